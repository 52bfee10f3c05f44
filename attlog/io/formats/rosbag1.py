"""ROS 1 bag (docs/formats.md, "ROS bags"): the IMU and magnetometer topics, read with rosbags
and converted as MCAP's ROS 2 channels are (attlog.io.rosbag)."""
from __future__ import annotations

from typing import Any

NAME = "rosbag1"
DESCRIPTION = "ROS 1 bag (.bag: sensor_msgs/Imu, MagneticField)"
SUFFIXES = (".bag",)
MAGIC = b"#ROSBAG V2.0\n"  # attlog.io.rosbag.ROSBAG1_MAGIC
AUTO = True


def detect(head: bytes) -> bool:
    return head.startswith(MAGIC)


def read(source: Any, label: str, *, imu_topic: str | None = None, mag_topic: str | None = None,
         time: str = "header", frame: str | None = None, **_: Any) -> Any:
    """The IMU (and magnetometer) topic (attlog.io.rosbag.read_bag_source)."""
    from ..rosbag import read_bag_source  # numpy, rosbags: not at `attlog --help` (base.py)

    return read_bag_source(source, NAME, label, imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame)


def info(path: str) -> dict[str, Any]:
    """attlog.io.rosbag.rosbag_info: topics, types, message counts."""
    from ..rosbag import rosbag_info  # as in read

    return rosbag_info(path, NAME)
