"""Obstacle geometry (pure numpy, no I/O): primitives, their distances and the grid index.

The package, bottom to top (each module may import only those listed before it):

- `primitives`: `Primitive`, its kinds, `Nearest`, query-point validation;
- `grid`: the uniform grid over x, y whose cells list the items near them;
- `clusters`: cloud points grouped into field primitives (cell components), and their join;
- `kernels`: the element and polygon tables and the distance kernels that run on a block;
- `prepared`: `PreparedObstacles` (a batch grouped and listed) and the merge of parts;
- `obstacles`: `ObstacleSet`, the immutable indexed snapshot, with its point and segment queries;
- `distance`: `distance_to`, the same distance for a few primitives, without an index.

The public names are importable from here (``from apf_companion.geometry import ObstacleSet``).
The package must not import anything of apf_companion above it (planner, fusion, service,
config, links) nor any I/O library (pymavlink, zenoh).
"""

from apf_companion.geometry.clusters import cluster_points
from apf_companion.geometry.distance import distance_to
from apf_companion.geometry.obstacles import ObstacleSet
from apf_companion.geometry.prepared import PreparedObstacles
from apf_companion.geometry.primitives import KINDS, FloatArray, Kind, Nearest, Primitive

__all__ = [
    "KINDS",
    "FloatArray",
    "Kind",
    "Nearest",
    "ObstacleSet",
    "PreparedObstacles",
    "Primitive",
    "cluster_points",
    "distance_to",
]
