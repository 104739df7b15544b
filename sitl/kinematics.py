"""Point-mass multicopter kinematics of the SITL stub (pure: no clock, no I/O; dt is a parameter).

The vehicle is a point in the local NED frame (x north, y east, z down) with a heading. Each step
turns a `Command` (position and/or velocity target, yaw or yaw rate, motors on/off) into a desired
velocity, limits it (horizontal speed, climb and descent rate), reaches it under an acceleration
limit, integrates, and keeps the vehicle above the ground plane ``z = ground_z_m``. Touchdown is a
contact: the vertical speed goes to zero at once there (the only place the accel limit is exceeded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

GRAVITY_M_S2 = 9.80665
_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Limits:
    """Kinematic limits and the position-loop gain (SI units)."""

    max_speed_m_s: float = 5.0  # horizontal, like ArduCopter WPNAV_SPEED / PX4 MPC_XY_VEL_MAX order
    max_climb_m_s: float = 2.5  # upward (negative z) speed
    max_descent_m_s: float = 1.5  # downward speed
    max_accel_m_s2: float = 3.0  # norm of the acceleration vector
    max_yaw_rate_rad_s: float = math.radians(90.0)
    position_gain_1_s: float = 1.0  # P gain of the position loop: desired speed per metre of error
    yaw_gain_1_s: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            "max_speed_m_s",
            "max_climb_m_s",
            "max_descent_m_s",
            "max_accel_m_s2",
            "max_yaw_rate_rad_s",
            "position_gain_1_s",
            "yaw_gain_1_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class VehicleState:
    """The truth: position and velocity (NED), last acceleration, heading, ground contact."""

    position: Vec3 = _ZERO
    velocity: Vec3 = _ZERO
    acceleration: Vec3 = _ZERO
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    on_ground: bool = True


@dataclass(frozen=True)
class Command:
    """What the autopilot asks of the airframe this step.

    ``position`` and ``velocity`` may both be set (velocity is then a feed-forward added to the
    position loop, as both autopilots do); neither set means "brake to a stop where you are".
    ``motors`` False means disarmed: no thrust at all.
    """

    position: Vec3 | None = None
    velocity: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    motors: bool = True


def wrap_pi(angle_rad: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _shaped_speed(error_m: float, limits: Limits) -> float:
    """Speed towards a target ``error_m`` away: the P loop, capped so that the accel limit can stop
    the vehicle at the target (v = sqrt(2 a d), with half the accel as margin)."""
    return min(limits.position_gain_1_s * error_m, math.sqrt(limits.max_accel_m_s2 * error_m))


def desired_velocity(state: VehicleState, command: Command, limits: Limits) -> Vec3:
    """The velocity the controller asks for, within the speed limits."""
    vx, vy, vz = command.velocity if command.velocity is not None else _ZERO
    if command.position is not None:
        ex = command.position[0] - state.position[0]
        ey = command.position[1] - state.position[1]
        ez = command.position[2] - state.position[2]
        horizontal_error_m = math.hypot(ex, ey)
        if horizontal_error_m > 1e-9:
            speed = _shaped_speed(horizontal_error_m, limits)
            vx += ex / horizontal_error_m * speed
            vy += ey / horizontal_error_m * speed
        if abs(ez) > 1e-9:
            vz += math.copysign(_shaped_speed(abs(ez), limits), ez)
    horizontal_m_s = math.hypot(vx, vy)
    if horizontal_m_s > limits.max_speed_m_s:
        scale = limits.max_speed_m_s / horizontal_m_s
        vx, vy = vx * scale, vy * scale
    vz = min(max(vz, -limits.max_climb_m_s), limits.max_descent_m_s)
    return (vx, vy, vz)


def _yaw_rate(state: VehicleState, command: Command, limits: Limits) -> float:
    if command.yaw_rad is not None:
        rate = limits.yaw_gain_1_s * wrap_pi(command.yaw_rad - state.yaw_rad)
    elif command.yaw_rate_rad_s is not None:
        rate = command.yaw_rate_rad_s
    else:
        rate = 0.0
    return min(max(rate, -limits.max_yaw_rate_rad_s), limits.max_yaw_rate_rad_s)


def step(
    state: VehicleState, command: Command, limits: Limits, dt_s: float, ground_z_m: float = 0.0
) -> VehicleState:
    """The state ``dt_s`` seconds later under ``command``."""
    px, py, pz = state.position
    vx, vy, vz = state.velocity
    if not command.motors:
        if state.on_ground:
            return VehicleState(state.position, _ZERO, _ZERO, state.yaw_rad, 0.0, True)
        # Unpowered: free fall, no control of the heading or the horizontal motion.
        ax, ay, az = 0.0, 0.0, GRAVITY_M_S2
        yaw_rate = 0.0
    else:
        dvx, dvy, dvz = desired_velocity(state, command, limits)
        if state.on_ground and dvz >= 0.0:
            # A multicopter on the ground does not slide: it stays until it is told to climb.
            return VehicleState(state.position, _ZERO, _ZERO, state.yaw_rad, 0.0, True)
        ax, ay, az = (dvx - vx) / dt_s, (dvy - vy) / dt_s, (dvz - vz) / dt_s
        accel = math.sqrt(ax * ax + ay * ay + az * az)
        if accel > limits.max_accel_m_s2:
            scale = limits.max_accel_m_s2 / accel
            ax, ay, az = ax * scale, ay * scale, az * scale
        yaw_rate = _yaw_rate(state, command, limits)
    nvx, nvy, nvz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
    # Trapezoidal integration: exact for constant acceleration over the step.
    npx = px + 0.5 * (vx + nvx) * dt_s
    npy = py + 0.5 * (vy + nvy) * dt_s
    npz = pz + 0.5 * (vz + nvz) * dt_s
    yaw = wrap_pi(state.yaw_rad + yaw_rate * dt_s)
    if npz >= ground_z_m:
        return VehicleState((npx, npy, ground_z_m), _ZERO, _ZERO, yaw, 0.0, True)
    return VehicleState(
        (npx, npy, npz), (nvx, nvy, nvz), (ax, ay, az), yaw, yaw_rate, on_ground=False
    )


def attitude(state: VehicleState) -> tuple[float, float]:
    """(roll, pitch) in radians of a multicopter producing the state's horizontal acceleration."""
    ax, ay, _ = state.acceleration
    cos_yaw, sin_yaw = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    forward = cos_yaw * ax + sin_yaw * ay
    right = -sin_yaw * ax + cos_yaw * ay
    # Nose down (negative pitch) accelerates forward; right wing down (positive roll) goes right.
    return math.atan2(right, GRAVITY_M_S2), -math.atan2(forward, GRAVITY_M_S2)
