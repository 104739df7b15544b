"""Obstacle primitives of docs/interfaces.md and the answer of a query (pure numpy, no I/O).

A primitive is given in 2-D (it spans every altitude: distances are taken in the horizontal plane)
or in 3-D. Every primitive carries an inflation radius ``radius`` (the sphere's own radius for a
sphere; the optional ``r`` of point, segment and polyline; 0 for polygon and cloud).

Owns `Primitive`, its kinds, `Nearest` (one query's answer) and the validation of a query point.
Imports only numpy: it is the bottom of the geometry package, which every other module of it (and
the codec, the planner, the stub) builds on; it must import nothing of apf_companion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

Kind = Literal["point", "sphere", "segment", "polyline", "polygon", "cloud"]
KINDS: tuple[Kind, ...] = ("point", "sphere", "segment", "polyline", "polygon", "cloud")


@dataclass(frozen=True, eq=False)
class Primitive:
    """One obstacle as reported: kind, vertices (K, d) with d in {2, 3}, inflation radius.

    - point: K = 1; sphere: K = 1 (the centre), ``radius`` > 0 is the sphere's (a disc in 2-D);
    - segment: K = 2; polyline: K >= 2, closed (a ring wall) when the last vertex repeats the first;
    - polygon: K >= 3, a solid footprint, always planar (its vertices' z, if any, are dropped);
    - cloud: K >= 1 sampled surface points, grouped into primitives before the field is evaluated.
    """

    kind: Kind
    points: FloatArray
    radius: float = 0.0

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64, copy=True)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 1:
            raise ValueError(f"points must be (K, 2) or (K, 3), got shape {pts.shape}")
        if self.kind == "polygon":
            pts = pts[:, :2].copy()
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def dim(self) -> int:
        """2 for a planar primitive (spans every altitude), 3 otherwise."""
        return int(self.points.shape[1])

    @property
    def closed(self) -> bool:
        """True for a polyline whose last vertex repeats its first (a ring wall)."""
        return (
            self.kind == "polyline"
            and self.points.shape[0] >= 3
            and bool(np.array_equal(self.points[0], self.points[-1]))
        )

    def translated(self, offset: FloatArray) -> Primitive:
        """The same primitive moved by ``offset`` (only its first ``dim`` components are used)."""
        shift = np.asarray(offset, dtype=np.float64)[: self.dim]
        return Primitive(self.kind, self.points + shift, self.radius)


@dataclass(frozen=True, eq=False)
class Nearest:
    """One entry per field primitive within a query radius: nearest surface point (P, d), signed
    surface distance (P,) (negative inside, inflation subtracted) and unit normal e_OR (P, d) from
    the obstacle to the query point (out of the solid for a point inside it)."""

    points: FloatArray
    distances: FloatArray
    normals: FloatArray

    def __len__(self) -> int:
        return int(self.distances.shape[0])


def _frozen(shape: tuple[int, ...]) -> FloatArray:
    arr = np.zeros(shape)
    arr.setflags(write=False)
    return arr


# The empty answers are shared (read-only): most queries in open space return one of them.
_EMPTY_NEAREST = {
    dim: Nearest(_frozen((0, dim)), _frozen((0,)), _frozen((0, dim))) for dim in (2, 3)
}


def _empty_nearest(dim: int) -> Nearest:
    return _EMPTY_NEAREST[dim]


def _as_query(position: FloatArray | list[float] | tuple[float, ...], what: str) -> FloatArray:
    """A query point as a float64 array of 2 or 3 finite coordinates (else ValueError)."""
    p = np.asarray(position, dtype=np.float64)
    if p.shape != (2,) and p.shape != (3,):
        raise ValueError(f"{what} must be a 2-D or 3-D point, got shape {p.shape}")
    # Python floats: cheaper than a numpy reduction at this size.
    if not all(map(math.isfinite, p.tolist())):
        raise ValueError(f"{what} must be finite, got {p.tolist()}")
    return p
