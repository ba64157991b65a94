"""ptc against computed torque + ESO tracking the same reference: the arrival blend.

``ptpin compare`` gives the blend to ``ptc`` only (the other controllers track x_d).
The blend is a reference shaper, not a feedback law: here computed torque + a linear
ESO (``computed-torque-eso``, ptc's loop after T without its time-varying parts)
tracks x_d + delta(t), the same quintic blend from the measured start state that
``ptc`` builds (:func:`ptpin.with_arrival`, T = ptc's T), and both
are scored against x_d as ``ptpin compare`` scores them: the protocol's scenarios
and seeds, one bandwidth (50 rad/s, ESO poles at 4 omega), 5 s at 1 ms, the worst
joint. Printed: per scenario and seed the RMS error after T of both and their
ratio; then the largest |ratio - 1| over all pairs.

    python benchmarks/same_reference.py [--robot panda] [--seeds 10]
        [--scenarios nominal,disturbance,payload] [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import ptpin
from ptpin.evaluation import T_AFTER, _setup
from ptpin.matching import tune
from ptpin.scenarios import get_scenario
from ptpin.scores import score_result


def rms_after_T(setup, scenario: str, seed: int, factory) -> float:
    """Worst-joint RMS error after T [rad] of one cell, scored against x_d."""
    cell = get_scenario(scenario).build(
        setup.robot, seed, factory, dt=setup.dt, duration=setup.duration
    )
    result = cell.run()
    scores = score_result(result, T_AFTER, final_bound=setup.eta_T)
    return float(np.max(scores["rms_e1_after_T"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenarios", default="nominal,disturbance,payload")
    ap.add_argument("--bandwidth", type=float, default=50.0)
    ap.add_argument("--json", action="store_true", help="one JSON line per pair, then the summary")
    args = ap.parse_args()
    robot = ptpin.load_robot(args.robot)
    setup = _setup(robot, 1e-3, 5.0, 4.0, 1.0)

    def ptc(model, dt):
        return tune("ptc", model, args.bandwidth, dt=dt)[0]

    def cte_blend(model, dt):
        inner = tune("computed-torque-eso", model, args.bandwidth, dt=dt)[0]
        return ptpin.with_arrival(inner, ptpin.tracking_params(model).T, robot=model)

    worst = 0.0
    for scenario in args.scenarios.split(","):
        for seed in range(args.seeds):
            a = rms_after_T(setup, scenario, seed, ptc)
            b = rms_after_T(setup, scenario, seed, cte_blend)
            ratio = b / a
            worst = max(worst, abs(ratio - 1.0))
            rec = {"scenario": scenario, "seed": seed, "ptc": a, "cte_blend": b, "ratio": ratio}
            print(
                json.dumps(rec)
                if args.json
                else f"{scenario:14s} seed {seed}: ptc {a * 1e3:.4g} mrad, "
                f"computed-torque-eso on the blend {b * 1e3:.4g} mrad, ratio {ratio:.5f}"
            )
    pairs = len(args.scenarios.split(",")) * args.seeds
    summary = {"pairs": pairs, "max_abs_ratio_minus_1": worst}
    print(json.dumps(summary) if args.json else f"{pairs} pairs: largest |ratio - 1| = {worst:.2e}")
    assert math.isfinite(worst)


if __name__ == "__main__":
    main()
