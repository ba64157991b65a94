"""Section 4 of the paper: the single-link simulation, its figures and metrics.

Plant: I theta'' + d theta' + M g l cos(theta) + tau_d = tau with
I = 4/3 M l^2, M = 1 kg, l = 0.25 m, d = 2 (``robots/single_link.urdf``).
Reference x_d = 2 sin(2 t); x1(0) = 0.5, x2(0) = 1; parameters of
:meth:`~ptpin.controllers.PrescribedTimeParams.paper`. What the paper leaves
open takes the spec's defaults: eta(0) = 1, t_F = T = 1 s, r1 = 50,
tau_d = 0.5 sin(t) + 0.2 N·m, g = 9.81, a 1 ms control step and 10 s.

Two modes: ``"paper"`` (tau = M u, the observer must estimate gravity,
damping and the disturbance) and ``"compensated"`` (the controller adds
C v + G + damping from its model; the observer sees only tau_d).
The plant is integrated by RK4 at the control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .controllers.prescribed_time import PrescribedTimeController, PrescribedTimeParams
from .errors import UnknownNameError
from .metrics import summary
from .performance import (
    ExponentialPerformance,
    FiniteTimePerformance,
    FixedTimePerformance,
    PrescribedTimePerformance,
)
from .result import SimulationResult
from .robot import load_robot
from .simulator import Simulator
from .trajectories import Sinusoid

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["MODES", "PaperCase", "paper_disturbance", "paper_figures", "paper_metrics", "run_paper"]

#: Modes of ``ptpin paper`` and the compensation each uses.
MODES = {"paper": "none", "compensated": "full"}


def paper_disturbance(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """tau_d(t) = 0.5 sin(t) + 0.2 [N·m] (the spec's default; the paper prints none)."""
    return np.array([0.5 * math.sin(t) + 0.2])


paper_disturbance.time_only = True  # type: ignore[attr-defined]  # ptpin.fast samples it


@dataclass(frozen=True, kw_only=True)
class PaperCase:
    """The Section 4 set-up, each open choice overridable.

    Attributes:
        mode: ``"paper"`` or ``"compensated"``.
        dt: Control (and integration) step [s].
        duration: Simulated time [s].
        q0: x1(0) [rad].
        v0: x2(0) [rad/s].
        params: Controller parameters; default the paper's, with the mode's compensation.
    """

    mode: str = "paper"
    dt: float = 1e-3
    duration: float = 10.0
    q0: float = 0.5
    v0: float = 1.0
    params: PrescribedTimeParams | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise UnknownNameError("mode", self.mode, list(MODES))

    def controller_params(self) -> PrescribedTimeParams:
        """The controller parameters this case runs with."""
        if self.params is not None:
            return self.params
        return PrescribedTimeParams.paper(compensation=MODES[self.mode])  # type: ignore[arg-type]


def run_paper(case: PaperCase | None = None, **kwargs: Any) -> SimulationResult:
    """Run Section 4 and return the logged result.

    Args:
        case: The set-up; or give its fields as keyword arguments.
    """
    case = case if case is not None else PaperCase(**kwargs)
    robot = load_robot("single_link")
    controller = PrescribedTimeController(robot, case.controller_params(), dt=case.dt)
    reference = Sinusoid(amplitude=2.0, frequency=1.0 / math.pi)
    sim = Simulator(robot, dt=case.dt, integrator="rk4")
    result = sim.run(
        controller,
        reference,
        case.duration,
        q0=[case.q0],
        v0=[case.v0],
        disturbance=paper_disturbance,
    )
    result.meta["paper_mode"] = case.mode
    return result


def paper_metrics(result: SimulationResult) -> dict[str, Any]:
    """The metrics ``ptpin paper`` writes, as scalars (one joint)."""
    T = float(result.meta["controller"]["T"])
    s = summary(result, T)
    scalar = {
        k: (v[0] if isinstance(v, list) and len(v) == 1 else v)
        for k, v in s.items()
        if k not in ("joints",)
    }
    return {
        "mode": result.meta.get("paper_mode"),
        **scalar,
        "barrier_clips": int(
            np.sum(result.internals["xi1_clipped"]) + np.sum(result.internals["xi2_clipped"])
        ),
        "parameters": result.meta["controller"],
        "dt": result.meta["dt"],
        "duration": result.meta["duration"],
        "disturbance": "0.5 sin(t) + 0.2 N·m",
        "reference": "2 sin(2 t) rad",
        "x0": [float(result.joint_pos[0, 0]), float(result.v[0, 0])],
    }


def figure2() -> Figure:
    """Figure 2: the PTPPF against exponential, finite-time and fixed-time PPFs.

    Solid lines start from eta(0) = 1, dashed from eta(0) = 2: only the PTPPF
    settles at the same time (T = 1 s) from both.
    """
    from matplotlib.figure import Figure

    t = np.linspace(0.0, 3.0, 1201)
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    colors = {
        "PTPPF (7), T = 1 s": "C0",
        "exponential": "C1",
        "finite-time": "C2",
        "fixed-time": "C3",
    }
    for eta0, style in ((1.0, "-"), (2.0, "--")):
        funcs = {
            "PTPPF (7), T = 1 s": PrescribedTimePerformance(
                eta0=eta0, eta_T=0.4, k=1.0, c=2.0, T=1.0, m=4.0
            ),
            "exponential": ExponentialPerformance(eta0=eta0, eta_inf=0.4, l=2.0),
            "finite-time": FiniteTimePerformance(eta0=eta0, eta_inf=0.4, kappa=1.0, beta=0.5),
            "fixed-time": FixedTimePerformance(eta0=eta0, eta_inf=0.4, a=1.0, b=2.0),
        }
        for name, f in funcs.items():
            eta = np.array([float(f.value(ti)) for ti in t])
            ax.plot(t, eta, style, color=colors[name], label=name if style == "-" else None)
    ax.axvline(1.0, color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("eta(t) [rad]")
    ax.set_title("Performance functions; solid: eta(0) = 1, dashed: eta(0) = 2")
    ax.legend()
    return fig


def paper_figures(result: SimulationResult) -> dict[str, Figure]:
    """Figures 2-8 of the paper for a Section 4 run, keyed ``figure2`` ... ``figure8``."""
    mode = result.meta.get("paper_mode", "")
    return {
        "figure2": figure2(),
        **_tracking_figures(result, mode),
        "figure6": _observer_figure(result, mode),
        **_internal_figures(result, mode),
    }


def _single(title: str, ylabel: str, mode: str) -> tuple[Figure, Any]:
    """A one-axes figure over t [s] with the prescribed time T = 1 s marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.6), layout="constrained")
    ax = fig.subplots()
    ax.set_title(f"{title} ({mode} mode)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.axvline(1.0, color="0.6", ls=":", lw=0.8)
    return fig, ax


def _tracking_figures(result: SimulationResult, mode: str) -> dict[str, Figure]:
    """Figures 3-5: angle, angular velocity, and the error inside its bounds."""
    t = result.t
    fig3, ax = _single("Fig. 3: angle tracking", "angle [rad]", mode)
    ax.plot(t, result.joint_pos[:, 0], label="x1 (actual)")
    ax.plot(t, result.q_ref[:, 0], "--", label="x_d (desired)")
    ax.legend()

    fig4, ax = _single("Fig. 4: angular velocity tracking", "velocity [rad/s]", mode)
    ax.plot(t, result.v[:, 0], label="x2 (actual)")
    ax.plot(t, result.v_ref[:, 0], "--", label="x_d' (desired)")
    ax.legend()

    fig5, ax = _single("Fig. 5: tracking error and prescribed-time bounds", "e1 [rad]", mode)
    eta = result.internal("eta")[:, 0]
    ax.plot(t, result.error[:, 0], label="e1")
    ax.plot(t, eta, "r--", lw=1, label="eta")
    ax.plot(t, -eta, "r-.", lw=1, label="-eta")
    ax.legend()
    return {"figure3": fig3, "figure4": fig4, "figure5": fig5}


def _observer_figure(result: SimulationResult, mode: str) -> Figure:
    """Figure 6: the three PTESO observation errors."""
    from matplotlib.figure import Figure

    from .metrics import observer_errors

    phis = observer_errors(result)
    fig = Figure(figsize=(7, 6), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for a, phi, name, unit in zip(axes, phis, ("phi1", "phi2", "phi3"), ("rad", "rad/s", "rad/s²")):
        a.plot(result.t, phi[:, 0])
        a.set_ylabel(f"{name} [{unit}]")
        a.axvline(1.0, color="0.6", ls=":", lw=0.8)
    axes[0].set_title(f"Fig. 6: PTESO observation errors ({mode} mode)")
    axes[-1].set_xlabel("t [s]")
    return fig


_INTERNAL_FIGURES = {
    "figure7": (
        "Fig. 7",
        (("xi1", "(a) transformed error xi1", ""), ("xi2", "(b) error xi2", "rad/s")),
    ),
    "figure8": (
        "Fig. 8",
        (("alpha1", "(a) virtual control alpha1", "rad/s"), ("u", "(b) control u", "rad/s²")),
    ),
}


def _internal_figures(result: SimulationResult, mode: str) -> dict[str, Figure]:
    """Figures 7 and 8: two of the controller's internals each."""
    from matplotlib.figure import Figure

    figs = {}
    for key, (title, pairs) in _INTERNAL_FIGURES.items():
        fig = Figure(figsize=(7, 5.5), layout="constrained")
        axes = fig.subplots(2, 1, sharex=True)
        for a, (name, label, unit) in zip(axes, pairs):
            a.plot(result.t, result.internal(name)[:, 0])
            a.set_title(f"{title}{label} ({mode} mode)", fontsize=10)
            a.set_ylabel(f"{name}" + (f" [{unit}]" if unit else ""))
            a.axvline(1.0, color="0.6", ls=":", lw=0.8)
        axes[-1].set_xlabel("t [s]")
        figs[key] = fig
    return figs


def write_paper_outputs(
    result: SimulationResult, out: Path, *, csv: bool = False
) -> dict[str, Any]:
    """Write figures (PNG), ``metrics.json``, ``result.npz`` (compressed) and, with ``csv``,
    ``trajectory.csv`` into ``out``, each under a temporary name then renamed; return the metrics."""
    import json

    from .result import atomic_write

    out.mkdir(parents=True, exist_ok=True)
    for name, fig in paper_figures(result).items():
        with atomic_write(out / f"{name}.png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    metrics = paper_metrics(result)
    with atomic_write(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    result.save(out / "result.npz")
    if csv:
        result.to_csv(out / "trajectory.csv")
    return metrics
