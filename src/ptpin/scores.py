"""The metric schema and the one scorer every backend uses.

:data:`SCHEMA` is the table of every per-run metric: its name (the key in
``metrics.json``, in :class:`~ptpin.batch.BatchResult`, in sweep and
``compare`` CSV rows), unit, meaning, whether it is per joint, how a row
reduces it over the joints, and where it can be computed. The definitions
follow the evaluation protocol (``/work/shared/spec/evaluation.md``).

:class:`Scorer` is a streaming accumulator: it takes the samples of a run
as they come (a chunk of K samples at a time, each of shape (n,) for one run
or (B, n) for a batch), keeps O(B n) running values and yields the metrics
at the end. :func:`score_result` scores a logged
:class:`~ptpin.result.SimulationResult` with it (plus what needs the whole
log: the high-frequency torque share, the start transient's effort
(:func:`start_effort`) and the controller diagnostics), so a
single run, a numpy batch and the compiled batch give the same numbers for
the same samples.

"After T" means samples with t >= T, "before T" those with t < T (the start
transient); with no such sample those metrics are ``nan``, never 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "EVALUATION_METRICS",
    "HF_CUTOFF",
    "METRIC_NAMES",
    "ONE_MRAD",
    "SCHEMA",
    "Metric",
    "Scorer",
    "hf_torque_share",
    "metric",
    "row",
    "score_result",
    "start_effort",
]

#: Cut-off of the high-frequency torque share [Hz].
HF_CUTOFF = 50.0
#: The bound of ``time_to_1mrad`` [rad].
ONE_MRAD = 1e-3


@dataclass(frozen=True, kw_only=True)
class Metric:
    """One entry of the metric schema.

    Attributes:
        name: Key in every output.
        unit: Unit of the value (joint units: rad or m, N·m or N).
        meaning: What is measured.
        per_joint: One value per joint (else one per run).
        row: How a row reduces the joints: ``"max"`` (the worst joint),
            ``"sum"`` or ``"value"`` (already one per run).
        streaming: Computed by the streaming :class:`Scorer` (batches);
            otherwise it needs the full log and is ``nan`` in batch results.
        compiled: Computed by the compiled batch (:func:`ptpin.fast.simulate_batch`);
            otherwise ``nan`` there.
    """

    name: str
    unit: str
    meaning: str
    per_joint: bool
    row: str
    streaming: bool = True
    compiled: bool = True


SCHEMA: tuple[Metric, ...] = (
    Metric(
        name="rms_e1_after_T",
        unit="rad",
        meaning="root mean square of the tracking error e1 over the samples with t >= T",
        per_joint=True,
        row="max",
    ),
    Metric(
        name="max_abs_e1_after_T",
        unit="rad",
        meaning="max |e1| over the samples with t >= T",
        per_joint=True,
        row="max",
    ),
    Metric(
        name="time_to_enter_final_bound",
        unit="s",
        meaning="first time after which |e1| < eta_T for the rest of the run "
        "(0 if never outside, inf if outside at the end)",
        per_joint=True,
        row="max",
        compiled=False,
    ),
    Metric(
        name="time_to_1mrad",
        unit="s",
        meaning="first time after which |e1| < 1 mrad for the rest of the run (same rule)",
        per_joint=True,
        row="max",
        compiled=False,
    ),
    Metric(
        name="max_abs_tau",
        unit="N·m",
        meaning="peak |tau| of the applied torque",
        per_joint=True,
        row="max",
    ),
    Metric(
        name="max_abs_tau_before_T",
        unit="N·m",
        meaning="peak |tau| of the applied torque over the samples with t < T (the start "
        "transient); nan with no such sample",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
    Metric(
        name="saturated_fraction_before_T",
        unit="1",
        meaning="fraction of the samples with t < T in which the command was clipped at the "
        "effort limit (whether the start transient's peak is the limit); nan with no such "
        "sample",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
    Metric(
        name="torque_total_variation",
        unit="N·m",
        meaning="sum over samples of |tau_k+1 - tau_k| of the applied torque",
        per_joint=True,
        row="sum",
        compiled=False,
    ),
    Metric(
        name="hf_torque_share",
        unit="1",
        meaning=f"share of the power of tau - mean(tau) after T above {HF_CUTOFF:g} Hz (FFT); "
        "nan when the log's Nyquist frequency is below the cut-off",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
    Metric(
        name="saturated_fraction",
        unit="1",
        meaning="fraction of the samples in which the command was clipped at the effort limit",
        per_joint=True,
        row="max",
    ),
    Metric(
        name="saturated_any_fraction",
        unit="1",
        meaning="fraction of the samples in which some joint's command was clipped at the "
        "effort limit (the protocol's saturated fraction)",
        per_joint=False,
        row="value",
        compiled=False,
    ),
    Metric(
        name="bound_violations",
        unit="samples",
        meaning="samples in which some joint has |e1| >= eta(t) (needs the bound)",
        per_joint=False,
        row="value",
    ),
    Metric(
        name="position_limit_violations",
        unit="samples",
        meaning="samples in which some joint is outside its URDF position limits",
        per_joint=False,
        row="value",
    ),
    Metric(
        name="velocity_limit_violations",
        unit="samples",
        meaning="samples in which some joint's |v| exceeds its URDF velocity limit",
        per_joint=False,
        row="value",
        compiled=False,
    ),
    Metric(
        name="diverged",
        unit="bool",
        meaning="the state became non-finite or ran away (the run stopped there)",
        per_joint=False,
        row="value",
    ),
    Metric(
        name="diverged_at",
        unit="s",
        meaning="time of divergence, nan if the run did not diverge",
        per_joint=False,
        row="value",
    ),
    Metric(
        name="stop_contacts",
        unit="samples",
        meaning="samples in which some joint presses against a hard stop "
        "(ptpin.joint_stops; 0 when the run did not model stops)",
        per_joint=False,
        row="value",
        compiled=False,
    ),
    Metric(
        name="max_abs_xi1",
        unit="1",
        meaning="max |xi1| = |e1| / eta (prescribed-time controllers; nan otherwise)",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
    Metric(
        name="max_abs_xi2",
        unit="rad/s",
        meaning="max |xi2| = |x2 - alpha1| (prescribed-time controllers; nan otherwise)",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
    Metric(
        name="max_abs_phi3_after_T",
        unit="rad/s²",
        meaning="max |x3 - z3| after T, the observer's disturbance-estimate error "
        "(controllers that log u, z2, z3, phi1; nan otherwise)",
        per_joint=True,
        row="max",
        streaming=False,
        compiled=False,
    ),
)

#: Every metric name, in schema order.
METRIC_NAMES: tuple[str, ...] = tuple(m.name for m in SCHEMA)
#: The metrics of the evaluation protocol (the schema without the
#: prescribed-time controller's diagnostics): the columns of sweep and compare rows.
EVALUATION_METRICS: tuple[str, ...] = METRIC_NAMES[: METRIC_NAMES.index("diverged_at") + 1]
_BY_NAME = {m.name: m for m in SCHEMA}


def metric(name: str) -> Metric:
    """The schema entry of ``name``.

    Raises:
        UnknownNameError: Not a metric; the message lists the valid names.
    """
    from .errors import UnknownNameError

    try:
        return _BY_NAME[name]
    except KeyError:
        raise UnknownNameError("metric", name, METRIC_NAMES) from None


class Scorer:
    """Streaming accumulator of the schema's streaming metrics.

    Args:
        shape: Shape of one sample: (n,) for one run, (B, n) for a batch.
        T: Start of the "after T" metrics [s].
        position_limits: (lower, upper) per joint [rad] (inf where none).
        velocity_limit: Per joint [rad/s] (inf where none).
        final_bound: eta_T per joint, shape (n,) or ``shape``, for
            ``time_to_enter_final_bound``; ``None`` leaves it ``nan``.

    Memory is O(B n) whatever the run's length. Feed samples with
    :meth:`update`, read the metrics with :meth:`values`.
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        *,
        T: float,
        position_limits: tuple[np.ndarray, np.ndarray],
        velocity_limit: np.ndarray,
        final_bound: np.ndarray | float | None = None,
    ) -> None:
        self.shape = tuple(shape)
        self.T = float(T)
        self.lower = np.asarray(position_limits[0], dtype=float)
        self.upper = np.asarray(position_limits[1], dtype=float)
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        self.final_bound = (
            None if final_bound is None else np.broadcast_to(np.asarray(final_bound, float), shape)
        )
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        s, c = self.shape, self.shape[:-1]
        self.times: list[float] = []
        self.n_after = 0
        self.max_e, self.sum_e2 = np.zeros(s), np.zeros(s)
        # index of the last sample outside the bound, -1 if none (-> the entry times)
        self.out_final, self.out_mrad = np.full(s, -1, np.int64), np.full(s, -1, np.int64)
        self.max_tau, self.tv, self.sat = np.zeros(s), np.zeros(s), np.zeros(s)
        self.sat_any = np.zeros(c, dtype=np.int64)  # samples with some joint clipped
        self.prev_tau: np.ndarray | None = None
        self.bound = np.zeros(c, dtype=np.int64)
        self.has_bound = False
        self.position = np.zeros(c, dtype=np.int64)
        self.velocity = np.zeros(c, dtype=np.int64)
        self.contacts = np.zeros(c, dtype=np.int64)
        self._check_position = bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any())
        self._check_velocity = bool(np.isfinite(self.velocity_limit).any())

    @property
    def n_samples(self) -> int:
        """Samples seen so far."""
        return len(self.times)

    def update(
        self,
        t: float | np.ndarray,
        e: np.ndarray,
        tau: np.ndarray,
        *,
        theta: np.ndarray,
        v: np.ndarray,
        saturated: np.ndarray,
        eta: np.ndarray | None = None,
        alive: np.ndarray | None = None,
        contact: np.ndarray | None = None,
    ) -> None:
        """Add one sample (``t`` a scalar, the others of shape ``shape``) or K
        samples (``t`` of shape (K,), the others (K, *shape)).

        Args:
            t: Sample times [s].
            e: Tracking error e1 [rad].
            tau: Applied torque [N·m].
            theta: Joint positions [rad].
            v: Joint velocities [rad/s].
            saturated: Where the command was clipped (bool).
            eta: The bound eta(t) [rad] the error is checked against, or ``None``.
            alive: Per run, bool of shape ``shape[:-1]``: ``False`` items are
                no longer scored (a diverged batch item).
            contact: Where a joint pressed against a hard stop (bool), or
                ``None`` (no stops modelled).
        """
        live = None if alive is None or alive.all() else alive
        if contact is not None and contact.any():
            hit = np.any(contact, axis=-1) if live is None else np.any(contact, axis=-1) & live
            self.contacts += hit.sum(axis=0) if np.ndim(t) else hit
        if np.ndim(t) == 0:
            self._one(float(t), e, tau, theta, v, saturated, eta, live)
        else:
            self._many(np.asarray(t, dtype=float), e, tau, theta, v, saturated, eta, live)

    def _one(self, t, e, tau, theta, v, saturated, eta, live) -> None:
        """One sample (the per-step path of a batch: a few ufuncs on (B, n)).

        The last ``tau`` is kept by reference (for the total variation): pass
        a fresh array each time.
        """
        k = len(self.times)
        abs_e = np.abs(e)
        if t >= self.T:
            np.maximum(self.max_e, abs_e, out=self.max_e)
            self.sum_e2 += e * e
            self.n_after += 1
        if self.final_bound is not None:
            np.copyto(self.out_final, k, where=abs_e >= self.final_bound)
        np.copyto(self.out_mrad, k, where=abs_e >= ONE_MRAD)
        abs_tau = np.abs(tau)
        jump = None if self.prev_tau is None else np.abs(tau - self.prev_tau)
        if live is not None:  # np.where, not a product: a diverged item's NaN must not leak
            keep = live[..., None]
            abs_tau, saturated = np.where(keep, abs_tau, 0.0), saturated & keep
            jump = None if jump is None else np.where(keep, jump, 0.0)
        np.maximum(self.max_tau, abs_tau, out=self.max_tau)
        if jump is not None:
            self.tv += jump
        self.sat += saturated
        self.sat_any += np.any(saturated, axis=-1)
        self.prev_tau = tau
        if eta is not None:
            self.has_bound = True
            self.bound += _hits(abs_e >= eta, live)
        if self._check_position and not _inside(theta, self.lower, self.upper):
            self.position += _hits((theta < self.lower) | (theta > self.upper), live)
        if self._check_velocity and not _inside(v, -self.velocity_limit, self.velocity_limit):
            self.velocity += _hits(np.abs(v) > self.velocity_limit, live)
        self.times.append(t)

    def _many(self, t, e, tau, theta, v, saturated, eta, live) -> None:
        """K samples at once (a whole log)."""
        k0, abs_e = len(self.times), np.abs(e)
        after = t >= self.T
        if after.any():
            np.maximum(self.max_e, abs_e[after].max(axis=0), out=self.max_e)
            self.sum_e2 += np.square(e[after]).sum(axis=0)
            self.n_after += int(after.sum())
        if self.final_bound is not None:
            _last_outside(self.out_final, k0, abs_e >= self.final_bound)
        _last_outside(self.out_mrad, k0, abs_e >= ONE_MRAD)
        prev = tau[:1] if self.prev_tau is None else self.prev_tau[None]
        jumps = np.abs(np.diff(np.concatenate([prev, tau]), axis=0))
        abs_tau = np.abs(tau)
        if live is not None:
            keep = live[..., None]
            abs_tau, jumps, saturated = (
                np.where(keep, abs_tau, 0.0),
                np.where(keep, jumps, 0.0),
                saturated & keep,
            )
        np.maximum(self.max_tau, abs_tau.max(axis=0), out=self.max_tau)
        self.tv += jumps.sum(axis=0)
        self.sat += saturated.sum(axis=0)
        self.sat_any += np.any(saturated, axis=-1).sum(axis=0)
        self.prev_tau = np.array(tau[-1], dtype=float)
        self._counts(abs_e, theta, v, eta, live)
        self.times.extend(t.tolist())

    def _counts(self, abs_e, theta, v, eta, live) -> None:
        """Samples (leading axis) with some joint out of the bound or the limits."""

        def count(bad: np.ndarray) -> np.ndarray:
            hit = np.any(bad, axis=-1)
            return np.sum(hit if live is None else hit & live, axis=0)

        if eta is not None:
            self.has_bound = True
            self.bound += count(abs_e >= eta)
        if self._check_position:
            self.position += count((theta < self.lower) | (theta > self.upper))
        if self._check_velocity:
            self.velocity += count(np.abs(v) > self.velocity_limit)

    def _entry_times(self, last_out: np.ndarray) -> np.ndarray:
        """First sample time after the last one outside (0 if none was, inf if the last was)."""
        times = np.append(np.asarray(self.times, dtype=float), np.inf)
        return np.where(last_out < 0, 0.0, times[last_out + 1])

    def values(self, diverged_at: np.ndarray | float | None = None) -> dict[str, np.ndarray]:
        """The streaming metrics of the schema (the others ``nan``), as arrays of
        shape ``shape`` (per joint) or ``shape[:-1]`` (per run).

        Args:
            diverged_at: Per run, the time of divergence [s] (``nan`` where none):
                the error metrics of a diverged run are ``nan``.
        """
        s, c = self.shape, self.shape[:-1]
        dead = np.zeros(c, dtype=bool)
        if diverged_at is not None:
            dead = np.isfinite(np.broadcast_to(np.asarray(diverged_at, dtype=float), c))
        n_after = self.n_after
        out = _blank(s, c)
        out["rms_e1_after_T"] = np.sqrt(self.sum_e2 / n_after) if n_after else np.full(s, np.nan)
        out["max_abs_e1_after_T"] = self.max_e.copy() if n_after else np.full(s, np.nan)
        if self.final_bound is not None:
            out["time_to_enter_final_bound"] = self._entry_times(self.out_final)
        out["time_to_1mrad"] = self._entry_times(self.out_mrad)
        out["max_abs_tau"] = self.max_tau.copy()
        out["torque_total_variation"] = self.tv.copy()
        out["saturated_fraction"] = self.sat / self.n_samples if self.n_samples else np.zeros(s)
        out["saturated_any_fraction"] = (
            self.sat_any / self.n_samples if self.n_samples else np.zeros(c)
        )
        if self.has_bound:
            out["bound_violations"] = self.bound.copy()
        out["position_limit_violations"] = self.position.copy()
        out["velocity_limit_violations"] = self.velocity.copy()
        out["stop_contacts"] = self.contacts.copy()
        return finish(out, diverged_at=diverged_at, dead=dead)


def finish(
    out: dict[str, np.ndarray], *, diverged_at: Any, dead: np.ndarray
) -> dict[str, np.ndarray]:
    """Set the divergence fields and blank the error metrics of diverged runs."""
    c = dead.shape
    out["diverged"] = dead.copy() if c else np.asarray(bool(dead))
    out["diverged_at"] = (
        np.full(c, np.nan)
        if diverged_at is None
        else np.array(np.broadcast_to(np.asarray(diverged_at, dtype=float), c))
    )
    if dead.any():
        for name in _ERROR_METRICS:
            out[name] = np.where(dead[..., None], np.nan, out[name])
    return out


#: Metrics that say nothing once a run has diverged.
_ERROR_METRICS = (
    "rms_e1_after_T",
    "max_abs_e1_after_T",
    "time_to_enter_final_bound",
    "time_to_1mrad",
)


def _blank(s: tuple[int, ...], c: tuple[int, ...]) -> dict[str, np.ndarray]:
    return {m.name: np.full(s if m.per_joint else c, np.nan) for m in SCHEMA}


def _inside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Every sample's every joint within [lo, hi] (two reductions: the usual case)."""
    flat = x.reshape(-1, x.shape[-1])
    return bool((flat.min(axis=0) >= lo).all() and (flat.max(axis=0) <= hi).all())


def _hits(bad: np.ndarray, live: np.ndarray | None) -> np.ndarray:
    """Per run (the sample's leading axes), whether some joint is ``bad`` (0/1)."""
    hit = np.any(bad, axis=-1)
    return hit if live is None else hit & live


def _last_outside(last: np.ndarray, k0: int, outside: np.ndarray) -> None:
    """Update (in place) the index of the last outside sample from a chunk starting at k0."""
    any_out = outside.any(axis=0)
    if any_out.any():
        k = outside.shape[0]
        np.copyto(last, k0 + k - 1 - np.argmax(outside[::-1], axis=0), where=any_out)


def hf_torque_share(t: np.ndarray, tau: np.ndarray, T: float) -> np.ndarray:
    """Per joint, the share of the power of tau - mean(tau) over t >= T above
    :data:`HF_CUTOFF` (FFT of the uniformly sampled log).

    ``nan`` with fewer than 4 samples after T or a Nyquist frequency below
    the cut-off; 0 for a constant torque.
    """
    sel = t >= T
    n = tau.shape[1]
    if sel.sum() < 4:
        return np.full(n, np.nan)
    ts, x = t[sel], tau[sel]
    step = float(np.median(np.diff(ts)))
    if not step > 0 or 0.5 / step <= HF_CUTOFF:
        return np.full(n, np.nan)
    power = np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0)) ** 2
    freq = np.fft.rfftfreq(x.shape[0], d=step)
    total = power.sum(axis=0)
    high = power[freq > HF_CUTOFF].sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, high / np.where(total > 0, total, 1.0), 0.0)


def start_effort(
    t: np.ndarray, tau: np.ndarray, saturated: np.ndarray, T: float
) -> dict[str, np.ndarray]:
    """Per joint, the start transient's effort: ``max_abs_tau_before_T``, the peak |tau|
    [N·m] over the samples with t < T, and ``saturated_fraction_before_T``, the share of
    those samples in which the command was clipped; ``nan`` with no sample before T.

    Args:
        t: Sample times [s], (N,).
        tau: Applied torque [N·m], (N, n).
        saturated: Where the command was clipped, (N, n).
        T: End of the start transient [s].
    """
    before = np.asarray(t, dtype=float) < T
    n = np.shape(tau)[1]
    if not before.any():
        return {"max_abs_tau_before_T": np.full(n, np.nan),
                "saturated_fraction_before_T": np.full(n, np.nan)}  # fmt: skip
    return {
        "max_abs_tau_before_T": np.max(np.abs(np.asarray(tau, dtype=float)[before]), axis=0),
        "saturated_fraction_before_T": np.mean(np.asarray(saturated, dtype=bool)[before], axis=0),
    }


def score_result(
    result: Any,
    T: float,
    *,
    final_bound: np.ndarray | float | None = None,
    eta: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Every metric of the schema for one logged run (a :class:`~ptpin.result.SimulationResult`).

    Args:
        result: The run.
        T: Start of the "after T" metrics [s].
        final_bound: eta_T for ``time_to_enter_final_bound`` (``None``: ``nan``).
        eta: The bound per sample, (N, nv) or (nv,); default the controller's
            logged ``eta`` if there is one (else ``bound_violations`` is ``nan``).
    """
    meta = result.meta
    nv = result.v.shape[1]
    lo = np.asarray(meta.get("position_lower", [-np.inf] * nv), dtype=float)
    hi = np.asarray(meta.get("position_upper", [np.inf] * nv), dtype=float)
    vmax = np.asarray(meta.get("velocity_limit", [np.inf] * nv), dtype=float)
    scorer = Scorer(
        (nv,), T=T, position_limits=(lo, hi), velocity_limit=vmax, final_bound=final_bound
    )
    if eta is None:
        eta = result.internals.get("eta")
    if len(result):
        bound = None if eta is None else np.broadcast_to(eta, result.error.shape)
        scorer.update(
            result.t,
            result.error,
            result.tau,
            theta=result.joint_pos,
            v=result.v,
            saturated=result.saturated,
            eta=bound,
            contact=result.stop_contact,
        )
    out = scorer.values()
    out["hf_torque_share"] = hf_torque_share(result.t, result.tau, T)
    out.update(start_effort(result.t, result.tau, result.saturated, T))
    out.update(_diagnostics(result, T))
    return out


def _diagnostics(result: Any, T: float) -> dict[str, np.ndarray]:
    """The controller diagnostics of the schema, from the logged internals."""
    ints: Mapping[str, np.ndarray] = result.internals
    nv = result.v.shape[1]
    out = {}
    if "xi1" in ints and len(result):
        out["max_abs_xi1"] = np.max(np.abs(ints["xi1"]), axis=0)
        out["max_abs_xi2"] = np.max(np.abs(ints["xi2"]), axis=0)
    if {"u", "z2", "z3", "phi1"} <= ints.keys():
        from .metrics import observer_errors

        sel = result.t >= T
        _, _, phi3 = observer_errors(result)
        out["max_abs_phi3_after_T"] = (
            np.max(np.abs(phi3[sel]), axis=0) if sel.any() else np.full(nv, np.nan)
        )
    return out


def row(values: Mapping[str, Any], names: tuple[str, ...] = METRIC_NAMES) -> dict[str, Any]:
    """One plain row per run: each metric reduced over the joints as the schema says.

    ``values`` holds one run's metrics (per-joint sequences or scalars; a
    missing or ``None`` value gives ``nan``).
    """
    out: dict[str, Any] = {}
    for name in names:
        m = _BY_NAME[name]
        val = values.get(name)
        if val is None:
            out[name] = float("nan") if name != "diverged" else False
            continue
        arr = np.asarray(val, dtype=float)
        if m.per_joint:
            out[name] = (
                float(np.sum(arr) if m.row == "sum" else np.max(arr)) if arr.size else float("nan")
            )
        elif name == "diverged":
            out[name] = bool(arr)
        elif m.unit == "samples" and np.isfinite(arr):
            out[name] = int(arr)
        else:
            out[name] = float(arr)
    return out
