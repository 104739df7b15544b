"""Obstacle primitives of CONTRACT section 3 and the distances to them (pure numpy, no I/O).

A primitive is given in 2-D (it spans every altitude: distances are taken in the horizontal plane)
or in 3-D. Every primitive carries an inflation radius ``radius`` (the sphere's own radius for a
sphere; the optional ``r`` of point, segment and polyline; 0 for polygon and cloud).
"""

from __future__ import annotations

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
