"""Scaling study: cost per closed-loop step against DOF, batch size and duration.

Writes ``scaling.json`` and ``scaling.png`` beside this file.

    python benchmarks/scaling.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

from _common import aba_us, best_of, panda_case

import ptpin
from ptpin import fast
from ptpin.batch import BatchSimulator

HERE = Path(__file__).parent


def single_cost(name: str, seconds: float, compiled: bool = False) -> tuple[int, float, float]:
    robot, q0, ref = panda_case(name)
    sim = ptpin.Simulator(robot, dt=1e-3)

    def run():
        ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), dt=1e-3)
        if compiled:
            fast.simulate(robot, ctrl, ref, seconds, q0=q0)
        else:
            sim.run(ctrl, ref, seconds, q0=q0, log_every=10)

    return robot.nv, best_of(run, 2) / (seconds * 1e3) * 1e6, aba_us(robot, 5000)


def batch_cost(B: int, seconds: float) -> float:
    robot, q0, base = panda_case("panda")
    sim = BatchSimulator(robot, B)

    def run():
        ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), batch=B)
        sim.run(ctrl, base, seconds, q0=q0)

    return best_of(run, 2) / (seconds * 1e3) / B * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    args = ap.parse_args()
    s = 0.5 if args.quick else 2.0
    warnings.simplefilter("ignore", ptpin.GainResolutionWarning)  # g1's tiny joint ranges
    names = ("double_pendulum", "ur5", "panda", "g1")
    dof = {n: single_cost(n, s) for n in names}
    dof_c = {n: single_cost(n, s, compiled=True) for n in names} if fast.available() else {}
    batch = {B: batch_cost(B, s / 2) for B in (1, 10, 100, 1000)}
    duration = {d: single_cost("panda", d)[1] for d in (0.5, 2.0, 8.0)}
    out = {
        "dof": {
            k: {
                "nv": v[0],
                "us_per_step": v[1],
                "aba_us": v[2],
                "compiled_us_per_step": dof_c.get(k, (0, None))[1],
            }
            for k, v in dof.items()
        },
        "batch_us_per_item_step": batch,
        "duration_us_per_step": duration,
    }
    (HERE / "scaling.json").write_text(json.dumps(out, indent=2) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
    nv = [v[0] for v in dof.values()]
    axes[0].plot(nv, [v[1] for v in dof.values()], "o-", label="closed-loop step (Python)")
    if dof_c:
        axes[0].plot(nv, [v[1] for v in dof_c.values()], "^-", label="closed-loop step (compiled)")
    axes[0].plot(nv, [v[2] for v in dof.values()], "s--", label="bare pin.aba")
    for name, v in dof.items():
        axes[0].annotate(name, (v[0], v[1]), fontsize=8)
    axes[0].set(xlabel="DOF", ylabel="us per step", yscale="log", title="single run vs DOF")
    axes[0].legend()
    axes[1].plot(list(batch), list(batch.values()), "o-")
    axes[1].set(
        xscale="log",
        yscale="log",
        xlabel="batch size B",
        ylabel="us per item-step",
        title="Panda batch vs B",
    )
    axes[2].plot(list(duration), list(duration.values()), "o-")
    axes[2].set(
        xlabel="simulated time [s]",
        ylabel="us per step",
        title="Panda single run vs duration",
        ylim=(0, None),
    )
    fig.savefig(HERE / "scaling.png", dpi=100)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
