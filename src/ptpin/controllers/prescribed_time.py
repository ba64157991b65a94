"""The paper's controller: prescribed-time, prescribed-performance,
barrier-constrained backstepping with a prescribed-time ESO.

Wang, Zheng, Zhang, "Prescribed-Time-Based Anti-Disturbance Tracking Control
of Manipulators Under Multiple Constraints", Actuators 2025, 14(3), 157.
Every law acts per joint, vectorised, each joint with its own parameters:

- scaling rate rho(t), (3)-(4): :mod:`ptpin.scaling`;
- bound eta(t), PTPPF (7): :mod:`ptpin.performance`;
- observer, PTESO (10) or a linear ESO: :mod:`ptpin.observer`;
- virtual control (16) and control law (22): :mod:`ptpin.backstepping`;
- derivative of alpha1 by the LTD (19): :mod:`ptpin.differentiator`.

The torque is tau = M(q) u plus, by ``compensation``, the terms the model
knows (see :class:`PrescribedTimeParams`).

Two variants (``PrescribedTimeParams.variant``):

- ``"paper"``: the laws above, unchanged (Section 4 is reproduced with it).
- ``"blend"``: the same backstepping structure made to deliver what a user
  sees. T governs the arrival: the controller tracks the reference blended
  from the measured start state, which reaches x_d at T for every joint
  (:mod:`ptpin.arrival`; why a blend rather than the rho(t) gains is argued
  there). The bandwidth is the user's: the gains come from it, not from the
  bound (:mod:`ptpin.tuning`, :meth:`PrescribedTimeController.linearised_gains`).
  The barrier keeps |x - x_r| < eta_T, so the bound on the error to x_d is
  eta_T + |delta(t)| (+ the saturation relaxation |zeta|, logged as
  ``eta_relaxation``). The rho(t) gains, the PTPPF and the LTD are not used
  (alpha1' is computed from the measured velocity); the default observer is a
  linear ESO at ``observer_ratio`` x bandwidth that starts faster, at the
  step's cap gain_step / h, and slows to it within ~10 / (observer_ratio x
  bandwidth) (:mod:`ptpin.observer`): started at the measured state, its one
  initial error is the unknown disturbance, which a slow observer leaves the
  feedback to cover (a transient that T cannot shorten). An observer asked for
  runs as itself: a PTESO (``observer=PTESOParams(...)``, e.g.
  :func:`~ptpin.observer.pteso_from_bandwidth`) with its W(t) schedule to
  t_F = T, capped at w_max, and its phase after t_F.

Before the first step the start is checked (:mod:`ptpin.feasibility`): the
velocity half of A2 (paper) always, everything :func:`ptpin.check_feasibility`
checks when the controller is given the ``reference``.

Discrete time. Internal states (observer, LTD) advance by explicit Euler with
the time elapsed between calls. The unbounded gains are capped: rho at
``rho_max`` and W at ``w_max``. With the default ``gain_step`` = kappa = 0.5
and control step h, the caps are the largest gains with h x (loop gain)
<= kappa, a quarter of explicit Euler's stability limit of 2:

    rho_max = min_j min( (kappa / h - k_u - L2^2) / c_u,
                         (kappa eta_T / h - k_alpha) / c_alpha )
    w_max   = kappa / (h |lambda_max|),  lambda_max the fastest root of
              s^3 + G1 s^2 + G2 s + G3

(the xi2 loop has gain k_u + c_u rho + L2^2, the xi1 loop
(k_alpha + c_alpha rho) / eta, the observer's poles are W lambda_i). A step
too coarse for the fixed gains (h (k_u + L2^2) >= 2) is refused; one whose
caps fall below the gains' starting values warns (GainResolutionWarning).

Barriers. If |xi1| reaches 1 - ``barrier_margin`` (or |xi2| reaches
L2 (1 - margin)) the bound has been, or is about to be, crossed: a real loop
must still output a finite torque. The law is then evaluated at the clipped
value (its largest finite value, which pushes hardest back inside) and the
event is logged (``xi1_clipped``, ``xi2_clipped``, counted in
:attr:`PrescribedTimeController.barrier_events`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, make_dataclass, replace
from typing import Any, Literal

import numpy as np

from .._validation import check_real, per_joint
from ..backstepping import clip_to_barrier, control_law, virtual_control
from ..differentiator import LinearTrackingDifferentiator
from ..dynamics import Dynamics
from ..errors import (
    AssumptionError,
    ConfigurationError,
    GainResolutionWarning,
    StartClippedWarning,
    UnknownNameError,
)
from ..feedback import FEEDBACK_LAWS, BarrierLaw, PDLaw
from ..governor import GovernorParams, LimitGovernor, NoGovernor, check_barrier_hold
from ..joint_friction import SMOOTHING, JointFriction
from ..observer import (
    LinearESO,
    LinearESOParams,
    NoObserver,
    NoObserverParams,
    PrescribedTimeESO,
    PTESOParams,
    default_w_max,
)
from ..performance import PrescribedTimePerformance
from ..robot import Robot
from ..saturation import EffortLimiter
from ..scaling import PrescribedTimeScaling
from ..shaping import ArrivalParams, ArrivalShaping, NoShaping
from ..trajectories import ReferenceSample
from ..tuning import (
    LinearisedGains,
    bandwidth_gains,
    bandwidth_linearisation,
    default_bandwidth,
    paper_linearisation,
)
from .base import Controller

__all__ = [
    "COMPENSATIONS",
    "JOINT_PARAMETERS",
    "SATURATIONS",
    "SHARED_PARAMETERS",
    "PrescribedTimeController",
    "PrescribedTimeParams",
    "ResolvedGains",
]

#: Model compensation modes.
COMPENSATIONS = ("none", "gravity", "full")
#: How the effort limits are met (``PrescribedTimeParams.saturation``): the
#: :class:`~ptpin.saturation.EffortLimiter` methods, and "scale-closest", which is
#: EffortLimiter.fit with method "scale" (the fallback where no scale fits: the closest torque).
SATURATIONS = (*EffortLimiter.METHODS, "scale-closest")
#: Control laws: the paper's (3)-(22), or the prescribed-time blend (:mod:`ptpin.arrival`).
VARIANTS = ("paper", "blend")
_OBSERVER_INITS = ("zero", "measured")

Compensation = Literal["none", "gravity", "full"]


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def _joint(unit: str, optional: bool = False, **check: float) -> dict[str, Any]:
    """Field metadata of a per-joint parameter: a scalar or one value per joint,
    checked by ``check`` (``gt``/``ge``/``lt``) in ``unit`` (``optional``: None
    allowed, resolved by the controller). The controller resolves every such
    field to an array (see :data:`JOINT_PARAMETERS`)."""
    return {"per_joint": True, "unit": unit, "check": check, "optional": optional}


@dataclass(frozen=True, kw_only=True)
class PrescribedTimeParams:
    """Parameters of the prescribed-time controller.

    Gains may be scalars (all joints) or one value per joint. Defaults are the
    paper's Section 4 values where it gives them; :meth:`paper` also sets the
    paper's initialisation (all observer and LTD states zero).

    Attributes:
        T: Prescribed time [s]: of the scaling (3) (paper), of the arrival (blend).
        m: Exponent of the scaling (3), > 0.
        eta0: eta(0) of the PTPPF (7) [rad]; must exceed |e1(0)| (A2).
        eta_T: Final error bound [rad], > 0.
        k_eta: k_eta of (7) [1/s], > 0.
        c_eta: c_eta of (7), >= 2.
        k_alpha: k_alpha of (16) [1/s], > 0.
        c_alpha: c_alpha of (16), >= 2.
        k_u: k_u of (22) [1/s], > 0.
        c_u: c_u of (22), >= 2.
        L2: Barrier width on xi2 = x2 - alpha1 (20) [rad/s], > 0.
        r1: LTD rate (19) [1/s], > 0.
        bandwidth: Closed-loop bandwidth omega [rad/s] of the loop after T, per
            joint. ``"blend"``: the gains k_alpha, k_u and the barrier cross
            weight are derived from it (:mod:`ptpin.tuning`), whatever eta_T
            and L2; ``None`` is :func:`ptpin.tuning.default_bandwidth` of the
            control step (50 rad/s at 1 ms). ``"paper"``: ``None`` keeps the
            given k_alpha, k_u, L2 (the bandwidth is then what they imply,
            :meth:`PrescribedTimeController.linearised_gains`); a value derives
            k_alpha, k_u and L2 = omega eta_T sqrt(1 - 0.75 zeta^2) for law (22).
        damping: Damping ratio zeta of that loop, in (0, 1.155).
        variant: ``"paper"`` (the laws (3)-(22) unchanged) or ``"blend"`` (the
            reference blended from the start state so that every joint arrives
            at T, :mod:`ptpin.arrival`, tracked at ``bandwidth`` with the
            barrier on x - x_r at eta_T; the rho(t) gains are not used).
        observer_ratio: k_o > 1: in ``"blend"`` with the variant's own observer
            (``observer=None``), the linear ESO at k_o x bandwidth (with a start
            window at gain_step / dt, :mod:`ptpin.observer`).
        observer: :class:`~ptpin.observer.PTESOParams` (the PTESO (10), in either
            variant), :class:`~ptpin.observer.LinearESOParams` or
            :class:`~ptpin.observer.NoObserverParams` (none: z3 = 0); tuned from a
            bandwidth by :func:`~ptpin.observer.eso_from_bandwidth`,
            :func:`~ptpin.observer.pteso_from_bandwidth`. ``None``: the variant's
            own, ``PTESOParams()`` for the paper and the linear ESO of
            ``observer_ratio`` for the blend (resolved by the controller,
            :attr:`PrescribedTimeController.observer_params`).
        compensation: ``"none"`` (the paper: tau = M u, the observer
            estimates everything else), ``"gravity"`` (adds G(q)), or
            ``"full"`` (adds C(q, v) v + G(q) + URDF damping and friction, so
            the observer estimates only what the model misses). In
            ``"full"`` mode the inertia is M + h D, D = d tau_f / d v the
            friction's slope and h the control period: over a held step a
            stiffly damped joint (h d >> its inertia, e.g. xArm7's wrist)
            reaches only M / (M + h D) of the commanded velocity change, and
            this is the sampled-data inverse of that (it vanishes as h -> 0).
        rho_max: Cap on rho [1/s]; ``None`` derives it from the control step.
        gain_step: kappa, the largest loop-gain x step product the default
            caps allow (explicit Euler is unstable at 2), in (0, 2).
        observer_init: ``"zero"`` (the paper: z = 0, alpha1_hat = 0) or
            ``"measured"`` (z1 = x1, z2 = x2, z3 = 0, alpha1_hat = alpha1(0)).
        auto_eta0: If |e1(0)| >= eta0 on a joint, raise eta0 there to
            ``eta0_margin`` |e1(0)| instead of refusing to start; and where
            |xi2(0)| >= L2 (the velocity half of A2), warn and start clipped
            instead of raising InfeasibleError.
        eta0_margin: Factor > 1 for ``auto_eta0``.
        barrier_margin: Relative distance to a barrier at which the law is
            clipped, in (0, 0.5).
        friction_smoothing: Coulomb smoothing speed [rad/s] of the friction
            model used by ``"full"`` compensation; ``None`` resolves per variant.
            ``"paper"``: 0.1, ten times the simulator's default on purpose: it
            cancels dry friction at the *measured* velocity, and a sampled loop
            that does so with a steep tanh chatters about v = 0; the smoother
            model leaves the residual near rest to the observer. ``"blend"``:
            0.01, the simulator's default: the blend feeds dry friction forward
            at the tracked reference's velocity x_r', which is smooth, so a
            sharp model cannot chatter, and a smooth one would leave up to
            0.7 f of torque near every velocity reversal to the observer
            (xArm7: the joints leave eta_T after T with 0.1).
        saturate: Keep the torque inside the model's URDF effort limits
            (:class:`~ptpin.saturation.EffortLimiter`) and feed the observer
            the input the plant then receives (anti-windup): an observer fed
            the unlimited u would read the missing torque as a disturbance
            and wind up.
        saturation: How the limits are met (:class:`~ptpin.saturation.EffortLimiter`):
            ``"scale"`` (u shortened as a whole; where no scale fits, the bias
            alone being outside the limits, tau clipped joint by joint),
            ``"scale-closest"`` (scale, and where no scale fits the closest
            torque, as :meth:`EffortLimiter.fit <ptpin.saturation.EffortLimiter.fit>`
            does for method "scale": the ESO baselines' choice; one state, not
            a batch), ``"closest"`` (the feasible acceleration closest to u) or
            ``"clip"`` (tau clipped joint by joint); ``None``: "clip" for the
            blend, "scale" for the paper.
            Measured on UR5 with effort limits near gravity (scenario
            effort-limited), paper variant: with "closest" the barrier's
            near-infinite demand on one joint takes all the torque and the arm
            spins off; "scale" keeps it inside its limits, though out of the
            funnel. The blend relaxes its reference by what the limits cut
            (:class:`~ptpin.arrival.SaturationRelaxation`), so the cut can stay
            on the joints that hit their limits: with "scale" every joint pays
            for one (TALOS arm, 0.5 kg + sine: RMS error after T 4.8 mrad against
            1.95 with "clip"; ``benchmarks/degradation.py``).
        velocity_share: Blend: the share of each URDF velocity limit v_bar the
            law may drive a joint to, in (0, 1]. The acceleration it asks of the
            plant, u + z3, is cut to bandwidth x ([-v_bar, v_bar] - v), so a
            joint nears v_bar no faster than a first-order lag; the cut feeds
            the relaxation like a saturation (Kinova, 0.5 kg + sine: 41 samples
            over the wrist's limit without it, 0 with it).
        barrier_hold: Blend: the share of eta_T beyond which the tracked
            reference yields (the relaxation zeta takes up the excess of
            |x - x_r|, :meth:`~ptpin.arrival.SaturationRelaxation.hold`) instead of
            the barrier term growing without bound, in (0, 1), or ``math.inf``: no
            hold, the reference relaxed only by what the limits cut (the
            barrier then meets its own bound). A model far from
            the plant (SO-101 with 0.5 kg, ten times its wrist's inertia) otherwise
            drives the barrier into its clip, and the arm spins off.
        return_ratio: Blend with the governor: omega_r / bandwidth, the pace at
            which the relaxation zeta returns to zero, > 0
            (:class:`~ptpin.governor.GovernorParams`, whose default it takes).
        arrival: The reference shaping part (:mod:`ptpin.shaping`): track the
            prescribed-time arrival blend (True) or x_d as given (False); ``None``:
            the variant's own (blend True, paper False). With the paper's laws the
            error they act on, and A2, are then to the blend.
        governor: The limit governor part (:mod:`ptpin.governor`): the velocity
            cut, the relaxation of the reference by what the limits cut, the hold
            and the position band; ``None``: the variant's own (blend True, paper
            False; the paper's laws refuse it).
        law: The feedback law part of the blend (:mod:`ptpin.feedback`):
            ``"barrier"`` (BLF backstepping (13)-(22) in the bandwidth design) or
            ``"pd"`` (computed torque's PD on the error to x_r, k_p = omega^2,
            k_d = 2 zeta omega) or ``"pd-observer"`` (ADRC's: the same PD on the
            observer's z1, z2). The paper variant has the barrier law with its
            rho(t) schedule only.
        friction_at_reference: ``"full"`` compensation feeds the URDF's dry friction
            forward at the tracked reference's velocity x_r' (True) or cancels it at
            the measured velocity (False, with the sampled-data inertia per step, as
            the baselines do); ``None``: the variant's own (blend True, paper False).

    :attr:`parts` names the composition these four choices (and ``observer``) make;
    the compiled kernel runs every composition of the blend, and the paper's laws
    without the arrival.
    """

    T: float = 1.0
    m: float = 4.0
    eta0: Any = field(default=1.0, metadata=_joint("rad", gt=0))
    eta_T: Any = field(default=0.4, metadata=_joint("rad", gt=0))
    k_eta: Any = field(default=1.0, metadata=_joint("1/s", gt=0))
    c_eta: Any = field(default=2.0, metadata=_joint("", ge=2))
    k_alpha: Any = field(default=1.0, metadata=_joint("1/s", gt=0))
    c_alpha: Any = field(default=2.0, metadata=_joint("", ge=2))
    k_u: Any = field(default=1.0, metadata=_joint("1/s", gt=0))
    c_u: Any = field(default=2.0, metadata=_joint("", ge=2))
    L2: Any = field(default=10.0, metadata=_joint("rad/s", gt=0))
    r1: Any = field(default=50.0, metadata=_joint("1/s", gt=0))
    bandwidth: Any = field(default=None, metadata=_joint("rad/s", optional=True, gt=0))
    damping: Any = field(default=1.0, metadata=_joint("", gt=0, lt=1.155))
    variant: Literal["paper", "blend"] = "paper"
    observer_ratio: float = 4.0
    observer: PTESOParams | LinearESOParams | NoObserverParams | None = None
    compensation: Compensation = "none"
    rho_max: float | None = None
    gain_step: float = 0.5
    observer_init: Literal["zero", "measured"] = "measured"
    auto_eta0: bool = False
    eta0_margin: float = 1.25
    barrier_margin: float = 1e-3
    friction_smoothing: float | None = None
    saturate: bool = True
    saturation: Literal["closest", "scale", "clip", "scale-closest"] | None = None
    velocity_share: float = 0.9
    barrier_hold: float = 0.5
    return_ratio: float = GovernorParams.return_ratio
    arrival: bool | None = None
    governor: bool | None = None
    law: Literal["barrier", "pd", "pd-observer"] = "barrier"
    friction_at_reference: bool | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "T", check_real("T", self.T, gt=0, unit="s"))
        s(self, "m", check_real("m", self.m, gt=0))
        for f in fields(self):
            if f.metadata.get("per_joint") and not (
                f.metadata["optional"] and getattr(self, f.name) is None
            ):
                arr = per_joint(
                    f.name, getattr(self, f.name), unit=f.metadata["unit"], **f.metadata["check"]
                )
                s(self, f.name, arr.item() if arr.ndim == 0 else tuple(arr.tolist()))
        if np.any(np.asarray(self.eta_T) >= np.asarray(self.eta0)):
            raise ConfigurationError(
                f"eta0 must exceed eta_T on every joint, got eta0={self.eta0}, eta_T={self.eta_T}"
            )
        kinds = (PTESOParams, LinearESOParams, NoObserverParams)
        if self.observer is not None and not isinstance(self.observer, kinds):
            raise ConfigurationError(
                "observer must be PTESOParams, LinearESOParams, NoObserverParams or None, got "
                f"{type(self.observer).__name__}"
            )
        if self.variant not in VARIANTS:
            raise UnknownNameError("variant", str(self.variant), VARIANTS)
        s(self, "observer_ratio", check_real("observer_ratio", self.observer_ratio, gt=1))
        if self.compensation not in COMPENSATIONS:
            raise UnknownNameError("compensation", str(self.compensation), COMPENSATIONS)
        if self.saturation is None:
            s(self, "saturation", "clip" if self.variant == "blend" else "scale")
        if self.saturation not in SATURATIONS:
            raise UnknownNameError("saturation", str(self.saturation), SATURATIONS)
        if self.observer_init not in _OBSERVER_INITS:
            raise UnknownNameError("observer_init", str(self.observer_init), _OBSERVER_INITS)
        if self.rho_max is not None:
            s(self, "rho_max", check_real("rho_max", self.rho_max, gt=0, unit="1/s"))
        s(self, "gain_step", check_real("gain_step", self.gain_step, gt=0, lt=2))
        s(self, "eta0_margin", check_real("eta0_margin", self.eta0_margin, gt=1))
        s(self, "barrier_margin", check_real("barrier_margin", self.barrier_margin, gt=0, lt=0.5))
        s(self, "velocity_share", check_real("velocity_share", self.velocity_share, gt=0))
        if self.velocity_share > 1.0:
            raise ConfigurationError(
                f"velocity_share must be in (0, 1] (a share of the velocity limit), got {self.velocity_share!r}"
            )
        s(self, "barrier_hold", check_barrier_hold(self.barrier_hold))
        s(self, "return_ratio", check_real("return_ratio", self.return_ratio, gt=0))
        self._check_parts()
        if self.friction_smoothing is None:
            s(self, "friction_smoothing", SMOOTHING if self.variant == "blend" else 0.1)
        s(
            self,
            "friction_smoothing",
            check_real("friction_smoothing", self.friction_smoothing, gt=0, unit="rad/s"),
        )

    def _check_parts(self) -> None:
        """Resolve and check the parts the controller is composed of (:attr:`parts`)."""
        s = object.__setattr__
        blend = self.variant == "blend"
        for name in ("arrival", "governor", "friction_at_reference"):
            value = getattr(self, name)
            if value is None:
                s(self, name, blend)
            elif not isinstance(value, (bool, np.bool_)):
                raise ConfigurationError(f"{name} must be True, False or None, got {value!r}")
            else:
                s(self, name, bool(value))
        if self.law not in FEEDBACK_LAWS:
            raise UnknownNameError("feedback law", str(self.law), FEEDBACK_LAWS)
        if not blend and (self.governor or self.law != "barrier" or self.friction_at_reference):
            raise ConfigurationError(
                "the paper variant composes only with the arrival (arrival=True): its law is "
                f"the barrier with the rho(t) schedule and no governor, got law={self.law!r}, "
                f"governor={self.governor!r}; use variant='blend' for the other parts"
            )

    @property
    def parts(self) -> dict[str, str]:
        """The composition: reference shaping, observer, feedback law and limit governor."""
        blend = self.variant == "blend"
        if isinstance(self.observer, NoObserverParams):
            observer = "none"
        elif isinstance(self.observer, LinearESOParams):
            observer = "eso"
        elif isinstance(self.observer, PTESOParams):
            observer = "pteso"
        else:  # None: the variant's own
            observer = "eso" if blend else "pteso"
        law = ("barrier" if blend else "barrier-paper") if self.law == "barrier" else self.law
        return {
            "shaping": "arrival" if self.arrival else "none",
            "observer": observer,
            "law": law,
            "governor": "on" if self.governor else "off",
        }

    @classmethod
    def paper(cls, **overrides: Any) -> PrescribedTimeParams:
        """The paper's Section 4 parameters, with the spec's defaults for
        what it leaves open (eta0 = 1, t_F = T, r1 = 50) and its zero
        initialisation of observer and LTD. Keyword arguments override."""
        base = cls(observer=PTESOParams(G1=6, G2=8, G3=2, K=4, k3=5), observer_init="zero")
        return replace(base, **overrides) if overrides else base

    def with_(self, **changes: Any) -> PrescribedTimeParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


#: Names of the per-joint parameters of :class:`PrescribedTimeParams` (from its field metadata).
JOINT_PARAMETERS: tuple[str, ...] = tuple(
    f.name for f in fields(PrescribedTimeParams) if f.metadata.get("per_joint")
)
#: The other parameters: one value for a whole batch.
SHARED_PARAMETERS: tuple[str, ...] = tuple(
    f.name for f in fields(PrescribedTimeParams) if not f.metadata.get("per_joint")
)


def _gains_doc() -> str:
    return (
        "The gains a :class:`PrescribedTimeController` uses, resolved per joint.\n\n"
        "One read-only float array per per-joint parameter of :class:`PrescribedTimeParams` "
        f"({', '.join(JOINT_PARAMETERS)}), of shape (n,) or (B, n) for a batch with per-item "
        "gains (k_alpha, k_u, L2, bandwidth, damping as used, derived or given), the barrier "
        "cross weight ``cross`` (gamma of :mod:`ptpin.tuning`; 1 in the paper's law), "
        "and the caps the step allows: ``rho_max`` [1/s] (a float, or (B, 1) per item; 0 "
        "for the blend, which does not use rho), "
        "``w_max`` (the PTESO's W cap) and ``t_F`` [s] (inf for a linear ESO)."
    )


def _gains_as_dict(self: Any) -> dict[str, np.ndarray]:
    """The per-joint arrays by parameter name (without the caps)."""
    return {name: getattr(self, name) for name in JOINT_PARAMETERS}


ResolvedGains = make_dataclass(
    "ResolvedGains",
    [(name, np.ndarray) for name in JOINT_PARAMETERS]
    + [("cross", np.ndarray), ("rho_max", Any), ("w_max", float), ("t_F", float)],
    frozen=True,
    kw_only=True,
    namespace={"__doc__": _gains_doc(), "as_dict": _gains_as_dict},
)
ResolvedGains.__module__ = __name__


def _parameter_list(
    params: PrescribedTimeParams | Sequence[PrescribedTimeParams] | None, batch: int | None
) -> tuple[list[PrescribedTimeParams], int | None, bool]:
    """(parameter sets, batch size, per_item) after checking that a batch's sets agree
    on every shared parameter."""
    if not isinstance(params, (list, tuple)):
        return [params if params is not None else PrescribedTimeParams()], batch, False
    plist = list(params)
    if batch is None:
        batch = len(plist)
    if len(plist) != batch:
        raise ConfigurationError(f"got {len(plist)} parameter sets for a batch of {batch}")
    for k in SHARED_PARAMETERS:
        if len({repr(getattr(q, k)) for q in plist}) > 1:
            raise ConfigurationError(
                f"batch parameter sets may differ only in their gains and bounds; {k!r} differs"
            )
    return plist, batch, True


def _joint_value(q: PrescribedTimeParams, name: str, n: int) -> np.ndarray:
    value = getattr(q, name)
    return np.full(n, np.nan) if value is None else per_joint(name, value, n)


def _joint_arrays(
    plist: list[PrescribedTimeParams], n: int, per_item: bool
) -> dict[str, np.ndarray]:
    """Every per-joint parameter as an array, (n,) or (B, n) with per-item sets
    (NaN where an optional one is None)."""
    if per_item:
        return {
            name: np.stack([_joint_value(q, name, n) for q in plist]) for name in JOINT_PARAMETERS
        }
    return {name: _joint_value(plist[0], name, n) for name in JOINT_PARAMETERS}


def _design(p: PrescribedTimeParams, g: dict[str, np.ndarray], h: float) -> np.ndarray:
    """Resolve bandwidth and damping in ``g`` (in place) and derive the gains from
    them (:mod:`ptpin.tuning`); return the barrier cross weight gamma per joint
    (1 for the paper's law)."""
    w = g["bandwidth"]
    if p.variant == "blend":
        default = default_bandwidth(h, gain_step=p.gain_step, observer_ratio=p.observer_ratio)
        g["bandwidth"] = np.where(np.isnan(w), default, w)
        d = bandwidth_gains(g["bandwidth"], g["damping"], g["eta_T"], g["L2"])
        g["k_alpha"], g["k_u"] = d["k_alpha"], d["k_u"]
        return d["cross"]
    if np.isnan(w).all():
        lin = paper_linearisation(g["k_alpha"], g["k_u"], g["L2"], g["eta_T"])
        g["bandwidth"], g["damping"] = lin.omega_n, lin.zeta
        return np.ones_like(w)
    if np.isnan(w).any():
        raise ConfigurationError("bandwidth must be given for every joint or for none")
    zeta, eta_T = g["damping"], g["eta_T"]
    d = bandwidth_gains(w, zeta, eta_T, 1.0)
    g["L2"] = np.sqrt(d["cross"])  # gamma = 1: c = L2^2 / eta_T^2
    g["k_alpha"] = d["k_alpha"]
    g["k_u"] = d["k_u"] - g["L2"] ** 2
    if np.any(g["k_u"] <= 0):
        raise ConfigurationError(
            f"bandwidth {np.ravel(w).tolist()} rad/s with eta_T {np.ravel(eta_T).tolist()} needs "
            "k_u <= 0 in the paper's law; lower eta_T or the bandwidth, or use variant='blend'"
        )
    return np.ones_like(w)


def _check_fixed_gains(
    g: dict[str, np.ndarray], h: float, joint_names: Sequence[str]
) -> np.ndarray:
    """Refuse a step too coarse for the fixed gains; return k_u + L2^2 per joint."""
    fixed_inner = g["k_u"] + g["L2"] ** 2
    if np.any(h * fixed_inner >= 2.0):
        flat = np.ravel(fixed_inner)
        j = int(np.argmax(flat))
        raise ConfigurationError(
            f"control step dt={h} s cannot resolve the fixed gain k_u + L2^2 = {flat[j]:g} "
            f"of joint {joint_names[j % len(joint_names)]!r}: explicit Euler needs dt < {2.0 / flat[j]:.3g} s"
        )
    r1 = g["r1"]
    if np.any(h * r1 >= 2.0):
        raise ConfigurationError(
            f"control step dt={h} s cannot resolve the LTD rate r1={r1.max():g}: need dt < {2 / r1.max():.3g} s"
        )
    return fixed_inner


def _default_rate_cap(
    p: PrescribedTimeParams, g: dict[str, np.ndarray], h: float, fixed_inner: np.ndarray
) -> Any:
    """The largest rho whose loops keep h x gain <= kappa (module doc); warns when
    it falls below the starting rate m / T."""
    kappa = p.gain_step
    inner = (kappa / h - fixed_inner) / g["c_u"]
    outer = (kappa * g["eta_T"] / h - g["k_alpha"]) / g["c_alpha"]
    per_joint_cap = np.minimum(inner, outer)
    if per_joint_cap.ndim == 2:  # a batch with per-item gains: one cap per item
        rho_max: Any = per_joint_cap.min(axis=1, keepdims=True)
    else:
        rho_max = float(per_joint_cap.min())
    rho_start = p.m / p.T
    if np.min(rho_max) <= rho_start:
        warnings.warn(
            f"control step dt={h} s is too coarse for the prescribed-time gains: the rate cap "
            f"rho_max={np.min(rho_max):.3g} 1/s is below the starting rate m/T={rho_start:.3g} 1/s, so "
            "the scaling is flat and convergence by T is not to be expected; use a smaller dt or "
            "a larger T",
            GainResolutionWarning,
            stacklevel=4,
        )
        rho_max = np.maximum(rho_max, 0.0) if isinstance(rho_max, np.ndarray) else max(rho_max, 0.0)
    return rho_max


def _rate_cap(
    p: PrescribedTimeParams, g: dict[str, np.ndarray], h: float, fixed_inner: np.ndarray
) -> Any:
    """rho_max: the given cap (warning if the step cannot resolve it) or the default."""
    if p.rho_max is None:
        return _default_rate_cap(p, g, h, fixed_inner)
    worst = float(np.max(h * (fixed_inner + g["c_u"] * p.rho_max)))
    if worst >= 2.0:
        warnings.warn(
            f"rho_max={p.rho_max:g} 1/s gives dt x loop gain = {worst:.3g} >= 2 at dt={h} s: the "
            "discrete loop will go unstable as rho reaches its cap",
            GainResolutionWarning,
            stacklevel=4,
        )
    return p.rho_max


def _observer_cap(obs: PTESOParams | LinearESOParams, h: float, kappa: float) -> float:
    """w_max for a PTESO (1 for a linear ESO or none), with the checks of the module doc."""
    if isinstance(obs, NoObserverParams):
        return 1.0
    if isinstance(obs, LinearESOParams):
        if h * obs.bandwidth >= 2.0:
            raise ConfigurationError(
                f"control step dt={h} s cannot resolve the ESO bandwidth {obs.bandwidth:g} rad/s: "
                f"need dt < {2.0 / obs.bandwidth:.3g} s"
            )
        return 1.0
    if obs.after_t_F == "linear" and obs.w_after is not None:
        fastest = obs.w_after * obs.fastest_pole
        if h * fastest >= 2.0:
            raise ConfigurationError(
                f"control step dt={h} s cannot resolve the PTESO after t_F (w_after="
                f"{obs.w_after:g}, fastest pole {fastest:.4g} rad/s): need dt < {2.0 / fastest:.3g} s "
                "or a lower w_after (a lower bandwidth or k_o)"
            )
    if obs.w_max is None:
        if h * obs.fastest_pole >= kappa:
            warnings.warn(
                f"control step dt={h} s cannot resolve the PTESO gains even at W = 1 "
                f"(dt x fastest pole = {h * obs.fastest_pole:.3g})",
                GainResolutionWarning,
                stacklevel=4,
            )
        return default_w_max(obs, h, kappa)
    if h * obs.w_max * obs.fastest_pole >= 2.0:
        warnings.warn(
            f"w_max={obs.w_max:g} makes dt x observer pole = {h * obs.w_max * obs.fastest_pole:.3g} >= 2: "
            "the observer will go unstable as W reaches its cap",
            GainResolutionWarning,
            stacklevel=4,
        )
    return obs.w_max


def raised_eta0(eta0: np.ndarray, e1: np.ndarray, margin: float) -> np.ndarray:
    """eta(0) under ``auto_eta0`` [rad]: where Assumption A2 |e1(0)| < eta(0) fails, raised
    to ``margin`` |e1(0)|; kept elsewhere (and returned as given when A2 holds everywhere).
    The one statement of this policy: the controller and :mod:`ptpin.feasibility` use it."""
    bad = np.abs(e1) >= eta0
    if not bad.any():
        return eta0
    out = np.array(np.broadcast_to(eta0, np.shape(e1)), dtype=float)
    out[bad] = margin * np.abs(np.asarray(e1))[bad]
    return out


class PrescribedTimeController(Controller):
    """The paper's tracking controller for any robot of 1-DOF joints.

    Args:
        robot: The controller's model of the robot (it may differ from the
            simulated plant).
        params: Controller parameters; default :class:`PrescribedTimeParams`.
            For a batch, also a sequence of B parameter sets that differ only
            in gains and bounds.
        dt: Control period h [s] the controller is designed for; the default
            gain caps follow from it.
        batch: ``None`` for one robot (arrays of shape (n,)), or B to control
            B independent copies at once (arrays of shape (B, n), dynamics
            through Pinocchio's parallel kernels; see :mod:`ptpin.batch`).
        num_threads: Threads of the parallel kernels (batch only).
        reference: The reference the run will follow, if known: the start
            then runs :func:`ptpin.check_feasibility` on it (single runs).
            Without it, only what the start sample tells is checked (A2, both
            halves).

    The controller implements the simulator interface: ``reset(t, q, v)``,
    ``step(t, q, v, ref) -> tau`` [N·m], ``report()``. Its time origin is the
    ``reset`` time: the prescribed time T counts from there.

    Raises:
        ConfigurationError: Parameters of the wrong size, or a control step
            too coarse for the fixed gains.
        InfeasibleError: At the start (``reset`` with the reference sample, or
            the first ``step``): |xi2(0)| >= L2 (paper variant), or, given
            ``reference``, any finding of :func:`ptpin.check_feasibility`.
    """

    def __init__(
        self,
        robot: Robot,
        params: PrescribedTimeParams | Sequence[PrescribedTimeParams] | None = None,
        *,
        dt: float = 1e-3,
        batch: int | None = None,
        num_threads: int | None = None,
        reference: Callable[[float], ReferenceSample] | None = None,
    ) -> None:
        robot.require_one_dof()
        self.reference = reference
        self.robot = robot
        self.dt = check_real("dt", dt, gt=0, unit="s")
        self.control_dt = self.dt
        n = self.n = robot.nv
        plist, batch, per_item = _parameter_list(params, batch)
        p = self.params = plist[0]
        self._blend = p.variant == "blend"
        self._law_reads_observer = p.law == "pd-observer"  # ADRC's PD on z1, z2
        self.batch = batch
        self.shape = (n,) if batch is None else (batch, n)
        self._g = _joint_arrays(plist, n, per_item)
        self._cross = _design(p, self._g, self.dt)
        self._observer_params = p.observer
        if p.observer is None and p.variant == "blend":  # the blend's own: the linear ESO
            w_obs = p.observer_ratio * float(np.max(self._g["bandwidth"]))
            w_start = max(w_obs, p.gain_step / self.dt)  # the start window (ptpin.observer)
            self._observer_params = LinearESOParams(bandwidth=w_obs, start_bandwidth=w_start)
        elif p.observer is None:  # the paper's own
            self._observer_params = PTESOParams()
        self.scaling = PrescribedTimeScaling(T=p.T, m=p.m)
        self.rho_max, self.w_max = self._gain_caps()
        obs = self._observer_params
        self.t_F = (obs.t_F or p.T) if isinstance(obs, PTESOParams) else math.inf
        self._gains = ResolvedGains(
            **{k: _read_only(v) for k, v in self._g.items()},
            cross=_read_only(self._cross),
            rho_max=self.rho_max,
            w_max=self.w_max,
            t_F=self.t_F,
        )
        self._build_dynamics(num_threads)
        self.barrier_events = 0
        self._started = False
        self._warned_step = False

    def _build_dynamics(self, num_threads: int | None) -> None:
        """Friction model, the controller's dynamics (with the sampled-data inertia
        M + h D in "full" mode) and the effort limiter."""
        robot, p, batch = self.robot, self.params, self.batch
        self._armature = np.asarray(robot.model.armature, dtype=float).copy()
        fr = self._friction = JointFriction(
            damping=robot.damping, coulomb=robot.friction, smoothing=p.friction_smoothing
        )
        # blend: dry friction fed forward at the tracked reference's velocity (smooth, so
        # no chatter about v = 0, and the same torque as at zero error); only the viscous
        # part then depends on the measured v, and M + h d is constant
        self._coulomb_ff = p.friction_at_reference and fr.has_coulomb
        self._coulomb_v: np.ndarray | None = None  # blend: x_r' of the last step
        model = robot.model
        if p.compensation == "full" and fr.active and (self._coulomb_ff or not fr.has_coulomb):
            # constant slope: the sampled-data inertia M + h d is set once, here
            model = robot.model.copy()
            model.armature = self._armature + self.dt * fr.damping
        self._armature_set = model is not robot.model
        if (
            batch is not None
            and p.compensation == "full"
            and fr.has_coulomb
            and not self._coulomb_ff
        ):
            raise ConfigurationError(
                f"robot {robot.name!r} has Coulomb friction, whose sampled-data inertia varies per "
                "batch item; batch runs of the paper variant support damping only (use the "
                "single-run controller or the blend variant)"
            )
        self._dyn = Dynamics(model, batch=batch, num_threads=num_threads)
        self._dyn0 = Dynamics(model, batch=batch, gravity=False, num_threads=num_threads)
        self._zero_v = self._dyn.zero
        if p.saturation == "scale-closest" and batch is not None:
            raise ConfigurationError(
                'saturation "scale-closest" works on one state (its fallback is "closest"); '
                'use "scale" for a batch'
            )
        # "scale-closest" is the limiter's "scale", its fit (SATURATIONS)
        method = "scale" if p.saturation == "scale-closest" else p.saturation
        self._limiter = EffortLimiter(robot, method, inertia=self._dyn0)
        self._saturate = p.saturate and self._limiter.active

    # ---- public read-only views ---------------------------------------------
    @property
    def gains(self) -> Any:
        """The resolved gains (:data:`ResolvedGains`): per-joint arrays and the caps."""
        return self._gains

    @property
    def friction(self) -> JointFriction:
        """The friction model the "full" compensation cancels."""
        return self._friction

    @property
    def saturates(self) -> bool:
        """Whether the controller keeps its torque inside the URDF effort limits."""
        return self._saturate

    @property
    def last_error(self) -> np.ndarray:
        """e1 [rad] of the last :meth:`step` (shape (n,) or (B, n))."""
        return self._last[0]

    @property
    def last_bound(self) -> np.ndarray:
        """eta [rad] of the last :meth:`step`, the bound e1 was held to."""
        return self._last[1]

    # ---- gain caps ---------------------------------------------------------
    def _gain_caps(self) -> tuple[Any, float]:
        p, g, h = self.params, self._g, self.dt
        obs_cap = _observer_cap(self._observer_params, h, p.gain_step)
        if p.variant == "blend":
            fixed = 2.0 * g["damping"] * g["bandwidth"]  # k_d, the fastest fixed gain
            _check_fixed_gains({**g, "k_u": fixed, "L2": 0.0 * fixed}, h, self.robot.joint_names)
            return 0.0, obs_cap
        fixed_inner = _check_fixed_gains(g, h, self.robot.joint_names)
        return _rate_cap(p, g, h, fixed_inner), obs_cap

    def linearised_gains(self) -> LinearisedGains:
        """The loop after T as e'' + kd e' + kp e = residual, per joint
        (:mod:`ptpin.tuning`): kp [1/s²], kd [1/s], omega_n [rad/s], zeta."""
        g = self._g
        if self.params.variant == "blend":
            return bandwidth_linearisation(g["bandwidth"], g["damping"])
        return paper_linearisation(g["k_alpha"], g["k_u"], g["L2"], g["eta_T"])

    # ---- simulator interface -------------------------------------------------

    @property
    def observer_params(self) -> Any:
        """The observer's resolved parameters (:mod:`ptpin.observer`): the one asked
        for, or the variant's own (``observer=None``): the blend's linear ESO with its
        start window, the paper's ``PTESOParams()``."""
        return self._observer_params

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Start at time t [s] in state (q, v).

        With ``ref`` (the reference at t), Assumption A2 |e1(0)| < eta(0) is
        checked here; otherwise at the first :meth:`step`.

        Raises:
            AssumptionError: A2 fails on some joint and ``auto_eta0`` is off.
        """
        self._t0 = float(t)
        self._prev_t: float | None = None
        self._started = False
        self.barrier_events = 0
        self._warned_step = False
        self._q0, self._v0 = np.array(q, dtype=float), np.array(v, dtype=float)
        if ref is not None:
            self._start(ref)

    def _start(self, ref: ReferenceSample) -> None:
        p, g = self.params, self._g
        e1 = self.robot.joint_error(self._q0, np.asarray(ref.q, dtype=float))
        self._build_parts()
        self.shaping.reset(e1, self._v0 - ref.v)
        if self._blend:
            self.eta0_used = g["eta_T"] + np.abs(e1)
            law_e1 = e1  # the barrier acts on x - x_r, which starts at zero with the arrival
        else:
            d0 = self.shaping.offset(0.0)[0]
            law_e1 = e1 - d0 if self.shaping.active else e1
            self._start_bound(law_e1)
        self._check_start(law_e1, ref)
        obs = self._observer_params
        if isinstance(obs, PTESOParams):
            self.observer = PrescribedTimeESO(obs, self.shape, t_F=self.t_F, w_max=self.w_max)
        elif isinstance(obs, NoObserverParams):
            self.observer = NoObserver(obs, self.shape)
        else:
            self.observer = LinearESO(obs, self.shape)
        self.ltd = LinearTrackingDifferentiator(g["r1"], self.shape)
        if p.observer_init == "measured":
            x1 = self.robot.joint_positions(self._q0)
            self.observer.reset(x1, self._v0, np.zeros(self.shape))
            if not self._blend:
                eta, eta_dot = self.performance.evaluate(0.0)
                rho = self.scaling.rate(0.0, self.rho_max)
                v_ref = ref.v + self.shaping.offset(0.0)[1] if self.shaping.active else ref.v
                alpha1 = virtual_control(
                    law_e1 / eta, rho, eta_dot, v_ref, g["k_alpha"], g["c_alpha"]
                )
            else:
                alpha1 = np.broadcast_to(self._v0, self.shape)
            self.ltd.reset(alpha1, np.zeros(self.shape))
        self._started = True

    def _build_parts(self) -> None:
        """The parts of the composition (:attr:`PrescribedTimeParams.parts`): reference
        shaping (:mod:`ptpin.shaping`), feedback law (:mod:`ptpin.feedback`; the paper's
        schedule is :meth:`_law_paper`) and limit governor (:mod:`ptpin.governor`). The
        observer is built with them in :meth:`_start`."""
        p, g = self.params, self._g
        self.shaping = ArrivalShaping(ArrivalParams(T=p.T)) if p.arrival else NoShaping(self.shape)
        if not self._blend:
            self.law = None
            self.governor = NoGovernor(self.shape)
            return
        if p.law in ("pd", "pd-observer"):
            lin = bandwidth_linearisation(g["bandwidth"], g["damping"])
            feedback = "observer" if p.law == "pd-observer" else "measured"
            self.law = PDLaw(kp=lin.kp, kd=lin.kd, eta_T=g["eta_T"], feedback=feedback)
        else:
            self.law = BarrierLaw(
                k_alpha=g["k_alpha"], k_u=g["k_u"], L2=g["L2"], cross=self._cross,
                eta_T=g["eta_T"], margin=p.barrier_margin,
            )  # fmt: skip
        if p.governor:
            gov = GovernorParams(
                velocity_share=p.velocity_share, barrier_hold=p.barrier_hold,
                return_ratio=p.return_ratio,
            )  # fmt: skip
            self.governor = LimitGovernor(
                gov, self.shape, bandwidth=g["bandwidth"], eta_T=g["eta_T"],
                position_limits=self.robot.position_limits, velocity_limit=self.robot.velocity_limit,
            )  # fmt: skip
        else:
            self.governor = NoGovernor(self.shape)

    def _check_start(self, e1: np.ndarray, ref: ReferenceSample) -> None:
        """Refuse an infeasible start (InfeasibleError); batches are not checked."""
        from ..feasibility import check_feasibility, check_start

        if self.batch is not None:
            return
        if self.reference is not None:
            report = check_feasibility(
                self.robot, self.params, self.reference, self._q0, self._v0, dt=self.dt
            )
        else:
            de = self._v0 - ref.v if not self.shaping.active else 0.0 * self._v0
            report = check_start(self.robot, self.params, e1, de, dt=self.dt)
            if not report.feasible and self.params.auto_eta0:
                f = report.findings[0]
                warnings.warn(
                    f"Assumption A2 fails on the velocity half for joint {f.joint!r}: |xi2(0)| = "
                    f"{f.needed:.4g} >= L2 = {f.available:.4g}; the law starts clipped at its barrier "
                    f"(auto_eta0 on; a T >= {report.min_T:.3g} s would meet it)",
                    StartClippedWarning,
                    stacklevel=4,
                )
                return
        report.raise_if_infeasible()

    def _start_bound(self, e1: np.ndarray) -> None:
        """The paper's bound eta(t), after checking Assumption A2 (or raising eta0)."""
        p, g = self.params, self._g
        eta0 = g["eta0"]  # kept (n,) when shared: the bound is then computed once per step
        bad = np.abs(e1) >= eta0
        if bad.any():
            if not p.auto_eta0:
                where = np.argwhere(bad)
                rows = ", ".join(
                    (f"item {w[0]} " if len(w) > 1 else "")
                    + f"{self.robot.joint_names[w[-1]]!r}: |e1(0)| = {abs(e1[tuple(w)]):.4g} >= eta0 = {np.broadcast_to(eta0, e1.shape)[tuple(w)]:.4g}"
                    for w in where[:5]
                )
                raise AssumptionError(
                    f"Assumption A2 |e1(0)| < eta(0) fails on {rows}; raise eta0, start closer to the "
                    "reference, or set auto_eta0=True"
                )
            eta0 = raised_eta0(eta0, e1, p.eta0_margin)
        self.eta0_used = eta0
        self.performance = PrescribedTimePerformance(
            eta0=eta0, eta_T=g["eta_T"], k=g["k_eta"], c=g["c_eta"], T=p.T, m=p.m
        )

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """Torque [N·m] for the measured state at time t and the reference sample."""
        if not self._started:
            self._start(ref)
        tl = t - self._t0
        self._advance(tl)
        law = self._law_blend if self._blend else self._law_paper
        e1, eta, eta_dot, xi1, xi2, alpha1, u, rho, hit1, hit2 = law(tl, q, v, ref)
        if hit1.any() or hit2.any():
            self.barrier_events += 1
        u_cmd = self.governor.govern(v, u, self.observer.z3) if self._blend else u
        tau, u_obs = self._limit(q, v, u_cmd, self._torque(q, v, u_cmd))
        # state for the next update and for report()
        self._phi1 = self.robot.joint_error(q, self.observer.z1)
        self._u, self._alpha1, self._prev_t = u_obs, alpha1, tl
        self._last = (e1, eta, eta_dot, xi1, xi2, alpha1, u, rho, hit1, hit2, tl)
        return tau

    def _advance(self, tl: float) -> None:
        """Advance the observer and the LTD from the previous call to tl [s]."""
        prev = self._prev_t
        if prev is None:
            return
        h = tl - prev
        if h <= 0:
            return
        if h > self.dt * (1 + 1e-6) and not self._warned_step:
            self._warned_step = True
            warnings.warn(
                f"the controller is called every {h:.3g} s but was designed for dt={self.dt} s; "
                "its gain caps may be too high for this step",
                GainResolutionWarning,
                stacklevel=3,
            )
        self.observer.update(prev, self._phi1, self._u, h)
        self.ltd.update(self._alpha1, h)
        if self.governor.active:
            self.governor.update(self._u - self._last[6], h)

    def _law_paper(self, tl: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> tuple:
        """Laws (7), (16), (19), (22) of the paper (on x - x_r with the arrival)."""
        g = self._g
        e1 = e_law = self.robot.joint_error(q, ref.q)
        v_ref, d = ref.v, None
        if self.shaping.active:  # the arrival: the laws act on x - x_r, x_r = x_d + delta
            d, dv, _ = self.shaping.offset(tl)
            e_law, v_ref = e1 - d, ref.v + dv
        eta, eta_dot = self.performance.evaluate(tl)
        rho = self.scaling.rate(tl, self.rho_max)
        margin = self.params.barrier_margin
        xi1, hit1 = clip_to_barrier(e_law / eta, 1.0, margin)
        alpha1 = virtual_control(xi1, rho, eta_dot, v_ref, g["k_alpha"], g["c_alpha"])
        xi2, hit2 = clip_to_barrier(v - alpha1, g["L2"], margin)
        z3, rate = self.observer.z3, self.ltd.rate
        u = control_law(xi1, xi2, eta, rho, z3, rate, g["k_u"], g["c_u"], g["L2"])
        if d is not None:  # the bound on the error to x_d: eta + |delta|
            eta = eta + np.abs(d)
        return e1, eta, eta_dot, xi1, xi2, alpha1, u, rho, hit1, hit2

    def _law_blend(self, tl: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> tuple:
        """Backstepping on x - x_r, x_r = x_d + delta + zeta (:mod:`ptpin.arrival`; zeta the
        saturation's relaxation, :class:`~ptpin.arrival.SaturationRelaxation`), gains from
        the bandwidth (:mod:`ptpin.tuning`), barrier |x - x_r| < eta_T."""
        g = self._g
        d, dv, da = self.shaping.offset(tl)
        zeta = self.governor
        e1 = self.robot.joint_error(q, ref.q)
        eta_e = g["eta_T"]
        zeta.relax(e1 - d, np.asarray(ref.q, dtype=float) + d)  # yield before the barrier
        offset = d + zeta.z
        v_r = ref.v + dv + zeta.zv
        if self._coulomb_ff:
            self._coulomb_v = v_r
        a_r = ref.a + da + zeta.za
        obs = self.observer
        phi1 = self.robot.joint_error(q, obs.z1) if self._law_reads_observer else None
        xi1, xi2, alpha1, u, hit1, hit2 = self.law.step(
            e1, offset, v, v_r, a_r, obs.z3, phi1, obs.z2
        )
        eta = eta_e + np.abs(d) + np.abs(zeta.z)
        rho = np.zeros_like(self.rho_max) if isinstance(self.rho_max, np.ndarray) else 0.0
        return e1, eta, -np.sign(d) * dv, xi1, xi2, alpha1, u, rho, hit1, hit2  # no rho(t) gains

    def _limit(
        self, q: np.ndarray, v: np.ndarray, u: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(torque inside the effort limits, the u it realises) when saturating."""
        if not (self._saturate and self._limiter.exceeded(tau)):
            return tau, u
        if self.params.saturation != "scale":  # "scale-closest" too: EffortLimiter.fit
            return self._limiter.fit(q, u, tau)
        tau, s = self._limiter.scale(q, u, tau)
        u_obs = s * u
        if np.any(s < 0.0):  # gravity alone beyond the limits: what does the clipped torque give?
            u_obs = np.where(s >= 0.0, u_obs, self._input_of(q, v, tau))
        return tau, u_obs

    def _torque(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        mode = self.params.compensation
        if mode == "none":
            return self._dyn0.rnea(q, self._zero_v, u)
        if mode == "gravity":
            return self._dyn.rnea(q, self._zero_v, u)
        fr = self._friction
        if fr.active:
            if not self._armature_set:
                arm = fr.sampled_armature(self._armature, self.dt, v)
                self._dyn.set_armature(arm)
                self._limiter.set_armature(arm)  # the shared gravity-free dynamics
            return self._dyn.rnea(q, v, u) + fr.torque(v, self._coulomb_v)
        return self._dyn.rnea(q, v, u)

    def _input_of(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The u that ``tau`` realises under the compensation mode (inverse of :meth:`_torque`)."""
        mode = self.params.compensation
        if mode == "none":
            return self._dyn0.aba(q, self._zero_v, tau)
        if mode == "gravity":
            return self._dyn.aba(q, self._zero_v, tau)
        if self._friction.active:
            tau = tau - self._friction.torque(v, self._coulomb_v)
        return self._dyn.aba(q, v, tau)

    def report(self) -> dict[str, Any]:
        """Internals at the last step, for the log.

        Keys: e1, eta, eta_dot, xi1, xi2, alpha1, alpha1_hat, alpha1_hat_dot,
        u (the law's output; the observer is fed u_applied, which differs
        only while the torque is clipped), u_applied, z1, z2, z3, phi1 (x1 - z1), rho and W (the capped values used), P
        (1 before t_F), xi1_clipped, xi2_clipped. The total disturbance the
        observer estimates is x3 = q'' - u (the result's ``ddq`` minus ``u``).
        """
        e1, eta, eta_dot, xi1, xi2, alpha1, u, rho, hit1, hit2, tl = self._last
        obs = self.observer
        return {
            "e1": e1,
            "eta": eta,
            "eta_dot": eta_dot,
            "xi1": xi1,
            "xi2": xi2,
            "alpha1": alpha1,
            "alpha1_hat": self.ltd.value,
            "alpha1_hat_dot": self.ltd.rate,
            "u": u,
            "u_applied": self._u,
            "z1": obs.z1,
            "z2": obs.z2,
            "z3": obs.z3,
            "phi1": self._phi1,
            "rho": rho,
            "W": obs.W(tl),
            "P": 1.0 if tl < self.t_F else 0.0,
            "xi1_clipped": hit1.astype(float),
            "xi2_clipped": hit2.astype(float),
            "eta_relaxation": np.abs(self.governor.z) if self._blend else np.zeros_like(e1),
        }

    def describe(self) -> dict[str, Any]:
        """Plain-data description for the result's metadata (parameters and caps used)."""
        p = self.params
        obs = self._observer_params
        return {
            "type": "PrescribedTimeController",
            "variant": p.variant,
            "compensation": p.compensation,
            "T": p.T,
            "m": p.m,
            **{k: v.tolist() for k, v in self._g.items()},
            "cross": self._cross.tolist(),
            "eta0_used": getattr(self, "eta0_used", self._g["eta0"]).tolist(),
            "observer": {
                "type": type(obs).__name__,
                **{k: getattr(obs, k) for k in obs.__dataclass_fields__},
            },
            "t_F": self.t_F,
            "rho_max": self.rho_max.ravel().tolist()
            if isinstance(self.rho_max, np.ndarray)
            else self.rho_max,
            "w_max": self.w_max,
            "gain_step": p.gain_step,
            "observer_init": p.observer_init,
            "saturation": p.saturation,
            "velocity_share": p.velocity_share,
            "barrier_hold": p.barrier_hold,
            "return_ratio": p.return_ratio,
            "dt": self.dt,
        }

    def __repr__(self) -> str:
        return (
            f"PrescribedTimeController({self.robot.name!r}, compensation={self.params.compensation!r}, "
            f"dt={self.dt}, rho_max={np.min(self.rho_max):.4g}, w_max={self.w_max:.4g})"
        )
