"""The start transient of the paper's law, per joint: is its peak torque the effort limit?

``ptpin compare`` reports ``max_abs_tau_before_T`` and ``saturated_fraction_before_T``
for the worst joint (:func:`ptpin.scores.start_effort`). This prints them per joint,
for the cells ``ptpin compare`` runs (its scenarios, seeds, set-up and bandwidth
tuning, 5 s at 1 ms): per controller, scenario and joint, the median and the largest
peak |tau| over t < T = 1 s across the seeds, the joint's effort limit, the largest
share of the samples before T clipped at it, and in how many seeds it was clipped
(then, per controller and scenario, in how many seeds some joint was).

    python benchmarks/start_transient.py [--robot panda] [--seeds 5]
        [--controllers ptc-paper,ptc-paper-section4] [--scenarios nominal,disturbance]
        [--bandwidth 50] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import ptpin
from ptpin.evaluation import T_AFTER, _make, _setup
from ptpin.scenarios import get_scenario
from ptpin.scores import start_effort
from ptpin.tuning import default_bandwidth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--controllers", default="ptc-paper,ptc-paper-section4")
    ap.add_argument("--scenarios", default="nominal,disturbance")
    ap.add_argument("--bandwidth", type=float, default=None, help="default: compare's")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    dt = 1e-3
    robot = ptpin.load_robot(a.robot)
    omega = a.bandwidth if a.bandwidth is not None else default_bandwidth(dt)
    setup = _setup(robot, dt, a.duration, 4.0, 1.0)  # compare's k_o and zeta
    limit = np.asarray(robot.model.effortLimit, dtype=float)
    records, clipped = [], {}
    for name in a.controllers.split(","):
        for sc_name in a.scenarios.split(","):
            sc = get_scenario(sc_name)
            peaks, sats = [], []
            for seed in range(a.seeds):

                def make(model, h, name=name):
                    return _make(setup, name, omega, model, h)[0]

                res = sc.build(robot, seed, make, dt=dt, duration=a.duration).run()
                eff = start_effort(res.t, res.tau, res.saturated, T_AFTER)
                peaks.append(eff["max_abs_tau_before_T"])
                sats.append(eff["saturated_fraction_before_T"])
            peaks, sats = np.array(peaks), np.array(sats)
            clipped[name, sc_name] = int(np.sum(np.any(sats > 0, axis=1)))
            for j, joint in enumerate(robot.joint_names):
                records.append({
                    "robot": a.robot, "controller": name, "scenario": sc_name, "joint": joint,
                    "peak_median": float(np.median(peaks[:, j])),
                    "peak_max": float(np.max(peaks[:, j])), "effort_limit": float(limit[j]),
                    "saturated_max": float(np.max(sats[:, j])),
                    "seeds_saturated": int(np.sum(sats[:, j] > 0)), "seeds": a.seeds,
                    "bandwidth": omega,
                })  # fmt: skip
    if a.json:
        print(json.dumps(records))
        return
    clip = ", ".join(f"{c} {s}: {k}/{a.seeds}" for (c, s), k in clipped.items())
    print(f"{a.robot}, omega = {omega:g} rad/s, {a.seeds} seeds, peak |tau| over t < {T_AFTER} s")
    print(f"{'controller':<19} {'scenario':<12} {'joint':<20} median    max   limit  sat.max seeds")
    for r in records:
        print(
            f"{r['controller']:<19} {r['scenario']:<12} {r['joint']:<20} {r['peak_median']:6.3g} "
            f"{r['peak_max']:7.3g} {r['effort_limit']:7.3g} {100 * r['saturated_max']:7.2f}% "
            f"{r['seeds_saturated']:>3}/{r['seeds']}"
        )
    print(f"seeds with some joint clipped before T: {clip}")


if __name__ == "__main__":
    main()
