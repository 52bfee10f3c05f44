"""MCAP (docs/mcap.md): ROS 2 / Foxglove recordings in (their IMU and magnetometer channels)
and out (a run's estimate as a ROS 2 bag, or for Foxglove; a log as a ROS 2 bag); attlog.io.mcap."""
from __future__ import annotations

import os
from typing import Any

NAME = "mcap"
DESCRIPTION = "MCAP recording (ROS 2 CDR, JSON or protobuf IMU / MagneticField channels)"
SUFFIXES = (".mcap",)
MAGIC = b"\x89MCAP0\r\n"  # the MCAP magic (attlog.io.mcap.records.MCAP_MAGIC)
AUTO = True

OUTPUT_SUFFIXES = (".mcap",)
TABLE = False  # a file of channels, not a table: no column selection

#: What a run's .mcap holds (docs/mcap.md): "ros2" (default) a ROS 2 bag (tf2_msgs/TFMessage,
#: sensor_msgs/Imu, geometry_msgs/Vector3Stamped; CDR), written as the run streams; "foxglove"
#: JSON foxglove.FrameTransform / PoseInFrame and every output column, written from the whole
#: estimate.
PROFILES = ("ros2", "foxglove")


def detect(head: bytes) -> bool:
    return head.startswith(MAGIC)


def read(source: Any, label: str, *, imu_topic: str | None = None, mag_topic: str | None = None,
         time: str = "header", frame: str | None = None, **_: Any) -> Any:
    """The IMU (and magnetometer) channel; stdin is spooled to a temporary file first (the
    reader needs a file)."""
    from ...atomic import discard_spool, spool_stdin
    from ..mcap.reader import read_mcap_log  # numpy, then mcap: not at `attlog --help` (base.py)

    temporary = not isinstance(source, (str, os.PathLike))
    path = str(spool_stdin(source)) if temporary else str(source)
    try:
        return read_mcap_log(path, imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame)
    finally:
        if temporary:
            discard_spool(path)


def info(path: str) -> dict[str, Any]:
    """attlog.io.mcap.info.mcap_info: channels, schemas, chunks, CRCs, index, damage."""
    from ..mcap.info import mcap_info  # as in read

    return mcap_info(path)


def write(*args: Any, **kwargs: Any) -> Any:
    """attlog.io.mcap.writer.write_mcap_log: a log as a ROS 2 bag."""
    from ..mcap.writer import write_mcap_log  # as in read

    return write_mcap_log(*args, **kwargs)


def write_log(path: str, log: Any, *, protect: Any = ()) -> dict[str, int]:
    if str(path) == "-":
        from ...errors import LogFormatError  # not at the top: `attlog --help` reads this module

        raise LogFormatError("MCAP output needs a file path, not '-'")
    _, written = write(path, log, protect=protect)
    return written


def write_result(path: str, est: Any, *, profile: str = "ros2", world: str = "ned", **kwargs: Any) -> Any:
    """A run's estimate held in memory: attlog.io.mcap.ros2_result.write_mcap_ros2 (profile
    "ros2"), or attlog.io.mcap.writer.write_mcap_result for Foxglove (profile "foxglove")."""
    if profile == "foxglove":
        from ..mcap.writer import write_mcap_result  # as in read

        return write_mcap_result(path, est, world=world, **kwargs)
    from ..mcap.ros2_result import write_mcap_ros2  # as in read

    return write_mcap_ros2(path, est, **kwargs)


def open_result(path: str, log_meta: Any, init_mode: str, meta: Any, *, protect: Any = ()) -> Any:
    """attlog.io.mcap.ros2_result.open_ros2_result: a ROS 2 bag written chunk by chunk."""
    from ..mcap.ros2_result import open_ros2_result  # as in read

    return open_ros2_result(path, log_meta, init_mode, meta, protect=protect)
