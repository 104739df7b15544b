"""Cost of `Fusion.snapshot` after a small report while a large point cloud is held.

The soak's feeds in one process, without the transport: ``lidar`` holds the soak's wall cloud
(``--cloud-points``, 10,000 by default, 3-D, binary), ``posts`` sends its two spheres (JSON) again
and again, both through `Fusion.ingest` as the Zenoh link hands them over. Each round ingests one
posts report and times the snapshot that follows it; every tenth round a new cloud arrives and
the snapshot after it is timed apart. Every report moves its obstacles by a millimetre, so the
picture changed and the snapshot cannot be the cached one (a report that repeats its source's
obstacles exactly is a stamp update, no rebuild: ``--repeat`` times that). Figures are the
median and the 95th percentile over the rounds.

    .venv/bin/python benchmarks/fusion_snapshot.py [--cloud-points P] [--rounds N] [--repeat]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.codec.reports import encode_cloud
from apf_companion.config import FeedsConfig
from apf_companion.fusion import Fusion
from benchmarks.soak import POSTS, wall_cloud

CELL_SIZE_M = 1.0  # the soak's g0
TTL_S = 60.0  # long enough that nothing expires during the run


def _figures_ms(samples: list[float]) -> str:
    arr = np.asarray(samples) * 1e3
    return f"median {np.median(arr):.3f} ms, p95 {np.percentile(arr, 95):.3f} ms"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cloud-points", type=int, default=10_000, help="points in the cloud")
    parser.add_argument("--rounds", type=int, default=300, help="posts reports")
    parser.add_argument(
        "--repeat", action="store_true", help="the same obstacles in every report (stamps move)"
    )
    args = parser.parse_args(argv)
    cloud = wall_cloud(args.cloud_points)
    fusion = Fusion(FeedsConfig(), CELL_SIZE_M)
    t = time.time()
    after_posts: list[float] = []
    after_cloud: list[float] = []
    for i in range(args.rounds):
        t += 0.01
        shift_m = 0.0 if args.repeat else 1e-3 * i
        if i % 10 == 0:
            payload, attachment = encode_cloud(cloud + shift_m, stamp=t, ttl=TTL_S)
            assert fusion.ingest("lidar", payload, "application/octet-stream", attachment, t)
            start = time.perf_counter()
            fusion.snapshot(t)
            after_cloud.append(time.perf_counter() - start)
        moved = [{**post, "c": [c + shift_m for c in post["c"]]} for post in POSTS]
        posts = json.dumps({"stamp": t, "ttl": TTL_S, "obstacles": moved}).encode()
        assert fusion.ingest("posts", posts, "application/json", None, t)
        start = time.perf_counter()
        snap = fusion.snapshot(t)
        after_posts.append(time.perf_counter() - start)
    print(
        f"Fusion.snapshot, {args.cloud_points}-point cloud held "
        f"({snap.obstacles.field_count} field primitives; "
        f"{'the same obstacles repeated' if args.repeat else 'every report moved 1 mm'})"
    )
    print(f"  after a posts report ({len(after_posts)}): {_figures_ms(after_posts)}")
    print(f"  after a new cloud ({len(after_cloud)}):    {_figures_ms(after_cloud)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
