"""The barrier in ``tight-bound`` with the governor's hold and without it.

Issue 22 asks whether the governor's hold (the reference yields where
|x - x_r| passes ``barrier_hold`` x eta_T, 0.5 by default) keeps the barrier
from ever acting, and, if so, for the barrier measured with the relaxation only
on saturation. Here the barrier (BLF) and PD, both with the ESO at k_o omega,
run ``tight-bound`` (eta_T calibrated as ``ptpin compare`` calibrates it) with
the governor on, once with the hold (0.5) and once without it
(``barrier_hold=inf``: the relaxation acts only on what the limits cut), with
and without the arrival. Printed per (arrival, hold): the paired effect of
BLF over PD over the seeds (ratio BLF / PD; a difference for violations),
median [95 % bootstrap interval], and how much the hold relaxed.

    python benchmarks/barrier_hold.py [--robot panda] [--seeds 10] [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import ptpin
from ptpin.ablation import pair_values
from ptpin.evaluation import evaluate
from ptpin.scenarios import get_scenario
from ptpin.statistics import bootstrap_median

METRICS = {
    "max_abs_e1_after_T": "ratio",
    "rms_e1_after_T": "ratio",
    "max_abs_tau": "ratio",
    "torque_total_variation": "ratio",
    "bound_violations": "difference",
}


def compositions() -> dict[str, dict]:
    """The eight cells: arrival {off, on} x hold {0.5, inf} x feedback {pd, blf}."""
    out = {}
    for arrival in (False, True):
        for hold in (0.5, math.inf):
            for law in ("pd", "barrier"):
                name = f"{'arrival' if arrival else 'x_d'}/hold-{hold:g}/{law}"
                out[name] = {"arrival": arrival, "governor": True, "law": law, "barrier_hold": hold}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    robot = ptpin.load_robot(args.robot)
    cells = compositions()
    ev = evaluate(
        robot, tuple(cells), (get_scenario("tight-bound"),), tuple(range(args.seeds)),
        compositions=cells, bandwidth=50.0,
    )  # fmt: skip
    by = {(r["controller"], int(r["seed"])): r for r in ev.runs}
    records = []
    for arrival in ("x_d", "arrival"):
        for hold in ("0.5", "inf"):
            rec = {"robot": robot.name, "arrival": arrival, "hold": hold}
            for metric, kind in METRICS.items():
                pairs = [
                    pair_values(
                        by[(f"{arrival}/hold-{hold}/barrier", s)][metric],
                        by[(f"{arrival}/hold-{hold}/pd", s)][metric],
                        kind,
                    )
                    for s in range(args.seeds)
                ]
                iv = bootstrap_median(pairs)
                rec[metric] = [iv.median, iv.low, iv.high]
            for law in ("pd", "barrier"):
                runs = [by[(f"{arrival}/hold-{hold}/{law}", s)] for s in range(args.seeds)]
                rec[f"{law}_max_abs_e1_after_T"] = bootstrap_median(
                    [r["max_abs_e1_after_T"] for r in runs]
                ).median
                rec[f"{law}_bound_violations"] = bootstrap_median(
                    [r["bound_violations"] for r in runs]
                ).median
            records.append(rec)
    eta = ev.calibration.get("eta_T", {}).get("tight-bound", math.nan)
    if args.json:
        for rec in records:
            print(json.dumps({**rec, "eta_T": eta, "seconds": ev.seconds}))
        return
    print(f"{robot.name}: tight-bound, eta_T {eta:.3g} rad, {args.seeds} seeds, {ev.seconds:.0f} s")
    print("arrival | hold | max error BLF/PD | violations BLF-PD | peak |tau| BLF/PD | "
          "PD max err [rad] | BLF max err [rad]")  # fmt: skip
    for rec in records:
        m, v, t = rec["max_abs_e1_after_T"], rec["bound_violations"], rec["max_abs_tau"]
        print(
            f"{rec['arrival']} | {rec['hold']} | {m[0]:.3g} [{m[1]:.3g}, {m[2]:.3g}] | "
            f"{v[0]:.3g} [{v[1]:.3g}, {v[2]:.3g}] | {t[0]:.3g} [{t[1]:.3g}, {t[2]:.3g}] | "
            f"{rec['pd_max_abs_e1_after_T']:.3g} | {rec['barrier_max_abs_e1_after_T']:.3g}"
        )


if __name__ == "__main__":
    main()
