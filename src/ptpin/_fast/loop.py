"""The compiled closed loop's runs: what it supports, and one run or one batch
through the kernel (:mod:`ptpin._fast.compiler` builds and loads it).

:class:`~ptpin.simulator.Simulator` and :class:`~ptpin.batch.BatchSimulator`
call :func:`unsupported` to choose their loop and :func:`run_loop` /
:func:`run_batch_loop` to run it; :mod:`ptpin.fast` is the public face.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigurationError, PtpinError
from ..result import SimulationResult
from ..robot import Robot
from . import compiler
from .compiler import NOT_BUILT, available

__all__ = [
    "CompiledRun",
    "loop_line",
    "loop_notice",
    "plant_step",
    "run_batch_loop",
    "run_loop",
    "unsupported",
]


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def unsupported(
    sim: Any,
    controller: Any,
    reference: Any,
    disturbance: Any,
    *,
    on_sample: Any = None,
    need_built: bool = False,
) -> str | None:
    """Why the compiled loop cannot run this (``None``: it can).

    Args:
        sim: The :class:`~ptpin.simulator.Simulator` or
            :class:`~ptpin.batch.BatchSimulator` (its public settings).
        controller, reference, disturbance: What its ``run`` received
            (the controller already wrapped, never ``None``).
        on_sample: A live-view callback (the compiled loop has none).
        need_built: Also refuse when the kernel is not built yet (``"auto"``
            never starts a compilation).
    """
    from . import inputs

    if not available():
        return "no C++ compiler or Eigen headers for the kernel (pip install 'ptpin[fast]')"
    engine = getattr(sim, "plant", "pinocchio")  # a Simulator's engine name
    if isinstance(engine, str) and engine != "pinocchio":
        return f"the plant engine is {engine!r} (the compiled loop runs Pinocchio)"
    if sim.integrator.name != "euler":
        return f"the integrator is {sim.integrator.name!r} (compiled: semi-implicit Euler)"
    if on_sample is not None:
        return "a live view (on_sample) is attached"
    _, why = inputs.classify_disturbance(disturbance)
    if why is not None:
        return why
    why = _measurement_reason(sim, controller)
    if why is not None:
        return why
    inner = inputs.measurement(controller).controller
    try:
        _packed(inner)
    except ConfigurationError as exc:
        return str(exc)
    robot = getattr(inner, "robot", None)
    if robot is not None and (robot.nv, robot.nq) != (sim.robot.nv, sim.robot.nq):
        return f"the controller's model {robot.name!r} and the plant differ in size"
    if need_built and not compiler.is_built():
        return NOT_BUILT
    return None


def _measurement_reason(sim: Any, controller: Any) -> str | None:
    """Why the controller's measurement model is not compiled (``None``: it is, or it has none)."""
    from ..measurement import Noisy
    from . import inputs

    seen = inputs.measurement(controller)
    if seen.reason is not None or not seen.stages:
        return seen.reason
    if getattr(sim, "batch", None) is not None:
        return "a measurement wrapper in a batch (BatchSimulator runs none)"
    # the kernel moves q along the tangent with the controller's model
    model = getattr(getattr(seen.controller, "robot", None), "model", sim.robot.model)
    joints = [j.shortname() for j in model.joints]
    for stage in seen.stages:
        if isinstance(stage, Noisy) and [j.shortname() for j in stage.robot.model.joints] != joints:
            return f"the noise model's robot {stage.robot.name!r} has other joints than the controller's"
    return None


_recent: dict[int, tuple[Any, Any]] = {}  # thread -> (controller, its Packed), see _packed


def _packed(controller: Any) -> Any:
    """The controller's compiled twin: ``Packed(kind, params, internals)``
    (:func:`ptpin._fast.controller_layouts.pack_controller`, from its public resolved
    parameters, which a reset does not change). The last one packed in this thread is
    kept, so that :func:`unsupported` and the run that follows pack once."""
    from .controller_layouts import pack_controller

    key = threading.get_ident()
    last = _recent.get(key)
    if last is not None and last[0] is controller:
        return last[1]
    packed = pack_controller(controller)
    _recent[key] = (controller, packed)
    return packed


@dataclass
class CompiledRun:
    """What :func:`run_loop` gives :meth:`ptpin.Simulator.run`.

    Attributes:
        result: The logged run (up to the divergence, if any).
        diverged: ``None``, or (t [s], q, v) of the state that ran away.
    """

    result: SimulationResult
    diverged: tuple[float, np.ndarray, np.ndarray] | None


def run_loop(
    sim: Any,
    controller: Any,
    reference: Any,
    q: np.ndarray,
    v: np.ndarray,
    *,
    disturbance: Any,
    steps: tuple[int, int, int],
    meta: dict[str, Any],
) -> CompiledRun:
    """One run of a :class:`~ptpin.simulator.Simulator`, compiled (called by its
    ``run`` with the checked start state, ``steps`` = (physics steps, physics
    steps per control step, log_every) and the result's ``meta``)."""
    from . import inputs

    robot = sim.robot
    n, nq = robot.nv, robot.nq
    n_steps, ratio, log_every = steps
    ref0 = reference(0.0)
    controller.reset(0.0, q.copy(), v.copy(), ref0)
    seen = inputs.measurement(controller)
    packed = _packed(seen.controller)
    n_ctrl = -(-n_steps // ratio)
    tables, _ = inputs.sampled_inputs(reference, disturbance, n, n_steps, ratio, sim.dt, None)
    measure = inputs.measurement_blocks(seen.stages, n, n_ctrl + 1)  # the reset: call 0
    names = tuple(packed.internals)
    run = inputs.run_block(
        robot, n_steps=n_steps, ratio=ratio, log_every=log_every, T_after=0.0,
        dist_table=tables.dist is not None, ref_per_item=False, internals=names, final_bound=False,
        measurements=len(seen.stages),
    )  # fmt: skip
    item = inputs.item_blocks(n, None, disturbance, None)[0]
    n_log = -(-n_ctrl // log_every)
    log = _new_log(n_log, nq, n, len(names))
    state = np.ascontiguousarray(np.concatenate([q, v]), dtype=float)
    scores = inputs.score_blocks(n, 1)
    blocks = (run, item, scores, *measure)
    ret = _call_simulate(sim, seen.controller.robot, packed, blocks, tables, state, log)
    k = ret if ret >= 0 else -ret - 1
    result = _result(sim, controller, log, k, names, meta, disturbed=disturbance is not None)
    diverged = None
    if ret < 0:
        t_div = float(inputs.SCORES.unpack(scores[0], n)["diverged_at"])
        diverged = (t_div, state[:nq].copy(), state[nq:].copy())
    return CompiledRun(result, diverged)


def _new_log(n_log: int, nq: int, n: int, n_int: int) -> dict[str, np.ndarray]:
    """The log buffers of one run: (rows, width) per quantity, the reference as
    (3, rows, n) and the internals as (n_int, rows, n), so that each signal is one
    contiguous array the result keeps as it is (kernel.cpp, Log). Not zeroed: the
    kernel writes every quantity of each row it logs, and the result keeps only those
    rows (:func:`_result`)."""
    rows, e = n_log, np.empty
    return {
        "t": e(rows), "q": e((rows, nq)), "v": e((rows, n)),
        "ddq": e((rows, n)), "ref": e((3, rows, n)), "tau_cmd": e((rows, n)),
        "tau": e((rows, n)), "dist": e((rows, n)),
        "int": e((max(n_int, 1), rows, n)),
        "sat": e((rows, n), dtype=np.uint8), "contact": e((rows, n), dtype=np.uint8),
    }  # fmt: skip


def _ubytes(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte))


def _call_simulate(sim, model, packed, blocks, tables, state, log) -> int:
    """ptpin_simulate with the controller's model ``model`` (a Robot) and ``blocks`` =
    (run, item, scores, measure blocks, noise tables)."""
    from . import inputs

    err = ctypes.create_string_buffer(2048)
    params = np.ascontiguousarray(packed.params, dtype=float).reshape(-1)
    plant, (run, item, scores, measure, noise) = inputs.plant_block(sim), blocks
    dist = None if tables.dist is None else _ptr(tables.dist)
    ret = compiler.load().ptpin_simulate(
        *_model_texts(model, sim.robot), int(packed.kind), _ptr(params), _ptr(plant),
        _ptr(run), _ptr(item), _ptr(tables.ref), dist, _ptr(measure), _ptr(noise), _ptr(state),
        *(_ptr(log[k]) for k in ("t", "q", "v", "ddq", "ref", "tau_cmd", "tau", "dist", "int")),
        _ubytes(log["sat"]), _ubytes(log["contact"]), _ptr(scores), err, len(err),
    )  # fmt: skip
    if ret == -1000000000:
        raise PtpinError(f"the compiled kernel failed: {err.value.decode()}")
    return ret


_texts: dict[int, tuple[Any, bytes]] = {}  # id(model) -> (a copy of it, its text)
_texts_lock = threading.Lock()
_MAX_TEXTS = 8


def _model_text(robot: Robot) -> bytes:
    """``robot.model.saveToString()``, kept for the next run of the same model (saving
    and parsing it were half a run's fixed cost, docs/benchmarks.md): reused only while the model
    still equals (``==``: every joint, inertia, frame, limit, the gravity) the copy
    taken when it was saved, so a model changed in place is saved again."""
    model = robot.model
    with _texts_lock:
        kept = _texts.get(id(model))
    if kept is not None and kept[0] == model:
        return kept[1]
    text = model.saveToString().encode()
    with _texts_lock:
        _texts.pop(id(model), None)
        _texts[id(model)] = (model.copy(), text)
        while len(_texts) > _MAX_TEXTS:
            del _texts[next(iter(_texts))]  # the oldest
    return text


def _model_texts(controller_robot: Robot, plant: Robot) -> tuple[bytes, bytes]:
    """The two models' texts, serialised once when they are the same model."""
    text = _model_text(controller_robot)
    return text, (text if plant.model is controller_robot.model else _model_text(plant))


def _internals(values: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The logged internals by name, (N, nv), or (N,) for those the Python controller
    reports once per run (the kernel writes them broadcast over the joints)."""
    from . import controller_layouts

    scalars = getattr(controller_layouts, "SCALAR_INTERNALS", {}).get("ptc", ("rho", "W", "P"))
    return {
        name: values[i, :, 0].copy() if name in scalars else values[i]
        for i, name in enumerate(names)
    }


def _result(sim, controller, log, k, names, meta, *, disturbed) -> SimulationResult:
    """The :class:`SimulationResult` of the first ``k`` logged samples, built as
    the Python simulator builds it (saturation from the applied torque); its arrays
    are views of this run's own log buffers (none copied)."""
    robot = sim.robot
    q, ref, tau = log["q"][:k], log["ref"][:, :k], log["tau"][:k]
    level = sim.saturation_level()
    sat = np.zeros(tau.shape, bool) if level is None else np.abs(tau) >= level
    if robot.one_dof:
        theta, error = robot.joint_positions(q), robot.joint_error(q, ref[0])
    else:
        theta = error = np.full(tau.shape, np.nan)
    meta = {**meta, "controller": controller.describe(), "backend": "compiled"}
    return SimulationResult(
        t=log["t"][:k], q=q, v=log["v"][:k], ddq=log["ddq"][:k],
        q_ref=ref[0], v_ref=ref[1], a_ref=ref[2],
        tau_cmd=log["tau_cmd"][:k], tau=tau, saturated=sat,
        disturbance=log["dist"][:k] if disturbed else np.zeros(tau.shape),
        joint_pos=theta, error=error, meta=meta,
        internals=_internals(log["int"][:, :k], names),
        stop_contact=log["contact"][:k].astype(bool),
    )  # fmt: skip


def _batch_inputs(
    sim: Any,
    reference: Any,
    disturbance: Any,
    names: tuple[str, ...],
    n_steps: int,
    T: float,
    final_bound: Any,
) -> tuple[Any, np.ndarray, np.ndarray]:
    """The tables, ``run`` block and ``item`` blocks of a compiled batch
    (:func:`ptpin._fast.inputs.sampled_inputs`)."""
    from . import inputs

    robot, B, n = sim.robot, sim.batch, sim.robot.nv
    tables, sinusoid = inputs.sampled_inputs(reference, disturbance, n, n_steps, 1, sim.dt, B)
    run = inputs.run_block(
        robot, n_steps=n_steps, ratio=1, log_every=1, T_after=T, dist_table=tables.dist is not None,
        ref_per_item=tables.ref.ndim == 4, internals=names, final_bound=final_bound is not None,
        ref_sinusoid=sinusoid is not None,
    )  # fmt: skip
    return tables, run, inputs.item_blocks(n, B, disturbance, final_bound, sinusoid)


def run_batch_loop(
    sim: Any,
    controller: Any,
    reference: Any,
    q: np.ndarray,
    v: np.ndarray,
    *,
    disturbance: Any,
    n_steps: int,
    T: float,
    final_bound: Any,
) -> Any:
    """One run of a :class:`~ptpin.batch.BatchSimulator`, compiled (called by its
    ``run`` with the (B, nq), (B, nv) start states): a :class:`~ptpin.batch.BatchResult`."""
    from ..batch import BatchResult
    from ..dynamics import default_threads
    from . import inputs

    robot, B = sim.robot, sim.batch
    n, nq = robot.nv, robot.nq
    controller.reset(0.0, q.copy(), v.copy(), reference(0.0))
    packed = _packed(controller)
    params = np.ascontiguousarray(np.broadcast_to(
        np.atleast_2d(np.asarray(packed.params, dtype=float)), (B, np.shape(packed.params)[-1])
    ))  # fmt: skip
    names = tuple(packed.internals)
    tables, run, items = _batch_inputs(sim, reference, disturbance, names, n_steps, T, final_bound)
    scores = inputs.score_blocks(n, B)
    state = np.ascontiguousarray(np.concatenate([q, v], axis=1), dtype=float)
    threads = int(sim.num_threads or default_threads())
    err = ctypes.create_string_buffer(2048)
    dist = None if tables.dist is None else _ptr(tables.dist)
    plant = inputs.plant_block(sim, batch=True)  # abaInParallel's WORLD ABA (plant_block)
    ret = compiler.load().ptpin_simulate_batch(
        *_model_texts(controller.robot, robot), B, threads, int(packed.kind),
        _ptr(params), params.shape[1], _ptr(plant), _ptr(run), _ptr(items), _ptr(tables.ref),
        dist, _ptr(state), _ptr(scores), err, len(err),
    )  # fmt: skip
    if ret < 0:
        raise PtpinError(f"the compiled kernel failed: {err.value.decode()}")
    values = inputs.SCORES.unpack_batch(scores, n)
    return BatchResult.from_scores(
        values,
        n_steps=n_steps,
        dt=sim.dt,
        has_bound="eta" in names,
        has_final_bound=final_bound is not None,
        q=state[:, :nq].copy(),
        v=state[:, nq:].copy(),
    )


def plant_step(
    sim: Any,
    q: np.ndarray,
    v: np.ndarray,
    tau_cmd: np.ndarray,
    tau_d: np.ndarray | None = None,
    *,
    batch: bool = False,
) -> dict[str, np.ndarray]:
    """One compiled physics step of ``sim`` (a :class:`~ptpin.simulator.Simulator`,
    semi-implicit Euler on Pinocchio) from (q, v) under the command ``tau_cmd``
    [N·m] and the disturbance ``tau_d`` [N·m] (``None``: none): what the
    Simulator does in one step between two control instants. With ``batch``,
    the step of a compiled batch item (Pinocchio's WORLD-convention ABA, as its
    ``abaInParallel``; a single run uses ``pin.aba``'s LOCAL one).

    Returns:
        ``q``, ``v`` (the next state), ``a`` (q'' at the start), ``tau`` (the
        applied torque), ``saturated`` and ``contact`` (bool, per joint).
    """
    from .inputs import plant_block

    robot = sim.robot
    n, nq = robot.nv, robot.nq
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (q, v, tau_cmd)]
    dist = None if tau_d is None else np.ascontiguousarray(tau_d, dtype=float)
    out = {"q": np.zeros(nq), "v": np.zeros(n), "a": np.zeros(n), "tau": np.zeros(n)}
    flags = {"saturated": np.zeros(n, np.uint8), "contact": np.zeros(n, np.uint8)}
    err = ctypes.create_string_buffer(2048)
    ret = compiler.load().ptpin_plant_step(
        _model_text(robot), _ptr(plant_block(sim, batch=batch)), *map(_ptr, arrays),
        None if dist is None else _ptr(dist), *map(_ptr, out.values()),
        *map(_ubytes, flags.values()), err, len(err),
    )  # fmt: skip
    if ret != 0:
        raise PtpinError(f"the compiled plant step failed: {err.value.decode()}")
    return {**out, **{k: f.astype(bool) for k, f in flags.items()}}


def loop_line(reason: str | None) -> str:
    """The one line saying which loop a run takes: ``compiled (ptpin.fast)`` or
    ``Python (<reason>)``."""
    return "compiled (ptpin.fast)" if reason is None else f"Python ({reason})"


def loop_notice() -> str:
    """Which loop runs of the built-in controllers take here (``ptpin compare`` /
    ``sweep`` print it once)."""
    if not available():
        return loop_line("no C++ compiler or Eigen headers: pip install 'ptpin[fast]'")
    if not compiler.is_built():
        return loop_line(NOT_BUILT)
    return "compiled (ptpin.fast) for the runs it supports, Python for the others"
