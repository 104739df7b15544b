"""A hold that never ends (issue 10, part 2), flown on the stub: the daemon at its defaults gets
round a wall across the way to a goal beyond it, instead of holding for good with "no safe step"
next to the wall. Judged by the stub's log (`benchmarks.hold_campaign.fly`): the vehicle at the
goal, no collision. The issue's own world in real time, and a seeded subset of the hold
campaign's layouts at the campaign's speed-up."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from apf_companion.geometry import Primitive
from benchmarks.hold_campaign import Layout, draw_layout, fly, solvable

# The issue's world: a wall at x = 6, y in [-3, 3], spheres beyond, the goal at (18, 1). Before
# the fix the PX4 flavour held for good next to the wall in 5 of 6 runs.
ISSUE_LAYOUT = Layout(
    0,  # the stub's seed (no noise in these flights: it changes nothing)
    (
        Primitive("segment", np.array([[6.0, -3.0], [6.0, 3.0]]), 0.0),
        Primitive("sphere", np.array([[9.0, 3.0]]), 0.8),
        Primitive("sphere", np.array([[11.0, -1.0]]), 1.0),
        Primitive("sphere", np.array([[13.5, 2.5]]), 0.7),
    ),
    np.array([18.0, 1.0]),
)
CAMPAIGN_SPEEDUP = 3.0


@pytest.mark.slow
def test_issue_world_px4_reaches_the_goal(tmp_path: Path) -> None:
    """The issue's mission on the PX4-flavour stub, in real time: reached, no collision. (On
    this machine this world was reached before the fix too; the seeded layouts below were not.)"""
    outcome = fly(ISSUE_LAYOUT, "px4", 1.0, tmp_path)
    assert outcome.reached, outcome.detail
    assert not outcome.collided


# Layouts 3 and 8 held for good on the PX4-flavour stub before the fix (3 of the campaign's first
# 10 layouts did, at this speed-up); 6 is flown by the ArduPilot flavour.
@pytest.mark.slow
@pytest.mark.parametrize(("seed", "flavor"), [(3, "px4"), (8, "px4"), (6, "ardupilot")])
def test_campaign_layout_reaches_the_goal(tmp_path: Path, seed: int, flavor: str) -> None:
    """A seeded hold-campaign layout on the stub: reached, no collision."""
    layout = draw_layout(seed)
    assert solvable(layout)
    outcome = fly(layout, flavor, CAMPAIGN_SPEEDUP, tmp_path)
    assert outcome.reached, outcome.detail
    assert not outcome.collided
