"""The demo's figure (issue 21, item 6): the top view is a map (east across, north up), and the
altitude is drawn against the flight's time in seconds."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from apf_companion import plots
from apf_companion.scenario import load_scenario, resolve_scenario


def test_top_view_is_a_map_and_altitude_is_against_seconds() -> None:
    scenario = load_scenario(resolve_scenario("demo-forest"))
    # north 10 m, then east 4 m, climbing to 3 m; sampled at 10 Hz from t = 100 s
    track = np.array(
        [[0.1 * i, 0.0, -0.03 * i] for i in range(100)] + [[10.0, 0.1 * i, -3.0] for i in range(40)]
    )
    times = 100.0 + 0.1 * np.arange(len(track))
    fig = plots.flight_figure(scenario, track, "t", times)
    try:
        top, alt = fig.axes
        assert top.get_xlabel().startswith("east") and top.get_ylabel().startswith("north")
        flown = next(line for line in top.get_lines() if line.get_label() == "flown")
        np.testing.assert_allclose(flown.get_xdata(), track[:, 1])  # east across
        np.testing.assert_allclose(flown.get_ydata(), track[:, 0])  # north up
        goal = next(line for line in top.get_lines() if line.get_label() == "goal")
        assert goal.get_xdata()[0] == scenario.goal[1] and goal.get_ydata()[0] == scenario.goal[0]
        assert alt.get_xlabel() == "time (s)"
        (altitude,) = alt.get_lines()
        np.testing.assert_allclose(altitude.get_xdata(), times - 100.0)
        np.testing.assert_allclose(altitude.get_ydata(), -track[:, 2])
    finally:
        plt.close(fig)
