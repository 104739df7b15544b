"""PX4's multicopter position controller and the SIH airframe, as the PX4-flavour stub flies them.

Pure: no clock, no I/O; ``dt_s`` is a parameter. The kinematic model of `sitl.kinematics` reaches
any desired velocity under an acceleration limit with no lag, so a stub flight keeps every
clearance the companion plans. Real PX4 does not: its cascade lags the setpoints, and the
companion's margin has to absorb it (issue 12: 0.72 m from a wall with a 1.0 m keep-out). This
module is that cascade, from the PX4 sources:

- ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``: ``_positionControl``:
  ``vel_sp = vel_ff + MPC_XY_P * (pos_sp - pos)`` (``MPC_Z_P`` vertically), the horizontal part
  limited to ``MPC_XY_VEL_MAX`` (the stub's ``--max-speed``), the vertical one to
  ``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_VEL_MAX_DN``; ``_velocityControl``: a PID on the velocity error
  (``MPC_XY_VEL_P_ACC``, ``MPC_XY_VEL_I_ACC``, ``MPC_XY_VEL_D_ACC``; ``MPC_Z_VEL_*_ACC``), the D
  term on the measured acceleration, tracking anti-windup on the horizontal integrator while the
  tilt limit (``MPC_TILTMAX_AIR``) saturates the output (gain ``2 / P``).
- ``src/modules/simulation/simulator_sih/sih.cpp``: the airframe is a rigid body with linear
  drag ``SIH_KDV`` (N per m/s) on mass ``SIH_MASS``: the integrator has to hold the drag at any
  steady speed, which is why the vehicle trails a moving setpoint.
- The attitude loop (``mc_att_control``, ``mc_rate_control``) is a first-order lag on the
  commanded acceleration, ``attitude_tau_s``: fitted to the real PX4 SITL's response (docs/
  stub-fidelity.md, section PX4, has the measurement and the fit).

Defaults are the parameters of the PX4 SITL SIH quad (``10040_sihsim_quadx``, read from a
running instance with ``px4-param show``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sitl.kinematics import GRAVITY_M_S2, Command, Limits, Vec3, VehicleState, _yaw_rate, wrap_pi

_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Px4Gains:
    """The MPC_* and SIH_* parameters the cascade uses (PX4 names and units)."""

    xy_p_1_s: float = 0.95  # MPC_XY_P
    z_p_1_s: float = 1.0  # MPC_Z_P
    # MPC_XY_VEL_P_ACC is 1.8; the fit to the real SITL gives 2.5 as the effective gain (the
    # hover-thrust scaling of _velocityControl and SIH's rotor model are not modelled)
    xy_vel_p: float = 2.5  # m/s^2 per m/s
    # MPC_XY_VEL_I_ACC is 0.4; 0.7 makes a commanded stop overshoot as the real SITL's does
    # (0.56 m against 0.58 m; the position RMS of the fit goes from 0.254 to 0.266 m)
    xy_vel_i: float = 0.7  # m/s^2 per m
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC, m/s^2 per m/s^2
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    drag_1_s: float = 1.0  # SIH_KDV / SIH_MASS (1.0 N/(m/s) on 1.0 kg)
    attitude_tau_s: float = 0.05  # attitude and rate loops as one lag (fitted)
    delay_s: float = 0.3  # setpoint to response: link, estimator and scheduling (fitted)

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class Px4ControlState:
    """What the cascade remembers between steps: the velocity integrator and the acceleration
    the attitude loop delivers now (both NED, m/s^2)."""

    integral: Vec3 = _ZERO
    thrust_accel: Vec3 = _ZERO
    # commands not yet in effect, oldest first, each with its age in seconds
    pending: tuple[tuple[float, Command], ...] = ()
    active: Command | None = None


def delayed(
    control: Px4ControlState, command: Command, delay_s: float, dt_s: float
) -> tuple[Command, Px4ControlState]:
    """The command in effect now (the newest one at least ``delay_s`` old) and the new queue."""
    queue = [(age + dt_s, cmd) for age, cmd in control.pending]
    queue.append((0.0, command))
    active = control.active
    while queue and queue[0][0] >= delay_s - 1e-9:
        active = queue.pop(0)[1]
    if active is None:
        active = Command(position=None, velocity=None) if command.motors else command
    return active, replace(control, pending=tuple(queue), active=active)


def _velocity_setpoint(
    state: VehicleState, command: Command, limits: Limits, gains: Px4Gains
) -> Vec3:
    """PositionControl::_positionControl: feed-forward plus the P correction, then the limits."""
    vx, vy, vz = command.velocity if command.velocity is not None else _ZERO
    px, py, pz = _ZERO
    if command.position is not None:
        px = gains.xy_p_1_s * (command.position[0] - state.position[0])
        py = gains.xy_p_1_s * (command.position[1] - state.position[1])
        pz = gains.z_p_1_s * (command.position[2] - state.position[2])
    # ControlMath::constrainXY: the component towards the position setpoint has priority over
    # the feed-forward; the sum is within the horizontal limit.
    vx, vy = _constrain_xy((px, py), (vx, vy), limits.max_speed_m_s)
    vz = min(max(vz + pz, -limits.max_climb_m_s), limits.max_descent_m_s)
    return (vx, vy, vz)


def _constrain_xy(
    v0: tuple[float, float], v1: tuple[float, float], max_m_s: float
) -> tuple[float, float]:
    """ControlMath::constrainXY: v0 + v1 limited to ``max_m_s``, keeping as much of v0 as fits and
    then the part of v1 that still fits along it."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= max_m_s:
        return sx, sy
    n0 = math.hypot(*v0)
    if n0 >= max_m_s:
        return v0[0] / n0 * max_m_s, v0[1] / n0 * max_m_s
    if math.hypot(*v1) < 1e-9:
        return v0
    # the largest s in [0, 1] with |v0 + s v1| = max_m_s
    a = v1[0] ** 2 + v1[1] ** 2
    b = 2.0 * (v0[0] * v1[0] + v0[1] * v1[1])
    c = n0**2 - max_m_s**2
    s = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return v0[0] + s * v1[0], v0[1] + s * v1[1]


def step(
    state: VehicleState,
    control: Px4ControlState,
    command: Command,
    limits: Limits,
    gains: Px4Gains,
    dt_s: float,
    ground_z_m: float = 0.0,
) -> tuple[VehicleState, Px4ControlState]:
    """The vehicle and the controller ``dt_s`` seconds later under ``command``."""
    px, py, pz = state.position
    vx, vy, vz = state.velocity
    if not command.motors:
        if state.on_ground:
            return VehicleState(
                state.position, _ZERO, _ZERO, state.yaw_rad, 0.0, True
            ), Px4ControlState()
        ax, ay, az = 0.0, 0.0, GRAVITY_M_S2
        yaw_rate = 0.0
        control = Px4ControlState()
    else:
        if gains.delay_s > 0:
            command, control = delayed(control, command, gains.delay_s, dt_s)
        sx, sy, sz = _velocity_setpoint(state, command, limits, gains)
        if state.on_ground and sz >= 0.0:
            # A multicopter on the ground does not slide: it stays until it is told to climb
            # (PX4's land detector keeps the integrators reset while landed).
            landed = Px4ControlState(pending=control.pending, active=control.active)
            return VehicleState(state.position, _ZERO, _ZERO, state.yaw_rad, 0.0, True), landed
        ex, ey, ez = sx - vx, sy - vy, sz - vz
        lx, ly, _ = state.acceleration
        ix, iy, iz = control.integral
        # PositionControl::_velocityControl: PID on the velocity error, D on the acceleration.
        ux = gains.xy_vel_p * ex + ix - gains.xy_vel_d * lx
        uy = gains.xy_vel_p * ey + iy - gains.xy_vel_d * ly
        uz = gains.z_vel_p * ez + iz
        # Vertical: the stub flies no thrust curve; the climb and descent stay within 1 g.
        uz = min(max(uz, -GRAVITY_M_S2), GRAVITY_M_S2)
        # Tilt limit: the horizontal acceleration a tilted thrust vector can give.
        max_xy = GRAVITY_M_S2 * math.tan(gains.tilt_max_rad)
        norm_xy = math.hypot(ux, uy)
        sat_x, sat_y = ux, uy
        if norm_xy > max_xy:
            sat_x, sat_y = ux / norm_xy * max_xy, uy / norm_xy * max_xy
        # Tracking anti-windup (Rundqwist): the integrator unwinds the saturation.
        arw = 2.0 / gains.xy_vel_p if gains.xy_vel_p > 0 else 0.0
        ex -= arw * (ux - sat_x)
        ey -= arw * (uy - sat_y)
        integral = (
            ix + gains.xy_vel_i * ex * dt_s,
            iy + gains.xy_vel_i * ey * dt_s,
            iz + gains.z_vel_i * ez * dt_s,
        )
        # The attitude loop delivers the commanded acceleration with a lag.
        tx, ty, tz = control.thrust_accel
        blend = 1.0 if gains.attitude_tau_s <= 0 else min(dt_s / gains.attitude_tau_s, 1.0)
        tx += (sat_x - tx) * blend
        ty += (sat_y - ty) * blend
        tz += (uz - tz) * blend
        control = replace(control, integral=integral, thrust_accel=(tx, ty, tz))
        # SIH: thrust (hover compensated) minus linear drag.
        ax = tx - gains.drag_1_s * vx
        ay = ty - gains.drag_1_s * vy
        az = tz - gains.drag_1_s * vz
        yaw_rate = _yaw_rate(state, command, limits)
    nvx, nvy, nvz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
    npx = px + 0.5 * (vx + nvx) * dt_s
    npy = py + 0.5 * (vy + nvy) * dt_s
    npz = pz + 0.5 * (vz + nvz) * dt_s
    yaw = wrap_pi(state.yaw_rad + yaw_rate * dt_s)
    if npz >= ground_z_m:
        return VehicleState((npx, npy, ground_z_m), _ZERO, _ZERO, yaw, 0.0, True), Px4ControlState()
    vehicle = VehicleState((npx, npy, npz), (nvx, nvy, nvz), (ax, ay, az), yaw, yaw_rate, False)
    return vehicle, control
