"""The `apf-companion` command line (CONTRACT section 1): one function per subcommand.

Owns argument parsing, logging set-up and the translation of input errors into exit codes:
0 success, 1 the run did not reach its goal (``simulate``), 2 bad arguments or bad input files.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path

from apf_companion import __version__
from apf_companion.errors import InputError

LOG_LEVELS = ("debug", "info", "warning", "error", "critical")
EXIT_OK = 0
EXIT_NOT_REACHED = 1
EXIT_BAD_INPUT = 2

log = logging.getLogger("apf_companion")


def _add_log_level(parser: argparse.ArgumentParser, default: str | None) -> None:
    parser.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        # On subcommands SUPPRESS keeps the top-level value unless the option is repeated there.
        default=argparse.SUPPRESS if default is None else default,
        help="log verbosity on stderr (default: warning)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; each sets ``handler`` to its function."""
    parser = argparse.ArgumentParser(
        prog="apf-companion",
        description="Companion-computer obstacle avoidance with the modified APF planner.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    _add_log_level(parser, "warning")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = commands.add_parser(
        "simulate",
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
    return parser


def cmd_simulate(args: argparse.Namespace) -> int:
    """`apf-companion simulate`: load, run, report; writes only the files asked for."""
    from apf_companion import simulate
    from apf_companion.scenario import load_scenario, resolve_scenario

    scenario = load_scenario(resolve_scenario(args.scenario))
    if args.plot is not None:
        from apf_companion import plots

        plots.require_matplotlib()  # before the run: a missing extra fails fast
    log.info("simulating %s (%d obstacles)", scenario.name, len(scenario.obstacles))
    result = simulate.run(scenario, kind=args.planner)
    if args.trace is not None:
        simulate.write_trace(result, args.trace)
    if args.plot is not None:
        plots.plot_run(scenario, result, args.plot)
    if args.json:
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


def main(argv: list[str] | None = None) -> int:
    """Entry point of `apf-companion` and `python -m apf_companion`; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level.upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except InputError as exc:
        print(f"apf-companion {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"apf-companion {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
