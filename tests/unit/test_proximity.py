"""OBSTACLE_DISTANCE from the fused picture (apf_companion.proximity) and the proximity config."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from apf_companion.config import ConfigErrors, ProximityConfig, parse_config
from apf_companion.geometry import Primitive
from apf_companion.proximity import INCREMENT_DEG, SECTORS, SectorMap, obstacle_distance

HERE = np.array([0.0, 0.0, -5.0])


def cm_of(primitives: list[Primitive], yaw: float = 0.0, position: np.ndarray = HERE) -> list[int]:
    return list(obstacle_distance(primitives, position, yaw, 1.0, 0.2, 30.0).distances_cm)


def reference(a: np.ndarray, b: np.ndarray, r: float, samples: int = 4000) -> np.ndarray:
    """Per sector, the nearest of a dense sampling of a 2-D capsule's boundary (metres; inf)."""
    ts = np.linspace(0.0, 1.0, samples)
    centre = a[None, :] + ts[:, None] * (b - a)[None, :]
    angles = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * r
    pts = (centre[:, None, :] + ring[None, :, :]).reshape(-1, 2) if r > 0 else centre
    bearing = np.degrees(np.arctan2(pts[:, 1], pts[:, 0])) % 360.0
    sector = np.floor((bearing + INCREMENT_DEG / 2) / INCREMENT_DEG).astype(int) % SECTORS
    dist = np.hypot(pts[:, 0], pts[:, 1])
    out = np.full(SECTORS, np.inf)
    np.minimum.at(out, sector, dist)
    return out


class TestSectors:
    @given(
        distance=st.floats(2.0, 25.0),
        radius=st.floats(0.1, 1.5),
        yaw_deg=st.floats(-180.0, 180.0),
    )
    def test_a_sphere_straight_ahead_reads_in_sector_0(
        self, distance: float, radius: float, yaw_deg: float
    ) -> None:
        """Ahead along any heading: sector 0 reads the surface distance to the cm (floored)."""
        yaw = math.radians(yaw_deg)
        centre = HERE + np.array([math.cos(yaw), math.sin(yaw), 0.0]) * distance
        cm = cm_of([Primitive("sphere", centre[None, :], radius)], yaw)
        surface_cm = (distance - radius) * 100.0
        assert surface_cm - 1.01 <= cm[0] <= surface_cm + 0.01
        assert min(cm) == cm[0]

    @given(distance=st.floats(2.0, 25.0), yaw_deg=st.floats(-180.0, 180.0))
    def test_a_sphere_on_the_right_reads_in_sector_18(
        self, distance: float, yaw_deg: float
    ) -> None:
        """Right is 90 degrees clockwise from the nose: element 18; left is element 54."""
        yaw = math.radians(yaw_deg)
        right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        cm = cm_of([Primitive("sphere", (HERE + right * distance)[None, :], 0.5)], yaw)
        assert cm[18] == min(cm) and cm[0] == cm[36] == cm[54] == 3001
        assert abs(cm[18] - (distance - 0.5) * 100.0) <= 1.01
        cm = cm_of([Primitive("sphere", (HERE - right * distance)[None, :], 0.5)], yaw)
        assert cm[54] == min(cm) and cm[18] == 3001

    @settings(max_examples=40, deadline=None)
    @given(
        ax=st.floats(-20, 20),
        ay=st.floats(-20, 20),
        bx=st.floats(-20, 20),
        by=st.floats(-20, 20),
        r=st.sampled_from([0.0, 0.3, 1.0]),
    )
    def test_every_sector_matches_a_dense_sampling(
        self, ax: float, ay: float, bx: float, by: float, r: float
    ) -> None:
        """A capsule anywhere: each element is the nearest of its surface within +-2.5 degrees,
        as a dense sampling of that surface finds it (to the sampling's spacing and the cm)."""
        a, b = np.array([ax, ay]), np.array([bx, by])
        seg = b - a
        t = np.clip(-(a @ seg) / max(seg @ seg, 1e-12), 0.0, 1.0)
        if np.hypot(*(a + t * seg)) - r < 0.3:
            return  # the vehicle inside (or on) it: covered by test_inside_reads_min
        prim = Primitive("segment", np.array([[ax, ay], [bx, by]]), r)
        cm = np.array(cm_of([prim], 0.0, np.zeros(3)))
        ref = reference(a, b, r) * 100.0
        spacing_cm = 100.0 * (np.hypot(*seg) / 4000 + 2 * math.pi * r / 720) + 2.0
        for i in range(SECTORS):
            if ref[i] > 3000.0 + spacing_cm:
                assert cm[i] == 3001, i
            elif ref[i] < 2990.0:
                assert ref[i] - spacing_cm <= cm[i] <= ref[i] + 0.01, (i, cm[i], ref[i])

    def test_nothing_reads_max_plus_one_never_unknown(self) -> None:
        """Free space is max_distance + 1 (MAVLink), not UINT16_MAX (PX4: unknown = blocked)."""
        msg = obstacle_distance([], HERE, 0.0, 1.0, 0.2, 30.0)
        assert msg.distances_cm == (3001,) * SECTORS
        assert (msg.min_distance_cm, msg.max_distance_cm, msg.free_cm) == (20, 3000, 3001)
        far = Primitive("sphere", np.array([[40.0, 0.0, -5.0]]), 1.0)
        assert cm_of([far]) == [3001] * SECTORS

    def test_closer_than_min_reads_min(self) -> None:
        """A surface 5 cm away reads min_distance: ArduPilot ignores readings below it
        (AP_Proximity_MAV.cpp), and the obstacle must not vanish by coming closer."""
        cm = cm_of([Primitive("sphere", np.array([[1.05, 0.0, -5.0]]), 1.0)])
        assert cm[0] == 20

    def test_inside_reads_min(self) -> None:
        """Inside a solid polygon or a capsule: blocked every way."""
        square = Primitive(
            "polygon", np.array([[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]])
        )
        assert cm_of([square]) == [20] * SECTORS
        wall = Primitive("segment", np.array([[-3.0, 0.0], [3.0, 0.0]]), 0.5)
        assert cm_of([wall]) == [20] * SECTORS

    def test_altitude_band(self) -> None:
        """A 3-D obstacle counts only within band_m of the vehicle's altitude; 2-D always."""
        high = Primitive("sphere", np.array([[5.0, 0.0, -12.0]]), 1.0)  # surface 6 m above
        assert cm_of([high]) == [3001] * SECTORS
        near = Primitive("sphere", np.array([[5.0, 0.0, -6.9]]), 1.0)  # 0.9 m above: in band
        assert cm_of([near])[0] == 400
        flat = Primitive("point", np.array([[5.0, 0.0]]), 0.5)
        assert cm_of([flat], position=np.array([0.0, 0.0, -80.0]))[0] == 450
        cloud = Primitive("cloud", np.array([[4.0, 0.0, -5.0], [3.0, 0.0, -20.0]]))
        assert cm_of([cloud])[0] == 400  # the point 15 m up is ignored

    def test_a_wall_to_the_right(self) -> None:
        """A wall 5 m to the right, along the heading: element 18 is 5 m, 18 +- k reads the
        first hit on the nearer edge ray, 5 / cos(5k - 2.5 deg); the left half is free."""
        wall = Primitive("polyline", np.array([[-10.0, 5.0], [0.0, 5.0], [10.0, 5.0]]))
        cm = cm_of([wall], position=np.zeros(3))
        assert cm[18] == 500
        for k in range(1, 6):
            expected = 500.0 / math.cos(math.radians(5 * k - 2.5))
            assert abs(cm[18 + k] - expected) <= 1.0 and abs(cm[18 - k] - expected) <= 1.0
        assert all(v == 3001 for v in cm[37:72])

    def test_bad_pose_is_refused(self) -> None:
        with pytest.raises(ValueError):
            obstacle_distance([], np.array([0.0, math.nan, 0.0]), 0.0, 1.0, 0.2, 30.0)
        with pytest.raises(ValueError):
            obstacle_distance([], HERE, math.inf, 1.0, 0.2, 30.0)


class TestConfig:
    def test_defaults(self) -> None:
        assert parse_config({}).proximity == ProximityConfig(10.0, 0.2, 30.0, True)

    def test_values(self) -> None:
        data = {"proximity": {"to_autopilot_hz": 0, "min_distance_m": 0.5, "max_distance_m": 12}}
        assert parse_config(data).proximity == ProximityConfig(0.0, 0.5, 12.0, True)

    @pytest.mark.parametrize(
        ("body", "message"),
        [
            ({"to_autopilot_hz": -1}, "proximity.to_autopilot_hz: must be >= 0, got -1"),
            ({"to_autopilot_hz": True}, "proximity.to_autopilot_hz: expected a number"),
            ({"min_distance_m": 2, "max_distance_m": 1}, "proximity.max_distance_m: must be >"),
            ({"max_distance_m": 700}, "proximity.max_distance_m: must be <= 655"),
            ({"from_autopilot": "yes"}, "proximity.from_autopilot: must be true or false"),
            ({"rate": 3}, "proximity.rate: unknown key"),
        ],
    )
    def test_errors_name_the_key(self, body: dict[str, object], message: str) -> None:
        with pytest.raises(ConfigErrors) as caught:
            parse_config({"proximity": body})
        assert any(str(e).startswith(message) for e in caught.value.errors), caught.value


class TestClouds:
    @settings(max_examples=25, deadline=None)
    @given(
        ax=st.floats(-15, 15), ay=st.floats(-15, 15), bx=st.floats(-15, 15), by=st.floats(-15, 15)
    )
    def test_a_dense_cloud_along_a_wall_reads_as_the_wall(
        self, ax: float, ay: float, bx: float, by: float
    ) -> None:
        """Cloud points take the fast path (each in its bearing's sector): sampled along a wall
        every 5 mm they read as the wall's segment does, to the sampling."""
        a, b = np.array([ax, ay]), np.array([bx, by])
        seg = b - a
        t = np.clip(-(a @ seg) / max(seg @ seg, 1e-12), 0.0, 1.0)
        if np.hypot(*(a + t * seg)) < 0.5:
            return
        n = max(2, int(np.hypot(*seg) / 0.005))
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * seg[None, :]
        wall = cm_of([Primitive("segment", np.stack([a, b]))], 0.0, np.zeros(3))
        cloud = cm_of([Primitive("cloud", pts)], 0.0, np.zeros(3))
        for i in range(SECTORS):
            if wall[i] <= 2990:
                assert abs(cloud[i] - wall[i]) <= 2, (i, wall[i], cloud[i])


def _primitive(draw: st.DrawFn, span: float) -> Primitive:
    """Any kind, 2-D or 3-D, somewhere within ``span`` of the origin."""
    kind = draw(st.sampled_from(["point", "sphere", "segment", "polyline", "polygon", "cloud"]))
    dim = 2 if kind == "polygon" else draw(st.sampled_from([2, 3]))
    coord = st.floats(-span, span, allow_nan=False)
    centre = np.array([draw(coord) for _ in range(dim)])
    step = st.floats(-span / 4, span / 4, allow_nan=False)
    if kind in ("point", "sphere"):
        radius = draw(st.floats(0.05, 3.0)) if kind == "sphere" else draw(st.sampled_from([0, 0.4]))
        return Primitive(kind, centre[None, :], radius)
    if kind == "polygon":
        n = draw(st.integers(3, 7))
        angles = np.sort(
            np.array(draw(st.lists(st.floats(0, 2 * math.pi), min_size=n, max_size=n)))
        )
        size = draw(st.floats(0.5, 2 * span))  # up to well past max_distance: the vehicle inside
        ring = centre + size * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return Primitive(kind, ring)
    if kind == "cloud":
        seed = draw(st.integers(0, 2**32 - 1))
        n = draw(st.sampled_from([1, 20, 300, 2000]))  # 300 and 2,000: the grid's sizes
        spread = draw(st.floats(0.1, span))
        return Primitive(kind, centre + np.random.default_rng(seed).normal(0, spread, (n, dim)))
    n = 2 if kind == "segment" else draw(st.integers(2, 8))
    walk = np.cumsum(np.array([[draw(step) for _ in range(dim)] for _ in range(n)]), axis=0)
    return Primitive(kind, centre + walk, draw(st.sampled_from([0.0, 0.3])))


@st.composite
def _scenes(draw: st.DrawFn) -> tuple[list[tuple[Primitive, ...]], list[np.ndarray], float]:
    span = draw(st.sampled_from([5.0, 30.0, 120.0]))
    groups = [
        tuple(_primitive(draw, span) for _ in range(draw(st.integers(0, 5))))
        for _ in range(draw(st.integers(1, 4)))
    ]
    coord = st.floats(-span, span, allow_nan=False)
    dim = draw(st.sampled_from([2, 3]))
    path = [np.array([draw(coord) for _ in range(dim)]) for _ in range(draw(st.integers(1, 4)))]
    return groups, path, draw(st.sampled_from([10.0, 30.0, 30.004]))


class TestSectorMap:
    @settings(max_examples=150, deadline=None)
    @given(scene=_scenes(), yaw=st.floats(-math.pi, math.pi), band=st.sampled_from([0.0, 1.0]))
    # Subnormal body-frame coordinates: the kernels' products underflowed, so brute force and
    # map each read different nonsense; they are the vehicle's own position now.
    @example(
        scene=(
            [(Primitive("segment", np.array([[0.0, 0.0], [0.0, 3.27837412e-308]])),)],
            [np.array([2.9e-308, 2.9e-308])],
            10.0,
        ),
        yaw=0.0,
        band=0.0,
    )
    # The vehicle 2.4e-16 m from a polygon's vertex: its edges' bearings are rounding noise, far
    # wider than the pruning's slack, so the map missed rays the brute force hit.
    @example(
        scene=(
            [
                (
                    Primitive(
                        "polygon",
                        np.array(
                            [
                                [5.40302306e-01, 8.41470985e-01],
                                [5.40302306e-01, 8.41470985e-01],
                                [1.0, -2.44929360e-16],
                            ]
                        ),
                    ),
                    Primitive("point", np.array([[0.0, 0.0]])),
                )
            ],
            [np.array([1.0, 0.0])],
            10.0,
        ),
        yaw=0.0,
        band=0.0,
    )
    def test_the_same_message_as_cutting_everything_anew(
        self,
        scene: tuple[list[tuple[Primitive, ...]], list[np.ndarray], float],
        yaw: float,
        band: float,
    ) -> None:
        """Kept groups, gridded from their second message on, give the message of the brute
        force over every primitive, to the bit, wherever the vehicle goes; a group replaced by
        another object (a source's new report) is cut anew. (The second call at a position is
        the remembered message; the grid is looked up from the second position on.)"""
        groups, path, max_m = scene
        sectors = SectorMap()
        for k, position in enumerate(path):
            if k == 2:
                groups = [tuple(reversed(g)) for g in groups]  # new objects: new reports
            everything = [p for g in groups for p in g]
            expected = obstacle_distance(everything, position, yaw, band, 0.2, max_m)
            for _ in range(2):  # the message made, then the one remembered
                assert (
                    sectors.obstacle_distance(groups, position, yaw, band, 0.2, max_m) == expected
                )

    def test_the_same_inputs_give_the_remembered_message(self) -> None:
        """The same groups (the objects), pose and limits: the last message itself, not made
        again; any of them changed: made anew (and the brute force's)."""
        sectors = SectorMap()
        posts = (Primitive("sphere", np.array([[4.0, 1.0, -5.0]]), 0.5),)
        first = sectors.obstacle_distance([posts], HERE, 0.0, 1.0, 0.2, 30.0)
        assert sectors.obstacle_distance([posts], HERE.copy(), 0.0, 1.0, 0.2, 30.0) is first
        for groups, position, yaw, max_m in (
            ([posts], HERE, 0.1, 30.0),  # turned
            ([posts], HERE + np.array([0.01, 0.0, 0.0]), 0.0, 30.0),  # moved
            ([posts], HERE, 0.0, 3.0),  # another limit
            ([tuple(list(posts))], HERE, 0.0, 30.0),  # another report (a new object)
        ):
            msg = sectors.obstacle_distance(groups, position, yaw, 1.0, 0.2, max_m)
            everything = [p for g in groups for p in g]
            assert msg == obstacle_distance(everything, position, yaw, 1.0, 0.2, max_m)
            assert msg is not first
        moved = (Primitive("sphere", np.array([[2.0, 1.0, -5.0]]), 0.5),)
        assert sectors.obstacle_distance([moved], HERE, 0.0, 1.0, 0.2, 30.0) != first

    def test_a_replaced_group_reads_its_own_obstacles(self) -> None:
        """A group is kept by identity only: a new report of the same size elsewhere counts."""
        sectors = SectorMap()
        ahead = (Primitive("cloud", np.array([[5.0, y, -5.0] for y in np.linspace(-1, 1, 300)])),)
        for _ in range(3):
            cm = sectors.obstacle_distance([ahead], HERE, 0.0, 1.0, 0.2, 30.0).distances_cm
            assert cm[0] == 500
        behind = (Primitive("cloud", ahead[0].points * np.array([-1.0, 1.0, 1.0])),)
        cm = sectors.obstacle_distance([behind], HERE, 0.0, 1.0, 0.2, 30.0).distances_cm
        assert cm[36] == 500 and cm[0] == 3001

    def test_inside_a_polygon_whose_edges_are_all_far(self) -> None:
        """A solid footprint 1 km across around the vehicle blocks every way, though no edge
        lies within max_distance."""
        square = Primitive(
            "polygon",
            np.array([[-500.0, -500.0], [500.0, -500.0], [500.0, 500.0], [-500.0, 500.0]]),
        )
        sectors = SectorMap()
        for _ in range(2):
            msg = sectors.obstacle_distance([(square,)], HERE, 0.3, 1.0, 0.2, 30.0)
            assert msg.distances_cm == (20,) * SECTORS

    def test_far_out_obstacles_and_positions(self) -> None:
        """Beyond what a cell key holds (1e20 m out) the map still gives the brute force's
        message, and a vehicle position far beyond any obstacle is answered, not refused."""
        far = np.array([1e20, -3e20])
        ring = far + 5.0 * np.stack([np.cos(np.arange(300)), np.sin(np.arange(300))], axis=1)
        groups = [(Primitive("cloud", ring),), (Primitive("sphere", np.array([[2.0, 0.0]]), 0.5),)]
        sectors = SectorMap()
        for position in (np.array([*far, -5.0]), HERE, np.array([1e30, -1e30, -5.0])):
            expected = obstacle_distance(
                [p for g in groups for p in g], position, 0.2, 1.0, 0.2, 30.0
            )
            for _ in range(2):
                assert sectors.obstacle_distance(groups, position, 0.2, 1.0, 0.2, 30.0) == expected
