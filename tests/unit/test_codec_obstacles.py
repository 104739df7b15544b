"""primitive_to_dict is the exact inverse of parse_obstacle."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.codec.obstacles import parse_obstacle, primitive_to_dict
from apf_companion.errors import ReportError
from apf_companion.geometry import KINDS, Kind, Primitive

coord = st.floats(-1e6, 1e6)


@st.composite
def primitives(draw: st.DrawFn) -> Primitive:
    kind: Kind = draw(st.sampled_from(KINDS))
    dim = 2 if kind == "polygon" else draw(st.sampled_from([2, 3]))
    count = {"point": 1, "sphere": 1, "segment": 2}.get(kind) or draw(
        st.integers(3 if kind == "polygon" else 2 if kind == "polyline" else 1, 8)
    )
    pts = np.array(draw(st.lists(st.tuples(*[coord] * dim), min_size=count, max_size=count)))
    radius = 0.0
    if kind == "sphere":
        radius = draw(st.floats(0.01, 100))
    elif kind in ("point", "segment", "polyline"):
        radius = draw(st.one_of(st.just(0.0), st.floats(0.01, 100)))
    return Primitive(kind, pts, radius)


@settings(max_examples=200, deadline=None)
@given(primitives())
def test_round_trip(p: Primitive) -> None:
    """parse_obstacle(primitive_to_dict(p)) has p's kind, points and radius."""
    back = parse_obstacle(primitive_to_dict(p), "o", ReportError)
    assert back.kind == p.kind and back.radius == p.radius
    np.testing.assert_array_equal(back.points, p.points)


def test_uninflated_point_has_no_r() -> None:
    """A point without inflation is written without r, as CONTRACT's example."""
    assert primitive_to_dict(Primitive("point", np.array([[1.0, 2.0]]))) == {
        "type": "point",
        "p": [1.0, 2.0],
    }
