"""Peak memory of a B = 1000, 10 s, 1 kHz batch run (metrics only, no full log).

python benchmarks/memory_check.py [--batch 1000] [--duration 10] [--json]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from _common import emit, panda_batch_case

import ptpin
from ptpin.batch import BatchSimulator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    B = args.batch
    robot, ref, q0s, dist = panda_batch_case(B)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), batch=B)
    t0 = time.perf_counter()
    res = BatchSimulator(robot, B).run(ctrl, ref, args.duration, q0=q0s, disturbance=dist)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    emit(
        {
            "benchmark": "memory_check",
            "robot": "panda",
            "batch": B,
            "duration_s": args.duration,
            "peak_rss_mb": round(peak, 1),
            "rss_before_run_mb": round(before, 1),
            "wall_s": round(wall, 1),
            "limit_mb": 2048,
            "bound_violations_total": int(res.bound_violations.sum()),
            "diverged": int(np.isfinite(res.diverged_at).sum()),
        },
        args.json,
    )


if __name__ == "__main__":
    main()
