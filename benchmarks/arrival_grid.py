"""Issue 12, point 2: every joint enters eta_T by T and not before T/2, and the peak
feedback torque falls with T (T = 2 at most half of T = 0.5).

Grid: Panda, UR5, xArm7; initial error 0.05, 0.1, 0.2 rad on every joint (alternating
signs); eta_T = 0.01 rad; the default sine disturbance; T in {0.5, 1, 2, 4} s, each run
only where ``ptpin.check_feasibility`` calls it feasible. The blend variant, default
bandwidth. Writes ``arrival_grid.json``; ``--figure PATH`` also draws one robot, three T.

    python benchmarks/arrival_grid.py [--figure notebooks/figures/arrival.png]
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

import ptpin
from ptpin.metrics import max_abs_feedback_torque, time_to_enter
from ptpin.tracking import initial_configuration, parse_disturbance, start_configuration

ROBOTS = ("panda", "ur5", "xarm7")
ERRORS = (0.05, 0.1, 0.2)
TIMES = (0.5, 1.0, 2.0, 4.0)
ETA_T = 0.01


def run_one(robot, e0: float, T: float):
    """(feasible, result, entry times, peak feedback torque per joint)."""
    qs = start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=qs)
    q0 = initial_configuration(robot, qs, e0)
    p = ptpin.tracking_params(robot, variant="blend", T=T, eta_T=ETA_T, eta0=4 * ETA_T)
    report = ptpin.check_feasibility(robot, p, ref, q0)
    if not report.feasible:
        return False, None, None, None
    ctrl = ptpin.PrescribedTimeController(robot, p)
    res = ptpin.Simulator(robot).run(
        ctrl, ref, T + 0.5, q0=q0, disturbance=parse_disturbance("sine", robot)
    )
    return True, res, time_to_enter(res, ETA_T), max_abs_feedback_torque(res, robot)


def grid() -> list[dict]:
    rows = []
    for name in ROBOTS:
        robot = ptpin.load_robot(name)
        for e0 in ERRORS:
            for T in TIMES:
                ok, res, entry, fb = run_one(robot, e0, T)
                row = {"robot": name, "e0": e0, "T": T, "feasible": ok}
                if ok:
                    row.update(
                        entry_min=float(entry.min()),
                        entry_max=float(entry.max()),
                        in_window=bool(np.all((entry <= T) & (entry >= 0.5 * T))),
                        peak_feedback_torque=float(fb.max()),
                        max_abs_e_after_T=float(np.abs(res.error[res.t >= T]).max()),
                    )
                rows.append(row)
                print(json.dumps(row))
    return rows


def verdicts(rows: list[dict]) -> list[dict]:
    """Per robot and e0: the ratio peak(T = 2) / peak(T = 0.5) where both ran."""
    out = []
    for name in ROBOTS:
        for e0 in ERRORS:
            by = {r["T"]: r for r in rows if r["robot"] == name and r["e0"] == e0 and r["feasible"]}
            if 0.5 in by and 2.0 in by:
                ratio = by[2.0]["peak_feedback_torque"] / by[0.5]["peak_feedback_torque"]
                out.append(
                    {"robot": name, "e0": e0, "ratio_T2_over_T05": ratio, "half": ratio <= 0.5}
                )
    return out


def figure(path: Path, name: str = "panda", e0: float = 0.1, times=(0.5, 1.0, 2.0)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = ptpin.load_robot(name)
    fig, axes = plt.subplots(1, len(times), figsize=(4.2 * len(times), 3.4), sharey=True)
    for ax, T in zip(axes, times):
        _, res, entry, _ = run_one(robot, e0, T)
        for j in range(robot.nv):
            ax.semilogy(res.t, np.maximum(np.abs(res.error[:, j]), 1e-7), lw=1)
        ax.semilogy(res.t, res.internal("eta").max(axis=1), "k--", lw=1, label="eta(t)")
        ax.axhline(ETA_T, color="r", lw=0.8, ls=":", label="eta_T")
        ax.axvline(T, color="grey", lw=0.8)
        ax.set_title(f"T = {T:g} s: joints enter eta_T at {entry.min():.2f}-{entry.max():.2f} s")
        ax.set_xlabel("t [s]")
    axes[0].set_ylabel("|e| per joint [rad]")
    axes[0].legend(loc="lower left")
    fig.suptitle(f"{name}, {e0} rad start error on every joint, sine disturbance")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", default=None, help="also draw the three-T figure here")
    ap.add_argument("--no-grid", action="store_true", help="only the figure")
    args = ap.parse_args()
    warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
    if not args.no_grid:
        rows = grid()
        v = verdicts(rows)
        for x in v:
            print(json.dumps(x))
        Path(__file__).with_name("arrival_grid.json").write_text(
            json.dumps({"rows": rows, "verdicts": v}, indent=1) + "\n"
        )
    if args.figure:
        figure(Path(args.figure))


if __name__ == "__main__":
    main()
