"""MCAP in and out (docs/mcap.md), one module per job:

* ``records``: the record layer, one validating pass over a file (walk_mcap, WalkResult, the
  channels' roles, chunk decompression within limits, damage found and where reading stopped);
* ``decoders``: message payloads (ROS 2 CDR, JSON, protobuf) → columns, batch by batch;
* ``ros_cdr``: the fixed-layout numpy CDR decoder and encoder of sensor_msgs Imu / MagneticField;
* ``reader``: read_mcap_log, an MCAP file's IMU and magnetometer channels → ImuLog (frames,
  units, time base);
* ``info``: mcap_info, what `attlog info` shows of an MCAP file;
* ``writer``: write_mcap_result (the attitude for Foxglove) and write_mcap_log (an ImuLog as a
  ROS 2 bag).

The mcap, mcap_ros2 and protobuf libraries load only when a file is read or written.
"""
