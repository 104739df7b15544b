"""Figures of a simulated run, as the paper draws them (figures 8-28): the path over the obstacles,
the attraction and repulsion energies against steps, and the potential surface.

Owns drawing only; matplotlib is an optional extra (``pip install 'apf-companion[plot]'``) and is
imported here, lazily, so that the planner and the daemon never need it.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from apf_companion.errors import InputError
from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.planner import PlannerKind, evaluate_field
from apf_companion.scenario import Scenario
from apf_companion.simulate import SimResult, build_obstacles

if TYPE_CHECKING:
    from apf_companion.record.read import Flight

SURFACE_GRID = 90  # grid points per side of the potential surface


def require_matplotlib() -> None:
    """Raise a clear `InputError` when the optional matplotlib extra is missing."""
    if importlib.util.find_spec("matplotlib") is None:
        raise InputError(
            "--plot",
            "needs matplotlib, the optional 'plot' extra: pip install 'apf-companion[plot]'",
        )


def plot_run(
    scenario: Scenario, result: SimResult, path: Path, obstacles: ObstacleSet | None = None
) -> None:
    """Write a PNG at ``path`` with the paper's three views of ``result`` on ``scenario``."""
    require_matplotlib()
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on a companion computer or in CI
    import matplotlib.pyplot as plt

    world = build_obstacles(scenario) if obstacles is None else obstacles
    fig = plt.figure(figsize=(16, 5.2))
    ax_path = fig.add_subplot(1, 3, 1)
    ax_energy = fig.add_subplot(1, 3, 2)
    ax_surface = fig.add_subplot(1, 3, 3, projection="3d")
    outcome = "reached" if result.reached else result.status
    fig.suptitle(f"{scenario.name}: {result.planner}, {outcome} in {result.steps} steps")
    _draw_path(ax_path, scenario, result)
    _draw_energies(ax_energy, result)
    _draw_surface(ax_surface, scenario, result, world)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_obstacle(ax: Any, primitive: Primitive, map_view: bool = False) -> None:
    """One obstacle in the horizontal plane: x along the horizontal axis, or, with
    ``map_view``, as a map (east along the horizontal axis, north up)."""
    import matplotlib.patches as mpatches

    pts = primitive.points[:, [1, 0]] if map_view else primitive.points[:, :2]
    style = {"color": "dimgray"}
    if primitive.kind == "sphere" or (primitive.kind == "point" and primitive.radius > 0):
        ax.add_patch(mpatches.Circle(tuple(pts[0]), primitive.radius, alpha=0.6, **style))
    if primitive.kind == "point":
        ax.plot(pts[0, 0], pts[0, 1], "o", markersize=3, **style)
    elif primitive.kind in ("segment", "polyline"):
        ax.plot(pts[:, 0], pts[:, 1], "-", linewidth=2, **style)
        if primitive.radius > 0:
            ax.plot(pts[:, 0], pts[:, 1], "-", linewidth=2, alpha=0.3, **style)
    elif primitive.kind == "polygon":
        ax.add_patch(mpatches.Polygon(pts, closed=True, alpha=0.6, **style))
    elif primitive.kind == "cloud":
        ax.plot(pts[:, 0], pts[:, 1], ".", markersize=1.5, **style)


def _draw_path(ax: Any, scenario: Scenario, result: SimResult) -> None:
    for primitive in scenario.obstacles:
        _draw_obstacle(ax, primitive)
    xy = result.positions[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", linewidth=1.2, label="path")
    if result.route is not None:
        corners = result.route[:, :2]
        label = f"route ({result.route_length_m:.1f} m)"
        ax.plot(corners[:, 0], corners[:, 1], "--o", color="tab:orange", linewidth=1.0,
                markersize=3, label=label)  # fmt: skip
    ax.plot(*scenario.start[:2], "s", color="tab:green", label="start")
    ax.plot(*scenario.goal[:2], "*", color="tab:red", markersize=12, label="goal")
    ax.set_xlabel("x (north), m")
    ax.set_ylabel("y (east), m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("path over the obstacles")
    ax.legend(loc="best", fontsize="small")


def _draw_energies(ax: Any, result: SimResult) -> None:
    steps = np.arange(len(result.u_att))
    ax.plot(steps, result.u_att, label="U_att (attraction)")
    ax.plot(steps, result.u_rep, label="U_rep (repulsion)")
    ax.set_xlabel("step")
    ax.set_ylabel("potential energy")
    if (result.u_att > 0).any() or (result.u_rep > 0).any():
        ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_title("energies against steps")
    ax.legend(loc="best", fontsize="small")


def _surface_grid(scenario: Scenario, result: SimResult) -> tuple[FloatArray, FloatArray]:
    xy = np.vstack([result.positions[:, :2], scenario.goal[:2], scenario.start[:2]])
    low, high = xy.min(axis=0), xy.max(axis=0)
    pad = 0.15 * float(max(high - low)) + 2.0 * scenario.planner.g0
    xs = np.linspace(low[0] - pad, high[0] + pad, SURFACE_GRID)
    ys = np.linspace(low[1] - pad, high[1] + pad, SURFACE_GRID)
    return np.meshgrid(xs, ys)


def _draw_surface(ax: Any, scenario: Scenario, result: SimResult, world: ObstacleSet) -> None:
    params = scenario.planner
    kind: PlannerKind = result.planner
    if kind != params.kind:
        params = replace(params, kind=kind)
    gx, gy = _surface_grid(scenario, result)
    goal = np.asarray(scenario.goal, dtype=np.float64)
    potential = np.empty_like(gx)
    for index in np.ndindex(gx.shape):
        # A 3-D scenario is cut at the start's altitude.
        point = np.array([gx[index], gy[index], *scenario.start[2:]], dtype=np.float64)
        # The field acts within g0 of the keep-out and is undefined inside it (planner/field.py).
        keep_out_m = params.robot_radius_m
        near = world.query(point, keep_out_m + params.g0)
        fld = evaluate_field(point, goal, near.distances, near.normals, params)
        inside = bool(len(near.distances)) and float(near.distances.min()) <= keep_out_m
        potential[index] = np.nan if inside else fld.u_att + fld.u_rep
    # The repulsion grows without bound at the surfaces; cap it where the attraction tops out so
    # that the shape of the whole field stays visible.
    cap = float(np.nanmax(0.5 * params.k_s * ((gx - goal[0]) ** 2 + (gy - goal[1]) ** 2)))
    shown = np.minimum(np.nan_to_num(potential, nan=cap), cap)
    ax.plot_surface(gx, gy, shown, cmap="viridis", linewidth=0, antialiased=False, alpha=0.9)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_zlabel("U (capped)")
    ax.set_title("potential surface")


def plot_flight(
    scenario: Scenario,
    track: FloatArray,
    path: Path,
    title: str = "",
    times_s: FloatArray | None = None,
) -> None:
    """Write a PNG of a flown track (N, 3) local NED over the scenario's obstacles
    (``apf-companion demo``): the top view drawn as a map, north up and east to the right (a
    local NED x/y plot with x across reads mirrored), and the altitude against ``times_s``
    (seconds of the flight, one per row of ``track``; the sample index if None)."""
    require_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = flight_figure(scenario, track, title, times_s)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def flight_figure(
    scenario: Scenario, track: FloatArray, title: str = "", times_s: FloatArray | None = None
) -> Any:
    """The figure `plot_flight` writes (a matplotlib Figure; the caller closes it)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5))
    ax_top = fig.add_subplot(1, 2, 1)
    ax_alt = fig.add_subplot(1, 2, 2)
    fig.suptitle(title or scenario.name)
    for primitive in scenario.obstacles:
        _draw_obstacle(ax_top, primitive, map_view=True)
    if track.shape[0]:
        ax_top.plot(track[:, 1], track[:, 0], "-", color="tab:blue", label="flown")
        if times_s is None:
            ax_alt.plot(-track[:, 2], color="tab:blue")
        else:
            ax_alt.plot(times_s - times_s[0], -track[:, 2], color="tab:blue")
    ax_top.plot(scenario.start[1], scenario.start[0], "o", color="tab:green", label="start")
    ax_top.plot(
        scenario.goal[1], scenario.goal[0], "*", color="tab:red", markersize=12, label="goal"
    )
    ax_top.set_xlabel("east (m)  \u2192")
    ax_top.set_ylabel("north (m)  \u2192")
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.set_title("top view (north up)")
    ax_top.annotate(
        "N", xy=(0.95, 0.95), xytext=(0.95, 0.83), xycoords="axes fraction",
        ha="center", arrowprops={"arrowstyle": "-|>", "color": "black"},
    )  # fmt: skip
    ax_top.legend(loc="lower right")
    ax_alt.set_xlabel("time (s)" if times_s is not None else "sample")
    ax_alt.set_ylabel("altitude above the local origin (m)")
    ax_alt.set_title("altitude")
    ax_alt.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


# The service's states as `report --plot` colours them.
STATE_COLOURS = {
    "waiting_for_vehicle": "silver",
    "waiting_for_position": "silver",
    "idle": "gray",
    "navigating": "tab:blue",
    "reached": "tab:green",
    "holding": "tab:red",
    "paused": "tab:purple",
    "failsafe": "black",
}


def plot_report(flight: Flight, path: Path, title: str = "") -> None:
    """Write a PNG of a recorded flight (``apf-companion report --plot``), in `plot_flight`'s
    style: the top view as a map (north up) of the track over every obstacle fused, the track
    coloured by the service's state and the routes dashed; the altitude and the clearance to
    the fused obstacles (the status's nearest_obstacle) against time, coloured alike."""
    require_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from apf_companion.record.report import state_intervals

    fig = plt.figure(figsize=(16, 5))
    ax_top = fig.add_subplot(1, 3, 1)
    ax_alt = fig.add_subplot(1, 3, 2)
    ax_clear = fig.add_subplot(1, 3, 3)
    fig.suptitle(title or ", ".join(p.name for p in flight.files))
    for primitive in flight.obstacles:
        _draw_obstacle(ax_top, primitive, map_view=True)
    if len(flight.cloud):
        ax_top.plot(flight.cloud[:, 1], flight.cloud[:, 0], ".", markersize=1.5, color="dimgray")
    for i, corners in enumerate(flight.routes):
        ax_top.plot(corners[:, 1], corners[:, 0], "--", color="tab:orange", linewidth=0.8,
                    alpha=0.6, label="route" if i == 0 else None)  # fmt: skip
    t0 = flight.start_s
    times, track = flight.pose_times_s, flight.positions
    labelled: set[str] = set()
    for state, a, b, _ in state_intervals(flight):
        colour = STATE_COLOURS.get(state, "tab:cyan")
        inside = (times >= a) & (times <= b)
        # one sample either side, so that the coloured pieces join
        idx = np.flatnonzero(inside)
        if idx.size:
            idx = np.arange(max(idx[0] - 1, 0), min(idx[-1] + 2, len(times)))
            label = None if state in labelled else state
            labelled.add(state)
            ax_top.plot(track[idx, 1], track[idx, 0], "-", color=colour, label=label)
            ax_alt.plot(times[idx] - t0, -track[idx, 2], "-", color=colour)
        ax_clear.axvspan(a - t0, b - t0, color=colour, alpha=0.12, linewidth=0)
    if len(track):
        ax_top.plot(track[0, 1], track[0, 0], "o", color="tab:green", label="start")
        ax_top.plot(track[-1, 1], track[-1, 0], "s", color="black", label="end")
    near = [(s["stamp"] - t0, s["nearest_obstacle"]) for s in flight.statuses
            if s.get("nearest_obstacle") is not None]  # fmt: skip
    if near:
        ts, ds = zip(*near, strict=True)
        ax_clear.plot(ts, ds, "-", color="black", linewidth=1.0)
    ax_top.set_xlabel("east (m)  \u2192")
    ax_top.set_ylabel("north (m)  \u2192")
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.set_title("top view (north up), by state")
    ax_top.legend(loc="best", fontsize="small")
    ax_alt.set_xlabel("time (s)")
    ax_alt.set_ylabel("altitude above the local origin (m)")
    ax_alt.set_title("altitude")
    ax_alt.grid(True, alpha=0.3)
    ax_clear.set_xlabel("time (s)")
    ax_clear.set_ylabel("nearest obstacle surface (m)")
    ax_clear.set_title("clearance to what was fused (states shaded)")
    ax_clear.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
