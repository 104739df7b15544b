"""A seeded subset of the randomised campaign (`benchmarks/campaign.py`) in every test run."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.campaign import (
    FULL_LENGTH_M,
    GOAL_TOLERANCE_M,
    REACHED_SLACK_M,
    Summary,
    first_world,
    fly_full_stack,
    fly_offline,
    worlds,
)

OFFLINE_WORLDS = 50
# Seed 1's first 50 worlds are all reached. 2 of its first 1000 are not (the escape follows a
# boundary until it runs out of steps when another obstacle lies across the way out).
SEED = 1
# The target is a median of 1.25 over 1000 worlds (seed 1: 1.209, see the README); these
# first 50 give 1.260 today (1.254 before the field was taken beyond the keep-out). The bound
# catches a regression of the escape or the goal-line step (before them this subset gave 1.51).
MEDIAN_RATIO_BOUND = 1.35


def test_offline_subset_reaches_every_goal_without_collision() -> None:
    """50 seeded worlds of every family, planner alone: every goal reached, no collision judged
    by the stub's world, no path shorter than the reference, the median ratio within bound."""
    outcomes = [fly_offline(world) for world in worlds(seed=SEED, count=OFFLINE_WORLDS)]
    summary = Summary.of(outcomes)
    assert summary.collisions == 0, [o.name for o in outcomes if o.collided]
    assert summary.reached == OFFLINE_WORLDS, [o.name for o in outcomes if not o.reached]
    assert all(o.ratio >= 1.0 - 1e-6 for o in outcomes), "a path beat the reference"
    assert summary.median_ratio <= MEDIAN_RATIO_BOUND


@pytest.mark.slow
@pytest.mark.parametrize(
    ("family", "seed", "flavor"), [("u-pocket", 0, "ardupilot"), ("gap", 3, "px4")]
)
def test_full_stack_flies_a_campaign_world(
    tmp_path: Path, family: str, seed: int, flavor: str
) -> None:
    """The stub with a generated world and its sensor feed, and the daemon, which knows the
    obstacles only from the feed: the goal is reached and the stub's world saw no collision."""
    world = first_world(seed, family, FULL_LENGTH_M)
    outcome = fly_full_stack(world, tmp_path, flavor)
    assert outcome.reached, outcome.detail
    assert not outcome.collided
    assert outcome.min_clearance_m > 0.0
    # The reference runs to the goal itself; a flight counts as reached anywhere within the
    # tolerance of it (and the stub's slack), so it may end that much short of the reference.
    assert outcome.path_m >= world.reference_m - (GOAL_TOLERANCE_M + REACHED_SLACK_M)
