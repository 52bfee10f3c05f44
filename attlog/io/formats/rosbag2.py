"""rosbag2 SQLite bag (docs/formats.md, "ROS bags"): the IMU and magnetometer topics, read with rosbags
and converted as MCAP's ROS 2 channels are (attlog.io.rosbag)."""
from __future__ import annotations

from typing import Any

NAME = "rosbag2"
DESCRIPTION = "rosbag2 SQLite bag (.db3: sensor_msgs/Imu, MagneticField in CDR)"
SUFFIXES = (".db3",)
MAGIC = None  # an SQLite file holding rosbag2's tables: detect
_SQLITE = b"SQLite format 3\x00"
_TABLES = (b"CREATE TABLE topics", b"CREATE TABLE messages")  # in the file's first page (its schema)
AUTO = True


def detect(head: bytes) -> bool:
    """An SQLite file whose schema has rosbag2's topics and messages tables (attlog.io.rosbag)."""
    return head.startswith(_SQLITE) and all(t in head for t in _TABLES)


def read(source: Any, label: str, *, imu_topic: str | None = None, mag_topic: str | None = None,
         time: str = "header", frame: str | None = None, **_: Any) -> Any:
    """The IMU (and magnetometer) topic (attlog.io.rosbag.read_bag_source)."""
    from ..rosbag import read_bag_source  # numpy, rosbags: not at `attlog --help` (base.py)

    return read_bag_source(source, NAME, label, imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame)


def info(path: str) -> dict[str, Any]:
    """attlog.io.rosbag.rosbag_info: topics, types, message counts."""
    from ..rosbag import rosbag_info  # as in read

    return rosbag_info(path, NAME)
