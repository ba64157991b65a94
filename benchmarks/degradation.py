"""Issue 12, point 3: where the limits bind, the blend controller degrades gracefully.

Cases: UR5 in the effort-limited scenario of :mod:`ptpin.scenarios` (seed 0), Kinova,
SO-101 and the TALOS arm with a 0.5 kg payload (unknown to the controller) and the
default sine disturbance, Panda from 0.4 rad on every joint at T = 0.5 s. Each is run
with ptc (variant "blend", default bandwidth) and computed torque + a linear ESO tuned
to the same bandwidth (``ptpin.matching.tune("computed-torque-eso", ...)``). A case that
``ptpin.check_feasibility`` (or the payload check of ``ptpin.track``) refuses is
recorded as refused, with its reason. Prints one row per (case, controller) and
writes ``degradation.json``.

    python benchmarks/degradation.py [--duration 5]
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

import ptpin
from ptpin.errors import InfeasibleError, SimulationDivergedError
from ptpin.matching import tune
from ptpin.metrics import position_limit_violations, rms_after, velocity_limit_violations
from ptpin.scenarios import get_scenario
from ptpin.tracking import run_tracking

T = 1.0
CASES = (
    ("ur5 effort-limited", "ur5", {"scenario": "effort-limited"}),
    ("kinova 0.5 kg + sine", "kinova", {"payload": 0.5}),
    ("so101 0.5 kg + sine", "so101", {"payload": 0.5}),
    ("talos_arm 0.5 kg + sine", "talos_arm", {"payload": 0.5}),
    ("panda 0.4 rad, T = 0.5", "panda", {"initial_error": 0.4, "T": 0.5}),
)


def _ptc(robot, dt, T_arrival):
    p = ptpin.tracking_params(robot, dt=dt, variant="blend", T=T_arrival)
    return ptpin.PrescribedTimeController(robot, p, dt=dt)


def _ct_eso(robot, dt, omega):
    return tune("computed-torque-eso", robot, omega, dt=dt)[0]


def _scores(result, T_arrival) -> dict:
    finite = bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v)))
    return {
        "diverged": not finite,
        "position_limit_violations": position_limit_violations(result),
        "velocity_limit_violations": velocity_limit_violations(result),
        "rms_error_after_T": float(np.max(rms_after(result.error, result, T_arrival))),
    }


def _run_scenario(name, robot, which, duration, omega):
    T_arrival = T
    factory = (
        (lambda m, dt: _ptc(m, dt, T_arrival))
        if which == "ptc"
        else (lambda m, dt: _ct_eso(m, dt, omega))
    )
    cell = get_scenario(name).build(robot, 0, factory, duration=duration)
    return _scores(cell.run(), T_arrival)


def _run_track(robot, which, spec, duration, omega):
    T_arrival = spec.get("T", T)
    ctrl = _ptc(robot, 1e-3, T_arrival) if which == "ptc" else _ct_eso(robot, 1e-3, omega)
    run = run_tracking(
        robot,
        controller=ctrl,
        duration=duration,
        disturbance="sine" if "payload" in spec else None,
        payload=spec.get("payload", 0.0),
        initial_error=spec.get("initial_error", ptpin.tracking.DEFAULT_INITIAL_ERROR),
    )
    return _scores(run.result, T_arrival)


def run_case(label, robot_name, spec, which, duration) -> dict:
    robot = ptpin.load_robot(robot_name)
    omega = float(np.max(_ptc(robot, 1e-3, T).gains.bandwidth))
    row = {"case": label, "controller": "ptc" if which == "ptc" else "computed-torque-eso"}
    try:
        if "scenario" in spec:
            row.update(_run_scenario(spec["scenario"], robot, which, duration, omega))
        else:
            row.update(_run_track(robot, which, spec, duration, omega))
        row["status"] = "ran"
    except InfeasibleError as exc:
        row.update(status="refused", reason=str(exc))
    except SimulationDivergedError as exc:
        row.update(status="ran", diverged=True, reason=str(exc).splitlines()[0])
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    args = ap.parse_args()
    warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
    rows = []
    head = f"{'case':26s} {'controller':20s} {'status':8s} {'div':>5s} {'pos':>5s} {'vel':>5s} {'rms>T [mrad]':>12s}"
    print(head)
    for label, robot_name, spec in CASES:
        for which in ("ptc", "ct-eso"):
            r = run_case(label, robot_name, spec, which, args.duration)
            rows.append(r)
            rms = r.get("rms_error_after_T", float("nan")) * 1e3
            print(
                f"{label:26s} {r['controller']:20s} {r['status']:8s} {r.get('diverged', '-')!s:>5s} "
                f"{r.get('position_limit_violations', '-')!s:>5s} "
                f"{r.get('velocity_limit_violations', '-')!s:>5s} {rms:12.3g}",
                flush=True,
            )
    out = Path(__file__).with_name("degradation.json")
    out.write_text(json.dumps({"duration": args.duration, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
