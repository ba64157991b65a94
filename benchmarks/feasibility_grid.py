"""Issue 23, point 3: does ``ptpin.check_feasibility`` predict the run?

Grid: Panda, UR5, Kinova, the SO-100 (a light arm) and the ASR two-DOF arm of
example-robot-data (in no test); initial error 0.1, 0.2, 0.4 rad on every joint
(alternating signs, ``ptpin.tracking.initial_configuration``); T at min_T, 0.8 min_T
and 1.25 min_T (min_T as the check finds it for that start, reference and
disturbance; where it finds none, the min_T it finds without the disturbance); without and with the default sine disturbance (``--disturbance sine``,
given to the check as ``ptpin track`` gives it). ptc (the blend, default bandwidth),
the default reference, 1 ms, run through ``ptpin.run_tracking(check=False)`` for
T + 1.5 s (the compiled loop when its kernel is built, as ``ptpin track``).

For each cell: the check's decision at that T (accepted: ``report.feasible``; a
late-arrival note: ``report.notes``), then the run's verdict, ``run.verdict``
(:mod:`ptpin.verdict`, the one ``ptpin track`` prints): its four promises, the
error bound as set (eta_T + |delta(t)|, eta_T from T on), the position, velocity
and effort limits, each held or VIOLATED with its sample count. A false accept is
accepted, then a promise VIOLATED (or the run diverged); a false refusal is
refused, yet every promise held. Apart from the promises, the arrival: the bound's
relaxation (``eta_relaxation``, where a limit cut the law) over by T (at most
``ptpin.feasibility.ARRIVED_SHARE`` = 2 % of eta_T from T on, per joint); an
accepted run that arrives late should carry the check's note, and at min_T the
relaxation should be over by T.
Prints one row per cell and the totals; writes ``feasibility_grid.json``
(``--quick``: Panda and the SO-100, 0.1 and 0.4 rad, with the sine only; written to
``feasibility_grid_quick.json`` unless ``--out`` says otherwise).

    python benchmarks/feasibility_grid.py [--quick] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

import ptpin
from ptpin.feasibility import ARRIVED_SHARE, check_feasibility
from ptpin.tracking import (
    default_reference,
    initial_configuration,
    make_controller,
    parse_disturbance,
    run_tracking,
    start_configuration,
)

ROBOTS = ("panda", "ur5", "kinova", "so100", "asr_twodof")
ERRORS = (0.1, 0.2, 0.4)
FACTORS = (1.0, 0.8, 1.25)
DISTURBANCES = ("none", "sine")
QUICK = {"robots": ("panda", "so100"), "errors": (0.1, 0.4), "disturbances": ("sine",)}
AFTER_T = 1.5  # simulated time after T [s]
DT = 1e-3


def promises(run, T: float, eta_T: np.ndarray) -> dict:
    """What the run kept, from its verdict (module doc): per promise, the samples that
    broke it (0 = held), ``kept`` (every promise held), and the arrival: the relaxation
    left from T on, ``arrived`` (at most ARRIVED_SHARE of eta_T on every joint)."""
    result, verdict = run.result, run.verdict
    after = result.t >= T - 0.5 * DT
    relax = result.internals.get("eta_relaxation")
    out = {key: verdict[key].samples for key in ("bound", "position_limits")}
    out.update({key: verdict[key].samples for key in ("velocity_limits", "effort_limits")})
    out["status"] = {p.key: p.status for p in verdict.promises}
    out["kept"] = bool(verdict.held)
    out["relaxation_after_T"] = float(np.max(relax[after])) if relax is not None else 0.0
    left = np.max(relax[after], axis=0) if relax is not None else np.zeros_like(eta_T)
    out["relaxation_after_T_share"] = float(np.max(left / eta_T))
    out["arrived"] = bool(np.all(left <= ARRIVED_SHARE * eta_T))
    out["diverged"] = bool(verdict.diverged)
    out["max_abs_e_after_T"] = float(np.nanmax(np.abs(result.error[after])))
    out["rms_e_after_T"] = float(np.sqrt(np.nanmean(result.error[after] ** 2)))
    return out


def cells_for(name: str, e0: float, dist_spec: str) -> list[dict]:
    """The three T of one (robot, start error, disturbance)."""
    robot = ptpin.load_robot(name)
    qs = start_configuration(robot)
    ref = default_reference(robot, q_start=qs)
    q0 = initial_configuration(robot, qs, e0)
    dist = parse_disturbance(dist_spec, robot)
    params = make_controller("ptc", robot, dt=DT).params
    world = {"plant": robot, "disturbance": dist, "dt": DT}
    t0 = time.perf_counter()
    min_T = check_feasibility(robot, params, ref, q0, **world).min_T
    base = {"robot": name, "e0": e0, "disturbance": dist_spec, "min_T": min_T}
    base["check_seconds"] = time.perf_counter() - t0
    T0, base["T_base"] = min_T, "min_T"
    if not math.isfinite(min_T):  # refused at every T: the runs at the nominal min_T tell
        T0 = check_feasibility(robot, params, ref, q0, **{**world, "disturbance": None}).min_T
        base["T_base"] = "min_T without the disturbance"
    if not math.isfinite(T0):
        return [{**base, "factor": None, "status": "no feasible T"}]
    rows = []
    for f in FACTORS:
        T = f * T0
        rep = check_feasibility(robot, params.with_(T=T), ref, q0, search=False, **world)
        run = run_tracking(
            robot,
            controller="ptc",
            controller_params={"T": T},
            reference=ref,
            initial_error=e0,
            disturbance=dist,
            duration=T + AFTER_T,
            dt=DT,
            check=False,
        )
        kept = promises(run, T, np.asarray(run.metrics["eta_T"]))
        first = rep.findings[0] if rep.findings else None
        rows.append(
            {
                **base,
                "factor": f,
                "T": T,
                "accepted": rep.feasible,
                "finding": None
                if first is None
                else f"{first.joint}: {first.condition} at t = {first.time:.3g} s, "
                f"needs {first.needed:.4g}, has {first.available:.4g}",
                "note": rep.late_arrival() or None,
                "loop": run.result.meta.get("loop", "Python"),
                **kept,
            }
        )
    return rows


def totals(rows: list[dict]) -> dict:
    """False accepts and refusals over the cells that ran; the late arrivals among the
    accepted and their notes; the relaxation at min_T."""
    ran = [r for r in rows if r.get("factor") is not None]
    accepted = [r for r in ran if r["accepted"]]
    refused = [r for r in ran if not r["accepted"]]
    at_min = [r for r in ran if r["factor"] == 1.0 and r["T_base"] == "min_T"]
    out = {
        "cells": len(ran),
        "no_feasible_T": len(rows) - len(ran),
        "accepted": len(accepted),
        "refused": len(refused),
        "at_min_T": len(at_min),
        "at_min_T_relaxed_after_T": sum(not r["arrived"] for r in at_min),
        "at_min_T_max_relaxation_share": max(
            (r["relaxation_after_T_share"] for r in at_min), default=0.0
        ),
    }
    wrong = sum(r["kept"] for r in refused)
    out["false_accepts"] = sum(not r["kept"] for r in accepted)
    out["false_refusals"] = wrong
    out["false_refusal_share"] = wrong / len(refused) if refused else 0.0
    late = [r for r in accepted if not r["arrived"]]
    out["accepted_late"] = len(late)
    out["accepted_late_noted"] = sum(r["note"] is not None for r in late)
    out["accepted_on_time_noted"] = sum(r["note"] is not None for r in accepted if r["arrived"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a quick subset (module doc)")
    ap.add_argument("--out", default=None, help="JSON file to write")
    args = ap.parse_args()
    warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
    robots = QUICK["robots"] if args.quick else ROBOTS
    errors = QUICK["errors"] if args.quick else ERRORS
    dists = QUICK["disturbances"] if args.quick else DISTURBANCES
    name = "feasibility_grid_quick.json" if args.quick else "feasibility_grid.json"
    out = Path(args.out) if args.out else Path(__file__).with_name(name)
    print(
        f"{'robot':10s} {'e0':>4s} {'dist':5s} {'T/minT':>6s} {'T [s]':>6s} {'acc':>4s} "
        f"{'note':>4s} {'kept':>5s} {'bnd':>4s} {'pos':>4s} {'vel':>4s} {'eff':>4s} {'relax>T':>8s} "
        f"{'rms>T [mrad]':>12s}"
    )
    rows, t0 = [], time.perf_counter()
    for robot in robots:
        for e0 in errors:
            for d in dists:
                for r in cells_for(robot, e0, d):
                    rows.append(r)
                    if r.get("factor") is None:
                        print(f"{robot:10s} {e0:4.1f} {d:5s} no feasible T")
                        continue
                    print(
                        f"{robot:10s} {e0:4.1f} {d:5s} {r['factor']:6.2f} {r['T']:6.3f} "
                        f"{'yes' if r['accepted'] else 'no':>4s} {'late' if r['note'] else '':>4s} "
                        f"{'yes' if r['kept'] else 'NO':>5s} {r['bound']:4d} {r['position_limits']:4d} "
                        f"{r['velocity_limits']:4d} {r['effort_limits']:4d} "
                        f"{r['relaxation_after_T']:8.2g} {1e3 * r['rms_e_after_T']:12.3g}",
                        flush=True,
                    )
                    if r["finding"] and r["kept"]:
                        print(f"    refused for {r['finding']}")
    summary = totals(rows)
    summary["seconds"] = time.perf_counter() - t0
    print(json.dumps(summary))
    out.write_text(json.dumps({"totals": summary, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
