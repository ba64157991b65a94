"""The verdict of a run: every promise it makes, held, VIOLATED or not evaluated.

A tracking run (:func:`ptpin.run_tracking`, ``ptpin track``) makes four promises, each
checked at every logged sample:

- ``bound``, the error bound: |e1| < eta(t) on every joint, eta(t) the bound *set*,
  before any relaxation the controller made (``eta_relaxation``). For the
  prescribed-time controller's arrival blend and for every other controller (a
  baseline, a user's own) it is eta_T + |delta(t)| (:mod:`ptpin.arrival`,
  :func:`blend_bound`), delta the blend from the run's own start state: the same eta_T
  and T whoever the controller. For the paper's laws it is their eta(t), PTPPF (7).
  The promise is about the arrival at T too: a run with no sample at t >= T that
  stayed inside is **not evaluated** (never "held"); one that left the bound before
  T is VIOLATED all the same.
- ``position_limits``: every joint inside its URDF position limits.
- ``velocity_limits``: |v| <= the URDF velocity limit on every joint.
- ``effort_limits``: the torque *applied* to the robot, |tau| <= the URDF effort
  limit. A command beyond the limit that the plant clipped (effort saturation, on by
  default) keeps the promise: the clipping is what the limit is for, and the bound
  says whether the run still tracked. It is counted and reported
  (``saturated_samples``, the worst joint's command against its limit) but is no
  violation; only a run without saturation can break this promise.

A diverged run keeps no promise. Each :class:`Promise` names the worst joint and its
worst value against its limit (for a promise held: the joint closest to its limit);
:class:`Verdict` gathers them, says whether every promise held (``held``) and was
evaluated (``evaluated``), and gives the lines ``ptpin track`` prints
(:meth:`Verdict.lines`) and the keys of ``metrics.json`` (:meth:`Verdict.to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .arrival import PrescribedTimeBlend
from .result import SimulationResult

__all__ = [
    "HELD",
    "NOT_EVALUATED",
    "PROMISES",
    "VIOLATED",
    "Promise",
    "Verdict",
    "blend_bound",
    "judge",
]

HELD, VIOLATED, NOT_EVALUATED = "held", "VIOLATED", "not evaluated"
#: The promises, by key (the ``<key>_held`` of ``metrics.json``) and label.
PROMISES = (
    ("bound", "error bound"),
    ("position_limits", "position limits"),
    ("velocity_limits", "velocity limits"),
    ("effort_limits", "effort limits"),
)


@dataclass(frozen=True, kw_only=True)
class Promise:
    """One promise of a run and how it fared.

    Attributes:
        key: ``bound``, ``position_limits``, ``velocity_limits`` or ``effort_limits``.
        status: :data:`HELD`, :data:`VIOLATED` or :data:`NOT_EVALUATED`.
        samples: Samples in which some joint broke it.
        joint: The worst joint (the one furthest past, or closest to, its limit: by
            |e1| - eta for the bound, by how far past the limit for positions, by the
            share of the limit for velocities and torques); ``None`` where no joint has a
            finite limit.
        value: That joint's worst value (|e1|, the position, |v|, |tau|) [its unit].
        limit: The limit it is held against at that sample [same unit].
        unit: The unit of ``value`` and ``limit``.
        note: What else the verdict says (why not evaluated, a relaxation, saturation).
        side: Which limit ``limit`` is (``"lower"``, ``"upper"``), where it matters.
    """

    key: str
    status: str
    samples: int
    joint: str | None
    value: float | None
    limit: float | None
    unit: str
    note: str = ""
    side: str = ""

    @property
    def label(self) -> str:
        """The promise for people ("error bound", "velocity limits"...)."""
        return dict(PROMISES)[self.key]

    @property
    def held(self) -> bool | None:
        """True held, False VIOLATED, None not evaluated."""
        return None if self.status == NOT_EVALUATED else self.status == HELD

    def line(self) -> str:
        """``<label> held at every sample (...)`` or ``<label> VIOLATED in N samples (...)``."""
        head = {
            HELD: f"{self.label} held at every sample",
            VIOLATED: f"{self.label} VIOLATED in {self.samples} samples",
            NOT_EVALUATED: f"{self.label} NOT EVALUATED",
        }[self.status]
        parts = ["applied torque"] if self.key == "effort_limits" else []
        if self.joint is not None and self.value is not None:
            word = "worst" if self.status == VIOLATED else "closest"
            side = f"{self.side} limit " if self.side else ""
            parts.append(
                f"{word} joint {self.joint}: {self.value:.3g} {self.unit} vs {side}"
                f"{self.limit:.3g} {self.unit}"
            )
        if self.note:
            parts.append(self.note)
        return head + (f" ({'; '.join(parts)})" if parts else "")

    def to_dict(self) -> dict[str, Any]:
        """Plain data: status, samples, joint, value, limit, unit, note."""
        return {
            "status": self.status,
            "samples": self.samples,
            "joint": self.joint,
            "value": self.value,
            "limit": self.limit,
            "unit": self.unit,
            "side": self.side,
            "note": self.note,
        }


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """Every promise of one run.

    Attributes:
        promises: One :class:`Promise` per entry of :data:`PROMISES`, in that order.
        diverged: The run diverged (then nothing held).
        saturated_samples: Samples in which some joint's command was clipped.
        unevaluated: Why a promise was not evaluated ("" if every one was).
    """

    promises: tuple[Promise, ...]
    diverged: bool = False
    saturated_samples: int = 0
    unevaluated: str = ""

    @property
    def evaluated(self) -> bool:
        """Every promise was evaluated."""
        return all(p.status != NOT_EVALUATED for p in self.promises)

    @property
    def held(self) -> bool:
        """Every promise evaluated and held, and the run did not diverge."""
        return not self.diverged and all(p.status == HELD for p in self.promises)

    def __getitem__(self, key: str) -> Promise:
        return next(p for p in self.promises if p.key == key)

    def headline(self) -> str:
        """``verdict: every promise held``, ``verdict: VIOLATED (...)`` or
        ``verdict: not evaluated (...)``."""
        if self.diverged:
            return "verdict: VIOLATED (the run diverged)"
        broken = [p.label for p in self.promises if p.status == VIOLATED]
        if broken:
            return f"verdict: VIOLATED ({', '.join(broken)})"
        if not self.evaluated:
            return f"verdict: not evaluated ({self.unevaluated})"
        return "verdict: every promise held (error bound, position, velocity and effort limits)"

    def lines(self) -> list[str]:
        """The headline, then one line per promise."""
        return [self.headline(), *(p.line() for p in self.promises)]

    def to_dict(self) -> dict[str, Any]:
        """The keys of ``metrics.json``: ``<promise>_held`` (``None``: not evaluated),
        ``held``, ``evaluated``, ``verdict`` (:meth:`headline` without its "verdict: "),
        ``saturated_samples`` and ``promises`` (each :meth:`Promise.to_dict`)."""
        out: dict[str, Any] = {f"{p.key}_held": p.held for p in self.promises}
        out.update(
            held=self.held,
            verdict=self.headline().removeprefix("verdict: "),
            evaluated=self.evaluated,
            saturated_samples=self.saturated_samples,
            promises={p.key: p.to_dict() for p in self.promises},
        )
        return out


def blend_bound(result: SimulationResult, eta_T: Any, T: float) -> np.ndarray:
    """eta_T + |delta(t)| on the run's samples (N, nv) [rad or m]: the bound of the
    arrival blend (:class:`~ptpin.arrival.PrescribedTimeBlend`) from the run's first
    sample, e0 = e1(t_0) and e0' = v(t_0) - v_ref(t_0), arriving at t_0 + T."""
    n, nv = result.error.shape
    eta_T = np.broadcast_to(np.asarray(eta_T, dtype=float), (nv,))
    if not n:
        return np.zeros((0, nv))
    blend = PrescribedTimeBlend(e0=result.error[0], de0=result.v[0] - result.v_ref[0], T=T)
    t0 = float(result.t[0])
    return np.array([eta_T + np.abs(blend.evaluate(float(t) - t0)[0]) for t in result.t])


def judge(
    result: SimulationResult,
    *,
    bound: np.ndarray,
    T: float,
    diverged: bool = False,
    note: str = "",
) -> Verdict:
    """The verdict of a logged run (module doc).

    Args:
        result: The run; its limits are the ones in ``result.meta`` (the plant's URDF).
        bound: The error bound set, (N, nv) or (nv,) [rad or m].
        T: Prescribed time [s]: with no sample at t >= T the bound is not evaluated.
        diverged: The run diverged.
        note: Said of the bound (e.g. how far the controller relaxed it).
    """
    nv = result.v.shape[1]
    meta, names = result.meta, result.joint_names
    units = [result.units(j) for j in range(nv)]

    def limits(key: str, default: float) -> np.ndarray:
        return np.asarray(meta.get(key, [default] * nv), dtype=float)

    lo, hi = limits("position_lower", -np.inf), limits("position_upper", np.inf)
    vmax, emax = limits("velocity_limit", np.inf), limits("effort_limit", np.inf)
    e = np.abs(result.error)
    eta = np.broadcast_to(np.asarray(bound, dtype=float), e.shape)
    reached = bool(len(result)) and float(result.t[-1]) >= T
    why = (
        ""
        if reached
        else f"the run ends at t = {float(result.t[-1]) if len(result) else 0.0:.3g} s, before T = {T:.3g} s"
    )
    pu = [u[0] for u in units]  # the bound's worst joint: the least margin, eta - |e1|
    bound_p = _promise("bound", e, eta, e >= eta, names, pu, not reached, score=e - eta)
    if note:
        bound_p = _with_note(bound_p, note)
    if why:
        bound_p = _with_note(bound_p, why)
    pos = result.joint_pos
    past_hi, past_lo = pos - hi, lo - pos
    over = np.maximum(past_hi, past_lo)
    limit = np.where(past_hi >= past_lo, hi, lo)
    position = _promise(
        "position_limits", pos, limit, (pos < lo) | (pos > hi), names, pu, score=over
    )
    speed = np.abs(result.v)
    if position.joint is not None:
        j = names.index(position.joint)
        side = "upper" if position.limit == hi[j] and np.isfinite(hi[j]) else "lower"
        position = replace(position, side=side)
    velocity = _promise("velocity_limits", speed, vmax, speed > vmax, names, [u[1] for u in units])
    tau = np.abs(result.tau)
    effort = _promise(
        "effort_limits", tau, emax, tau > emax * (1 + 1e-9) + 1e-12, names, [u[2] for u in units]
    )
    sat = np.asarray(result.saturated, dtype=bool)
    n_sat = int(np.any(sat, axis=1).sum()) if sat.size else 0
    effort = _with_note(effort, _saturation_note(result, sat, n_sat, emax, names, units))
    return Verdict(
        promises=(bound_p, position, velocity, effort),
        diverged=bool(diverged),
        saturated_samples=n_sat,
        unevaluated=why if bound_p.status == NOT_EVALUATED else "",
    )


def _promise(key, value, limit, bad, names, units, not_evaluated=False, *, score=None) -> Promise:
    """A promise from per-sample values, limits and where they broke it (N, nv);
    the worst joint is the one with the largest ``score`` (default value / limit)."""
    limit = np.broadcast_to(limit, value.shape)
    n = int(np.any(bad, axis=1).sum()) if bad.size else 0
    if score is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where(np.isfinite(limit), value / limit, -np.inf)
    score = np.where(np.isnan(score), -np.inf, score)
    status = VIOLATED if n else (NOT_EVALUATED if not_evaluated else HELD)
    if not score.size or not np.isfinite(score).any():
        return Promise(
            key=key, status=status, samples=n, joint=None, value=None, limit=None, unit=""
        )
    k, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return Promise(
        key=key,
        status=status,
        samples=n,
        joint=names[j],
        value=float(value[k, j]),
        limit=float(limit[k, j]),
        unit=units[j],
    )


def _with_note(p: Promise, note: str) -> Promise:
    if not note:
        return p
    return replace(p, note=f"{p.note}; {note}" if p.note else note)


def _saturation_note(result, sat, n_sat, emax, names, units) -> str:
    """What the applied torque does not show: the command clipped at the limit."""
    if not n_sat:
        return "the command was never clipped"
    cmd = np.abs(result.tau_cmd)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.where(sat & np.isfinite(emax), cmd / emax, -np.inf)
    k, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return (
        f"the command was clipped at the limit in {n_sat} samples, most on "
        f"{names[j]}: {cmd[k, j]:.3g} {units[j][2]} asked vs {emax[j]:.3g} {units[j][2]}"
    )
