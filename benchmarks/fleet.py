"""A fleet on one Zenoh router, measured as users fly it (issue 26; docs/benchmarks.md, "Fleet").

Each flight: N `apf-sitl` stubs and N `apf-companion run` daemons, the daemons Zenoh clients of
one router (a zenoh-python session in router mode), the vehicles (radius 0.4 m, shipped
defaults otherwise) on a 10 m circle, all sent at once to the opposite point
(tests/e2e/fleet.py). Judged from the stubs' own logs on one wall clock.

    .venv/bin/python benchmarks/fleet.py crossings   # N = 3, 4, 6 over seeds and start angles
    .venv/bin/python benchmarks/fleet.py cost        # N = 2..8: each daemon's CPU, state traffic

``crossings`` prints, per flight, whether every vehicle arrived, the closest pair (>= 0.8 m, both
radii, is the bar) and the slowest arrival over the time alone (<= 2 is the bar); the time alone is
a flight of one from the same start. ``cost`` prints, per N, the daemons' CPU (CPU seconds per
second of each, the mean of the N) while all hold at their start and over the crossing (and the
largest), and the state traffic per vehicle: messages and bytes a second each vehicle publishes,
and what each daemon receives.
One flight at a time: they run in real time.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.e2e.fleet import RADIUS_M, FleetFlight, fly

CROSSINGS = (3, 4, 6)
START_DEG = (0.0, 17.0, 41.0)  # start angle of vehicle 1 on the circle, one seed each
COST_NS = tuple(range(2, 9))


def _alone(tmp: Path, start_deg: float, seed: int) -> float:
    flight = fly(tmp / f"alone-{start_deg:g}-{seed}", 1, math.radians(start_deg), seed)
    arrival = flight.arrival_s["v1"]
    if arrival is None:
        raise SystemExit(f"a vehicle alone did not arrive (start {start_deg} deg, seed {seed})")
    return arrival


def crossings(tmp: Path) -> bool:
    print("| vehicles | start deg | seed | reached | closest pair m | slowest s | alone s | "
          "slowest / alone | collisions |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    ok = True
    for seed, start_deg in enumerate(START_DEG, start=1):
        alone = _alone(tmp, start_deg, seed)
        for n in CROSSINGS:
            f = fly(tmp / f"cross-{n}-{start_deg:g}-{seed}", n, math.radians(start_deg), seed)
            arrivals = [a for a in f.arrival_s.values() if a is not None]
            slowest = max(arrivals) if len(arrivals) == n else math.inf
            collisions = sum(t.collisions for t in f.tracks.values())
            good = (
                f.all_arrived
                and f.closest_m >= 2 * RADIUS_M
                and slowest <= 2.0 * alone
                and collisions == 0
            )
            ok = ok and good
            print(
                f"| {n} | {start_deg:g} | {seed} | {len(arrivals)}/{n} | {f.closest_m:.2f} "
                f"({'-'.join(f.closest_pair)}) | {slowest:.1f} | {alone:.1f} | "
                f"{slowest / alone:.2f} | {collisions} |",
                flush=True,
            )
    return ok


HOVER_S = 15.0  # the cost's second window: every vehicle holding at its start, states flowing


def _cost_row(f: FleetFlight) -> tuple[float, float, float, float, float, float]:
    cpu = [c / f.crossing_s for c in f.cpu_s.values()]
    hover = [c / f.hover_s for c in f.hover_cpu_s.values()] if f.hover_s > 0 else [math.nan]
    messages = [m / f.crossing_s for m in f.state_messages.values()]
    sizes = [b / f.crossing_s for b in f.state_bytes.values()]
    per_msg = sum(messages) / len(messages)
    per_bytes = sum(sizes) / len(sizes)
    return (
        sum(hover) / len(hover),
        sum(cpu) / len(cpu),
        max(cpu),
        per_msg,
        per_bytes,
        (f.n - 1) * per_msg,
    )


def cost(tmp: Path) -> bool:
    print(
        f"| vehicles | daemon CPU holding ({HOVER_S:g} s), mean | daemon CPU crossing, mean | "
        "crossing, max | state msg/s per vehicle | state B/s per vehicle | "
        "state msg/s into each daemon | all reached | closest m |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    hover: dict[int, float] = {}
    crossing: dict[int, float] = {}
    for n in COST_NS:
        f = fly(tmp / f"cost-{n}", n, math.radians(5.0), n, hover_s=HOVER_S)
        held, mean, top, msgs, size, into = _cost_row(f)
        hover[n], crossing[n] = held, mean
        print(
            f"| {n} | {held:.3f} | {mean:.3f} | {top:.3f} | {msgs:.1f} | {size:.0f} | "
            f"{into:.0f} | {f.all_arrived} | {f.closest_m:.2f} |",
            flush=True,
        )
    ratios = (hover[6] / hover[2], crossing[6] / crossing[2])
    print(
        f"\nCPU at N = 6 over N = 2 (CPU seconds per second of each daemon, the mean of them): "
        f"holding {ratios[0]:.2f}, crossing {ratios[1]:.2f} (the bar: <= 1.3)"
    )
    return max(ratios) <= 1.3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("what", choices=("crossings", "cost", "all"))
    parser.add_argument("--keep", type=Path, help="keep the flights' logs in this directory")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="apf-fleet-") as scratch:
        tmp = args.keep or Path(scratch)
        ok = True
        if args.what in ("crossings", "all"):
            ok = crossings(tmp) and ok
        if args.what in ("cost", "all"):
            ok = cost(tmp) and ok
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
