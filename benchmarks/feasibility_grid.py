"""Issue 23, point 3: does ``ptpin.check_feasibility`` predict the run?

Grid: Panda, UR5, Kinova, the SO-100 (a light arm) and the ASR two-DOF arm of
example-robot-data (in no test); initial error 0.1, 0.2, 0.4 rad on every joint
(alternating signs, ``ptpin.tracking.initial_configuration``); T at min_T, 0.8 min_T
and 1.25 min_T (min_T as the check finds it for that start, reference and
disturbance; where it finds none, the min_T it finds without the disturbance); without and with the default sine disturbance (``--disturbance sine``,
given to the check as ``ptpin track`` gives it). ptc (the blend, default bandwidth),
the default reference, 1 ms, run through ``ptpin.run_tracking(check=False)`` for
T + 1.5 s (the compiled loop when its kernel is built, as ``ptpin track``).

For each cell: the check's decision at that T, then the promises the run kept,
computed from the result alone: the bound after T (|e| <= eta_T at every sample
t >= T) and before it (|e| <= eta_T + |delta(t)|, the bound the user set, before
any relaxation: ``eta - eta_relaxation`` of the log), the position limits (inside
the URDF range, no stop contact), the velocity limits, the effort limits (the
commanded torque); and the arrival: the bound's relaxation (``eta_relaxation``,
where a limit cut the law) over by T (at most ``ptpin.feasibility.ARRIVED_SHARE``
= 2 % of eta_T from T on, per joint), so that from T the controller tracks x_d
itself, the prescribed-time promise. A false accept is accepted, then a promise
broken; a false refusal is refused, yet every promise kept. Both are counted with
and without the arrival among the promises (``*_without_arrival``).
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


def promises(result, robot, T: float, eta_T: np.ndarray) -> dict:
    """What the run kept, from the result alone (module doc): per promise, the number of
    samples that broke it (0 = kept), and the relaxation left at and after T."""
    after = result.t >= T - 0.5 * DT
    lo, hi = robot.position_limits
    x = result.joint_pos
    stops = result.stop_contact if result.stop_contact is not None else np.zeros_like(x, bool)
    relax = result.internals.get("eta_relaxation")
    eta = result.internals.get("eta")
    user = eta - relax if relax is not None else eta  # eta_T + |delta|: the bound the user set
    finite = bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v)))
    with np.errstate(invalid="ignore"):
        out = {
            "bound": int(np.sum(np.any(np.abs(result.error[after]) > eta_T, axis=1))),
            "bound_before_T": int(
                np.sum(np.any(np.abs(result.error[~after]) > user[~after] * (1 + 1e-9), axis=1))
            ),
            "position": int(np.sum(np.any((x < lo) | (x > hi) | stops, axis=1))),
            "velocity": int(np.sum(np.any(np.abs(result.v) > robot.velocity_limit, axis=1))),
            "effort": int(
                np.sum(np.any(np.abs(result.tau_cmd) > robot.effort_limit * (1 + 1e-9), axis=1))
            ),
        }
    out["kept_without_arrival"] = finite and not any(out.values())
    out["relaxation_after_T"] = float(np.max(relax[after])) if relax is not None else 0.0
    out["arrived"] = bool(np.all(np.max(relax[after], axis=0) <= ARRIVED_SHARE * eta_T))
    out["kept"] = out["kept_without_arrival"] and out["arrived"]
    out["diverged"] = not finite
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
        kept = promises(run.result, robot, T, np.asarray(run.metrics["eta_T"]))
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
                "loop": run.result.meta.get("loop", "Python"),
                **kept,
            }
        )
    return rows


def totals(rows: list[dict]) -> dict:
    """False accepts and refusals over the cells that ran; the relaxation at min_T."""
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
    }
    for key, suffix in (("kept", ""), ("kept_without_arrival", "_without_arrival")):
        wrong = sum(r[key] for r in refused)
        out["false_accepts" + suffix] = sum(not r[key] for r in accepted)
        out["false_refusals" + suffix] = wrong
        out["false_refusal_share" + suffix] = wrong / len(refused) if refused else 0.0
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
        f"{'kept':>5s} {'bnd':>4s} {'<T':>4s} {'pos':>4s} {'vel':>4s} {'eff':>4s} {'relax>T':>8s} "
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
                        f"{'yes' if r['accepted'] else 'no':>4s} {'yes' if r['kept'] else 'NO':>5s} "
                        f"{r['bound']:4d} {r['bound_before_T']:4d} {r['position']:4d} {r['velocity']:4d} {r['effort']:4d} "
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
