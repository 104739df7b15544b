"""MAVSDK (the native binding, `mavsdk` on PyPI) flies the PX4-flavour stub in OFFBOARD the way
its own examples do: one setpoint with ``offboard.set_position_ned``, then ``offboard.start()``
at once. Real PX4 accepts that (offboardCheck.cpp wants one setpoint younger than COM_OF_LOSS_T);
a stub that asked for a second of setpoints first answered COMMAND_DENIED.

Judged by the stub's log, not by what MAVSDK says: the vehicle armed, entered OFFBOARD and
reached the point it was sent to.
"""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

# A dev dependency (pyproject's dev extra): missing, the import fails the run, never skips it.
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port

TARGET_NED = (4.0, -3.0, -3.0)  # north, east, down (m)
TIMEOUT_S = 60.0


async def _fly(port: int) -> None:

    config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry = TelemetryAsync(system)
        async for health in telemetry.subscribe_health():
            if health.is_local_position_ok:
                break
        action = ActionAsync(system)
        offboard = OffboardAsync(system)
        await action.arm()
        # MAVSDK's offboard example: one setpoint, then start at once.
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_position_ned(PositionNedYaw(*TARGET_NED, 0.0))
        async for pos in telemetry.subscribe_position_velocity_ned():
            here = (pos.position.north_m, pos.position.east_m, pos.position.down_m)
            if math.dist(here, TARGET_NED) < 0.3:
                break
        await offboard.stop()


def test_mavsdk_set_then_start_offboard_flies(tmp_path: Path) -> None:
    """Arm, set_position_ned then start at once: OFFBOARD accepted, the vehicle flies there."""
    port = free_udp_port()
    log_path = tmp_path / "stub.jsonl"
    options = SitlOptions(
        mavlink_url=f"udpout:127.0.0.1:{port}",
        flavor="px4",
        speedup=2.0,
        ekf_delay_s=1.0,
        log_path=log_path,
    )
    with Sitl(options):
        asyncio.run(asyncio.wait_for(_fly(port), TIMEOUT_S))
    lines = [json.loads(line) for line in log_path.read_text().splitlines()]
    events = [line for line in lines if "event" in line]
    modes = [e["mode"] for e in events if e["event"] == "mode"]
    assert "OFFBOARD" in modes, f"never in OFFBOARD: {events}"
    assert any(e["event"] == "armed" for e in events)
    ticks = [line for line in lines if "position" in line]
    offboard = [t for t in ticks if t["mode"] == "OFFBOARD"]
    closest = min(math.dist(t["position"], TARGET_NED) for t in offboard)
    assert closest < 0.3, f"came no closer than {closest:.2f} m to {TARGET_NED}"
    assert not any(t["collision"] for t in ticks)
