"""What the compiled loop reads, packed from the public settings of a run.

The reference is sampled at the control instants and a time-only
disturbance at the physics instants, in Python (vectorised where the
trajectory or disturbance offers ``sample_many``), into tables the kernel
reads: every built-in reference and disturbance runs on one code path with
no C++ per kind. A sinusoidal disturbance (``SinusoidalDisturbance``,
``plant.PhasedSinusoid``) is passed as parameters instead (per item in a
batch, where B tables would be too big), and so is a batch :class:`~ptpin.Sinusoid`
reference with per-item parameters (:func:`item_sinusoid`). A disturbance that may read (q, v)
(one without ``time_only = True``) is not compiled. The measurement wrappers of
:mod:`ptpin.measurement` (``Noisy``, ``Delayed``, nested either way) become
``measure`` blocks, outermost first, and the noise of every call of the run is
drawn here by the wrapper itself (:meth:`~ptpin.measurement.Noisy.offsets`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..joint_friction import JointFriction
from ..joint_stops import JointStops
from ..robot import Robot
from .plant_layouts import ITEM, MEASURE, MEASURE_KINDS, PLANT, RUN, SCORES

__all__ = [
    "MAX_TABLE_BYTES",
    "Measurement",
    "Tables",
    "classify_disturbance",
    "disturbance_table",
    "item_blocks",
    "item_sinusoid",
    "measurement",
    "measurement_blocks",
    "plant_block",
    "reference_table",
    "run_block",
    "sampled_inputs",
    "score_blocks",
]

#: The largest reference or disturbance table the compiled loop accepts [bytes].
MAX_TABLE_BYTES = 2**30


@dataclass(frozen=True)
class Tables:
    """The sampled inputs of a run.

    Attributes:
        ref: (n_ctrl, 3, n), or (B, n_ctrl, 3, n) per item: q, v, a of the reference.
        dist: (n_steps, n) sampled time-only disturbance, or ``None``.
    """

    ref: np.ndarray
    dist: np.ndarray | None


def _q_index(robot: Robot) -> np.ndarray:
    """The configuration index of each velocity coordinate's joint (1-DOF joints)."""
    out = np.zeros(robot.nv)
    for jid in range(1, robot.model.njoints):
        j = robot.model.joints[jid]
        if j.nv == 1:
            out[j.idx_v] = j.idx_q
    return out


def plant_block(sim: Any, *, batch: bool = False) -> np.ndarray:
    """The ``plant`` block of a :class:`~ptpin.simulator.Simulator` or
    :class:`~ptpin.batch.BatchSimulator` (their public settings).

    Args:
        sim: The simulator.
        batch: Step with Pinocchio's WORLD-convention ABA, the one its
            ``abaInParallel`` runs (the batch baseline of ``benchmarks/batch_cost.py``,
            and the numpy :class:`~ptpin.batch.BatchSimulator`'s ABA on the steps where
            no stop acts and no Coulomb friction is modelled; its other steps call
            ``pin.aba``); otherwise as ``pin.aba`` (LOCAL), as the Python
            :class:`~ptpin.simulator.Simulator` does. Both give the same q'' to rounding.
    """
    robot, stops = sim.robot, sim.stops
    n = robot.nv
    fr = JointFriction(
        damping=robot.damping, coulomb=robot.friction, smoothing=sim.friction_smoothing
    )
    has = isinstance(stops, JointStops) and stops.active
    on = np.zeros(n)
    if has:
        on[stops.v_index] = 1.0
    limit = robot.effort_limit
    values = {
        "dt": sim.dt, "saturate": float(bool(sim.saturate) and bool(np.isfinite(limit).any())),
        "friction_smoothing": fr.smoothing, "max_velocity": sim.max_velocity,
        "world_aba": float(batch),
        "effort_limit": limit, "damping": fr.damping, "coulomb": fr.coulomb,
        "armature": np.asarray(robot.model.armature, dtype=float), "stop": on,
        "stop_lower": stops.lower if has else -np.inf, "stop_upper": stops.upper if has else np.inf,
        "stop_stiffness": stops.stiffness if has else 0.0, "stop_damping": stops.damping if has else 0.0,
        "q_index": _q_index(robot), "continuous": robot.continuous.astype(float),
    }  # fmt: skip
    return PLANT.pack(n, values)


def run_block(
    robot: Robot,
    *,
    n_steps: int,
    ratio: int,
    log_every: int,
    T_after: float,
    dist_table: bool,
    ref_per_item: bool,
    internals: tuple[str, ...],
    final_bound: bool,
    measurements: int = 0,
    ref_sinusoid: bool = False,
) -> np.ndarray:
    """The ``run`` block: steps, control period, score settings, number of measure blocks."""
    lo, hi = robot.position_limits
    values = {
        "n_steps": n_steps, "ratio": ratio, "log_every": log_every, "T_after": T_after,
        "dist_table": float(dist_table), "ref_stride": float(ref_per_item),
        "ref_sinusoid": float(ref_sinusoid),
        "e_internal": internals.index("e1") if "e1" in internals else -1,
        "eta_internal": internals.index("eta") if "eta" in internals else -1,
        "has_final_bound": float(final_bound), "measurements": measurements,
        "position_lower": lo, "position_upper": hi, "velocity_limit": robot.velocity_limit,
    }  # fmt: skip
    return RUN.pack(robot.nv, values)


def classify_disturbance(disturbance: Any) -> tuple[str, str | None]:
    """(``"none"``, ``"sinusoid"``, ``"table"`` or ``"python"``, reason if python)."""
    from ..plant import PhasedSinusoid, SinusoidalDisturbance

    if disturbance is None:
        return "none", None
    if isinstance(disturbance, (SinusoidalDisturbance, PhasedSinusoid)):
        return "sinusoid", None
    if getattr(disturbance, "time_only", False) is True:
        return "table", None
    return "python", (
        f"the disturbance {disturbance!r} may depend on (q, v) (a Python callable; mark a "
        "function of time alone with time_only = True)"
    )


def _sinusoid(disturbance: Any, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """A sin(w t + phi) + c of either sinusoidal disturbance, broadcast to ``shape``."""
    from ..plant import SinusoidalDisturbance

    if isinstance(disturbance, SinusoidalDisturbance):
        w, phase = disturbance.angular_frequency, 0.0
    else:
        w, phase = disturbance.omega, disturbance.phase
    parts = {
        "amplitude": disturbance.amplitude, "omega": w, "phase": phase, "offset": disturbance.offset
    }  # fmt: skip
    return {k: np.broadcast_to(np.asarray(v, dtype=float), shape) for k, v in parts.items()}


def item_sinusoid(reference: Any, batch: int | None, n: int) -> dict[str, np.ndarray] | None:
    """The ``item`` blocks' ``ref_*`` fields of a batch :class:`~ptpin.Sinusoid` with
    per-item parameters, shape (B, n) each; ``None`` for any other reference (sampled
    into a table). A subclass is sampled: it may redefine ``sample``."""
    from ..trajectories import Sinusoid

    if batch is None or type(reference) is not Sinusoid or reference.amplitude.shape != (batch, n):
        return None
    return {
        "ref_offset": reference.offset, "ref_amplitude": reference.amplitude,
        "ref_omega": reference.angular_frequency, "ref_phase": reference.phase,
        "ref_v_amp": reference.velocity_amplitude, "ref_a_amp": reference.acceleration_amplitude,
    }  # fmt: skip


def item_blocks(
    n: int,
    batch: int | None,
    disturbance: Any,
    final_bound: Any,
    reference: dict[str, np.ndarray] | None = None,
) -> np.ndarray:
    """The ``item`` blocks, (1, size) or (B, size): final bound, sinusoidal disturbance
    and the per-item sinusoid reference of :func:`item_sinusoid` (zeros without one)."""
    shape = (batch or 1, n)
    kind, _ = classify_disturbance(disturbance)
    if kind == "sinusoid":
        fields = _sinusoid(disturbance, shape)
    else:
        fields = {k: np.zeros(shape) for k in ("amplitude", "omega", "phase", "offset")}
    refs = [name for name in ITEM.names if name.startswith("ref_")]
    fields.update(reference or {k: np.zeros(shape) for k in refs})
    fields["final_bound"] = np.broadcast_to(
        np.asarray(0.0 if final_bound is None else final_bound, float), shape
    )
    rows = [{k: v[b] for k, v in fields.items()} for b in range(shape[0])]
    return np.ascontiguousarray(ITEM.pack_batch(n, rows))


def score_blocks(n: int, batch: int) -> np.ndarray:
    """Fresh ``scores`` blocks (B, size): zeros, last-outside indices -1, no divergence."""
    block = {name: 0.0 for name in SCORES.names}
    block.update(out_final=-1.0, out_mrad=-1.0, diverged_at=np.inf)
    out = SCORES.pack_batch(n, [block] * batch)
    out[:, SCORES.offset("diverged_at", n)] = np.nan
    return np.ascontiguousarray(out)


def _check_size(what: str, shape: tuple[int, ...]) -> None:
    from ..errors import ConfigurationError

    size = 8 * int(np.prod(shape))
    if size > MAX_TABLE_BYTES:
        raise ConfigurationError(
            f"the compiled loop's {what} table would take {size / 2**20:.0f} MiB (shape {shape}), "
            f"more than {MAX_TABLE_BYTES / 2**20:.0f} MiB; shorten the run or share the reference"
        )


def _sample(reference: Callable[[float], Any], t: np.ndarray) -> tuple[np.ndarray, ...]:
    many = getattr(reference, "sample_many", None)
    if many is not None:
        s = many(t)
        return tuple(np.asarray(x, dtype=float) for x in (s.q, s.v, s.a))
    rows = [reference(float(ti)) for ti in t]
    return tuple(np.array([getattr(r, k) for r in rows], dtype=float) for k in ("q", "v", "a"))


def reference_table(
    reference: Callable[[float], Any], n: int, n_ctrl: int, ratio: int, dt: float, batch: int | None
) -> np.ndarray:
    """The reference at the control instants k ratio dt: (n_ctrl, 3, n), or
    (B, n_ctrl, 3, n) for a batch reference with per-item parameters."""
    from ..errors import ConfigurationError

    t = (np.arange(n_ctrl) * ratio).astype(float) * dt
    q, v, a = _sample(reference, t)
    if q.shape == (n_ctrl, n):
        return np.ascontiguousarray(np.stack([q, v, a], axis=1))
    if batch is not None and q.shape == (n_ctrl, batch, n):
        _check_size("reference", (batch, n_ctrl, 3, n))
        return np.ascontiguousarray(np.stack([q, v, a], axis=2).transpose(1, 0, 2, 3))
    raise ConfigurationError(
        f"reference samples must have shape ({n},)" + (f" or ({batch}, {n})" if batch else "")
        + f", got {q.shape[1:]}"
    )  # fmt: skip


def sampled_inputs(
    reference: Callable[[float], Any],
    disturbance: Any,
    n: int,
    n_steps: int,
    ratio: int,
    dt: float,
    batch: int | None,
) -> tuple[Tables, dict[str, np.ndarray] | None]:
    """What a run reads of its reference and disturbance: the reference sampled at the
    control instants (:func:`reference_table`), except a batch :class:`~ptpin.Sinusoid`
    with per-item parameters, returned as its ``item`` fields instead
    (:func:`item_sinusoid`; its table is then a placeholder); a time-only disturbance
    sampled at the physics instants (:func:`disturbance_table`), ``None`` otherwise."""
    sinusoid = item_sinusoid(reference, batch, n)
    n_ctrl = -(-n_steps // ratio)
    ref = (
        reference_table(reference, n, n_ctrl, ratio, dt, batch)
        if sinusoid is None
        else np.zeros((1, 3, n))
    )
    kind, _ = classify_disturbance(disturbance)
    dist = disturbance_table(disturbance, n, n_steps, dt) if kind == "table" else None
    return Tables(ref, dist), sinusoid


def disturbance_table(disturbance: Any, n: int, n_steps: int, dt: float) -> np.ndarray:
    """A time-only disturbance at the physics instants k dt, (n_steps, n) [N·m]."""
    from ..errors import ConfigurationError

    _check_size("disturbance", (n_steps, n))
    t = np.arange(n_steps).astype(float) * dt
    many = getattr(disturbance, "sample_many", None)
    if many is not None:
        out = np.asarray(many(t), dtype=float)
    else:
        out = np.array([np.broadcast_to(disturbance(float(ti), None, None), (n,)) for ti in t])
    if out.shape != (n_steps, n):
        raise ConfigurationError(
            f"a compiled time-only disturbance must give ({n},) per instant (shared by a batch), "
            f"got {out.shape[1:]}"
        )
    return np.ascontiguousarray(out)


@dataclass(frozen=True)
class Measurement:
    """A controller's measurement model, unwrapped.

    Attributes:
        controller: The innermost controller (the one the kernel compiles).
        stages: The wrappers (``Noisy`` / ``Delayed``), outermost first.
        reason: Why the model is not compiled (``None``: it is).
    """

    controller: Any
    stages: tuple[Any, ...]
    reason: str | None


def measurement(controller: Any) -> Measurement:
    """Unwrap ``controller``'s :mod:`ptpin.measurement` wrappers (their public
    ``controller``); a wrapper other than ``Noisy`` / ``Delayed`` is not compiled."""
    from ..measurement import Delayed, MeasurementWrapper, Noisy

    stages: list[Any] = []
    while isinstance(controller, MeasurementWrapper):
        if type(controller) not in (Noisy, Delayed):
            why = f"the measurement model {type(controller).__name__} (compiled: Noisy, Delayed)"
            return Measurement(controller, tuple(stages), why)
        stages.append(controller)
        controller = controller.controller
    return Measurement(controller, tuple(stages), None)


def measurement_blocks(
    stages: tuple[Any, ...], n: int, calls: int
) -> tuple[np.ndarray, np.ndarray]:
    """The ``measure`` blocks (S, size), outermost first, and the noise array
    (n_noise, calls, 2, n): each ``Noisy`` stage's (dq, dv) of every call, the
    reset's first. Shapes are at least (1, ...) so the kernel always gets a pointer."""
    from ..measurement import Noisy

    blocks, noise = [], []
    for stage in stages:
        if isinstance(stage, Noisy):
            _check_size("measurement noise", (len(noise) + 1, calls, 2, n))
            noise.append(np.stack(stage.offsets(calls), axis=1))
            row = {"kind": MEASURE_KINDS.index("noise"), "steps": 0, "noise_index": len(noise) - 1}
        else:
            row = {"kind": MEASURE_KINDS.index("delay"), "steps": stage.steps, "noise_index": -1}
        blocks.append(row)
    packed = MEASURE.pack_batch(n, blocks) if blocks else np.zeros((1, MEASURE.size(n)))
    table = np.stack(noise) if noise else np.zeros((1, 1, 2, n))
    return np.ascontiguousarray(packed), np.ascontiguousarray(table)
