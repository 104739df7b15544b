"""Fusion of the obstacle feeds into the one snapshot the planner reads (docs/interfaces.md).

- `core`: `Fusion` (sources, policies, liveliness, other vehicles and the `Snapshot`), the one
  class the daemon holds;
- `parts`: the reports prepared for the snapshot's index in parts, kept while unchanged;
- `poses`: the vehicle's recent poses, for reports stamped in the body frame;
- `ros2`: ROS 2 sensor messages placed in local NED (mounts, cameras, memory, thinning).

Pure: no I/O, no clocks (time is a parameter). Imports geometry, config, codec, frames and memory;
never the links, the service or the daemon.
"""

from apf_companion.fusion.core import SHARED_PREFIX, Fusion, Snapshot, SourceStatus
from apf_companion.fusion.poses import POSE_HISTORY_LEN, POSE_TOLERANCE_S, PoseHistory
from apf_companion.fusion.ros2 import DEPTH_COLUMNS, ROS2_VOXEL_M, Ros2Returns, _thin

__all__ = [
    "DEPTH_COLUMNS",
    "POSE_HISTORY_LEN",
    "POSE_TOLERANCE_S",
    "ROS2_VOXEL_M",
    "SHARED_PREFIX",
    "Fusion",
    "PoseHistory",
    "Ros2Returns",
    "Snapshot",
    "SourceStatus",
    "_thin",
]
