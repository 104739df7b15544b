"""The direction of imports that DESIGN.md draws ("Layers and the direction of imports"), checked
on the source: every import statement of every module of apf_companion and sitl, parsed with
`ast` (function-level and TYPE_CHECKING imports included, since they are dependencies too).

Each module belongs to the unit of its longest listed prefix (so a module split into a package
keeps its unit); a unit may import itself and the units `ALLOWED` lists for it, nothing else of
ours. The pure units import no I/O, clock or thread library, and the wire libraries are imported
only at the edges. Inside the packages of `INNER_ORDERS` (geometry, the planner, the service,
the MAVLink link, ...), each module may import only those before it in its package's order.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("apf_companion", "sitl")

# Module prefix -> unit. "apf_companion" alone is the package's __init__ (its version string).
UNITS = {
    "apf_companion": "package",
    "apf_companion.__main__": "main",
    "apf_companion.cli": "cli",
    "apf_companion.logs": "logs",
    "apf_companion.errors": "errors",
    "apf_companion.geo": "geo",
    "apf_companion.frames": "frames",
    "apf_companion.memory": "memory",
    "apf_companion.geometry": "geometry",
    "apf_companion.planner": "planner",
    "apf_companion.fleet": "fleet",
    "apf_companion.route": "route",
    "apf_companion.config": "config",
    "apf_companion.codec": "codec",
    "apf_companion.fusion": "fusion",
    "apf_companion.scenario": "scenario",
    "apf_companion.simulate": "simulate",
    "apf_companion.plots": "plots",
    "apf_companion.service": "service",
    "apf_companion.proximity": "proximity",
    "apf_companion.proximity.inbound": "proximity_in",
    "apf_companion.proximity.bridge": "proximity_bridge",
    "apf_companion.links": "links",
    "apf_companion.daemon": "daemon",
    "apf_companion.route_worker": "route_worker",
    "apf_companion.record": "record",
    "apf_companion.demo": "demo",
    "sitl": "sitl",
}

# Unit -> the other units it may import (DESIGN.md's drawing, bottom to top).
ALLOWED: dict[str, frozenset[str]] = {
    "package": frozenset(),
    "errors": frozenset(),
    "geo": frozenset(),
    "logs": frozenset(),
    "frames": frozenset(),
    "memory": frozenset({"errors", "geometry", "config", "codec"}),
    "geometry": frozenset({"errors"}),
    "planner": frozenset({"errors", "geometry"}),
    # The vehicle term (issue 26): reciprocal velocity obstacles, from geometry's types alone.
    "fleet": frozenset({"errors", "geometry"}),
    # The global layer over the fused map (issue 23): the APF's sub-goals, from geometry alone.
    "route": frozenset({"errors", "geometry"}),
    "config": frozenset({"errors", "geometry", "planner"}),
    "codec": frozenset({"errors", "geometry", "config"}),
    "fusion": frozenset({"errors", "geometry", "fleet", "config", "codec", "frames", "memory"}),
    "scenario": frozenset({"errors", "geometry", "planner", "codec"}),
    "simulate": frozenset({"errors", "geometry", "planner", "route", "scenario"}),
    "plots": frozenset(
        {"errors", "geometry", "planner", "route", "scenario", "simulate", "record"}
    ),
    "service": frozenset(
        {"errors", "geo", "geometry", "planner", "fleet", "route", "config", "codec", "fusion"}
    ),
    # OBSTACLE_DISTANCE from the fused primitives: geometry only.
    "proximity": frozenset({"errors", "geometry"}),
    # DISTANCE_SENSOR / OBSTACLE_DISTANCE -> the mavlink source's report
    "proximity_in": frozenset({"errors", "geometry", "codec", "proximity"}),
    # the daemon's side of both: between the link and the fusion, never zenoh nor the loop
    "proximity_bridge": frozenset(
        {"errors", "geometry", "config", "fusion", "links", "proximity", "proximity_in"}
    ),
    "links": frozenset({"errors", "geo", "geometry", "config", "codec"}),
    # The route planner's child process (the daemon starts it): the route and nothing above it
    "route_worker": frozenset({"errors", "geometry", "route"}),
    # The flight recorder (issue 24): what a tick had, to Foxglove's messages and MCAP files
    "record": frozenset(
        {"errors", "geometry", "planner", "route", "config", "fusion", "service", "links"}
    ),
    "daemon": frozenset(
        {
            "record",
            "route_worker",
            "errors",
            "geo",
            "geometry",
            "planner",
            "fleet",
            "route",
            "config",
            "codec",
            "fusion",
            "service",
            "links",
            "proximity",
            "proximity_in",
            "proximity_bridge",
        }
    ),
    # The vehicle stub: the obstacle model, scenario files and the report codec, never the daemon
    # (nor the product's proximity: the judge measures with its own geometry, sitl/measure.py).
    "sitl": frozenset({"errors", "geo", "geometry", "codec", "scenario"}),
    "demo": frozenset({"errors", "geo", "config", "scenario", "plots", "daemon", "sitl"}),
    "cli": frozenset(
        {
            "package",
            "errors",
            "logs",
            "config",
            "scenario",
            "simulate",
            "plots",
            "daemon",
            "demo",
            "record",
        }
    ),
    "main": frozenset({"cli"}),
}

PURE = (
    "frames", "geometry", "planner", "fleet", "route", "config", "codec", "fusion", "scenario",
    "simulate", "service", "proximity", "proximity_in",
)  # fmt: skip
# No sockets, clocks, threads, processes or logging side effects in pure code (DESIGN.md).
IMPURE_LIBRARIES = frozenset(
    {
        "asyncio",
        "logging",
        "matplotlib",
        "multiprocessing",
        "pymavlink",
        "select",
        "signal",
        "socket",
        "subprocess",
        "threading",
        "time",
        "zenoh",
    }
)
# Third-party libraries with a side of the house: module prefixes that may import each.
EDGE_LIBRARIES = {
    # inside the link, only wire: it sets the MAVLINK20 switch before pymavlink loads
    "pymavlink": ("apf_companion.links.mavlink.wire", "sitl"),
    "zenoh": ("apf_companion.links.zenoh", "sitl"),
    "matplotlib": ("apf_companion.plots",),
    # the recorder writes with foxglove-sdk and reads with mcap (DESIGN.md, "Recording")
    "foxglove": ("apf_companion.record",),
    "mcap": ("apf_companion.record",),
    "mcap_protobuf": ("apf_companion.record",),
}

GEOMETRY_ORDER = (
    "primitives",
    "grid",
    "clusters",
    "kernels",
    "blocks",
    "prepared",
    "obstacles",
    "distance",
)

PLANNER_ORDER = ("params", "field", "state", "safe", "stall", "escape", "step")

ROUTE_ORDER = ("raster", "search", "plan", "follow")

SERVICE_ORDER = (
    "plan",
    "settings",
    "records",
    "speed",
    "hold",
    "mission",
    "authority",
    "backoff",
    "routing",
    "navigate",
    "decide",
    "giveway",
)

CONFIG_ORDER = ("reader", "links", "control", "feeds", "proximity", "ros2", "record", "load")

MAVLINK_ORDER = ("wire", "signing", "peer", "commands", "mission", "outbound", "state", "link")

# Packages with an internal order: package -> the order of its modules, bottom to top.
INNER_ORDERS = {
    "apf_companion.geometry": GEOMETRY_ORDER,
    "apf_companion.planner": PLANNER_ORDER,
    "apf_companion.route": ROUTE_ORDER,
    "apf_companion.service": SERVICE_ORDER,
    "apf_companion.config": CONFIG_ORDER,
    "apf_companion.links.mavlink": MAVLINK_ORDER,
    "apf_companion.fusion": ("parts", "poses", "ros2", "core"),
    "apf_companion.daemon": (
        "inputs",
        "status",
        "bringup",
        "mission",
        "route_thread",
        "route_process",
        "core",
        "check_link",
    ),
    "apf_companion.proximity": ("out", "inbound", "bridge"),
    "apf_companion.record": ("scene", "read", "report", "recorder"),
    "sitl.autopilot": ("protocol", "mission", "rules"),
    "sitl.endpoint": ("udp", "responder"),
}


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def unit_of(module: str) -> str | None:
    """The unit of one of our modules (longest prefix), None if it is not ours or not listed."""
    best = None
    for prefix in UNITS:
        if _within(module, prefix) and (best is None or len(prefix) > len(best)):
            best = prefix
    return None if best is None else UNITS[best]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported module) of every import in the file; ``from a import b`` counts as
    ``a.b`` when a is one of our packages (b may be a module), relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            ours = base.split(".")[0] in PACKAGES
            for alias in node.names:
                found.append((node.lineno, f"{base}.{alias.name}" if ours else base))
    return found


def all_modules() -> list[tuple[Path, str]]:
    files = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
    return [(p, module_name(p)) for p in files]


def _violations() -> list[str]:
    bad: list[str] = []
    for path, module in all_modules():
        unit = unit_of(module)
        where = path.relative_to(ROOT)
        if unit is None:
            bad.append(f"{where}: module {module} has no unit in the layer table")
            continue
        for line, name in imports_of(path, module):
            top = name.split(".")[0]
            if top in PACKAGES:
                target = unit_of(name)
                if target is None:
                    bad.append(f"{where}:{line}: imports {name}, which has no unit")
                elif target != unit and target not in ALLOWED[unit]:
                    bad.append(f"{where}:{line}: {unit} must not import {target} ({name})")
                elif unit == target:
                    bad.extend(_inner_order(where, line, module, name))
                continue
            if unit in PURE and top in IMPURE_LIBRARIES:
                bad.append(f"{where}:{line}: pure unit {unit} imports {top}")
            edges = EDGE_LIBRARIES.get(top)
            if edges is not None and not any(_within(module, e) for e in edges):
                bad.append(f"{where}:{line}: {top} may be imported only in {', '.join(edges)}")
    return bad


def _inner_order(where: Path, line: int, module: str, name: str) -> list[str]:
    """Inside a package with an order (geometry, planner, service, the MAVLink link, ...) a
    module imports only those before it; the package's __init__, which re-exports the public
    names, may import any."""
    for package, order in INNER_ORDERS.items():
        if not _within(module, package):
            continue
        depth = package.count(".") + 1
        inner = module.split(".")[depth:]  # [] for the package's __init__
        target = name.split(".")[depth:]
        short = package.split(".")[-1]
        if not inner or not _within(name, package):
            return []
        if not target or target[0] not in order or inner[0] not in order:
            return [
                f"{where}:{line}: {module} imports {name}: not a module before it in the "
                f"{short} order"
            ]
        if order.index(target[0]) >= order.index(inner[0]):
            return [f"{where}:{line}: {short}.{inner[0]} must not import {short}.{target[0]}"]
    return []


class TestLayers:
    def test_table_is_a_hierarchy(self) -> None:
        """The allowed directions have no cycle and name only known units."""
        known = set(ALLOWED)
        assert set(UNITS.values()) == known
        for unit, allowed in ALLOWED.items():
            assert allowed <= known, (unit, allowed - known)
        done: set[str] = set()
        order: list[str] = []
        while len(done) < len(known):
            ready = [u for u in sorted(known - done) if ALLOWED[u] <= done]
            assert ready, f"cycle among {sorted(known - done)}"
            done.update(ready)
            order.extend(ready)
        assert order

    def test_every_import_follows_the_design(self) -> None:
        """No module imports against the drawn direction (or an I/O library where it is pure)."""
        assert _violations() == []

    def test_the_check_sees_imports(self) -> None:
        """The parser finds the imports the check relies on (so an empty result means clean)."""
        found = {name for path, m in all_modules() for _, name in imports_of(path, m)}
        assert "apf_companion.geometry.ObstacleSet" in found
        assert "apf_companion.daemon.Daemon" in found
        assert "pymavlink" in found or "pymavlink.mavutil" in found

    @pytest.mark.parametrize(
        ("module", "unit"),
        [
            ("apf_companion.geometry.kernels", "geometry"),
            ("apf_companion.planner.escape", "planner"),
            ("apf_companion.service.navigate", "service"),
            ("apf_companion.geo", "geo"),
            ("apf_companion.links.mavlink", "links"),
            ("apf_companion.links.mavlink.state", "links"),
            ("apf_companion.config.links", "config"),
            ("apf_companion", "package"),
            ("sitl.world", "sitl"),
            ("sitl.endpoint.udp", "sitl"),
        ],
    )
    def test_units_by_longest_prefix(self, module: str, unit: str) -> None:
        assert unit_of(module) == unit


# What each command may load at all: the wire and plotting libraries only where they are used.
HEAVY = ("pymavlink", "zenoh", "matplotlib", "numpy.ma")


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", str(ROOT / "config" / "scenarios" / "s1-ring.yaml")],
        ["simulate", str(ROOT / "config" / "scenarios" / "s1-ring.yaml"), "--json"],
        ["check-config", str(ROOT / "config" / "companion.yaml")],
    ],
)
def test_commands_load_only_what_they_use(argv: list[str]) -> None:
    """simulate and check-config run without loading pymavlink, zenoh, matplotlib or numpy.ma
    (the first two belong to run and demo, matplotlib to --plot)."""
    code = (
        "import contextlib, io, sys\n"
        "from apf_companion.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    main({argv!r})\n"
        f"heavy = {HEAVY!r}\n"
        "print(sorted(m for m in sys.modules for h in heavy if m == h or m.startswith(h + '.')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.strip() == "[]", done.stdout


@pytest.mark.parametrize(
    ("argv", "logs"),
    [
        (["simulate", str(ROOT / "config" / "scenarios" / "s1-ring.yaml")], False),
        (["check-config", str(ROOT / "config" / "companion.yaml")], False),
        (
            [
                "simulate",
                str(ROOT / "config" / "scenarios" / "s1-ring.yaml"),
                "--log-level",
                "info",
            ],
            True,
        ),
        (["--log-level", "debug", "check-config", str(ROOT / "config" / "companion.yaml")], True),
    ],
)
def test_commands_that_log_nothing_start_without_logging(argv: list[str], logs: bool) -> None:
    """At the default level simulate and check-config log nothing, so they load neither the
    logging package nor shutil (argparse's terminal width): start-up (issue 11); asked for info
    or debug, the log is set up as for every command, and simulate says what it runs."""
    code = (
        "import contextlib, io, sys\n"
        "from apf_companion.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    main({argv!r})\n"
        "print('logging' in sys.modules, 'shutil' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.split() == [str(logs), "False"], done.stdout
    assert ("INFO apf_companion: simulating S1 ring" in done.stderr) == (
        logs and argv[0] == "simulate"
    ), done.stderr
