"""The stub's own geometry (sitl/measure.py) against the product's, by property tests: the judge
of every flight measures with code of its own, and the two must agree, so that a distance bug in
either shows here instead of blinding the planner and its judge together."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.proximity import obstacle_distance
from sitl.measure import SAMPLE_M, Measure, Scanner
from tests.unit.test_geometry import SETTINGS, point_of, primitives

SOLID = ("point", "sphere", "segment", "polyline", "polygon")


@SETTINGS
@given(st.lists(primitives(SOLID), min_size=1, max_size=5), st.sampled_from((2, 3)), st.data())
def test_clearance_is_the_products_distance(
    prims: list[Primitive], dim: int, data: st.DataObject
) -> None:
    """Every kind but the cloud (which the product groups into its field primitives): the
    same signed distance, to rounding, in 2-D and 3-D."""
    q = np.array(data.draw(point_of(dim)))
    judge = Measure.of(prims).clearance(q)
    product = ObstacleSet.build(prims).distance(q)
    assert math.isclose(judge, product, abs_tol=1e-9), (judge, product)


@SETTINGS
@given(st.lists(point_of(3), min_size=1, max_size=40), st.sampled_from((2, 3)), st.data())
def test_a_cloud_is_its_points(points: list[list[float]], dim: int, data: st.DataObject) -> None:
    """A cloud's clearance is the distance to its nearest point; the product's grouped field
    (segments through its clusters) is never farther."""
    cloud = Primitive("cloud", np.array(points)[:, :dim])
    q = np.array(data.draw(point_of(dim)))
    judge = Measure.of([cloud]).clearance(q)
    nearest = float(np.min(np.linalg.norm(cloud.points - q, axis=1)))
    assert math.isclose(judge, nearest, abs_tol=1e-9), (judge, nearest)
    assert ObstacleSet.build([cloud]).distance(q) <= judge + 1e-9


@SETTINGS
@given(
    st.lists(primitives(SOLID), min_size=1, max_size=4),
    point_of(2),
    point_of(2),
)
def test_track_clearance_within_its_sampling_of_the_products(
    prims: list[Primitive], a: list[float], b: list[float]
) -> None:
    """Along a leg: never below the product's exact segment clearance, at most half a sample
    above it."""
    judge = Measure.of(prims).track_clearance(np.array([a, b]))
    product = ObstacleSet.build(prims).segment_clearance(np.array(a), np.array(b))
    assert product - 1e-9 <= judge <= product + SAMPLE_M / 2 + 1e-9, (judge, product)


@SETTINGS
@given(
    st.lists(primitives(), min_size=1, max_size=4),
    point_of(3),
    st.floats(-math.pi, math.pi),
)
def test_scan_is_the_products_obstacle_distance(
    prims: list[Primitive], position: list[float], yaw: float
) -> None:
    """Every element of the stub's scan is the product's OBSTACLE_DISTANCE element, to a cm of
    rounding (a distance on a whole cm floors either way); 'nothing within range' and
    'inside' alike."""
    # not grazing a surface (within 1e-9 m, where touching or not is rounding's to decide),
    # judged where the scan is taken: at the vehicle's altitude (a 2-D query would call the
    # vehicle inside a sphere above it and let a point 1e-108 m from it through)
    assume(abs(Measure.of(prims).clearance(np.array(position))) > 1e-9)
    min_m, max_m = 0.2, 6.0
    judge = Scanner.of(prims).scan_cm(np.array(position), yaw, 0.0, min_m, max_m)
    product = obstacle_distance(prims, np.array(position), yaw, 0.0, min_m, max_m).distances_cm
    for i, (j, p) in enumerate(zip(judge, product, strict=True)):
        assert abs(j - p) <= 1, (i, judge, product)


def test_the_judge_imports_none_of_the_products_distance_code() -> None:
    """sitl/measure.py and sitl/proximity.py take only the Primitive type from the product:
    no distance, index or OBSTACLE_DISTANCE code of it."""
    root = Path(__file__).resolve().parents[2] / "sitl"
    for name in ("measure.py", "proximity.py"):
        tree = ast.parse((root / name).read_text(encoding="utf-8"))
        taken = {
            (node.module, alias.name)
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("apf_companion")
            for alias in node.names
        }
        plain = [
            alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.Import)
            for alias in node.names
            if alias.name.startswith("apf_companion")
        ]
        assert taken <= {("apf_companion.geometry", "Primitive")} and not plain, (name, taken)
