"""The daemon config: defaults, the documented example, every error by key path, YAML errors."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_companion.config import (
    Config,
    ConfigErrors,
    GeofenceConfig,
    SourceConfig,
    load_config,
    parse_config,
)

EXAMPLE = Path(__file__).resolve().parents[2] / "config" / "companion.yaml"

VALID: dict[str, Any] = {
    "vehicle": {
        "id": "uav7",
        "mavlink_url": "udpout:127.0.0.1:14600",
        "baud": 57600,
        "system_id": 1,
        "component_id": 191,
        "target_system": 1,
        "target_component": 1,
        "link_timeout_s": 2.0,
        "radius_m": 0.4,
        "auto_mode": True,
        "auto_arm": False,
        "signing": {"key_file": "keys/vehicle.key", "link_id": 3},
    },
    "zenoh": {
        "prefix": "apf",
        "mode": "client",
        "listen": [],
        "connect": ["tcp/10.0.0.1:7447"],
        "config_file": None,
    },
    "planner": {"kind": "modified", "g0": 1.5, "step": 0.2},
    "control": {
        "rate_hz": 50,
        "max_speed_m_s": 3.0,
        "max_accel_m_s2": 3.0,  # stopping distance 9 / 6 = 1.5 m: planner.g0 just meets it
        "position_timeout_s": 0.3,
        "safety_margin_m": 0.6,
        "yaw": "travel",
        "geofence": {
            "polygon": [[-10, -10], [10, -10], [10, 10], [-10, 10]],
            "min_altitude_m": 1.0,
            "max_altitude_m": 30.0,
        },
    },
    "mission": {"waypoints": [[5, 0, -5], [5, 5, -5]], "goal_tolerance_m": 0.3},
    "status": {"rate_hz": 2},
    "feeds": {
        "default_ttl_s": 0.8,
        "sources": {"lidar": {"policy": "required", "ttl_s": 0.5}, "map": {}},
        "other_vehicle_radius_m": 1.2,
        "max_points": 1000,
        "max_coordinate_m": 5000.0,
    },
    "proximity": {
        "to_autopilot_hz": 5,
        "min_distance_m": 0.3,
        "max_distance_m": 20,
        "from_autopilot": False,
    },
    "record": {
        "dir": "flights",
        "max_file_mb": 8,
        "max_total_mb": 100,
        "live_port": 8765,
        "live_host": "127.0.0.1",
    },
}


def errors_of(data: Any) -> list[str]:
    with pytest.raises(ConfigErrors) as caught:
        parse_config(data)
    return [str(error) for error in caught.value.errors]


class TestDefaults:
    def test_empty_sections_give_the_documented_defaults(self) -> None:
        """A config with only empty sections is the default Config."""
        assert parse_config({"vehicle": None, "control": {}}) == Config()

    def test_contract_defaults(self) -> None:
        """Component 191, 20 Hz setpoints, no auto mode, no auto arm, status at 5 Hz."""
        config = parse_config({"vehicle": {}})
        assert config.vehicle.component_id == 191
        assert config.control.rate_hz == 20.0
        assert config.vehicle.auto_mode is False and config.vehicle.auto_arm is False
        assert config.status.rate_hz == 5.0
        assert config.vehicle.signing.enabled is False

    def test_example_file_loads_and_documents_the_defaults(self) -> None:
        """config/companion.yaml loads and holds exactly the defaults it documents."""
        assert load_config(EXAMPLE) == Config()

    def test_example_file_documents_every_key(self) -> None:
        """Every key the parser knows appears in the example file, so none goes undocumented."""
        text = EXAMPLE.read_text()
        for section, body in VALID.items():
            assert re.search(rf"^{section}:", text, re.M), section
            for key in body:
                assert re.search(rf"^\s+{key}:", text, re.M), f"{section}.{key}"
        for key in ("policy", "ttl_s", "max_sources", "max_primitives", "max_payload_bytes",
                    "max_future_s", "max_coordinate_m", "goal"):  # fmt: skip
            assert key in text, key


class TestValues:
    def test_full_config_is_read(self) -> None:
        """Every section of a full config lands in its field, files resolved to the config dir."""
        config = parse_config(VALID, base_dir="/etc/apf")
        assert config.vehicle.id == "uav7"
        assert config.vehicle.signing.key_file == "/etc/apf/keys/vehicle.key"
        assert config.vehicle.signing.link_id == 3
        assert config.zenoh.mode == "client" and config.zenoh.connect == ("tcp/10.0.0.1:7447",)
        assert config.control.yaw == "travel"
        assert config.control.geofence == GeofenceConfig(
            polygon=((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)),
            min_altitude_m=1.0,
            max_altitude_m=30.0,
        )
        assert config.mission.waypoints == ((5.0, 0.0, -5.0), (5.0, 5.0, -5.0))
        assert config.feeds.sources == {
            "lidar": SourceConfig(policy="required", ttl_s=0.5),
            "map": SourceConfig(),
        }
        assert config.planner.g0 == 1.5 and config.planner.step == 0.2

    def test_planner_keeps_radius_plus_margin(self) -> None:
        """The planner's robot radius is the vehicle radius plus the safety margin."""
        config = parse_config(VALID)
        assert config.planner.robot_radius_m == pytest.approx(0.4 + 0.6)


class TestErrors:
    def test_negative_rate_names_the_key(self) -> None:
        """control.rate_hz = -1 is refused with the key path and the reason."""
        assert errors_of({"control": {"rate_hz": -1}}) == ["control.rate_hz: must be > 0, got -1"]

    def test_unknown_keys_are_named(self) -> None:
        """Unknown keys at the top, in a section and in a nested section are each named."""
        found = errors_of({"bogus": 1, "vehicle": {"sigining": {}, "signing": {"kee": "x"}}})
        assert [line.split(":")[0] for line in found] == [
            "bogus",
            "vehicle.sigining",
            "vehicle.signing.kee",
        ]

    def test_every_error_is_collected(self) -> None:
        """Problems in several sections, the planner included, are all reported at once."""
        found = errors_of(
            {
                "vehicle": {"component_id": 300, "auto_arm": "yes"},
                "planner": {"g0": -1, "step": "far"},
                "mission": {"goal": [1, math.nan]},
                "feeds": {"sources": {"lidar": {"policy": "sometimes"}}},
            }
        )
        paths = [line.split(":")[0] for line in found]
        assert paths == [
            "vehicle.component_id",
            "vehicle.auto_arm",
            "planner.g0",
            "planner.step",
            "mission.goal[1]",
            "feeds.sources.lidar.policy",
        ]

    def test_coordinate_limit_must_be_positive(self) -> None:
        """feeds.max_coordinate_m is a distance > 0; the value read is the one given."""
        assert errors_of({"feeds": {"max_coordinate_m": 0}})[0].startswith(
            "feeds.max_coordinate_m:"
        )
        assert parse_config(VALID).feeds.max_coordinate_m == 5000.0

    def test_wrong_types(self) -> None:
        """A string for a number, a number for a list, a list for a section are refused."""
        found = errors_of({"status": {"rate_hz": "fast"}, "zenoh": {"listen": 5}, "control": []})
        assert [line.split(":")[0] for line in found] == [
            "control",
            "zenoh.listen",
            "status.rate_hz",
        ]

    def test_bad_mavlink_url(self) -> None:
        """A udp URL without a port is refused."""
        assert errors_of({"vehicle": {"mavlink_url": "udpin:localhost"}})[0].startswith(
            "vehicle.mavlink_url: expected udpin:HOST:PORT"
        )

    def test_serial_url_accepted(self) -> None:
        """A serial device is a valid URL (baud from vehicle.baud)."""
        config = parse_config({"vehicle": {"mavlink_url": "/dev/ttyAMA0", "baud": 115200}})
        assert config.vehicle.mavlink_url == "/dev/ttyAMA0" and config.vehicle.baud == 115200

    def test_geofence_altitudes_ordered(self) -> None:
        """A geofence whose max altitude is not above its min is refused."""
        found = errors_of({"control": {"geofence": {"min_altitude_m": 5, "max_altitude_m": 5}}})
        assert found == ["control.geofence.max_altitude_m: must be > min_altitude_m (5), got 5"]

    def test_geofence_polygon_needs_three_xy_points(self) -> None:
        """A two-point polygon and a 3-D vertex are refused."""
        assert errors_of({"control": {"geofence": {"polygon": [[0, 0], [1, 1]]}}}) == [
            "control.geofence.polygon: needs at least 3 points, got 2"
        ]
        assert errors_of({"control": {"geofence": {"polygon": [[0, 0], [1, 0], [1, 1, 1]]}}})[
            0
        ].startswith("control.geofence.polygon[2]:")

    def test_goal_and_waypoints_exclusive(self) -> None:
        """mission.goal and mission.waypoints together are refused."""
        found = errors_of({"mission": {"goal": [1, 1], "waypoints": [[2, 2]]}})
        assert found == ["mission.waypoints: give mission.goal or mission.waypoints, not both"]

    def test_mission_source(self) -> None:
        """mission.source: config (default) or autopilot; autopilot takes no config goal."""
        assert parse_config({}).mission.source == "config"
        assert parse_config({"mission": {"source": "autopilot"}}).mission.source == "autopilot"
        assert errors_of({"mission": {"source": "qgc"}}) == [
            "mission.source: must be one of config | autopilot, got 'qgc'"
        ]
        assert errors_of({"mission": {"source": "autopilot", "goal": [1, 1]}}) == [
            "mission.source: autopilot flies the autopilot's mission: no goal or waypoints"
        ]

    def test_vehicle_id_must_be_a_key_chunk(self) -> None:
        """A vehicle id with a / or a wildcard would change the key expressions: refused."""
        assert errors_of({"vehicle": {"id": "a/b"}})[0].startswith("vehicle.id: must be one")
        assert errors_of({"vehicle": {"id": "*"}})[0].startswith("vehicle.id: must be one")

    def test_empty_document_is_an_error(self) -> None:
        """An empty document is refused."""
        assert errors_of(None) == ["the config is empty (expected a mapping of sections)"]

    def test_non_mapping_top_level_is_an_error(self) -> None:
        """A list at the top level is refused."""
        assert errors_of([1, 2]) == ["the top level must be a mapping, got list"]


class TestStoppingDistance:
    """planner.g0 >= control.max_speed_m_s^2 / (2 control.max_accel_m_s2) (docs/algorithm.md)."""

    def test_g0_below_the_stopping_distance_names_the_three_keys(self) -> None:
        """g0 0.5 m at the default 2 m/s and 2 m/s^2 (1 m to stop): one error at planner.g0
        naming the speed and braking keys and the distance."""
        found = errors_of({"planner": {"g0": 0.5}})
        assert len(found) == 1
        assert found[0].startswith("planner.g0: 0.5 m is below the stopping distance")
        assert "control.max_speed_m_s" in found[0] and "control.max_accel_m_s2" in found[0]
        assert "= 1 m" in found[0]

    def test_a_faster_vehicle_needs_a_longer_g0(self) -> None:
        """The default g0 (1 m) with 3 m/s and the default braking (2.25 m to stop) is refused,
        at the key the file gives; softer braking with the default speed too."""
        assert errors_of({"control": {"max_speed_m_s": 3.0}}) == [
            "control.max_speed_m_s: the default planner.g0 (1 m) is below the stopping distance "
            "control.max_speed_m_s^2 / (2 control.max_accel_m_s2) = 3^2 / (2 x 2) = 2.25 m: "
            "raise planner.g0, lower control.max_speed_m_s or raise control.max_accel_m_s2"
        ]
        found = errors_of({"control": {"max_accel_m_s2": 1.0}})
        assert found[0].startswith("control.max_accel_m_s2: the default planner.g0 (1 m)")
        config = parse_config({"control": {"max_speed_m_s": 3.0}, "planner": {"g0": 2.25}})
        assert config.planner.g0 == 2.25

    def test_a_wrong_speed_is_reported_alone(self) -> None:
        """A refused speed or braking value is not also judged against g0 by its default."""
        assert errors_of({"planner": {"g0": 0.2}, "control": {"max_speed_m_s": -1}}) == [
            "control.max_speed_m_s: must be > 0, got -1"
        ]
        assert [e.split(":")[0] for e in errors_of({"planner": {"g0": -1}})] == ["planner.g0"]

    def test_the_shipped_config_meets_it(self) -> None:
        """config/companion.yaml: g0 at least the stopping distance of its speed and braking."""
        config = load_config(EXAMPLE)
        control = config.control
        stopping_m = control.max_speed_m_s**2 / (2.0 * control.max_accel_m_s2)
        assert config.planner.g0 >= stopping_m

    @settings(max_examples=200, deadline=None)
    @given(
        speed=st.floats(0.1, 20.0),
        accel=st.floats(0.1, 20.0),
        g0=st.floats(0.05, 50.0),
    )
    def test_refused_exactly_below_the_stopping_distance(
        self, speed: float, accel: float, g0: float
    ) -> None:
        """Any speed, braking and g0: refused (at planner.g0) when g0 is below v^2 / 2a by more
        than rounding, accepted when it is at or above it."""
        data = {"planner": {"g0": g0}, "control": {"max_speed_m_s": speed, "max_accel_m_s2": accel}}
        stopping_m = speed * speed / (2.0 * accel)
        if g0 >= stopping_m:
            assert parse_config(data).planner.g0 == g0
        elif g0 < stopping_m * (1.0 - 1e-6):
            assert [e.split(":")[0] for e in errors_of(data)] == ["planner.g0"]


class TestLoad:
    def test_yaml_syntax_error_names_line_and_column(self, tmp_path: Path) -> None:
        """A YAML syntax error is reported with its line and column."""
        bad = tmp_path / "bad.yaml"
        bad.write_text("vehicle:\n  id: [unclosed\ncontrol: {}\n")
        with pytest.raises(ConfigErrors) as caught:
            load_config(bad)
        assert re.search(r"YAML syntax error at line \d+, column \d+", str(caught.value))

    def test_empty_file_is_an_error(self, tmp_path: Path) -> None:
        """An empty file is refused."""
        empty = tmp_path / "empty.yaml"
        empty.write_text("# nothing\n")
        with pytest.raises(ConfigErrors, match="empty"):
            load_config(empty)

    def test_missing_file_is_an_error(self, tmp_path: Path) -> None:
        """A file that does not exist is a ConfigErrors, not an OSError."""
        with pytest.raises(ConfigErrors, match="cannot read"):
            load_config(tmp_path / "absent.yaml")

    def test_relative_files_resolve_against_the_config(self, tmp_path: Path) -> None:
        """Relative key and Zenoh config files are taken relative to the config file."""
        file = tmp_path / "c.yaml"
        file.write_text(
            yaml.safe_dump(
                {"vehicle": {"signing": {"key_file": "k.hex"}}, "zenoh": {"config_file": "z.json5"}}
            )
        )
        config = load_config(file)
        assert config.vehicle.signing.key_file == str(tmp_path / "k.hex")
        assert config.zenoh.config_file == str(tmp_path / "z.json5")


# ---- property: random mutations either load or name a real key path ---------------------------

_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _resolves(data: Any, path: str) -> bool:
    """True when the key path names something present in the document."""
    node = data
    for name, index in _TOKEN.findall(path):
        if name:
            if not isinstance(node, dict) or name not in {str(k) for k in node}:
                return False
            node = next(v for k, v in node.items() if str(k) == name)
        else:
            if not isinstance(node, list) or int(index) >= len(node):
                return False
            node = node[int(index)]
    return True


def _containers(node: Any, trail: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    found: list[tuple[Any, ...]] = [trail]
    if isinstance(node, dict):
        for key, value in node.items():
            found += _containers(value, (*trail, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            found += _containers(value, (*trail, index))
    return found


_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([-1, -0.5, 0, math.nan, "", "x", "a/b", "*", [], {}, [1], {"k": 1}]),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True), max_size=4),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutations_load_or_name_a_real_key_path(data: st.DataObject) -> None:
    """Replacing any value with junk, or adding an unknown key anywhere, either still loads or
    raises ConfigErrors whose every error names a key path present in the mutated document."""
    document = copy.deepcopy(VALID)
    for _ in range(data.draw(st.integers(min_value=1, max_value=3))):
        trails = [t for t in _containers(document) if t]
        trail = data.draw(st.sampled_from(trails))
        parent = document
        for step in trail[:-1]:
            parent = parent[step]
        if isinstance(parent, dict) and data.draw(st.booleans()):
            parent[data.draw(st.text(alphabet="abcxyz_", min_size=1, max_size=6))] = data.draw(
                _junk
            )
        else:
            parent[trail[-1]] = data.draw(_junk)
    try:
        parse_config(document)
    except ConfigErrors as raised:
        assert raised.errors
        for error in raised.errors:
            assert error.path, str(error)
            assert _resolves(document, error.path), f"{error.path!r} not in {document!r}"


class TestFleet:
    def test_members_and_parameters(self) -> None:
        """fleet.members lists vehicle ids; horizon_s and keep_right_deg set the term."""
        config = parse_config(
            {
                "fleet": {
                    "members": ["v1", "v2"],
                    "horizon_s": 2.0,
                    "keep_right_deg": 10,
                    "state_rate_hz": 5,
                }
            }
        )
        assert config.fleet.state_rate_hz == 5.0
        assert config.fleet.members == ("v1", "v2")
        assert config.fleet.horizon_s == 2.0 and config.fleet.keep_right_deg == 10.0
        assert parse_config({}).fleet.members == ()  # every vehicle is taken

    def test_bad_members_named_by_path(self) -> None:
        """A member that is not one key chunk, listed twice, or members not a list: errors
        naming the key path."""
        assert any("fleet.members[1]" in e for e in errors_of({"fleet": {"members": ["a", "b/c"]}}))
        assert any("fleet.members[1]" in e for e in errors_of({"fleet": {"members": ["a", "a"]}}))
        assert any("fleet.members" in e for e in errors_of({"fleet": {"members": "v1"}}))
        assert any("fleet.horizon_s" in e for e in errors_of({"fleet": {"horizon_s": 0}}))
        assert any(
            "fleet.keep_right_deg" in e for e in errors_of({"fleet": {"keep_right_deg": 90}})
        )
        assert any("fleet.speed" in e for e in errors_of({"fleet": {"speed": 1}}))


class TestRecord:
    def test_off_by_default(self) -> None:
        """No record section: no file, no live view (the recorder is not even made)."""
        record = parse_config({"vehicle": {}}).record
        assert record.dir is None and record.live_port == 0 and not record.enabled
        assert record.live_host == "127.0.0.1"

    def test_keys_are_read_and_dir_is_relative_to_the_config(self) -> None:
        """record.dir is taken relative to the config's directory, like the other files."""
        data = {"record": {"dir": "flights", "max_file_mb": 8, "max_total_mb": 100,
                           "live_port": 8765, "live_host": "0.0.0.0"}}  # fmt: skip
        record = parse_config(data, base_dir="/var/lib/apf").record
        assert str(record.dir) == "/var/lib/apf/flights"
        assert (record.max_file_mb, record.max_total_mb) == (8.0, 100.0)
        assert (record.live_port, record.live_host) == (8765, "0.0.0.0")
        assert record.enabled

    @pytest.mark.parametrize(
        ("body", "path"),
        [
            ({"max_file_mb": 0}, "record.max_file_mb"),
            ({"max_total_mb": -1}, "record.max_total_mb"),
            ({"max_file_mb": 64, "max_total_mb": 10}, "record.max_total_mb"),
            ({"live_port": 70000}, "record.live_port"),
            ({"live_port": "x"}, "record.live_port"),
            ({"live_host": "my laptop"}, "record.live_host"),
            ({"dir": 3}, "record.dir"),
            ({"rotate": True}, "record.rotate"),
        ],
    )
    def test_bad_values_name_their_key(self, body: dict[str, Any], path: str) -> None:
        """Each bad record key is an error naming its path."""
        errors = errors_of({"record": body})
        assert any(e.startswith(f"{path}:") for e in errors), errors
