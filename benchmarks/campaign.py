"""The randomised campaign: seeded worlds at drone scale, flown offline and through the full stack.

A seeded generator draws worlds of one of six families (random spheres, a wall, a U pocket, an L
pocket, a narrow gap in a long wall, a goal next to a wall), each with some extra spheres of
clutter, randomly turned about the start. Only solvable worlds are kept: start and goal clear of
every obstacle and a reference path (`benchmarks/reference.py`, obstacles grown by the planner's
keep-out radius) exists. Each world is flown

- offline, by the thousand: `apf_companion.simulate.run` with the daemon's planner parameters;
  collisions and clearance are judged by the stub's world (`sitl.world.World`, its own index of
  the obstacles) along every step, with the vehicle's body radius;
- through the full stack, by the dozen: the SITL stub with the world and its range sensor on
  Zenoh, and the daemon (the end-to-end rig of `tests/e2e/rig.py`), which knows the obstacles
  only from the feed; collisions are the stub's, the path is the stub's logged track.

For each: success, collision, minimum clearance (body to surface), time (planning time offline,
flight time from the first navigating status to reached in the full stack), and path length over
the reference. Targets: 0 collisions, >= 99 % reached offline, 100 % in the full stack, median
path-length ratio <= 1.25. Exit status 1 when a target is missed.

    .venv/bin/python benchmarks/campaign.py [--offline N] [--full N] [--seed S] [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.geometry import FloatArray, Kind, ObstacleSet, Primitive
from apf_companion.planner import PlannerParams
from apf_companion.scenario import Scenario
from apf_companion.simulate import run
from benchmarks.reference import shortest_path
from sitl.world import World

BODY_RADIUS_M = 0.3  # the vehicle (vehicle.radius_m; the stub's robot_radius: collisions)
SAFETY_MARGIN_M = 0.3  # control.safety_margin_m
KEEP_OUT_M = BODY_RADIUS_M + SAFETY_MARGIN_M  # the planner's robot radius, and the reference's
G0_M = 2.0  # planner influence distance
STEP_M = 0.2  # planner step
GOAL_TOLERANCE_M = 0.3
REACHED_SLACK_M = 0.3  # full stack: the vehicle may settle this far past the daemon's tolerance
MAX_STEPS = 3000  # offline: 600 m of steps, 40 times the longest straight line
WALL_RADIUS_M = 0.1  # walls are segments of this inflation radius (20 cm thick)
CLEAR_ENDS_M = KEEP_OUT_M + 0.1  # start and goal keep at least this from every surface
OFFLINE_LENGTH_M = (8.0, 14.0)  # straight-line distance from start to goal
FULL_LENGTH_M = (6.0, 9.0)  # full-stack flights stay short (real time)
FULL_SPEED_M_S = 3.0
FAMILIES = ("spheres", "wall", "u-pocket", "l-pocket", "gap", "goal-wall")
TARGET_SUCCESS_OFFLINE = 0.99
TARGET_MEDIAN_RATIO = 1.25


@dataclass(frozen=True, eq=False)
class CampaignWorld:
    """One generated world: start (0, 0), a goal, the obstacles, the reference path length."""

    name: str
    family: str
    start: FloatArray  # (2,)
    goal: FloatArray  # (2,)
    obstacles: tuple[Primitive, ...]
    reference_m: float

    def scenario(self) -> Scenario:
        """The world as a scenario with the daemon's planner: keep-out radius for the planner,
        the vehicle's body radius for collisions."""
        params = PlannerParams(
            g0=G0_M,
            step=STEP_M,
            goal_tolerance=GOAL_TOLERANCE_M,
            max_steps=MAX_STEPS,
            robot_radius_m=KEEP_OUT_M,
        )
        return Scenario(self.name, self.start, self.goal, BODY_RADIUS_M, params, self.obstacles)

    def stub_world(self) -> World:
        """The stub's world of these obstacles (its own index, as `sitl.world.load_world`)."""
        index = ObstacleSet.build(self.obstacles, cell_size_m=G0_M)
        start = (float(self.start[0]), float(self.start[1]), 0.0)
        return World(self.name, start, BODY_RADIUS_M, self.obstacles, index)

    def scenario_yaml(self) -> dict[str, Any]:
        """The scenario file for the stub (``--world``)."""
        return {
            "name": self.name,
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
            "robot_radius": BODY_RADIUS_M,
            "planner": {"g0": G0_M, "step": STEP_M, "goal_tolerance": GOAL_TOLERANCE_M},
            "obstacles": [_obstacle_yaml(p) for p in self.obstacles],
        }


def _obstacle_yaml(prim: Primitive) -> dict[str, Any]:
    pts = prim.points.tolist()
    if prim.kind == "sphere":
        return {"type": "sphere", "c": pts[0], "r": prim.radius}
    if prim.kind == "polygon":
        return {"type": "polygon", "points": pts}
    if prim.kind == "segment":
        return {"type": "segment", "a": pts[0], "b": pts[1], "r": prim.radius}
    return {"type": prim.kind, "points": pts, "r": prim.radius}


# --- the generator ---------------------------------------------------------------------------


def _sphere(rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float]) -> Primitive:
    centre = [rng.uniform(*x), rng.uniform(*y)]
    return Primitive("sphere", np.array([centre]), float(rng.uniform(0.3, 1.2)))


def _wall(points: Sequence[Sequence[float]]) -> Primitive:
    kind: Kind = "segment" if len(points) == 2 else "polyline"
    return Primitive(kind, np.array(points, dtype=np.float64), WALL_RADIUS_M)


def _family_obstacles(rng: np.random.Generator, family: str, d: float) -> list[Primitive]:
    """The family's structure in the canonical frame: start (0, 0), goal (d, 0)."""
    if family == "spheres":
        n = int(rng.integers(3, 9))
        return [_sphere(rng, (1.5, d - 1.5), (-2.5, 2.5)) for _ in range(n)]
    if family == "wall":  # across the line, possibly tilted, ends at random distances
        x0 = rng.uniform(0.35, 0.65) * d
        a, b = rng.uniform(0.5, 4.0), rng.uniform(0.5, 4.0)
        tilt = rng.uniform(-0.5, 0.5)
        return [_wall([[x0 - a * tilt, -a], [x0 + b * tilt, b]])]
    if family == "u-pocket":  # open towards the start, the line runs into it
        width, depth = rng.uniform(1.8, 4.0), rng.uniform(1.2, 3.0)
        x0 = rng.uniform(0.3, 0.5) * d
        yc = rng.uniform(-0.3, 0.3) * width
        lo, hi = yc - width / 2, yc + width / 2
        return [_wall([[x0, lo], [x0 + depth, lo], [x0 + depth, hi], [x0, hi]])]
    if family == "l-pocket":  # a wall across and a return towards the start on one side
        x0 = rng.uniform(0.4, 0.65) * d
        a, b, depth = rng.uniform(0.5, 2.0), rng.uniform(1.0, 3.0), rng.uniform(1.0, 2.5)
        side = 1.0 if rng.random() < 0.5 else -1.0
        return [_wall([[x0 - depth, side * b], [x0, side * b], [x0, -side * a]])]
    if family == "gap":  # a long wall with one gap a little wider than the keep-out
        x0 = rng.uniform(0.35, 0.65) * d
        width = 2 * (KEEP_OUT_M + WALL_RADIUS_M) + rng.uniform(0.3, 1.2)
        yg = rng.uniform(-2.0, 2.0)
        return [
            _wall([[x0, -6.0], [x0, yg - width / 2]]),
            _wall([[x0, yg + width / 2], [x0, 6.0]]),
        ]
    if family == "goal-wall":  # the goal a little farther than the keep-out from a wall
        gap = KEEP_OUT_M + WALL_RADIUS_M + rng.uniform(0.15, 0.6)
        if rng.random() < 0.5:  # behind the goal
            return [_wall([[d + gap, rng.uniform(-3.0, -1.0)], [d + gap, rng.uniform(1.0, 3.0)]])]
        side = 1.0 if rng.random() < 0.5 else -1.0  # beside it, along the approach
        return [_wall([[d - rng.uniform(2.0, 4.0), side * gap], [d + 1.5, side * gap]])]
    raise ValueError(f"unknown family {family!r}")


def _turn(points: FloatArray, angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.asarray(points @ np.array([[c, s], [-s, c]]), dtype=np.float64)


def make_world(
    rng: np.random.Generator,
    family: str,
    length_m: tuple[float, float] = OFFLINE_LENGTH_M,
    name: str = "world",
) -> CampaignWorld | None:
    """One world of ``family`` drawn from ``rng``, or None when the draw is not solvable (a start
    or goal too close to an obstacle, or no reference path)."""
    d = float(rng.uniform(*length_m))
    prims = _family_obstacles(rng, family, d)
    prims += [_sphere(rng, (1.5, d - 1.5), (-4.0, 4.0)) for _ in range(int(rng.integers(0, 4)))]
    angle = float(rng.uniform(-math.pi, math.pi))
    turned = tuple(Primitive(p.kind, _turn(p.points, angle), p.radius) for p in prims)
    start = np.zeros(2)
    goal = _turn(np.array([[d, 0.0]]), angle)[0]
    index = ObstacleSet.build(turned, cell_size_m=G0_M)
    if min(index.distance(start), index.distance(goal)) < CLEAR_ENDS_M:
        return None
    reference = shortest_path(start, goal, turned, KEEP_OUT_M)
    if not reference.exists:
        return None
    return CampaignWorld(name, family, start, goal, turned, reference.length_m)


def first_world(
    seed: int, family: str, length_m: tuple[float, float] = FULL_LENGTH_M
) -> CampaignWorld:
    """The first solvable world of ``family`` drawn from a generator seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    while True:
        world = make_world(rng, family, length_m, name=f"{family}-{seed}")
        if world is not None:
            return world


def worlds(
    seed: int, count: int, length_m: tuple[float, float] = OFFLINE_LENGTH_M
) -> Iterator[CampaignWorld]:
    """``count`` solvable worlds, the families in turn, all drawn from one seeded generator."""
    rng = np.random.default_rng(seed)
    made = 0
    while made < count:
        family = FAMILIES[made % len(FAMILIES)]
        world = make_world(rng, family, length_m, name=f"{family}-{seed}-{made}")
        if world is not None:
            made += 1
            yield world


# --- the runs --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """One flight of one world."""

    name: str
    family: str
    reached: bool
    collided: bool
    min_clearance_m: float  # body to surface: negative is a collision
    time_s: float  # offline: planning time; full stack: flight time
    path_m: float
    reference_m: float
    detail: str = ""  # the planner's final status, or the daemon's last state and reason

    @property
    def ratio(self) -> float:
        return self.path_m / self.reference_m if self.reached else math.nan


def path_clearance_m(world: World, track: FloatArray) -> float:
    """The smallest body-to-surface distance along a track of positions (every leg checked, by
    the stub's own geometry: sitl.measure)."""
    return world.track_clearance(track) - world.robot_radius_m


def fly_offline(world: CampaignWorld) -> Outcome:
    """The planner alone (`simulate.run`), judged by the stub's world."""
    began = time.perf_counter()
    result = run(world.scenario())
    elapsed = time.perf_counter() - began
    clearance = path_clearance_m(world.stub_world(), result.positions[:, :2])
    return Outcome(
        world.name,
        world.family,
        result.reached,
        clearance < 0.0,
        clearance,
        elapsed,
        result.path_length,
        world.reference_m,
        result.status,
    )


def fly_full_stack(world: CampaignWorld, tmp: Path, flavor: str = "ardupilot") -> Outcome:
    """The stub with the world and its sensor feed, and the daemon, on loopback (the e2e rig);
    the daemon knows the obstacles only from the feed."""
    from tests.e2e.rig import rig  # the rig imports zenoh and pymavlink: only for these runs

    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / f"{world.name}.yaml"
    path.write_text(yaml.safe_dump(world.scenario_yaml()), encoding="utf-8")
    timeout_s = 30.0 + 3.0 * world.reference_m / 1.0
    reached = False
    detail = ""
    with rig(tmp, path, flavor=flavor) as r:
        r.start_daemon_thread(
            {
                "vehicle": {"radius_m": BODY_RADIUS_M},
                "planner": {"g0": G0_M, "step": STEP_M, "goal_tolerance": GOAL_TOLERANCE_M},
                "control": {"safety_margin_m": SAFETY_MARGIN_M, "max_speed_m_s": FULL_SPEED_M_S},
                "mission": {"goal": world.goal.tolist()},
            }
        )
        try:
            r.wait_state("reached", timeout_s)
            reached = True
        except AssertionError:
            last = r.status.latest() or {}
            detail = f"{last.get('state')}: {last.get('reason')}"
        truth = r.sitl.truth()
        statuses = r.status.all()
    log = r.sitl_log()  # once the stub has stopped: its log is complete and flushed
    ticks = [line for line in log if "position" in line]
    track = np.array([line["position"][:2] for line in ticks]).reshape(-1, 2)
    legs = np.diff(track, axis=0)
    stamps = [s["stamp"] for s in statuses if s["state"] == "navigating"]
    done = [s["stamp"] for s in statuses if s["state"] == "reached"]
    flight_s = done[0] - stamps[0] if reached and stamps and done else math.nan
    at_goal = float(np.linalg.norm(np.array(truth.position[:2]) - world.goal))
    reached = reached and at_goal <= GOAL_TOLERANCE_M + REACHED_SLACK_M
    collided = truth.collisions > 0 or any(line.get("collision") for line in ticks)
    return Outcome(
        world.name,
        world.family,
        reached,
        collided,
        path_clearance_m(world.stub_world(), track),
        flight_s,
        float(np.linalg.norm(legs, axis=1).sum()),
        world.reference_m,
        detail or f"reached, {at_goal:.2f} m from the goal",
    )


# --- the table -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Summary:
    """Figures over a set of outcomes."""

    runs: int
    reached: int
    collisions: int
    min_clearance_m: float
    median_ratio: float
    p90_ratio: float
    max_ratio: float
    median_time_s: float

    @classmethod
    def of(cls, outcomes: Sequence[Outcome]) -> Summary:
        ratios = np.array([o.ratio for o in outcomes if o.reached])
        times = np.array([o.time_s for o in outcomes if math.isfinite(o.time_s)])

        def pct(values: FloatArray, q: float) -> float:
            return float(np.percentile(values, q)) if len(values) else math.nan

        return cls(
            runs=len(outcomes),
            reached=sum(o.reached for o in outcomes),
            collisions=sum(o.collided for o in outcomes),
            min_clearance_m=min((o.min_clearance_m for o in outcomes), default=math.inf),
            median_ratio=pct(ratios, 50),
            p90_ratio=pct(ratios, 90),
            max_ratio=float(ratios.max()) if len(ratios) else math.nan,
            median_time_s=pct(times, 50),
        )

    @property
    def success(self) -> float:
        return self.reached / self.runs if self.runs else math.nan


def table(title: str, outcomes: Sequence[Outcome], time_label: str, time_scale: float) -> str:
    """One row per family and a total row."""
    head = (
        f"{title}\n{'family':10} {'runs':>5} {'reached':>8} {'collisions':>10} "
        f"{'min clr m':>9} {'ratio p50':>9} {'p90':>6} {'max':>6} {time_label:>10}"
    )
    rows = [head]
    groups = [(f, [o for o in outcomes if o.family == f]) for f in FAMILIES]
    for label, group in [*groups, ("all", list(outcomes))]:
        if not group:
            continue
        s = Summary.of(group)
        rows.append(
            f"{label:10} {s.runs:>5} {s.reached:>8} {s.collisions:>10} {s.min_clearance_m:>9.3f} "
            f"{s.median_ratio:>9.3f} {s.p90_ratio:>6.3f} {s.max_ratio:>6.3f} "
            f"{s.median_time_s * time_scale:>10.1f}"
        )
    return "\n".join(rows)


def targets(offline: Sequence[Outcome], full: Sequence[Outcome]) -> list[tuple[str, bool]]:
    """Each target of issue 6 and whether it was met (full-stack ones only when flown)."""
    checks = []
    everything = [*offline, *full]
    checks.append(("0 collisions", sum(o.collided for o in everything) == 0))
    if offline:
        s = Summary.of(offline)
        checks.append((f"offline success >= 99 % ({s.success:.1%})", s.success >= 0.99))
        checks.append(
            (f"offline median ratio <= 1.25 ({s.median_ratio:.3f})", s.median_ratio <= 1.25)
        )
    if full:
        s = Summary.of(full)
        checks.append((f"full-stack success 100 % ({s.reached}/{s.runs})", s.reached == s.runs))
        checks.append(
            (f"full-stack median ratio <= 1.25 ({s.median_ratio:.3f})", s.median_ratio <= 1.25)
        )
    return checks


def _failures(outcomes: Sequence[Outcome]) -> list[str]:
    return [
        f"  {o.name}: {'COLLIDED ' if o.collided else ''}"
        f"{'reached' if o.reached else 'not reached'} ({o.detail}), "
        f"path {o.path_m:.2f} m / reference {o.reference_m:.2f} m, "
        f"min clearance {o.min_clearance_m:.3f} m"
        for o in outcomes
        if o.collided or not o.reached
    ]


def _each(
    items: Sequence[CampaignWorld], fly: Callable[[CampaignWorld], Outcome], every: int
) -> list[Outcome]:
    out = []
    for i, world in enumerate(items, 1):
        out.append(fly(world))
        if every and i % every == 0:
            print(f"  ... {i}/{len(items)}", file=sys.stderr, flush=True)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--offline", type=int, default=1000, help="offline worlds (1000)")
    parser.add_argument("--full", type=int, default=12, help="full-stack flights (12)")
    parser.add_argument("--seed", type=int, default=1, help="generator seed (1)")
    parser.add_argument("--quick", action="store_true", help="100 offline worlds, 2 flights")
    args = parser.parse_args(argv)
    n_offline, n_full = (100, 2) if args.quick else (args.offline, args.full)
    began = time.perf_counter()
    offline_worlds = list(worlds(args.seed, n_offline))
    generated_s = time.perf_counter() - began
    print(
        f"campaign seed {args.seed}: {n_offline} offline worlds ({generated_s:.1f} s to draw "
        f"and solve), {n_full} full-stack flights; body {BODY_RADIUS_M} m, keep-out "
        f"{KEEP_OUT_M} m, g0 {G0_M} m, step {STEP_M} m",
        flush=True,
    )
    offline = _each(offline_worlds, fly_offline, every=250)
    print(table("\noffline (simulate.run)", offline, "plan ms", 1000.0), flush=True)
    full: list[Outcome] = []
    if n_full:
        # A generator of its own (seed + 1000), so that --offline does not change these worlds.
        full_worlds = list(worlds(args.seed + 1000, n_full, FULL_LENGTH_M))
        with tempfile.TemporaryDirectory(prefix="apf-campaign-") as tmp:
            for i, world in enumerate(full_worlds):
                flavor = "ardupilot" if i % 2 == 0 else "px4"
                outcome = fly_full_stack(world, Path(tmp) / world.name, flavor)
                full.append(outcome)
                print(
                    f"  {world.name} ({flavor}): {'reached' if outcome.reached else 'NOT reached'}"
                    f", ratio {outcome.ratio:.3f}, clearance {outcome.min_clearance_m:.2f} m",
                    file=sys.stderr,
                    flush=True,
                )
        print(table("\nfull stack (stub + feed + daemon)", full, "flight s", 1.0))
    failures = _failures([*offline, *full])
    if failures:
        print("\nnot reached or collided:\n" + "\n".join(failures))
    checks = targets(offline, full)
    print("\ntargets: " + "; ".join(f"{what}: {'met' if ok else 'MISSED'}" for what, ok in checks))
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
