"""Start-up of `apf-companion simulate` on a tiny scene beside `python -c "import numpy, yaml"`.

Both are fresh processes of this interpreter, started alternately (so that both see the same load
on the machine), each timed two ways:

- ``wall``: from spawn to exit, what a user waits for;
- ``cpu``: user + system time of the child (the kernel's account, `os.wait4`), with numpy's BLAS
  held to one thread (``OPENBLAS_NUM_THREADS=1``, in both) so that idle BLAS threads do not add to
  it: the process's own work, which moves far less than wall time when others share the machine.

Printed for each: the best of N runs of each command and the ratio of the two bests, and the
median over the N pairs of the ratio within a pair. The scene is four points and 30 steps: what
is measured is what the process loads, not the planning. Target (issue 11): ratio <= 1.25.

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
CLOCKS = ("wall", "cpu")


def _command(scene: Path) -> list[str]:
    """The console script beside this interpreter (what users run), else `python -m`."""
    script = Path(sys.executable).parent / "apf-companion"
    if script.exists():
        return [str(script), "simulate", str(scene)]
    return [sys.executable, "-m", "apf_companion", "simulate", str(scene)]


def _times_s(argv: list[str], env: dict[str, str]) -> dict[str, float]:
    """Wall and CPU seconds of one run of ``argv``."""
    cpu_env = {**env, "OPENBLAS_NUM_THREADS": "1"}
    began = time.perf_counter()
    done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - began
    child = subprocess.Popen(argv, env=cpu_env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    if done.returncode != 0 or os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(argv)} failed")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime}


def measure(
    mode: str, runs: int, scene: Path, cache: Path
) -> dict[str, tuple[float, float, float]]:
    """Per clock: best time (s) of the bare import, best of simulate, median ratio in a pair."""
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
        _times_s(bare, env)
        _times_s(simulate, env)
    pairs = [(_times_s(bare, env), _times_s(simulate, env)) for _ in range(runs)]
    return {
        clock: (
            min(b[clock] for b, _ in pairs),
            min(s[clock] for _, s in pairs),
            statistics.median(s[clock] / b[clock] for b, s in pairs),
        )
        for clock in CLOCKS
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=15, help="runs of each, best kept (default 15)")
    parser.add_argument("--mode", choices=("cached", "source", "both"), default="both")
    args = parser.parse_args()
    modes = ("cached", "source") if args.mode == "both" else (args.mode,)
    print(
        f"{'bytecode':8} {'clock':5} {'import numpy, yaml ms':>22} {'simulate ms':>12} "
        f"{'ratio':>6} {'median pair ratio':>18}"
    )
    with tempfile.TemporaryDirectory(prefix="apf-startup-") as tmp:
        scene = Path(tmp) / "startup.yaml"
        scene.write_text(SCENE, encoding="utf-8")
        for mode in modes:
            for clock, (bare, sim, paired) in measure(
                mode, args.runs, scene, Path(tmp) / "pycache"
            ).items():
                print(
                    f"{mode:8} {clock:5} {bare * 1e3:>22.1f} {sim * 1e3:>12.1f} "
                    f"{sim / bare:>6.2f} {paired:>18.2f}",
                    flush=True,
                )
    print(f"best of {args.runs} (ratio: of the bests); target ratio <= {TARGET_RATIO}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
