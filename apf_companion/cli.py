"""The `apf-companion` command line (README "Commands"): one function per subcommand.

Owns argument parsing, which commands set up the log (`logs`), and the translation of input errors
into exit codes:
0 success, 1 the run did not reach its goal (``simulate``), 2 bad arguments or bad input files.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from apf_companion import __version__
from apf_companion.errors import InputError, LinkUnavailableError

if TYPE_CHECKING:
    from apf_companion.config import Config

LOG_LEVELS = ("debug", "info", "warning", "error", "critical")
EXIT_OK = 0
EXIT_NOT_REACHED = 1
EXIT_BAD_INPUT = 2


def _add_log_level(parser: argparse.ArgumentParser, default: str | None) -> None:
    parser.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        type=str.lower,  # DEBUG or debug, as apf-sitl takes either
        # On subcommands SUPPRESS keeps the top-level value unless the option is repeated there.
        default=argparse.SUPPRESS if default is None else default,
        help="log verbosity on stderr (default: warning)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; each sets ``handler`` to its function."""
    parser = argparse.ArgumentParser(
        prog="apf-companion",
        formatter_class=_formatter,
        description="Companion-computer obstacle avoidance with the modified APF planner.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    _add_log_level(parser, "warning")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = commands.add_parser(
        "simulate",
        formatter_class=_formatter,
        help="offline planner run on a scenario file",
        description="Run the planner offline on a scenario file (or a bundled scenario's name) "
        "and print the outcome; exit 0 if the goal was reached, 1 if not, 2 on bad input.",
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file or bundled name")
    sim.add_argument(
        "--planner", choices=("apf", "modified"), help="override the scenario's planner kind"
    )
    sim.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sim.add_argument("--trace", metavar="FILE.csv", type=Path, help="write one CSV row per step")
    sim.add_argument(
        "--plot", metavar="FILE.png", type=Path, help="write path, energies and potential surface"
    )
    _add_log_level(sim, None)
    sim.set_defaults(handler=cmd_simulate)

    run = commands.add_parser(
        "run",
        formatter_class=_formatter,
        help="the daemon: MAVLink link, Zenoh feeds, planner and setpoint stream",
        description="Run the companion service until SIGTERM or SIGINT (exit 0). A bad config "
        "exits 2 with every error and its key path.",
    )
    run.add_argument("--config", required=True, type=Path, metavar="FILE", help="YAML config")
    _add_log_level(run, "info")
    run.set_defaults(handler=cmd_run)

    check = commands.add_parser(
        "check-config",
        formatter_class=_formatter,
        help="validate a config file",
        description="Validate a config file: exit 0 and a one-line summary, or exit 2 and "
        "every error with its key path.",
    )
    check.add_argument("config", type=Path, metavar="FILE", help="YAML config")
    _add_log_level(check, None)
    check.set_defaults(handler=cmd_check_config)

    link = commands.add_parser(
        "check-link",
        formatter_class=_formatter,
        help="check the wiring to the flight controller",
        description="Open the config's MAVLink link, wait for the autopilot, and print its "
        "type, version, system id, mode and the telemetry rates it sends at the daemon's "
        "rates; exit 0, or say what is missing and exit 2. Asks the autopilot for those "
        "rates, as the daemon does; commands nothing else.",
    )
    link.add_argument("config", type=Path, metavar="FILE", help="YAML config")
    link.add_argument(
        "--wait", type=float, default=10.0, metavar="S", help="wait this long for a heartbeat"
    )
    _add_log_level(link, None)
    link.set_defaults(handler=cmd_check_link)

    demo = commands.add_parser(
        "demo",
        formatter_class=_formatter,
        help="the stub, its sensor feed on a Zenoh peer and the service, flying a scenario",
        description="Fly a scenario end to end on loopback: the SITL stub with the scenario's "
        "world and its simulated range sensor publishing on an embedded Zenoh peer, and the "
        "service, which arms, takes off and flies to the goal. Exit 0 when the goal was reached "
        "with no collision, 1 otherwise.",
    )
    demo.add_argument(
        "--scenario", default="demo-forest", metavar="NAME", help="scenario file or bundled name"
    )
    demo.add_argument(
        "--out", default=Path("demo-out"), type=Path, metavar="DIR", help="where outputs go"
    )
    demo.add_argument(
        "--flavor", choices=("ardupilot", "px4"), default="ardupilot", help="the stub's autopilot"
    )
    demo.add_argument(
        "--timeout", type=float, default=240.0, metavar="S", help="give up after this long"
    )
    demo.add_argument(
        "--mission",
        nargs="?",
        const="bundled",
        default=None,
        metavar="FILE",
        help="fly a lat/lon mission (QGC WPL 110, as Mission Planner and QGroundControl save "
        "it) uploaded to the stub over MAVLink as a ground station would; without FILE, the "
        "scenario's bundled config/missions/<scenario>.waypoints",
    )
    _add_log_level(demo, None)
    demo.set_defaults(handler=cmd_demo)

    report = commands.add_parser(
        "report",
        formatter_class=_formatter,
        help="summarise a recorded flight (MCAP, record.dir)",
        description="Read a flight the recorder wrote (record.dir; one run's rotated parts may "
        "be given in order) and print its duration, path length, minimum clearance to what was "
        "fused, time per state, holds with their reasons and rejected inputs. A file cut short "
        "by a kill is read up to its last whole chunk. Exit 0, or 2 for a file that is not a "
        "recorded flight.",
    )
    report.add_argument("files", nargs="+", type=Path, metavar="FLIGHT.mcap", help="MCAP files")
    report.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    report.add_argument(
        "--plot", metavar="FILE.png", type=Path,
        help="write the track over the fused obstacles coloured by state, altitude, clearance",
    )  # fmt: skip
    _add_log_level(report, None)
    report.set_defaults(handler=cmd_report)
    return parser


def _logs_info(args: argparse.Namespace) -> bool:
    return LOG_LEVELS.index(args.log_level) <= LOG_LEVELS.index("info")


def cmd_simulate(args: argparse.Namespace) -> int:
    """`apf-companion simulate`: load, run, report; writes only the files asked for."""
    from apf_companion import simulate
    from apf_companion.scenario import load_scenario, resolve_scenario

    scenario = load_scenario(resolve_scenario(args.scenario))
    if args.plot is not None:
        from apf_companion import plots

        plots.require_matplotlib()  # before the run: a missing extra fails fast
    if _logs_info(args):
        import logging

        log = logging.getLogger("apf_companion")
        log.info("simulating %s (%d obstacles)", scenario.name, len(scenario.obstacles))
    result = simulate.run(scenario, kind=args.planner)
    if args.trace is not None:
        simulate.write_trace(result, args.trace)
    if args.plot is not None:
        plots.plot_run(scenario, result, args.plot)
    if args.json:
        import json  # only here: most runs print a line of text

        print(json.dumps(result.summary()))
    else:
        outcome = "reached" if result.reached else f"not reached ({result.status})"
        clearance = result.summary()["min_clearance"]
        print(
            f"{result.scenario} [{result.planner}]: {outcome} in {result.steps} steps, "
            f"path {result.path_length:.3f} m, min clearance "
            f"{'none' if clearance is None else f'{clearance:.3f} m'}, "
            f"collided {str(result.collided).lower()}, stuck events {result.stuck_events}, "
            f"final distance {result.final_distance:.3f} m"
        )
    return EXIT_OK if result.reached and not result.collided else EXIT_NOT_REACHED


def cmd_report(args: argparse.Namespace) -> int:
    """`apf-companion report`: a recorded flight's summary, and its figure with --plot."""
    from apf_companion.record.read import read_flight
    from apf_companion.record.report import format_summary, summarize

    if args.plot is not None:
        from apf_companion import plots

        plots.require_matplotlib()
    flight = read_flight(args.files)
    if not math.isfinite(flight.start_s):
        why = "holds no recorded message"
        if flight.cut_short:
            why += " (cut short before its first whole chunk: " + "; ".join(flight.cut_short) + ")"
        raise InputError(", ".join(str(p) for p in args.files), why)
    summary = summarize(flight)
    if args.plot is not None:
        plots.plot_report(flight, args.plot)
    if args.json:
        import json

        print(json.dumps(summary.as_dict()))
    else:
        print(format_summary(summary))
    return EXIT_OK


def _load_config(path: Path) -> Config | None:
    """The config at ``path``, or None after printing every error with its key path."""
    from apf_companion.config import ConfigErrors, load_config

    try:
        return load_config(path)
    except ConfigErrors as exc:
        for error in exc.errors:
            print(f"{path}: {error}", file=sys.stderr)
        return None


def cmd_check_config(args: argparse.Namespace) -> int:
    """`apf-companion check-config`: every error at once, or a one-line summary."""
    config = _load_config(args.config)
    if config is None:
        return EXIT_BAD_INPUT
    problems = _device_problems(config)
    for problem in problems:
        print(f"{args.config}: {problem}", file=sys.stderr)
    if problems:
        return EXIT_BAD_INPUT
    mission = config.mission
    goals = len(mission.waypoints) or (1 if mission.goal is not None else 0)
    sources = ", ".join(f"{n} ({s.policy})" for n, s in config.feeds.sources.items()) or "any"
    print(
        f"{args.config}: ok: vehicle {config.vehicle.id} on {config.vehicle.mavlink_url}, "
        f"zenoh {config.zenoh.mode} prefix {config.zenoh.prefix!r}, planner "
        f"{config.planner.kind}, control {config.control.rate_hz:g} Hz, {goals} goal(s), "
        f"feeds {sources}, signing {'on' if config.vehicle.signing.enabled else 'off'}"
        + (f", recording to {config.record.dir}" if config.record.dir is not None else "")
        + (
            f", live view on {config.record.live_host}:{config.record.live_port}"
            if config.record.live_port
            else ""
        )
    )
    return EXIT_OK


def _device_problems(config: Config) -> list[str]:
    """What check-config finds on this machine beyond the file: the serial device of
    ``vehicle.mavlink_url`` must exist and be a character device (``run`` waits for one that is
    not there yet, as a USB adapter plugged in late; check-config says so)."""
    import stat

    from apf_companion.config import serial_device

    serial = serial_device(config.vehicle.mavlink_url)
    if serial is None or serial[0].upper().startswith("COM"):
        return []
    where = "vehicle.mavlink_url"
    try:
        info = os.stat(serial[0])
    except FileNotFoundError:
        return [f"{where}: {serial[0]} does not exist (is the flight controller connected?)"]
    except OSError as error:
        return [f"{where}: {serial[0]}: {error.strerror}"]
    if not stat.S_ISCHR(info.st_mode):
        return [f"{where}: {serial[0]} is not a serial device (not a character device)"]
    return []


def cmd_check_link(args: argparse.Namespace) -> int:
    """`apf-companion check-link`: what the autopilot on the link says, or what is missing."""
    config = _load_config(args.config)
    if config is None:
        return EXIT_BAD_INPUT
    problems = _device_problems(config)
    if not problems:
        from apf_companion.daemon.check_link import check_link, verdict

        print(f"link: {config.vehicle.mavlink_url}")
        lines, problems = verdict(check_link(config, wait_s=args.wait))
        for line in lines:
            print(line)
    for problem in problems:
        print(f"{args.config}: {problem}", file=sys.stderr)
    return EXIT_BAD_INPUT if problems else EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    """`apf-companion run`: the daemon, until SIGTERM/SIGINT."""
    import logging
    import signal

    from apf_companion.daemon import Daemon

    config = _load_config(args.config)
    if config is None:
        return EXIT_BAD_INPUT
    daemon = Daemon(config)

    def stop(signum: int, _frame: object) -> None:
        logging.getLogger("apf_companion").info("%s: stopping", signal.Signals(signum).name)
        daemon.stop_event.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    return daemon.run()


def cmd_demo(args: argparse.Namespace) -> int:
    """`apf-companion demo`: exit 0 when the goal was reached with no collision."""
    from apf_companion.demo import MISSIONS, run_demo

    mission = None
    if args.mission is not None:
        mission = (
            MISSIONS / f"{Path(args.scenario).stem}.waypoints"
            if args.mission == "bundled"
            else Path(args.mission)
        )
        if not mission.is_file():
            print(f"apf-companion demo: --mission: no such file {mission}", file=sys.stderr)
            return EXIT_BAD_INPUT
    result = run_demo(
        args.scenario, args.out, flavor=args.flavor, timeout_s=args.timeout, mission=mission
    )
    return EXIT_OK if result.reached and result.collisions == 0 else EXIT_NOT_REACHED


def _help_width() -> int:
    """What argparse would ask shutil for (COLUMNS, else the terminal's, else 80) less its 2,
    without loading shutil (and the compression modules it loads) on every run."""
    try:
        columns = int(os.environ.get("COLUMNS", "0"))
    except ValueError:
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):
            columns = 80
    return columns - 2


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=_help_width())


def main(argv: list[str] | None = None) -> int:
    """Entry point of `apf-companion` and `python -m apf_companion`; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in ("run", "demo") or _logs_info(args):
        # simulate logs one info line and check-config none: at the default level they start
        # without the logging package (docs/benchmarks.md, start-up)
        from apf_companion import logs

        logs.configure(args.log_level)
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except InputError as exc:
        print(f"apf-companion {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except LinkUnavailableError as exc:
        print(f"apf-companion {args.command}: {exc}", file=sys.stderr)
        return EXIT_NOT_REACHED  # a runtime failure (README, Commands: exit 1)
    except OSError as exc:
        print(f"apf-companion {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
