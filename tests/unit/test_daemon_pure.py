"""The daemon's pure helpers: config -> service settings, link state -> service input, the
control mode per autopilot, and the status message of CONTRACT section 4 (no links opened)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from apf_companion.codec.messages import encode_status
from apf_companion.codec.reports import ObstacleReport
from apf_companion.config import Config, parse_config
from apf_companion.daemon import Daemon, control_mode_of, settings_from_config, vehicle_input
from apf_companion.errors import ReportError
from apf_companion.geometry import Primitive
from apf_companion.links.mavlink import VehicleState
from apf_companion.links.systemd import SystemdNotifier
from apf_companion.service import Decision

T = 1_765_500_000.0  # wall clock of the status tests, unix s


class FakeClock:
    """Both clocks, set by the test."""

    def __init__(self, monotonic: float = 100.0, wall: float = T) -> None:
        self.mono = monotonic
        self.wall_s = wall

    def monotonic(self) -> float:
        return self.mono

    def wall(self) -> float:
        return self.wall_s


def config(**sections: Any) -> Config:
    return parse_config(sections or {"vehicle": {}})


class TestSettingsFromConfig:
    def test_every_control_key_reaches_the_service(self) -> None:
        """Radius, margin, speed, braking, timeouts, yaw and takeoff altitude come from config."""
        s = settings_from_config(
            config(
                vehicle={"radius_m": 0.7, "link_timeout_s": 2.5},
                planner={"g0": 3.0},  # at least the stopping distance 3^2 / (2 x 1.5) = 3 m
                control={
                    "max_speed_m_s": 3.0,
                    "max_accel_m_s2": 1.5,
                    "position_timeout_s": 0.3,
                    "safety_margin_m": 0.4,
                    "yaw": "travel",
                },
                mission={"takeoff_altitude_m": 12.0},
            )
        )
        assert (s.robot_radius_m, s.safety_margin_m) == (0.7, 0.4)
        assert (s.max_speed_m_s, s.max_accel_m_s2) == (3.0, 1.5)
        assert (s.position_timeout_s, s.link_timeout_s) == (0.3, 2.5)
        assert (s.yaw_mode, s.takeoff_altitude_m) == ("travel", 12.0)
        assert math.isclose(s.keep_out_m, 1.1)

    def test_planner_plans_outside_the_back_away_threshold(self) -> None:
        """The planner keeps at least radius + margin from surfaces, so its own path never
        triggers the service's back-away."""
        s = settings_from_config(
            config(vehicle={"radius_m": 0.7}, control={"safety_margin_m": 0.4})
        )
        assert s.planner.robot_radius_m >= s.keep_out_m

    def test_mission_goal_tolerance_wins(self) -> None:
        """mission.goal_tolerance_m, when set, is the service's reached distance."""
        s = settings_from_config(config(mission={"goal_tolerance_m": 0.8}, planner={"step": 0.2}))
        assert s.goal_tolerance_m == 0.8

    def test_goal_tolerance_defaults_to_the_planner_tolerance(self) -> None:
        """Without mission.goal_tolerance_m the planner's tolerance (default: its step) is used."""
        assert settings_from_config(config(planner={"step": 0.2})).goal_tolerance_m == 0.2
        s = settings_from_config(config(planner={"step": 0.2, "goal_tolerance": 0.5}))
        assert s.goal_tolerance_m == 0.5

    def test_no_geofence_without_fence_keys(self) -> None:
        """No polygon and no altitude limits: no geofence at all."""
        assert settings_from_config(config()).geofence is None

    def test_geofence_polygon_and_altitudes(self) -> None:
        """The polygon becomes a (K, 2) array and the altitude limits are passed as given."""
        fence = {"polygon": [[0, 0], [10, 0], [10, 10]], "min_altitude_m": 2, "max_altitude_m": 30}
        s = settings_from_config(config(control={"geofence": fence}))
        assert s.geofence is not None and s.geofence.polygon is not None
        np.testing.assert_array_equal(s.geofence.polygon, [[0, 0], [10, 0], [10, 10]])
        assert (s.geofence.min_altitude_m, s.geofence.max_altitude_m) == (2.0, 30.0)

    def test_geofence_with_only_a_zero_maximum_altitude(self) -> None:
        """A maximum altitude of 0 m alone (never above the origin) is still a geofence."""
        s = settings_from_config(config(control={"geofence": {"max_altitude_m": 0}}))
        assert s.geofence is not None and s.geofence.max_altitude_m == 0.0
        assert s.geofence.violation(np.array([0.0, 0.0, -1.0])) is not None


class TestVehicleInput:
    def test_before_anything_arrives(self) -> None:
        """No heartbeat and no position yet: infinite ages, no position, not in control."""
        vin = vehicle_input(VehicleState(now=5.0), None)
        assert math.isinf(vin.heartbeat_age_s) and math.isinf(vin.position_age_s)
        assert vin.position is None and vin.velocity is None and not vin.in_control_mode

    def test_ages_are_measured_against_the_snapshot_clock(self) -> None:
        """Heartbeat and position ages are the snapshot's time minus their arrival times."""
        vs = VehicleState(
            now=10.0,
            heartbeat_time=9.25,
            position_time=9.9,
            position_ned=(1.0, 2.0, -3.0),
            velocity_ned=(0.5, 0.0, 0.0),
            yaw_rad=0.3,
            armed=True,
        )
        vin = vehicle_input(vs, "GUIDED")
        assert math.isclose(vin.heartbeat_age_s, 0.75) and math.isclose(vin.position_age_s, 0.1)
        assert vin.position is not None and vin.velocity is not None
        np.testing.assert_array_equal(vin.position, [1.0, 2.0, -3.0])
        np.testing.assert_array_equal(vin.velocity, [0.5, 0.0, 0.0])
        assert vin.position.dtype == np.float64 and (vin.yaw_rad, vin.armed) == (0.3, True)

    def test_in_control_mode_only_in_that_mode(self) -> None:
        """in_control_mode is true only when the vehicle's mode is the control mode."""
        assert vehicle_input(VehicleState(now=0.0, mode="GUIDED"), "GUIDED").in_control_mode
        assert not vehicle_input(VehicleState(now=0.0, mode="LOITER"), "GUIDED").in_control_mode
        assert not vehicle_input(VehicleState(now=0.0, mode=None), None).in_control_mode


class TestControlMode:
    def test_guided_for_ardupilot_offboard_for_px4(self) -> None:
        """ArduPilot follows setpoints in GUIDED, PX4 in OFFBOARD, an unknown autopilot in none."""
        assert control_mode_of(VehicleState(now=0.0, flavor="ardupilot")) == "GUIDED"
        assert control_mode_of(VehicleState(now=0.0, flavor="px4")) == "OFFBOARD"
        assert control_mode_of(VehicleState(now=0.0)) is None


def daemon_with_a_lidar_report() -> Daemon:
    cfg = config(vehicle={"id": "drone7"})
    daemon = Daemon(cfg, clock=FakeClock(), notifier=SystemdNotifier(environ={}))
    prims = (
        Primitive("sphere", np.array([[5.0, 0.0, -5.0]]), 0.5),
        Primitive("cloud", np.array([[1.0, 2.0, -2.0], [1.1, 2.0, -2.0], [1.2, 2.0, -2.0]])),
    )
    daemon.fusion.accept("lidar", ObstacleReport("local_ned", T - 0.25, 1.0, prims), T)
    return daemon


def navigating(nearest_m: float = 1.8) -> Decision:
    return Decision(
        "navigating",
        None,
        np.array([1.1, 2.0, -5.0]),
        np.array([0.5, 0.0, 0.0]),
        0.0,
        "moving",
        nearest_m,
        np.array([10.0, 0.0, -5.0]),
    )


def flying() -> VehicleState:
    return VehicleState(
        now=100.0,
        heartbeat_time=99.5,
        flavor="ardupilot",
        mode="GUIDED",
        armed=True,
        position_ned=(1.0, 2.0, -5.0),
        velocity_ned=(0.5, 0.0, 0.0),
        position_time=99.95,
    )


CONTRACT_KEYS = {
    "vehicle", "state", "stamp", "position", "velocity", "goal", "setpoint", "nearest_obstacle",
    "obstacle_count", "sources", "rejected_reports", "last_error", "stuck_events",
    "setpoints_sent", "uptime",
}  # fmt: skip


class TestStatus:
    def test_has_the_contract_keys_and_values(self) -> None:
        """The status carries every key of CONTRACT section 4 with the decision's values."""
        daemon = daemon_with_a_lidar_report()
        status = daemon.status(flying(), navigating(), daemon.fusion.snapshot(T), T)
        assert status.keys() >= CONTRACT_KEYS
        assert (status["vehicle"], status["state"], status["stamp"]) == ("drone7", "navigating", T)
        assert status["position"] == [1.0, 2.0, -5.0] and status["velocity"] == [0.5, 0.0, 0.0]
        assert status["goal"] == [10.0, 0.0, -5.0] and status["setpoint"] == [1.1, 2.0, -5.0]
        assert status["nearest_obstacle"] == 1.8
        assert status["rejected_reports"] == 0 and status["last_error"] is None

    def test_sources_count_primitives_and_cloud_points(self) -> None:
        """Each source has its report's age and count; a cloud counts its points."""
        daemon = daemon_with_a_lidar_report()
        status = daemon.status(flying(), navigating(), daemon.fusion.snapshot(T), T)
        lidar = status["sources"]["lidar"]
        assert math.isclose(lidar["age"], 0.25) and lidar["count"] == 4
        assert status["obstacle_count"] == 4

    def test_json_without_nan_or_inf(self) -> None:
        """With nothing known (no position, no obstacle) the status still encodes as strict JSON:
        an infinite nearest distance is null."""
        daemon = Daemon(config(), clock=FakeClock(), notifier=SystemdNotifier(environ={}))
        waiting = Decision("waiting_for_vehicle", "no heartbeat", None, None, None, None,
                           math.inf, None)  # fmt: skip
        status = daemon.status(VehicleState(now=1.0), waiting, daemon.fusion.snapshot(T), T)
        decoded = json.loads(encode_status(status))
        assert decoded["nearest_obstacle"] is None and decoded["position"] is None
        assert decoded["state"] == "waiting_for_vehicle" and decoded["setpoint"] is None

    def test_rejected_report_shows_in_the_counter_and_last_error(self) -> None:
        """A rejected report raises rejected_reports and names its source in last_error."""
        daemon = daemon_with_a_lidar_report()
        daemon.fusion.reject("lidar", ReportError("obstacles[0].r", "must be >= 0"), T)
        status = daemon.status(flying(), navigating(), daemon.fusion.snapshot(T), T)
        assert status["rejected_reports"] == 1
        assert status["last_error"] == "lidar: obstacles[0].r: must be >= 0"

    def test_the_daemons_own_error_comes_first(self) -> None:
        """A refused goal (the daemon's last_error) is shown before a report error."""
        daemon = daemon_with_a_lidar_report()
        daemon.fusion.reject("lidar", ReportError("frame", "unknown frame"), T)
        daemon.last_error = "goal from zenoh: waypoint 0 refused"
        status = daemon.status(flying(), navigating(), daemon.fusion.snapshot(T), T)
        assert status["last_error"] == "goal from zenoh: waypoint 0 refused"


class TestFleetMembers:
    def test_a_non_member_state_is_ignored_and_counted(self) -> None:
        """With fleet.members listed, another vehicle's state is ignored (not in the picture)
        and counted, with its id; nothing of it is decoded, so a bad one is no rejection."""
        daemon = Daemon(
            config(vehicle={"id": "v1"}, fleet={"members": ["v1", "v2"]}),
            clock=FakeClock(),
            notifier=SystemdNotifier(environ={}),
        )
        payload = json.dumps({"position": [0, 0, -5], "velocity": [0, 0, 0], "stamp": T}).encode()
        daemon._other_vehicle("intruder", payload, T)
        daemon._other_vehicle("intruder", b"not json", T)
        snapshot = daemon.fusion.snapshot(T)
        assert snapshot.vehicles == () and snapshot.rejected_reports == 0
        assert daemon.counters.ignored_states == 2
        assert daemon.counters.last_ignored_vehicle == "intruder"
