"""The real-autopilot tier: every test here carries the `sitl_real` marker.

`make test` leaves the tier out (`-m "not sitl_real"` in pytest's addopts); `make test-sitl-real`
runs it. With `APF_REQUIRE_SITL_REAL=1`, a skip in this tier fails the session: CI, which has the
binaries, must fly them, and a skip there would hide that it did not.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.sitl_real import peers

HERE = Path(__file__).parent
_skipped: list[str] = []


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.sitl_real)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # An xfailed test is reported as skipped; it flew, so it is not a skip (hasattr: wasxfail)
    flew = hasattr(report, "wasxfail")
    if report.skipped and not flew and report.nodeid.startswith("tests/sitl_real/"):
        _skipped.append(report.nodeid)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if peers.required() and _skipped:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(
                f"APF_REQUIRE_SITL_REAL is set, but {len(_skipped)} real-autopilot test(s) "
                "skipped: " + ", ".join(_skipped),
                red=True,
            )
