"""Every controller on the same scenarios (``ptpin compare``).

Scenarios, each on the robot's default reference (:func:`ptpin.tracking.default_reference`):

- ``nominal``: the plant is the model;
- ``disturbance``: tau_d = A sin(2 pi 0.5 t) + 0.4 A per joint, A from
  :func:`~ptpin.tracking.default_disturbance_amplitude`;
- ``payload``: 20 % of the robot's mass at the end effector, unknown to every controller;
- ``effort-limited``: the reference twice as fast (four times the
  acceleration) and the effort limits of plant and controllers cut to
  1.2 x the largest gravity torque along the reference (+ 5 % of the URDF
  limit, never above it): the arm can hold itself, but not accelerate as
  the reference asks, so the limits bind.

Baselines are scored against the same bound eta(t) the prescribed-time
controller imposes (its PTPPF with the robot's default eta0 and eta_T), so
"bound violations" asks the same question of every controller.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .constraints import default_performance
from .errors import SimulationDivergedError, UnknownNameError
from .metrics import summary
from .model_error import with_effort_limits
from .robot import Robot
from .scores import EVALUATION_METRICS, row
from .tracking import CONTROLLERS, default_reference, run_tracking, start_configuration
from .trajectories import Sinusoid, Trajectory

__all__ = [
    "COLUMNS",
    "SCENARIOS",
    "Scenario",
    "compare",
    "gravity_effort_limits",
    "to_markdown",
    "write_csv",
]

#: Columns of ``comparison.csv``: the run metrics of :data:`ptpin.scores.SCHEMA`
#: (:data:`~ptpin.scores.EVALUATION_METRICS`, reduced over the joints by
#: :func:`~ptpin.scores.row`) between the run's names and its error.
COLUMNS = ("controller", "scenario", *EVALUATION_METRICS, "error")


@dataclass(frozen=True)
class Scenario:
    """A named run set-up.

    Attributes:
        name: Scenario name.
        disturbance: A :func:`~ptpin.tracking.parse_disturbance` text.
        payload_fraction: Payload at the end effector, as a fraction of the robot's mass.
        speedup: Time scaling of the default reference (2 = twice as fast).
        gravity_margin: If set, effort limits = (1 + margin) x max |G(q_d(t))|
            + 5 % of the URDF limit, capped at the URDF limit.
    """

    name: str
    disturbance: str | None = None
    payload_fraction: float = 0.0
    speedup: float = 1.0
    gravity_margin: float | None = None


SCENARIOS = (
    Scenario("nominal"),
    Scenario("disturbance", disturbance="sine"),
    Scenario("payload", payload_fraction=0.2),
    Scenario("effort-limited", speedup=2.0, gravity_margin=0.2),
)


def gravity_effort_limits(
    robot: Robot, reference: Trajectory, duration: float, margin: float
) -> np.ndarray:
    """(1 + margin) x max_t |G(q_d(t))| + 5 % of the URDF limit, capped at the URDF limit [N·m]."""
    import pinocchio as pin

    data = robot.model.createData()
    g_max = np.zeros(robot.nv)
    for t in np.linspace(0.0, duration, 400):
        q = robot.configuration(np.asarray(reference(float(t)).q))
        g_max = np.maximum(g_max, np.abs(pin.computeGeneralizedGravity(robot.model, data, q)))
    urdf = robot.effort_limit
    extra = np.where(np.isfinite(urdf), 0.05 * urdf, 0.5)
    return np.minimum((1.0 + margin) * g_max + extra, urdf)


def compare(
    robot: Robot,
    *,
    controllers: Sequence[str] = CONTROLLERS,
    scenarios: Sequence[Scenario] = SCENARIOS,
    duration: float = 5.0,
    dt: float = 1e-3,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run each controller on each scenario; one row of :data:`COLUMNS` per pair.

    A run that diverges is recorded with its error (metrics ``nan``,
    ``diverged`` true, ``diverged_at`` its time); the comparison goes on.
    """
    for c in controllers:
        if c not in CONTROLLERS:
            raise UnknownNameError("controller", c, CONTROLLERS)
    q0 = start_configuration(robot)
    reference = default_reference(robot, q_start=q0)
    funnel = default_performance(robot, dt=dt)
    rows: list[dict[str, Any]] = []
    for sc in scenarios:
        ref, model = _scenario_set_up(robot, sc, reference, duration)
        for name in controllers:
            r = _compare_one(model, name, sc, ref, funnel, duration=duration, dt=dt, robot=robot)
            rows.append(r)
            if on_row is not None:
                on_row(r)
    return rows


def _scenario_set_up(
    robot: Robot, sc: Scenario, reference: Sinusoid, duration: float
) -> tuple[Sinusoid, Robot]:
    """The scenario's reference (sped up) and controller model (effort limits)."""
    ref = reference
    if sc.speedup != 1.0:
        ref = Sinusoid(
            amplitude=reference.amplitude,
            frequency=reference.frequency * sc.speedup,
            phase=reference.phase,
            offset=reference.offset,
        )
    model = robot
    if sc.gravity_margin is not None:
        model = with_effort_limits(
            robot, gravity_effort_limits(robot, ref, duration, sc.gravity_margin)
        )
    return ref, model


def _compare_one(model, name, sc, ref, funnel, *, duration, dt, robot) -> dict[str, Any]:
    """One row: the controller on the scenario, scored against the shared bound ``funnel``."""
    out: dict[str, Any] = {"controller": name, "scenario": sc.name}
    try:
        run = run_tracking(
            model,
            controller=name,
            reference=ref,
            duration=duration,
            dt=dt,
            disturbance=sc.disturbance,
            payload=sc.payload_fraction * robot.total_mass,
            check=False,
        )
    except SimulationDivergedError as exc:
        out.update(row({}, EVALUATION_METRICS))
        out.update(diverged=True, diverged_at=float(exc.t), error=f"diverged at t = {exc.t:.3g} s")
        return out
    res = run.result
    eta = np.array([funnel.value(float(t)) for t in res.t]).reshape(len(res), -1)
    m = summary(res, run.metrics["T"], np.asarray(funnel.eta_T), eta=eta)
    out.update(row(m, EVALUATION_METRICS))
    out["error"] = ""
    return out


def write_csv(rows: Sequence[dict[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write comparison rows with the :data:`COLUMNS` header."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})
    return path


#: Columns of :func:`to_markdown`: (metric, header, scale, format).
_MARKDOWN = (
    ("rms_e1_after_T", "RMS e after T [mrad]", 1e3, "{:.3g}"),
    ("max_abs_e1_after_T", "max e after T [mrad]", 1e3, "{:.3g}"),
    ("time_to_enter_final_bound", "enter eta_T [s]", 1.0, "{:.3g}"),
    ("bound_violations", "bound viol.", 1.0, "{:.0f}"),
    ("position_limit_violations", "pos. limit viol.", 1.0, "{:.0f}"),
    ("velocity_limit_violations", "vel. limit viol.", 1.0, "{:.0f}"),
    ("max_abs_tau", "peak tau [N·m]", 1.0, "{:.3g}"),
    ("torque_total_variation", "tau TV [N·m]", 1.0, "{:.3g}"),
    ("hf_torque_share", "tau > 50 Hz", 100.0, "{:.1f} %"),
    ("saturated_fraction", "saturated", 100.0, "{:.1f} %"),
)


def to_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of the rows (errors in mrad, torques in N·m)."""
    head = (
        "| controller | scenario | "
        + " | ".join(h for _, h, _, _ in _MARKDOWN)
        + " |\n|---|---|"
        + "---:|" * len(_MARKDOWN)
        + "\n"
    )

    def f(x: Any, scale: float, fmt: str) -> str:
        try:
            v = float(x) * scale
        except (TypeError, ValueError):
            return str(x)
        return "inf" if v == float("inf") else ("-" if v != v else fmt.format(v))

    body = "".join(
        f"| {r['controller']} | {r['scenario']} | "
        + " | ".join(f(r.get(k), sc, fmt) for k, _, sc, fmt in _MARKDOWN)
        + " |"
        + (f" {r['error']}" if r.get("error") else "")
        + "\n"
        for r in rows
    )
    return head + body
