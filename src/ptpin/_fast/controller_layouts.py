"""Layouts of the controller blocks the compiled kernel reads (:mod:`ptpin._fast.schema`).

Each built-in controller has a *kind* (:data:`KINDS`, the index the C++
``ptpin::make_controller`` dispatches on), one :class:`~ptpin._fast.schema.Layout`
of its parameters (:data:`LAYOUT_OF`; kinds that share a law share a layout)
and the names of the internal signals it logs (:data:`INTERNALS`, keys of the
Python controller's ``report()``, each nv values per step).
:func:`pack_controller` fills a block from the controller's *public resolved*
parameters (its params dataclass read through :func:`dataclasses.fields`,
``controller.gains``, ``controller.friction``...), so a numeric field added to
a parameter dataclass appears here without a second list.

Kinds are compositions, not CLI names: every joint-space baseline (and a
user's :class:`~ptpin.controllers.JointSpaceController`) is kind
``"joint-space"``, whose block carries the codes of its parts; the CLI's ``ptc``
and ``ptc-paper`` (either variant, any compensation mode) are kind ``"ptc"``.
Kind ``"composed"`` is :class:`~ptpin.composition.ComposedController` (the arrival
and the governor around any compiled controller): its block is followed by the
inner controller's block, and its internals are the inner's, then its own.
Anything a compiled law does not implement raises
:class:`~ptpin.errors.ConfigurationError` naming it, never different numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..controllers.joint_space import ACTUATIONS, LIMITS
from ..errors import ConfigurationError
from .schema import Codes, Field, Layout

__all__ = [
    "CODES",
    "INTERNALS",
    "KINDS",
    "LAYOUTS",
    "LAYOUT_OF",
    "SCALAR_INTERNALS",
    "Packed",
    "kind_of",
    "pack_controller",
    "run_steps",
]

#: The compiled compositions, in the order of the C++ dispatch (``make_controller``'s
#: ``kind``): every joint-space baseline, the prescribed-time controller, and the arrival
#: and governor around either.
KINDS: tuple[str, ...] = ("joint-space", "ptc", "composed")

# codes of the string-valued choices, as the C++ laws read them (controllers.cpp)
_CODES = {
    "compensation": {"none": 0, "gravity": 1, "full": 2},
    "observer_init": {"zero": 0, "measured": 1},
    "variant": {"paper": 0, "blend": 1},
    # "closest" (bounded least squares from the start): not for ptc
    "saturation": {"scale": 0, "clip": 1, "scale-closest": 2},
    "law": {"barrier": 0, "pd": 1, "pd-observer": 2},  # the blend's feedback law (ptpin.feedback)
}
_OBSERVER_KINDS = {"sign": 0, "linear": 1, "eso": 2, "none": 3}  # PTESO after t_F, ESO, none
#: The parts of a joint-space composition (ptpin.controllers.joint_space): its law (by the
#: class of ptpin.feedback and, for PDLaw, where it feeds back), actuation and limit.
_JS_LAWS = {"pd": 0, "pd-observer": 1, "joint-pd": 2, "pid": 3}
_JS_OBSERVERS = {"none": 0, "eso": 1}
_JS_ACTUATIONS = {name: i for i, name in enumerate(ACTUATIONS)}
_JS_LIMITS = {name: i for i, name in enumerate(LIMITS)}
#: The friction model a law compensates (JointFriction), as resolved scalars and per-joint arrays.
_FRICTION_SCALARS = ("friction_active", "friction_has_coulomb", "friction_smoothing")
_FRICTION_JOINTS = ("friction_damping", "friction_coulomb")


def _numeric_fields(cls: type) -> list[str]:
    """The fields of a parameter dataclass that are one number (or a bool) by default."""
    return [
        f.name
        for f in dataclasses.fields(cls)
        if isinstance(f.default, (bool, int, float)) and f.metadata.get("per_joint") is not True
    ]


def _optional_fields(cls: type) -> list[str]:
    """The fields of a parameter dataclass that default to None (given per joint, or resolved)."""
    return [f.name for f in dataclasses.fields(cls) if f.default is None]


def _joint_space_layout() -> Layout:
    """A joint-space composition: its parts' codes, the observer's bandwidths, the law's
    tuning (PDLaw's gains, or JointPDLaw's explicit ones: ``kp``, ``kd`` per joint; the
    start-inertia tuning's bandwidth and damping), its friction model and the limits."""
    scalars = ["law", "actuation", "limit", "observer", "observer_bandwidth",
               "observer_start_bandwidth", "bandwidth", "damping_ratio", "has_kp", "has_kd",
               "dt", "compensates_friction", *_FRICTION_SCALARS]  # fmt: skip
    return Layout.of("joint_space", scalars, ["kp", "kd", "effort_limit", *_FRICTION_JOINTS])


#: Resolved scalars of the prescribed-time law that are not numeric fields of its params.
_PTC_RESOLVED = ("arrival", "governor", "friction_at_reference", "rho_max", "w_max", "t_F", "dt", "saturates", "friction_active",
                 "friction_has_coulomb", "friction_smoothing", "obs_kind", "obs_G1", "obs_G2", "obs_G3", "obs_K",
                 "obs_k1", "obs_k2", "obs_k3", "obs_w_after", "obs_bandwidth",
                 "obs_start_bandwidth")  # fmt: skip


def _ptc_layout() -> Layout:
    from ..controllers.prescribed_time import JOINT_PARAMETERS, PrescribedTimeParams

    scalars = [*_numeric_fields(PrescribedTimeParams), *_CODES, *_PTC_RESOLVED]
    per_joint = [*JOINT_PARAMETERS, "cross", "effort_limit", *_FRICTION_JOINTS,
                 "position_lower", "position_upper", "velocity_limit"]  # fmt: skip
    return Layout("ptc", tuple([Field(s) for s in scalars] + [Field(p, True) for p in per_joint]))


def _composed_layout() -> Layout:
    """The parts around the inner controller: its kind, the arrival (ArrivalParams), the
    governor (GovernorParams, the loop's bandwidth, where the inner logs u and u_applied:
    the index in its internals or -1) and the hold's bound and position limits per joint."""
    from ..governor import GovernorParams
    from ..shaping import ArrivalParams

    parts = [*_numeric_fields(ArrivalParams), *_numeric_fields(GovernorParams)]
    scalars = ["inner_kind", "arrival", "governor", *parts, "bandwidth", "u_internal",
               "u_applied_internal"]  # fmt: skip
    return Layout.of("composed", scalars, ["eta_T", "position_lower", "position_upper"])


def _layouts() -> dict[str, Layout]:
    return {
        "joint-space": _joint_space_layout(),
        "ptc": _ptc_layout(),
        "composed": _composed_layout(),
    }


#: The layout of each kind's block.
LAYOUT_OF: dict[str, Layout] = _layouts()
#: Every controller layout (each once); the kernel's generated header has a view for each.
LAYOUTS: tuple[Layout, ...] = tuple({id(x): x for x in LAYOUT_OF.values()}.values())

_ESO_INTERNALS = ("z1", "z2", "z3", "u", "u_applied", "phi1")
#: Per kind, the internal signals (``report()`` keys) the compiled law writes, nv values each.
INTERNALS: dict[str, tuple[str, ...]] = {
    "joint-space": _ESO_INTERNALS,  # with an ESO; none without
    "ptc": ("e1", "eta", "eta_dot", "xi1", "xi2", "alpha1", "alpha1_hat", "alpha1_hat_dot",
            "u", "u_applied", "z1", "z2", "z3", "phi1", "rho", "W", "P", "xi1_clipped",
            "xi2_clipped", "eta_relaxation"),
    "composed": ("reference_offset", "eta_relaxation"),  # after the inner's; the second: governor
}  # fmt: skip
#: Per kind, the internals that are one value per step (``report()`` gives a scalar); the
#: compiled law writes them broadcast over the nv joints.
SCALAR_INTERNALS: dict[str, tuple[str, ...]] = {k: () for k in KINDS} | {"ptc": ("rho", "W", "P")}

#: The integer codes the compiled laws dispatch on, as the C++ sources name them: the
#: generated header (:func:`ptpin._fast.schema.render_header`) has one enum for each.
CODES: tuple[Codes, ...] = (
    Codes.of("Kind", "K_", KINDS, count=True),
    Codes.of("Compensation", "C_", _CODES["compensation"]),
    Codes.of("ObserverInit", "INIT_", _CODES["observer_init"]),
    Codes.of("Variant", "V_", _CODES["variant"]),
    Codes.of("Saturation", "SAT_", _CODES["saturation"]),
    Codes.of("Law", "LAW_", _CODES["law"]),
    Codes.of("ObserverKind", "O_", _OBSERVER_KINDS),
    Codes.of("JointSpaceLaw", "JL_", _JS_LAWS),
    Codes.of("JointSpaceObserver", "JO_", _JS_OBSERVERS),
    Codes.of("Actuation", "ACT_", _JS_ACTUATIONS),
    Codes.of("Limit", "LIM_", _JS_LIMITS),
    Codes.of("PtcInternal", "I_", INTERNALS["ptc"], count=True),
)


@dataclass(frozen=True)
class Packed:
    """A controller ready for the kernel.

    Attributes:
        kind: Index into :data:`KINDS`.
        params: One block of the kind's layout, shape (size,), or (B, size) for a batch.
        internals: Names of the internal signals the compiled law writes, in order.
    """

    kind: int
    params: np.ndarray
    internals: tuple[str, ...]

    @property
    def name(self) -> str:
        """The kind's name."""
        return KINDS[self.kind]

    @property
    def layout(self) -> Layout:
        """The kind's layout."""
        return LAYOUT_OF[self.name]


def _refuse(controller: Any, what: str) -> ConfigurationError:
    return ConfigurationError(
        f"the compiled kernel does not implement {what} of {type(controller).__name__} "
        "(run it in the Python Simulator)"
    )


def kind_of(controller: Any) -> str:
    """The compiled kind of a built-in controller (exact type, not a subclass), as its
    declaration names it (:mod:`ptpin.registry`), or ``"composed"`` for a
    :class:`~ptpin.composition.ComposedController` (whose inner controller
    :func:`pack_controller` checks)."""
    from ..composition import ComposedController
    from ..controllers.joint_space import JointSpaceController
    from ..registry import specs

    if type(controller) is ComposedController:
        return "composed"
    table = {s.cls: s.compiled for s in specs() if s.compiled is not None}
    table[JointSpaceController] = "joint-space"  # a user's composition of the parts
    kind = table.get(type(controller))
    if kind is None:
        raise ConfigurationError(
            f"the compiled kernel has no law for {type(controller).__name__}; compiled: "
            f"{', '.join(KINDS)} (a user's controller runs in the Python Simulator)"
        )
    return kind


def pack_controller(controller: Any) -> Packed:
    """The kind, parameter block(s) and internals of a built-in controller.

    Reads public resolved parameters only; the controller need not have been reset.
    A batch controller (``controller.batch = B``) gives B blocks, shape (B, size).

    Raises:
        ConfigurationError: A controller, or an option of one, that is not compiled (named).
    """
    kind = kind_of(controller)
    if kind == "composed":
        return _pack_composed(controller)
    items = {"joint-space": _pack_joint_space, "ptc": _pack_ptc}[kind](controller)
    layout, n = LAYOUT_OF[kind], controller.robot.nv
    batch = getattr(controller, "batch", None)
    params = layout.pack(n, items[0]) if batch is None else layout.pack_batch(n, items)
    internals = INTERNALS[kind]
    if kind == "joint-space" and not controller.has_observer:
        internals = ()
    return Packed(KINDS.index(kind), params, internals)


def _pack_composed(c: Any) -> Packed:
    """A composition: its block (:func:`_composed_layout`), then the inner controller's."""
    from ..composition import ComposedController
    from ..controllers.base import UserController
    from ..governor import GovernorParams
    from ..shaping import ArrivalParams, ArrivalShaping, NoShaping

    inner = c.inner
    on = ", ".join(k for k, v in c.parts.items() if v not in ("none", "off", "inner")) or "nothing"
    named = inner.inner if type(inner) is UserController else inner  # a user's object: its class
    where = f"the compiled kernel does not compose {on} around {type(named).__name__}"
    if type(inner) is ComposedController:
        raise ConfigurationError(f"{where} (a composition inside a composition: wrap the "
                                 "controller once, with_arrival / with_governor; or run it in "
                                 "the Python Simulator)")  # fmt: skip
    try:
        packed = pack_controller(inner)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{where}: {exc}") from exc
    if np.ndim(packed.params) != 1:  # pragma: no cover - ComposedController refuses batches
        raise ConfigurationError(f"{where}: a batch controller")
    if c.robot is not getattr(inner, "robot", None):
        raise ConfigurationError(
            f"{where} with another robot model than its own (robot={c.robot.name!r}; "
            "run it in the Python Simulator)"
        )
    shaping = c.shaping_spec
    if shaping is not None and type(shaping) not in (NoShaping, ArrivalShaping):
        raise ConfigurationError(f"{where} with the reference shaping {type(shaping).__name__}")
    arrival = type(shaping) is ArrivalShaping
    gov = c.governor_params
    names, n = packed.internals, c.robot.nv
    reads = inner.reports and "u" in names and "u_applied" in names  # ComposedController._govern
    lo, hi = c.robot.position_limits
    values = {
        "inner_kind": float(packed.kind), "arrival": float(arrival), "governor": float(gov is not None),
        "T": (shaping.params if arrival else ArrivalParams()).T,
        **_numeric_values(gov or GovernorParams()), "bandwidth": float(c.bandwidth),
        "u_internal": float(names.index("u")) if reads else -1.0,
        "u_applied_internal": float(names.index("u_applied")) if reads else -1.0,
        "eta_T": np.zeros(n) if c.eta_T is None else c.eta_T,
        "position_lower": lo, "position_upper": hi,
    }  # fmt: skip
    block = np.concatenate([LAYOUT_OF["composed"].pack(n, values), packed.params])
    own = INTERNALS["composed"] if gov is not None else INTERNALS["composed"][:1]
    return Packed(KINDS.index("composed"), block, (*names, *own))


def _numeric_values(params: Any) -> dict[str, float]:
    return {k: float(getattr(params, k)) for k in _numeric_fields(type(params))}


def _friction_values(fr: Any) -> dict[str, Any]:
    return {
        "friction_active": float(fr.active), "friction_has_coulomb": float(fr.has_coulomb),
        "friction_smoothing": float(fr.smoothing), "friction_damping": fr.damping,
        "friction_coulomb": fr.coulomb,
    }  # fmt: skip


def _law_values(c: Any, n: int) -> dict[str, Any]:
    """The law's code and tuning (:func:`_joint_space_layout`), read from the law object."""
    from .._validation import per_joint
    from ..feedback import JointPDLaw, PDLaw, PIDLaw

    law = c.law
    out = {"bandwidth": 0.0, "damping_ratio": 0.0, "has_kp": 0.0, "has_kd": 0.0,
           "kp": np.zeros(n), "kd": np.zeros(n)}  # fmt: skip
    if type(law) is PDLaw:
        code = "pd-observer" if law.feedback == "observer" else "pd"
        out.update(kp=np.broadcast_to(np.asarray(law.kp, dtype=float), (n,)),
                   kd=np.broadcast_to(np.asarray(law.kd, dtype=float), (n,)))  # fmt: skip
    elif type(law) is JointPDLaw:
        code = "joint-pd"
        out.update(bandwidth=law.bandwidth, damping_ratio=law.damping_ratio)
        for k, value in law.explicit.items():
            out[f"has_{k}"] = float(value is not None)
            out[k] = np.zeros(n) if value is None else per_joint(k, value, n, ge=0)
    elif type(law) is PIDLaw:
        code = "pid"
        out["bandwidth"] = law.bandwidth
    else:
        raise _refuse(c, f"the law {type(law).__name__}")
    return {**out, "law": float(_JS_LAWS[code])}


def _pack_joint_space(c: Any) -> list[dict[str, Any]]:
    """A joint-space composition: its parts' codes, the law, the observer and the friction
    model it compensates."""
    from ..observer import LinearESOParams

    obs, n = c.observer_params, c.robot.nv
    eso = isinstance(obs, LinearESOParams)
    start = obs.start_bandwidth if eso and obs.start_bandwidth is not None else 0.0
    return [{
        **_law_values(c, n), "actuation": float(_JS_ACTUATIONS[c.actuation]),
        "limit": float(_JS_LIMITS[c.limit]),
        "observer": float(_JS_OBSERVERS["eso" if eso else "none"]),
        "observer_bandwidth": float(obs.bandwidth) if eso else 0.0,
        "observer_start_bandwidth": float(start), "dt": float(c.dt),
        "compensates_friction": float(c.compensates_friction),
        **_friction_values(c.friction), "effort_limit": c.robot.effort_limit,
    }]  # fmt: skip


def _observer(c: Any) -> Any:
    """The observer parameters the controller resolved (its describe(), public)."""
    from ..observer import LinearESOParams, NoObserverParams, PTESOParams

    d = dict(c.describe()["observer"])
    cls = {"PTESOParams": PTESOParams, "LinearESOParams": LinearESOParams,
           "NoObserverParams": NoObserverParams}[d.pop("type")]  # fmt: skip
    return cls(**d)


def _observer_values(c: Any) -> dict[str, float]:
    from ..observer import LinearESOParams, NoObserverParams, PrescribedTimeESO

    obs = _observer(c)
    zeros = dict.fromkeys(("obs_G1", "obs_G2", "obs_G3", "obs_K", "obs_k1", "obs_k2", "obs_k3",
                           "obs_w_after", "obs_bandwidth", "obs_start_bandwidth"), 0.0)  # fmt: skip
    if isinstance(obs, NoObserverParams):
        return {**zeros, "obs_kind": _OBSERVER_KINDS["none"]}
    if isinstance(obs, LinearESOParams):
        start = 0.0 if obs.start_bandwidth is None else float(obs.start_bandwidth)
        return {**zeros, "obs_kind": _OBSERVER_KINDS["eso"], "obs_bandwidth": obs.bandwidth,
                "obs_start_bandwidth": start}  # fmt: skip
    g = c.gains
    eso = PrescribedTimeESO(obs, c.robot.nv, t_F=g.t_F, w_max=g.w_max)
    return {
        **zeros,
        "obs_kind": _OBSERVER_KINDS[obs.after_t_F],
        **{f"obs_{k}": float(getattr(obs, k)) for k in ("G1", "G2", "G3", "K", "k1", "k2", "k3")},
        "obs_w_after": float(eso.w_after),
    }


def _codes(c: Any) -> dict[str, float]:
    p = c.params
    out = {}
    for name, codes in _CODES.items():
        value = getattr(p, name)
        if value not in codes:
            if name == "saturation" and not c.saturates:
                out[name] = 0.0  # never applied
                continue
            raise _refuse(c, f"{name}={value!r}")
        out[name] = float(codes[value])
    return out


def _pack_ptc(c: Any) -> list[dict[str, Any]]:
    """One block per item (one for a single robot): shared values, then the item's gains."""
    p, g, fr = c.params, c.gains, c.friction
    lo, hi = c.robot.position_limits
    base: dict[str, Any] = {**_numeric_values(p), **_codes(c), **_observer_values(c)}
    base.update(
        w_max=float(g.w_max), t_F=float(g.t_F) if math.isfinite(g.t_F) else math.inf,
        dt=float(c.dt), saturates=float(c.saturates), friction_active=float(fr.active),
        friction_has_coulomb=float(fr.has_coulomb), friction_smoothing=float(fr.smoothing),
        arrival=float(p.arrival), governor=float(p.governor),
        friction_at_reference=float(p.friction_at_reference),
        effort_limit=c.robot.effort_limit, friction_damping=fr.damping, friction_coulomb=fr.coulomb, position_lower=lo,
        position_upper=hi, velocity_limit=c.robot.velocity_limit,
    )  # fmt: skip
    arrays = {**g.as_dict(), "cross": g.cross}
    if c.batch is None:
        per = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
        return [{**base, **per, "rho_max": float(np.asarray(g.rho_max))}]
    B, n = c.batch, c.robot.nv
    rows = {k: np.broadcast_to(np.asarray(v, dtype=float), (B, n)) for k, v in arrays.items()}
    rho = np.broadcast_to(np.asarray(g.rho_max, dtype=float).reshape(-1), (B,))
    return [
        {**base, **{k: v[b] for k, v in rows.items()}, "rho_max": float(rho[b])} for b in range(B)
    ]


def _library() -> Any:
    """The compiled kernel with ``ptpin_controller_run``'s argument types set."""
    import ctypes

    from .compiler import build

    lib = ctypes.CDLL(str(build(verbose=True)))
    f = lib.ptpin_controller_run
    dp = ctypes.POINTER(ctypes.c_double)
    f.argtypes = [ctypes.c_char_p, ctypes.c_int, dp, ctypes.c_int, dp, dp, dp, dp, dp, dp,
                  dp, dp, ctypes.c_char_p, ctypes.c_int]  # fmt: skip
    f.restype = ctypes.c_int
    return lib


def run_steps(
    controller: Any,
    t: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    qd: np.ndarray,
    vd: np.ndarray,
    ad: np.ndarray,
    *,
    item: int | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The compiled twin of ``controller`` reset at call 0 and stepped at every call k with
    (t[k], q[k], v[k], reference qd[k], vd[k], ad[k]) (``ptpin_controller_run``); of a
    batch controller, the twin of its item ``item``.

    Returns:
        The torques (K, nv) [N·m] and the internals by name, each (K, nv).

    Raises:
        ConfigurationError: The controller is not compiled.
        PtpinError: The compiled law refused the input (its message).
    """
    import ctypes

    from ..errors import PtpinError

    packed = pack_controller(controller)
    block = packed.params
    if block.ndim != 1:
        if item is None or not 0 <= item < len(block):
            raise ConfigurationError(
                f"item must be one of 0..{len(block) - 1} for a batch controller, got {item!r}"
            )
        block = block[item]
    robot = controller.robot
    k, nv = len(t), robot.nv
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (t, q, v, qd, vd, ad)]
    shapes = [(k,), (k, robot.nq), (k, nv), (k, nv), (k, nv), (k, nv)]
    for name, a, shape in zip(("t", "q", "v", "qd", "vd", "ad"), arrays, shapes, strict=True):
        if a.shape != shape:
            raise ConfigurationError(f"{name} must have shape {shape}, got {a.shape}")
    tau = np.zeros((k, nv))
    ints = np.zeros((k, len(packed.internals), nv))
    err = ctypes.create_string_buffer(2048)

    def ptr(a: np.ndarray) -> Any:
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    params = np.ascontiguousarray(block)
    ret = _library().ptpin_controller_run(
        robot.model.saveToString().encode(), packed.kind, ptr(params), k,
        *map(ptr, arrays), ptr(tau), ptr(ints), err, len(err),
    )  # fmt: skip
    if ret < 0:
        raise PtpinError(f"the compiled {packed.name} controller failed: {err.value.decode()}")
    return tau, {name: ints[:, i].copy() for i, name in enumerate(packed.internals)}
