"""Start-up of `apf-companion simulate` on a tiny scene beside `python -c "import numpy, yaml"`.

Both are fresh processes of this interpreter, started alternately (so that both see the same load
on the machine) and timed from spawn to exit (what a user waits for). Printed: the best of N runs
of each (the runs least disturbed by other work) and the ratio of the two bests, and the median
over the N pairs of the ratio within a pair (steadier when the load on the machine drifts). The
scene is four points and 30 steps: what is measured is what the process loads, not the planning.
(CPU time would not do: numpy's BLAS threads add to it whatever the process does.)
Target (issue 11): ratio <= 1.25.

Two settings of Python's byte-code cache, as the process would meet them:

- ``cached``: compiled modules in a private cache (``PYTHONPYCACHEPREFIX``, warmed by one run of
  each first): an installed product, whose installer wrote the .pyc files;
- ``source``: ``PYTHONDONTWRITEBYTECODE=1`` and the default cache, so that a source checkout
  that has never written its own .pyc files compiles every module of this project on every run
  (numpy's and yaml's came compiled with their wheels).

    .venv/bin/python benchmarks/startup.py [--runs N] [--mode cached|source|both]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_RATIO = 1.25
SCENE = """\
name: startup
start: [0.0, 0.0]
goal: [3.0, 0.0]
robot_radius: 0.0
planner: {kind: modified, g0: 0.5, step: 0.1}
obstacles:
  - {type: point, p: [1.0, 0.6]}
  - {type: point, p: [1.5, -0.7]}
  - {type: point, p: [2.0, 0.8]}
  - {type: point, p: [2.5, -0.9]}
"""


def _command(scene: Path) -> list[str]:
    """The console script beside this interpreter (what users run), else `python -m`."""
    script = Path(sys.executable).parent / "apf-companion"
    if script.exists():
        return [str(script), "simulate", str(scene)]
    return [sys.executable, "-m", "apf_companion", "simulate", str(scene)]


def _wall_s(argv: list[str], env: dict[str, str]) -> float:
    began = time.perf_counter()
    done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, check=False)
    took = time.perf_counter() - began
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {done.returncode}")
    return took


def measure(mode: str, runs: int, scene: Path, cache: Path) -> tuple[float, float, float]:
    """Best wall times (s) of the bare import and of simulate in ``mode``, and the median ratio
    of simulate's time to the bare import's within a pair of runs."""
    env = dict(os.environ)
    if mode == "cached":
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(cache)
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    bare = [sys.executable, "-c", "import numpy, yaml"]
    simulate = _command(scene)
    if mode == "cached":  # warm the cache
        _wall_s(bare, env)
        _wall_s(simulate, env)
    best_bare = best_sim = math.inf
    ratios: list[float] = []
    for _ in range(runs):
        took_bare = _wall_s(bare, env)
        took_sim = _wall_s(simulate, env)
        best_bare = min(best_bare, took_bare)
        best_sim = min(best_sim, took_sim)
        ratios.append(took_sim / took_bare)
    return best_bare, best_sim, statistics.median(ratios)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=15, help="runs of each, best kept (default 15)")
    parser.add_argument("--mode", choices=("cached", "source", "both"), default="both")
    args = parser.parse_args()
    modes = ("cached", "source") if args.mode == "both" else (args.mode,)
    print(
        f"{'bytecode':8} {'import numpy, yaml ms':>22} {'simulate ms':>12} {'ratio':>6} "
        f"{'median pair ratio':>18}"
    )
    with tempfile.TemporaryDirectory(prefix="apf-startup-") as tmp:
        scene = Path(tmp) / "startup.yaml"
        scene.write_text(SCENE, encoding="utf-8")
        for mode in modes:
            bare, sim, paired = measure(mode, args.runs, scene, Path(tmp) / "pycache")
            print(
                f"{mode:8} {bare * 1e3:>22.1f} {sim * 1e3:>12.1f} {sim / bare:>6.2f} "
                f"{paired:>18.2f}",
                flush=True,
            )
    print(f"best of {args.runs}; target ratio <= {TARGET_RATIO}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
