"""Forces and potentials (docs/algorithm.md): the field of either planner as a pure function
of the nearest points, and `Obstacles`, what the planner reads of an obstacle snapshot.

Imports only `params` of the package (and nothing of apf_companion above `errors`): the field
knows nothing of steps, stalls or the escape.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np

from apf_companion.planner.params import FloatArray, PlannerParams

_RHO_FLOOR_FRACTION = 1e-9


# ---------------------------------------------------------------------------------------------
# The obstacle snapshot the planner reads (geometry.ObstacleSet satisfies it structurally).


class Obstacles(Protocol):
    """What the planner needs from an obstacle snapshot: local queries and a segment check."""

    def query(self, position: FloatArray, radius_m: float) -> Any:
        """Nearest(points, distances, normals) of every field primitive within ``radius_m``."""

    def segment_clearance(self, a: FloatArray, b: FloatArray) -> float:
        """The smallest signed surface distance anywhere on the segment a -> b."""

    def segment_clear(self, a: FloatArray, b: FloatArray, clearance_m: float) -> bool:
        """Whether `segment_clearance` is at least ``clearance_m`` (decided with less work)."""

    def distance(self, position: FloatArray) -> float:
        """The signed surface distance of the nearest obstacle (inf if none)."""


# ---------------------------------------------------------------------------------------------
# Forces and potentials (docs/algorithm.md): pure functions of nearest points.


class Field(NamedTuple):
    """Attraction and summed repulsion at one position: force vectors and potential energies."""

    f_att: FloatArray
    f_rep: FloatArray
    u_att: float
    u_rep: float

    @property
    def force(self) -> FloatArray:
        """The total force F_att + F_rep."""
        return self.f_att + self.f_rep


def attraction(position: FloatArray, goal: FloatArray, k_s: float) -> tuple[FloatArray, float]:
    """F_att = k_s rho_g e_RG = k_s (goal - x) and U_att = 1/2 k_s rho_g^2 (both planners)."""
    offset = goal - position
    return k_s * offset, 0.5 * k_s * float(offset @ offset)


def evaluate_field(
    position: FloatArray,
    goal: FloatArray,
    distances: FloatArray,
    normals: FloatArray,
    params: PlannerParams,
) -> Field:
    """The field of the planner ``params.kind`` at ``position``, one repulsion per primitive.

    ``distances`` (P,) are the signed surface distances and ``normals`` (P, d) the unit vectors
    e_OR (obstacle -> robot) of the field primitives. The field acts on the clearance beyond the
    keep-out, rho = distance - ``params.robot_radius_m``; primitives with rho beyond g0 contribute
    nothing.
    """
    f_att, u_att = attraction(position, goal, params.k_s)
    g0 = params.g0
    z = params.z_effective
    if not distances.shape[0]:
        return Field(f_att, np.zeros_like(position), u_att, 0.0)
    # The paper's R_R is the distance to the obstacle itself: its robot is a point. Ours has a
    # radius r (the vehicle plus its margins), and no step comes closer than r to a surface, so on
    # R_R a field with g0 <= r would never act and g0 would mean something else for every vehicle
    # size. The field is therefore that of configuration-space obstacles (every surface grown by
    # r): rho = R_R - r, and g0 is the influence distance beyond the keep-out (docs/algorithm.md,
    # "Symbols"). With r = 0, the paper's scenarios, rho is R_R.
    rho = distances - params.robot_radius_m
    # Inside the keep-out (rho <= 0) the field is undefined; the step rule never goes there, and a
    # floor keeps the numbers finite if a moving obstacle overlaps the vehicle.
    rho = np.maximum(rho, _RHO_FLOOR_FRACTION * g0)
    # Clipping at zero is the "no repulsion beyond g0" of both potentials, without an index.
    excess = np.maximum(1.0 / rho - 1.0 / g0, 0.0)
    # Eq. 8 prints Z(1/R_R - 1/R_R^3)(1/R_R^3), without G0 and negative below 1 m (it would
    # attract); the gradient of U_rep = 1/2 z (1/rho - 1/g0)^2 is z (1/rho - 1/g0) / rho^2 e_OR.
    magnitudes = z * excess / (rho * rho)
    # Eqs. 9-10 and 22-23 project on the robot->obstacle angle; the force points obstacle->robot.
    direction_sum = magnitudes @ normals
    excess_sq = float(excess @ excess)
    energy = 0.5 * z * excess_sq
    if params.kind == "apf":
        return Field(f_att, direction_sum, u_att, energy)
    rho_g = math.sqrt(u_att * 2.0 / params.k_s)
    if rho_g == 0.0:
        return Field(f_att, np.zeros_like(position), u_att, 0.0)
    m = params.m
    e_rg = f_att / (params.k_s * rho_g)
    # Eqs. 20-21 add the two parts as scalars, divide F_R1 by R_A^3 and use R_A^M in F_R2; the
    # exact gradient of U_rep = 1/2 z (1/rho - 1/g0)^2 rho_g^m is F_rep1 e_OR + F_rep2 e_RG:
    f_rep1 = direction_sum * rho_g**m
    f_rep2 = (0.5 * m * z * excess_sq * rho_g ** (m - 1.0)) * e_rg
    return Field(f_att, f_rep1 + f_rep2, u_att, energy * rho_g**m)


def field_at(
    position: FloatArray, goal: FloatArray, obstacles: Obstacles, params: PlannerParams
) -> Field:
    """The field at ``position`` from the primitives within g0 of its keep-out (for plots and
    traces)."""
    near = obstacles.query(position, params.robot_radius_m + params.g0)
    return evaluate_field(position, goal, near.distances, near.normals, params)
