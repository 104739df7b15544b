"""The distance to a few primitives without an index (pure numpy, no I/O).

Owns `distance_to`: what ``ObstacleSet.build(primitives).distance(position)`` answers, for the few
primitives of one report (the daemon asks it whether a report brings an obstacle closer, between
ticks, without building a snapshot). It sits beside `obstacles` at the top of the geometry
package: it may import the modules below it, and must not import anything above geometry
(planner, fusion, service, links) nor any I/O library.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from apf_companion.geometry.kernels import _TINY_LEN2, _polygon_edges, _polygon_signed
from apf_companion.geometry.prepared import _segment_rows
from apf_companion.geometry.primitives import FloatArray, Primitive, _as_query


def distance_to(primitives: tuple[Primitive, ...] | list[Primitive], position: FloatArray) -> float:
    """Signed surface distance from ``position`` to the nearest of ``primitives`` (inf if none):
    what ``ObstacleSet.build(primitives).distance(position)`` answers, without building an index.

    For a few primitives looked at once (one report, to tell whether it brings an obstacle
    closer): every element is evaluated, so the cost grows with the report, not with the map, and
    nothing is grouped or listed. Primitives of a few vertices are computed in Python floats
    (numpy's per-call overhead would be most of their cost), larger ones vectorised."""
    p = _as_query(position, "position")
    q = p.tolist()
    best = math.inf
    for prim in primitives:
        if prim.kind == "polygon":
            d = float(_polygon_signed(p[np.newaxis, :2], _polygon_edges(prim.points))[0][0])
        else:
            # A planar primitive spans every altitude; a 2-D query sees the projection.
            use = min(len(q), prim.dim)
            if prim.kind == "cloud":
                diff = prim.points[:, :use] - p[:use]
                d = math.sqrt(float(np.einsum("ij,ij->i", diff, diff).min()))
            elif prim.points.shape[0] <= _SMALL_PRIMITIVE_VERTICES:
                d = _capsules_distance(prim.points.tolist(), prim.kind, q[:use]) - prim.radius
            else:
                a, dirs = _segment_rows(prim)
                d = _capsule_rows_distance(a[:, :use], dirs[:, :use], p[:use]) - prim.radius
        if d < best:
            best = d
    return best


_SMALL_PRIMITIVE_VERTICES = 16  # up to this many vertices distance_to loops in Python floats


def _capsules_distance(points: list[list[float]], kind: str, q: list[float]) -> float:
    """Distance from q to a point's or sphere's centre, or to the nearest of a segment's or a
    polyline's segments (no inflation), in q's dimension."""
    n = len(q)
    if kind in ("point", "sphere") or len(points) == 1:
        return math.dist(q, points[0][:n])
    best = math.inf
    for a, b in itertools.pairwise(points):
        dd = 0.0
        rd = 0.0
        for i in range(n):
            di = b[i] - a[i]
            dd += di * di
            rd += (q[i] - a[i]) * di
        t = 0.0 if dd <= _TINY_LEN2 else min(1.0, max(0.0, rd / dd))
        d2 = 0.0
        for i in range(n):
            e = q[i] - a[i] - t * (b[i] - a[i])
            d2 += e * e
        if d2 < best:
            best = d2
    return math.sqrt(best)


def _capsule_rows_distance(starts: FloatArray, dirs: FloatArray, q: FloatArray) -> float:
    """Distance from q to the nearest of the segments starts -> starts + dirs (vectorised)."""
    len2 = np.einsum("ij,ij->i", dirs, dirs)
    rel = q - starts
    t = np.divide(
        np.einsum("ij,ij->i", rel, dirs), len2, out=np.zeros_like(len2), where=len2 > _TINY_LEN2
    )
    np.clip(t, 0.0, 1.0, out=t)
    rel -= t[:, np.newaxis] * dirs
    return math.sqrt(float(np.einsum("ij,ij->i", rel, rel).min()))
