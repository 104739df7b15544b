"""The real autopilots start here and report their own position on a second link (the observer
every flight test in this tier is judged by)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.sitl_real import peers
from tests.sitl_real.observer import Observer

STARTUP_S = 90.0  # EKF / estimator ready: ArduCopter 10-20 s, PX4 a few seconds; loaded CI slower


@pytest.fixture
def arducopter(tmp_path: Path) -> Iterator[peers.RunningSitl]:
    running = peers.start_arducopter(peers.arducopter(), tmp_path / "arducopter")
    yield running
    running.stop()


@pytest.fixture
def px4(tmp_path: Path) -> Iterator[peers.RunningSitl]:
    running = peers.start_px4(peers.px4(), tmp_path / "px4")
    yield running
    running.stop()


@pytest.mark.parametrize("name", ["arducopter", "px4"])
def test_the_observer_hears_the_autopilots_own_position(
    name: str, request: pytest.FixtureRequest
) -> None:
    """On the observer's own link the autopilot streams LOCAL_POSITION_NED, and once its
    estimator has settled (PX4's first estimates after start can carry a speed of metres per
    second) it says the vehicle is on the ground (z within a metre of its start) and still."""
    sitl: peers.RunningSitl = request.getfixturevalue(name)
    observer = Observer(sitl.observer_url, target_system=sitl.system_id)
    try:
        observer.wait_for(lambda s: True, STARTUP_S, "LOCAL_POSITION_NED")
        sample = observer.wait_for(
            lambda s: abs(s.position[2]) < 1.0 and s.speed_m_s < 0.5,
            STARTUP_S,
            "the vehicle still on the ground",
        )
        assert sitl.alive(), sitl.output()[-2000:]
        assert abs(sample.position[2]) < 1.0
        assert not observer.wait_heartbeat().armed
    finally:
        observer.close()
