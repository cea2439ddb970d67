"""MCAP bags of the machine, rosbag2-compatible (storage plugin `mcap`, Jazzy, metadata version 9).

Pure Python on numpy/the standard library plus the `mcap` package (records, chunks, indexes,
summaries; zstd through `zstandard`) and `yaml` for QoS and metadata: no rclpy import here, so
that `./pkm bag info/plot/repair` work without a ROS graph. The recorder and player nodes
(nodes/recorder_node.py, nodes/player_node.py) are thin wrappers over this package.

- schemas.py: full `ros2msg` definitions and RIHS01 type hashes from the installed share/ files.
- qos.py:     the `offered_qos_profiles` YAML exactly as rosbag2 writes it, and its parser.
- writer.py:  crash-safe rosbag2 MCAP writer of raw CDR on `mcap.writer.Writer` (small zstd chunks,
              queue + background flush + fsync).
- reader.py:  indexed reading of a finished bag (`mcap.reader.make_reader`), salvage of an
              unfinished one (`mcap.stream_reader.StreamReader`); used by info, plot, replay, repair.
- repair.py:  rewrites a truncated bag into a fully indexed one.
- info.py:    `ros2 bag info`-like summary.
- plot.py:    PNG figures of a machine run.
- summary.py: the run summary of `./pkm demo` (tracking error, margin minima, events).
"""
