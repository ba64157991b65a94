"""Plots: functions of a :class:`~ptpin.result.SimulationResult` that return
a matplotlib Figure (matplotlib is imported only when a plot is made).

Each function draws one joint per row unless ``joints`` selects some.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .metrics import observer_errors, total_disturbance
from .result import SimulationResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "plot_barriers",
    "plot_comparison",
    "plot_errors",
    "plot_observer",
    "plot_observer_errors",
    "plot_signal",
    "plot_torques",
    "plot_tracking",
    "plot_velocity_tracking",
]


def _figure(
    rows: int, cols: int = 1, *, height: float = 2.2, width: float = 7.0
) -> tuple[Figure, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, max(2.6, height * rows)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).reshape(rows, cols)
    return fig, axes


def _joints(result: SimulationResult, joints: Sequence[int] | None) -> list[int]:
    return list(range(result.v.shape[1])) if joints is None else list(joints)


def _unit(result: SimulationResult, j: int, kind: str) -> str:
    """Unit of joint j for a signal kind: pos, vel, acc, eff (rad... or m... on prismatic joints)."""
    pos, vel, eff = result.units(j)
    return {"pos": pos, "vel": vel, "acc": f"{pos}/s²", "eff": eff}[kind]


def _title(fig: Figure, result: SimulationResult, what: str) -> None:
    """``what`` and the run it comes from, as the figure title."""
    robot = result.meta.get("robot", "")
    ctrl = (result.meta.get("controller") or {}).get("name") or (
        result.meta.get("controller") or {}
    ).get("type", "")
    run = ", ".join(str(x) for x in (robot, ctrl) if x)
    fig.suptitle(f"{what}" + (f" — {run}" if run else ""), fontsize=10)


def _controller_meta(result: SimulationResult, key: str) -> Any:
    return (result.meta.get("controller") or {}).get(key)


def _mark_T(ax: Axes, result: SimulationResult) -> None:
    T = _controller_meta(result, "T")
    if T is not None and result.t[-1] > T:
        ax.axvline(T, color="0.6", lw=0.8, ls=":")


def _actual_and_desired(
    result: SimulationResult,
    actual: np.ndarray,
    desired: np.ndarray,
    names: tuple[str, str],
    kind: str,
    joints: Sequence[int] | None,
    title: str,
) -> Figure:
    js = _joints(result, joints)
    fig, axes = _figure(len(js))
    for ax, j in zip(axes[:, 0], js):
        ax.plot(result.t, actual[:, j], label=names[0])
        ax.plot(result.t, desired[:, j], "--", label=names[1])
        ax.set_ylabel(f"{result.joint_names[j]} [{_unit(result, j, kind)}]")
        _mark_T(ax, result)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    _title(fig, result, title)
    return fig


def plot_tracking(result: SimulationResult, joints: Sequence[int] | None = None) -> Figure:
    """Joint position and its reference [rad or m], one row per joint."""
    return _actual_and_desired(
        result,
        result.joint_pos,
        result.q_ref,
        ("x1 (actual)", "x_d (desired)"),
        "pos",
        joints,
        "Joint positions and reference",
    )


def plot_velocity_tracking(result: SimulationResult, joints: Sequence[int] | None = None) -> Figure:
    """Joint velocity and reference velocity [rad/s or m/s]."""
    return _actual_and_desired(
        result,
        result.v,
        result.v_ref,
        ("x2 (actual)", "x_d' (desired)"),
        "vel",
        joints,
        "Joint velocities and reference",
    )


def plot_errors(
    result: SimulationResult,
    joints: Sequence[int] | None = None,
    *,
    eta: np.ndarray | None = None,
    log: bool = False,
) -> Figure:
    """Tracking error e1 [rad or m] with the bounds +-eta(t) (logged, or given); with
    ``log``, |e1| on a log scale under eta(t)."""
    js = _joints(result, joints)
    bound = result.internals.get("eta") if eta is None else np.broadcast_to(eta, result.error.shape)
    fig, axes = _figure(len(js))
    if log:
        for ax, j in zip(axes[:, 0], js):
            ax.semilogy(result.t, np.maximum(np.abs(result.error[:, j]), 1e-12), label="|e1|")
            if bound is not None:
                ax.semilogy(result.t, bound[:, j], "r--", lw=1, label="eta")
            ax.set_ylabel(f"{result.joint_names[j]} [rad]")
            _mark_T(ax, result)
        axes[0, 0].legend(loc="upper right")
        axes[-1, 0].set_xlabel("t [s]")
        return fig
    for ax, j in zip(axes[:, 0], js):
        ax.plot(result.t, result.error[:, j], label="e1")
        if bound is not None:
            ax.plot(result.t, bound[:, j], "r--", lw=1, label="+eta")
            ax.plot(result.t, -bound[:, j], "r--", lw=1, label="-eta")
        ax.set_ylabel(f"{result.joint_names[j]} [{_unit(result, j, 'pos')}]")
        _mark_T(ax, result)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    _title(fig, result, "Tracking error e1 and its bound ±eta(t)")
    return fig


def plot_observer(result: SimulationResult, joints: Sequence[int] | None = None) -> Figure:
    """The ESO's estimate z3 against the true total disturbance x3 = q'' - u [rad/s² or m/s²]."""
    return _actual_and_desired(
        result,
        total_disturbance(result),
        result.internal("z3"),
        ("x3 (true)", "z3 (estimate)"),
        "acc",
        joints,
        "Observer: total disturbance x3 and its estimate z3",
    )


def plot_observer_errors(result: SimulationResult, joint: int = 0) -> Figure:
    """phi1, phi2, phi3 of one joint, one panel each."""
    phis = observer_errors(result)
    fig, axes = _figure(3)
    for ax, phi, name, kind in zip(
        axes[:, 0], phis, ("phi1", "phi2", "phi3"), ("pos", "vel", "acc")
    ):
        ax.plot(result.t, phi[:, joint])
        ax.set_ylabel(f"{name} [{_unit(result, joint, kind)}]")
        _mark_T(ax, result)
    axes[-1, 0].set_xlabel("t [s]")
    _title(fig, result, f"Observer errors of joint {result.joint_names[joint]}")
    return fig


def plot_barriers(result: SimulationResult, joints: Sequence[int] | None = None) -> Figure:
    """xi1 = e1 / eta (barrier at +-1) and xi2 = x2 - alpha1 (barrier at +-L2), side by side."""
    js = _joints(result, joints)
    fig, axes = _figure(len(js), 2, width=10)
    L2 = _controller_meta(result, "L2")
    for row, j in enumerate(js):
        a, b = axes[row]
        a.plot(result.t, result.internal("xi1")[:, j])
        a.set_ylabel(f"{result.joint_names[j]}\nxi1")
        b.plot(result.t, result.internal("xi2")[:, j])
        b.set_ylabel(f"xi2 [{_unit(result, j, 'vel')}]")
        if L2 is not None:
            lim = np.broadcast_to(np.asarray(L2, dtype=float), (result.v.shape[1],))[j]
            for s in (-1, 1):
                b.axhline(s * lim, color="r", ls="--", lw=0.8)
        for s in (-1, 1):
            a.axhline(s, color="r", ls="--", lw=0.8)
        _mark_T(a, result)
        _mark_T(b, result)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    _title(fig, result, "Barriers: xi1 = e1 / eta (limit ±1) and xi2 (limit ±L2)")
    return fig


def plot_signal(
    result: SimulationResult, name: str, *, unit: str = "", joints: Sequence[int] | None = None
) -> Figure:
    """Any logged per-joint internal (e.g. ``"alpha1"``, ``"u"``)."""
    js = _joints(result, joints)
    x = result.internal(name)
    fig, axes = _figure(len(js))
    for ax, j in zip(axes[:, 0], js):
        ax.plot(result.t, x[:, j])
        ax.set_ylabel(f"{result.joint_names[j]}\n{name}" + (f" [{unit}]" if unit else ""))
        _mark_T(ax, result)
    axes[-1, 0].set_xlabel("t [s]")
    _title(fig, result, f"Controller signal {name}")
    return fig


def plot_torques(result: SimulationResult, joints: Sequence[int] | None = None) -> Figure:
    """Commanded and applied torque [N·m, or N on prismatic joints] with the effort limits."""
    js = _joints(result, joints)
    limits = np.asarray(result.meta.get("effort_limit", [np.inf] * result.v.shape[1]), dtype=float)
    fig, axes = _figure(len(js))
    for ax, j in zip(axes[:, 0], js):
        ax.plot(result.t, result.tau_cmd[:, j], color="0.6", lw=0.8, label="commanded")
        ax.plot(result.t, result.tau[:, j], label="applied")
        if np.isfinite(limits[j]):
            for s in (-1, 1):
                ax.axhline(s * limits[j], color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"{result.joint_names[j]} [{_unit(result, j, 'eff')}]")
        _mark_T(ax, result)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    _title(fig, result, "Joint torques, commanded and applied (dashed: effort limits)")
    return fig


def plot_comparison(rows: Sequence[dict[str, Any]], metric: str, *, log: bool = True) -> Figure:
    """A grouped bar chart of one metric from comparison rows
    (dicts with ``controller``, ``scenario`` and the metric)."""
    from matplotlib.figure import Figure

    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(scenarios))
    for i, c in enumerate(controllers):
        vals = [
            next(
                (float(r[metric]) for r in rows if r["controller"] == c and r["scenario"] == s),
                np.nan,
            )
            for s in scenarios
        ]
        ax.bar(x + i * width, vals, width, label=c)
    ax.set_xticks(x + 0.4 - width / 2, scenarios)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} per scenario and controller", fontsize=10)
    if log and all(v > 0 for r in rows for v in [float(r[metric])] if np.isfinite(v)):
        ax.set_yscale("log")
    ax.legend(fontsize=8)
    return fig
