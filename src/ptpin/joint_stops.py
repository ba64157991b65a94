"""Hard joint stops: the URDF position limits as stiff, damped, one-sided springs.

Model. Joint i with limits [lo_i, hi_i] (revolute or prismatic; continuous
joints and joints without limits have no stop) has penetration
p_i = q_i - hi_i at its upper stop (p_i = lo_i - q_i at the lower one); the
stop pushes it back with a spring-damper that only pushes, evaluated at the
end of the physics step h (linearly implicit, like the joint friction):

    tau_s,i = -s_i max(0, k_i (p_i + h s_i v_i) + c_i s_i v_i) - (h c_i + h² k_i) q''_i

with s_i = +1 at the upper stop and -1 at the lower one. The stop acts when
the joint is in contact (p_i > 0) or would enter within the step
(p_i + h s_i v_i > 0: a speculative contact, so that a fast joint is caught
at the stop instead of a step beyond it), and only while it pushes, so it
releases cleanly and never holds a joint at a distance at rest. The last
term, implicit in q'', goes into the joint's armature for that step (ABA
then solves (M + diag(h c + h² k)) q'' = ...). The torque enters the plant's
right-hand side beside the joint friction (:mod:`ptpin.plant`); both
integrators (semi-implicit Euler and RK4) see the same implicit stop.

Parameters, derived from the joint's inertia and the physics step h:

- stiffness k_i = I_i omega², damping c_i = 2 zeta I_i omega, with I_i the
  diagonal of M(q0) plus the armature [kg·m² or kg], omega = W / h with
  W = ``StopParams.omega_h`` = 2 (2000 rad/s at h = 1 ms) and zeta = 1
  (critically damped: a contact dissipates energy and does not bounce).
- Stability: implicit, the stop is stable for any W (a contact on a joint of
  inertia I multiplies its speed into the stop by 1 / (1 + W)² per step).
- Penetration (semi-implicit Euler, the default): a single joint of
  inertia I arriving at speed v under a steady torque tau ends at most
  h v / (1 + W)² + tau / k inside the stop (coupling through M(q) changes
  the inertia the stop sees; the Panda below stays well inside the bound) (:meth:`JointStops.max_penetration`). :attr:`JointStops.stated_penetration`
  is that bound at ``design_speed`` = 50 rad/s (or m/s) and the effort limit
  (100 N·m where the URDF gives none): 5.6-6.0 mrad on a Panda at 1 ms, where a
  passive run reaches 43 rad/s on the wrist and penetrates 1.8 mrad at most
  (tests/test_joint_stops.py). RK4 detects contacts at its stages, which
  can be up to half a step late: measured up to 0.3 h v.

Contacts (stop force non-zero) are logged per sample and joint
(``SimulationResult.stop_contact``) and counted by
:func:`ptpin.metrics.stop_contacts`. Batches (:mod:`ptpin.batch`) model
the same stops, item by item (an item in contact gets its own ABA for the
step); the compiled loops (:mod:`ptpin.fast`) do not model stops.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError

__all__ = ["CLEAR_SPEED", "JointStops", "StopParams"]

#: Joint speed [rad/s or m/s] below which :meth:`JointStops.clear` decides from
#: fixed margins (dt times this speed inside each limit) alone.
CLEAR_SPEED = 50.0


@dataclass(frozen=True, kw_only=True)
class StopParams:
    """How stiff and how damped the stops are.

    Attributes:
        omega_h: Stop natural frequency times the physics step, W = omega h, in (0, 100].
        damping_ratio: zeta of the spring-damper, in (0, 10] (1 is critical).
        design_speed: Impact speed [rad/s or m/s] at which the stated
            penetration is computed, > 0.
    """

    omega_h: float = 2.0
    damping_ratio: float = 1.0
    design_speed: float = 50.0

    def __post_init__(self) -> None:
        for name, value, hi in (
            ("omega_h", self.omega_h, 100.0),
            ("damping_ratio", self.damping_ratio, 10.0),
            ("design_speed", self.design_speed, math.inf),
        ):
            if not (math.isfinite(value) and 0.0 < value <= hi):
                raise ConfigurationError(f"{name} must be in (0, {hi:g}], got {value}")


@dataclass(frozen=True, kw_only=True)
class JointStops:
    """The stops of a robot for one physics step.

    Build with :meth:`for_robot`. Arrays are per velocity coordinate [nv];
    joints without a stop have k = c = 0. The instance is validated and its
    derived quantities (normalised ranges, shared zero results) are computed
    once, at construction.

    Attributes:
        lower: Lower limits [rad or m] (-inf: none).
        upper: Upper limits [rad or m] (+inf: none).
        stiffness: k per joint [N·m/rad or N/m].
        damping: c per joint [N·m·s/rad or N·s/m].
        omega: Natural frequency per joint [rad/s] (0 where no stop).
        q_index: Configuration index of each stopped joint.
        v_index: Velocity index of each stopped joint.
        dt: The physics step h the stops are built for [s].
        stated_penetration: Penetration bound at the design speed and the
            effort limit [rad or m] (0 where no stop).

    Raises:
        ConfigurationError: Arrays of different lengths, a stopped joint
            without a finite range (lower < upper) or a positive stiffness,
            indices out of range, negative damping, or a bad ``dt``.
    """

    lower: np.ndarray
    upper: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    omega: np.ndarray
    q_index: np.ndarray
    v_index: np.ndarray
    dt: float
    stated_penetration: np.ndarray = field(repr=False)
    _centre: np.ndarray = field(init=False, repr=False, compare=False)
    _inv_half: np.ndarray = field(init=False, repr=False, compare=False)
    _q_take: slice | np.ndarray = field(init=False, repr=False, compare=False)
    _inv_half_max: float = field(init=False, repr=False, compare=False)
    _inner: list[float] = field(init=False, repr=False, compare=False)
    _zero: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _validate(self)
        j = self.v_index
        lo, hi = self.lower[j], self.upper[j]
        inv_half = 2.0 / (hi - lo)
        derived = {
            "_centre": 0.5 * (lo + hi),
            "_inv_half": inv_half,  # u = (q - centre) inv_half is in (-1, 1) inside the range
            "_inv_half_max": float(inv_half.max()) if j.size else 0.0,
            # half ranges less the most a joint below CLEAR_SPEED moves in a step dt
            "_inner": np.maximum(1.0 / inv_half - self.dt * CLEAR_SPEED, 0.0).tolist(),
            "_q_take": _as_slice(self.q_index),
            "_zero": _read_only_zeros((self.lower.size,)),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @classmethod
    def for_robot(cls, robot: object, dt: float, params: StopParams | None = None) -> JointStops:
        """The stops of ``robot`` (a :class:`~ptpin.robot.Robot`) for a physics step ``dt`` [s]."""
        params = params or StopParams()
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be a finite number > 0 [s], got {dt}")
        model = robot.model  # type: ignore[attr-defined]
        lo, hi = robot.position_limits  # type: ignore[attr-defined]
        q_idx, v_idx = _stopped_joints(model, lo, hi)
        M = pin.crba(model, model.createData(), robot.q0)  # type: ignore[attr-defined]
        inertia = np.diag(M) + np.asarray(model.armature, dtype=float)
        omega = np.zeros(model.nv)
        omega[v_idx] = params.omega_h / dt
        k = inertia * omega**2
        stopped = np.isin(np.arange(model.nv), v_idx)
        elim = np.where(np.isfinite(robot.effort_limit), robot.effort_limit, 100.0)  # type: ignore[attr-defined]
        return cls(
            lower=np.where(stopped, lo, -np.inf),
            upper=np.where(stopped, hi, np.inf),
            stiffness=k,
            damping=2.0 * params.damping_ratio * inertia * omega,
            omega=omega,
            q_index=q_idx,
            v_index=v_idx,
            dt=float(dt),
            stated_penetration=_penetration_bound(
                float(dt), omega, k, v_idx, params.design_speed, elim
            ),
        )

    @property
    def active(self) -> bool:
        """Whether any joint has a stop."""
        return self.v_index.size > 0

    def penetration(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, s) for the stopped joints: penetration [rad or m] (> 0 in
        contact) and the side (+1 upper, -1 lower); ``q`` of shape (nq,) or (B, nq)."""
        x = q[..., self.q_index]
        j = self.v_index
        above = x - self.upper[j]
        below = self.lower[j] - x
        upper_side = above >= below
        return np.where(upper_side, above, below), np.where(upper_side, 1.0, -1.0)

    def clear(self, q: np.ndarray, v: np.ndarray, h: float = 0.0) -> bool:
        """Whether no stop can act in a step of ``h`` [s] from one state (q, v): a
        conservative test, cheap far from the limits (``False`` means
        :meth:`torque_and_slope` has to look). For ``h`` up to :attr:`dt`: |v| below
        ``CLEAR_SPEED`` and every stopped joint farther than ``dt * CLEAR_SPEED``
        from its limits (so that it cannot reach one within the step); a NaN is
        never clear."""
        if not self.active:
            return True
        if h > self.dt:  # a longer step than the margins are made for
            u = q[self._q_take] - self._centre
            u *= self._inv_half  # the stopped joints, in (-1, 1) inside their ranges
            reach = h * self._inv_half_max * math.sqrt(v.dot(v))  # >= h |v_j| / half range_j
            return max(map(abs, u.tolist())) + reach < 1.0 - 1e-9
        offset = (q[self._q_take] - self._centre).tolist()
        return v.dot(v) < CLEAR_SPEED**2 and all(map(operator.lt, map(abs, offset), self._inner))

    def slack(self, q: np.ndarray) -> float:
        """How far [rad or m] every stopped joint of one configuration ``q`` (nq,) is
        inside the fixed margins of :meth:`clear`: min over the stopped joints of
        (half range - ``dt * CLEAR_SPEED``) - |q_j - centre_j|; ``inf`` without stops,
        NaN for a NaN joint. For ``h`` up to :attr:`dt`, ``clear(q, v, h)`` is
        ``slack(q) > 0 and |v| < CLEAR_SPEED``; a joint that moves by at most d
        lowers it by at most d (what :class:`ptpin.integrators.SemiImplicitEuler`
        uses to skip the test along a run)."""
        if not self.active:
            return math.inf
        offset = np.abs(q[self._q_take] - self._centre)
        return float(np.min(np.subtract(self._inner, offset)))

    def torque_and_slope(
        self, q: np.ndarray, v: np.ndarray, h: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau_s, extra armature, contact mask), each of the shape of ``v``.

        ``q`` and ``v`` are one state, (nq,) and (nv,), or a batch, (B, nq)
        and (B, nv) (every item is treated as it would be alone). With
        ``h > 0`` (the plant passes the physics step) the stop is evaluated
        at the end of the step: tau_s = -s (k (p + h s v) + c s v)
        - (h c + h² k) q'', the last term going into the armature. With
        ``h = 0`` it is explicit (-s (k p + c s v)) and the extra armature is 0.
        Far from every stop the three are zeros (for one state, shared
        read-only arrays).
        """
        if not self.active or self._clear(q, v, h):  # the common case: far from every stop
            return self._zero if v.shape == self._zero[0].shape else _read_only_zeros(v.shape)
        tau, extra = np.zeros(v.shape), np.zeros(v.shape)
        contact = np.zeros(v.shape, dtype=bool)
        p, s = self.penetration(q)
        j = self.v_index
        k, c, vs = self.stiffness[j], self.damping[j], s * v[..., j]
        push = k * (p + h * vs) + c * vs
        on = (np.maximum(p, p + h * vs) > 0.0) & (push > 0.0)
        tau[..., j] = np.where(on, -s * push, 0.0)
        extra[..., j] = np.where(on, h * c + h * h * k, 0.0)
        contact[..., j] = on
        return tau, extra, contact

    def _clear(self, q: np.ndarray, v: np.ndarray, h: float) -> bool:
        """No stopped joint is, or will be within the step, beyond a limit (exact
        up to rounding; one state or a batch)."""
        if q.ndim == 1:
            x, w = q[self._q_take], v[self.v_index]
        else:
            x, w = q[:, self._q_take], v[:, self.v_index]
        u = (x - self._centre) * self._inv_half  # in (-1, 1) inside the range
        uh = u + (h * self._inv_half) * w
        return bool(np.maximum(np.abs(u), np.abs(uh)).max() < 1.0)

    def max_penetration(self, speed: np.ndarray | float, torque: np.ndarray | float) -> np.ndarray:
        """Penetration bound h v / (1 + omega h)² + tau / k per joint [rad or m]
        (semi-implicit Euler) for an impact at ``speed`` v [rad/s or m/s] under a
        steady ``torque`` tau [N·m or N]."""
        return _penetration_bound(self.dt, self.omega, self.stiffness, self.v_index, speed, torque)

    def describe(self) -> dict[str, list[float]]:
        """Plain data for a result's metadata."""
        return {
            "stiffness": self.stiffness.tolist(),
            "damping": self.damping.tolist(),
            "stated_penetration": self.stated_penetration.tolist(),
        }


def _validate(stops: JointStops) -> None:
    """Refuse inconsistent stops (see :class:`JointStops`), arrays made float/int."""
    names = ("lower", "upper", "stiffness", "damping", "omega", "stated_penetration")
    arrays = {n: np.asarray(getattr(stops, n), dtype=float).reshape(-1) for n in names}
    nv = arrays["lower"].size
    sizes = {n: a.size for n, a in arrays.items()}
    if set(sizes.values()) != {nv}:
        raise ConfigurationError(f"JointStops arrays must all have nv values, got sizes {sizes}")
    idx = {n: np.asarray(getattr(stops, n)).reshape(-1) for n in ("q_index", "v_index")}
    for n, a in idx.items():
        if a.size and not np.issubdtype(a.dtype, np.integer):
            raise ConfigurationError(f"JointStops {n} must hold integers, got {a.tolist()}")
    if idx["q_index"].size != idx["v_index"].size:
        raise ConfigurationError(
            f"JointStops q_index and v_index must have one entry per stopped joint, got "
            f"{idx['q_index'].tolist()} and {idx['v_index'].tolist()}"
        )
    dt = float(stops.dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigurationError(f"JointStops dt must be a finite number > 0 [s], got {dt}")
    j = idx["v_index"].astype(int)
    _validate_stopped(arrays, j, idx["q_index"], nv)
    for n, a in arrays.items():
        object.__setattr__(stops, n, a)
    for n, a in idx.items():
        object.__setattr__(stops, n, a.astype(int))
    object.__setattr__(stops, "dt", dt)


def _validate_stopped(
    arrays: dict[str, np.ndarray], j: np.ndarray, jq: np.ndarray, nv: int
) -> None:
    """The stopped joints have a finite range, k > 0 and c >= 0; indices in range."""
    if j.size and (j.min() < 0 or j.max() >= nv or np.unique(j).size != j.size or jq.min() < 0):
        raise ConfigurationError(
            f"JointStops v_index must be distinct indices in [0, {nv}), q_index >= 0, "
            f"got v_index {j.tolist()}, q_index {jq.tolist()}"
        )
    lo, hi = arrays["lower"][j], arrays["upper"][j]
    if not (np.all(np.isfinite(lo) & np.isfinite(hi)) and np.all(lo < hi)):
        raise ConfigurationError(
            f"JointStops limits of the stopped joints must be finite with lower < upper, "
            f"got lower {lo.tolist()}, upper {hi.tolist()}"
        )
    k, c = arrays["stiffness"][j], arrays["damping"][j]
    if not (np.all(np.isfinite(k) & (k > 0)) and np.all(np.isfinite(c) & (c >= 0))):
        raise ConfigurationError(
            f"JointStops stiffness of the stopped joints must be finite and > 0, damping "
            f"finite and >= 0, got stiffness {k.tolist()}, damping {c.tolist()}"
        )


def _penetration_bound(
    dt: float,
    omega: np.ndarray,
    stiffness: np.ndarray,
    v_index: np.ndarray,
    speed: np.ndarray | float,
    torque: np.ndarray | float,
) -> np.ndarray:
    """h v / (1 + omega h)² + tau / k at the stopped joints, 0 elsewhere [rad or m]."""
    speed = np.broadcast_to(np.abs(np.asarray(speed, dtype=float)), omega.shape)
    torque = np.broadcast_to(np.abs(np.asarray(torque, dtype=float)), omega.shape)
    out = np.zeros(omega.shape)
    j = v_index
    w = omega[j] * dt
    out[j] = dt * speed[j] / (1.0 + w) ** 2 + torque[j] / stiffness[j]
    return out


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is a contiguous increasing run (a view, cheaper
    to take every step), else the index array itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def _read_only_zeros(shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero torque, zero armature, no contact of ``shape``, read-only."""
    zeros = (np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool))
    for a in zeros:
        a.flags.writeable = False
    return zeros


def _stopped_joints(
    model: pin.Model, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(q indices, v indices) of the 1-DOF joints with nq = nv = 1 and a finite range."""
    q_idx, v_idx = [], []
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        if j.nq == 1 and j.nv == 1 and np.isfinite(lo[j.idx_v]) and np.isfinite(hi[j.idx_v]):
            q_idx.append(j.idx_q)
            v_idx.append(j.idx_v)
    return np.array(q_idx, dtype=int), np.array(v_idx, dtype=int)
