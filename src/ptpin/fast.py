"""A compiled closed loop: the prescribed-time controller and the simulator in C++.

:func:`simulate` runs the same arithmetic as ``Simulator(plant).run(controller,
...)`` — the controller's laws, effort scaling and observer anti-windup, the
plant's ABA with implicit friction and saturation, semi-implicit Euler — in
one compiled function (``_fast/kernel.cpp``) on Pinocchio's C++ API, so that
a step costs a few ``pin.aba`` calls instead of some forty numpy operations.
The result is a :class:`~ptpin.result.SimulationResult` equal to the Python
one to floating-point tolerance (``tests/test_fast.py``).

The kernel is compiled on first use (about 1.5 min with g++) into
``$PTPIN_CACHE`` (default ``~/.cache/ptpin``) and reused; it needs a C++17
compiler and the Eigen headers (``pip install cmeel-eigen``, in the ``fast``
extra). :func:`available` says whether it can be built here. The cache is
keyed by the kernel's source, the compiler (path and version), the flags,
the Python and the Pinocchio install (prefix and version), so installs that
share a cache never load each other's kernel; a build holds a file lock (one
compile per key, however many processes start at once); a file whose bytes
differ from what was built (damaged, or put there by something else) is
rebuilt; a cache that cannot be written falls back to a private temporary
folder with a :class:`~ptpin.errors.KernelCacheWarning`. Failures are a
:class:`~ptpin.errors.KernelBuildError` carrying the compiler's output.

:func:`simulate_batch` runs B such loops at once (OpenMP over the items),
scored as :meth:`ptpin.batch.BatchSimulator.run` scores them.

Supported: a :class:`~ptpin.controllers.PrescribedTimeController` with
``saturation="scale"``, a :class:`~ptpin.trajectories.Sinusoid`
reference, no disturbance or a
:class:`~ptpin.plant.SinusoidalDisturbance`, control step = physics step.
Anything else raises :class:`~ptpin.errors.ConfigurationError` naming it.

Not modelled: hard stops (:mod:`ptpin.joint_stops`). The compiled loops let
joints pass their position limits: :func:`simulate` equals
``Simulator(plant, stops=False)`` and :func:`simulate_batch` equals
``BatchSimulator(plant, B, stops=False)``, not the defaults (stops on); the
sweep therefore runs the numpy batch, never this one.
"""

from __future__ import annotations

import ctypes
import fcntl
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ._validation import check_real
from .errors import (
    ConfigurationError,
    KernelBuildError,
    KernelCacheWarning,
    PtpinError,
    SimulationDivergedError,
)
from .joint_friction import JointFriction
from .observer import LinearESOParams
from .plant import SinusoidalDisturbance
from .result import SimulationResult
from .robot import Robot
from .trajectories import Sinusoid

__all__ = ["INTERNALS", "available", "build", "simulate", "simulate_batch"]

_SOURCE = Path(__file__).parent / "_fast" / "kernel.cpp"
_DEFINES = (
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
    "-DNDEBUG",
)
#: Controller internals the compiled loop logs (a subset of the Python report()).
INTERNALS = ("e1", "eta", "xi1", "xi2", "alpha1", "u", "u_applied", "z2", "z3", "phi1")
_lib: Any = None


def _prefix() -> Path:
    return Path(pin.__file__).resolve().parents[4]  # .../cmeel.prefix


def _compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")


@functools.cache
def _compiler_id(cxx: str) -> str:
    """The compiler's resolved path and ``--version`` text (part of the cache key)."""
    try:
        proc = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as exc:
        raise KernelBuildError(f"the C++ compiler {cxx!r} cannot be run: {exc}") from exc
    return f"{shutil.which(cxx) or cxx}\n{proc.stdout}{proc.stderr}"


def available() -> bool:
    """Whether the kernel can be built (or loaded) here: a C++ compiler, Pinocchio's and Eigen's headers."""
    inc = _prefix() / "include"
    return (
        _compiler() is not None
        and (inc / "pinocchio").is_dir()
        and (inc / "eigen3" / "Eigen").is_dir()
    )


def _sources() -> list[Path]:
    """The kernel's translation units: every ``_fast/*.cpp``."""
    return sorted(_SOURCE.parent.glob("*.cpp"))


def _generated_header() -> str:
    """``ptpin_layout.hpp``, the C++ views of every layout (:mod:`ptpin._fast.schema`)."""
    from ._fast import controller_layouts, plant_layouts
    from ._fast.schema import render_header

    return render_header(plant_layouts.LAYOUTS + controller_layouts.LAYOUTS)


def _command(cxx: str, out: Path, gen: Path = Path("GEN")) -> list[str]:
    """The compile command (``gen``: the folder of the generated header). No RPATH: the
    kernel finds libboost_serialization through the copy the running Pinocchio loaded
    (see :func:`_preload`), never through the folder of whichever install built it."""
    prefix = _prefix()
    return [
        cxx, "-O2", "-std=c++17", "-fPIC", "-shared", *_DEFINES,
        f"-I{prefix / 'include'}", f"-I{prefix / 'include' / 'eigen3'}", f"-I{gen}",
        f"-I{_SOURCE.parent}", "-fopenmp", *map(str, _sources()), "-o", str(out),
        f"-L{prefix / 'lib'}", "-lboost_serialization",
    ]  # fmt: skip


def _key(cxx: str) -> str:
    """Cache key: kernel source, compiler (path and version), flags, Python, and the
    Pinocchio install (prefix and version) the kernel is compiled against."""
    h = hashlib.sha256()
    sources = {str(p) for p in _sources()}
    flags = [a for a in _command(cxx, Path("OUT")) if a not in sources]
    texts = [p.read_bytes() for p in sorted(_SOURCE.parent.glob("*.[ch]pp"))]
    parts = (
        *texts,
        _generated_header().encode(),
        _compiler_id(cxx).encode(),
        "\0".join(flags).encode(),
        f"{sys.version}\0{sys.implementation.cache_tag}\0{sys.platform}".encode(),
        f"{_prefix()}\0{pin.__version__}".encode(),
    )
    for part in parts:
        h.update(len(part).to_bytes(8, "little") + part)
    return h.hexdigest()[:24]


_private_cache: dict[str, Path] = {}


def _cache_dir() -> Path:
    """``$PTPIN_CACHE`` (default ``~/.cache/ptpin``), or, if it cannot be written, a
    private temporary folder for this process (with a :class:`KernelCacheWarning`)."""
    base = Path(os.environ.get("PTPIN_CACHE", Path.home() / ".cache" / "ptpin")).expanduser()
    if str(base) in _private_cache:
        return _private_cache[str(base)]
    try:
        base.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=base):
            pass
        return base
    except OSError as exc:
        private = Path(tempfile.mkdtemp(prefix="ptpin-kernel-"))
        warnings.warn(
            KernelCacheWarning(
                f"the kernel cache {str(base)!r} cannot be written ({exc.strerror or exc}); "
                f"building into the private folder {str(private)!r} instead (set PTPIN_CACHE "
                "to a writable folder to keep the kernel between runs)"
            ),
            stacklevel=3,
        )
        _private_cache[str(base)] = private
        return private


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _valid(lib: Path, key: str) -> bool:
    """Whether ``lib`` is the kernel this key describes, byte for byte as built."""
    try:
        manifest = json.loads(lib.with_suffix(".json").read_text())
        return manifest.get("key") == key and manifest.get("sha256") == _digest(lib)
    except (OSError, ValueError, AttributeError):
        return False


def _cached_path() -> Path:
    cxx = _compiler()
    if cxx is None:
        raise KernelBuildError(
            "the compiled kernel needs a C++17 compiler (g++) and Eigen's headers: "
            "pip install 'ptpin[fast]' (cmeel-eigen) and install g++"
        )
    return _cache_dir() / f"kernel-{_key(cxx)}.so"


def build(*, verbose: bool = False) -> Path:
    """Compile the kernel once, under a file lock; later calls (any process) return
    the cached library. A damaged or foreign file in its place is rebuilt.

    Raises:
        KernelBuildError: No compiler or headers, or the compilation failed
            (``.output`` holds the compiler's output).
    """
    out = _cached_path()
    key = out.stem.removeprefix("kernel-")
    if _valid(out, key):
        return out
    cxx = _compiler()
    assert cxx is not None
    if not (_prefix() / "include" / "eigen3").is_dir():
        raise KernelBuildError(
            "the compiled kernel needs Eigen's headers: pip install 'ptpin[fast]' (cmeel-eigen)"
        )
    with open(out.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one build per key at a time, across processes
        if _valid(out, key):  # another process built it while we waited
            return out
        _compile(cxx, out, key, verbose)
    return out


def _compile(cxx: str, out: Path, key: str, verbose: bool) -> None:
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    if verbose:
        print("ptpin.fast: compiling the kernel (about 1.5 min)...", file=sys.stderr)
    try:
        gen = Path(tempfile.mkdtemp(prefix="ptpin-gen-"))
        (gen / "ptpin_layout.hpp").write_text(_generated_header())
        proc = subprocess.run(_command(cxx, tmp, gen), capture_output=True, text=True)
        shutil.rmtree(gen, ignore_errors=True)
        if proc.returncode != 0 or not tmp.is_file():
            output = proc.stdout + proc.stderr
            raise KernelBuildError(
                f"compiling the kernel with {cxx!r} failed (exit {proc.returncode}):\n{output[-4000:]}",
                output=output,
            )
        manifest = {"key": key, "sha256": _digest(tmp), "compiler": _compiler_id(cxx).strip(),
                    "prefix": str(_prefix()), "python": sys.version}  # fmt: skip
        tmp.replace(out)
        out.with_suffix(".json.tmp").write_text(json.dumps(manifest, indent=1))
        out.with_suffix(".json.tmp").replace(out.with_suffix(".json"))
    finally:
        tmp.unlink(missing_ok=True)


def _preload() -> None:
    """Load the Pinocchio install's libboost_serialization globally, so that the
    kernel (built without RPATH) binds to the running install's copy."""
    for lib in sorted((_prefix() / "lib").glob("libboost_serialization.so*")):
        try:
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            return
        except OSError:
            continue


def _load() -> Any:
    global _lib
    if _lib is None:
        path = build(verbose=True)
        _preload()
        try:
            lib = ctypes.CDLL(str(path))
            f, g = lib.ptpin_simulate, lib.ptpin_simulate_batch
        except (OSError, AttributeError) as exc:
            raise KernelBuildError(
                f"the compiled kernel {str(path)!r} cannot be loaded: {exc}; delete it to rebuild",
                output=str(exc),
            ) from exc
        dp = ctypes.POINTER(ctypes.c_double)
        f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_double, dp, dp,
                      ctypes.POINTER(ctypes.c_int), dp, dp, dp, dp, dp, dp, dp, dp,
                      ctypes.POINTER(ctypes.c_ubyte), dp, dp, ctypes.c_char_p, ctypes.c_int]  # fmt: skip
        f.restype = ctypes.c_int
        lp = ctypes.POINTER(ctypes.c_longlong)
        g.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                      dp, dp, ctypes.POINTER(ctypes.c_int), dp, dp, dp, ctypes.c_double, lp, lp, lp,
                      dp, dp, dp, dp, dp, ctypes.c_char_p, ctypes.c_int]  # fmt: skip
        g.restype = ctypes.c_int
        _lib = lib
    return _lib


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def simulate(
    plant: Robot,
    controller: Any,
    reference: Sinusoid,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: SinusoidalDisturbance | None = None,
    saturate: bool = True,
    friction_smoothing: float = 0.01,
    max_velocity: float = 1e3,
) -> SimulationResult:
    """Run the closed loop compiled; the arguments mean what they mean for
    :meth:`ptpin.Simulator.run` (``dt`` is the controller's). No hard stops:
    the plant is that of ``Simulator(plant, stops=False)``.

    Raises:
        ConfigurationError: Something this path does not support (named).
        SimulationDivergedError: As the Python simulator, with the log so far.
    """
    _check_inputs(plant, controller, reference, disturbance, batch=False)
    robot = controller.robot
    n, nq, dt = robot.nv, robot.nq, controller.dt
    n_steps = _steps(duration, dt)
    q, v = _initial_state(plant, q0, v0, None)
    controller.reset(
        0.0, q.copy(), v.copy(), ref=reference(0.0)
    )  # A2, eta0, observer and LTD start

    scal, per, qidx = _pack(
        plant, controller, reference, disturbance, saturate, friction_smoothing, max_velocity
    )
    o, lt = controller.observer, controller.ltd
    state = np.concatenate([q, v, o.z1, o.z2, o.z3, lt.value, lt.rate]).astype(float)
    log = {
        "t": np.zeros(n_steps), "q": np.zeros((n_steps, nq)), "v": np.zeros((n_steps, n)),
        "ddq": np.zeros((n_steps, n)), "ref": np.zeros((n_steps, 3, n)), "tau_cmd": np.zeros((n_steps, n)),
        "tau": np.zeros((n_steps, n)), "sat": np.zeros((n_steps, n), dtype=np.uint8),
        "dist": np.zeros((n_steps, n)), "int": np.zeros((n_steps, len(INTERNALS), n)),
    }  # fmt: skip
    err = ctypes.create_string_buffer(2048)
    ret = _load().ptpin_simulate(
        robot.model.saveToString().encode(), plant.model.saveToString().encode(), n_steps, dt,
        _ptr(scal), _ptr(np.ascontiguousarray(per)), qidx.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
        _ptr(state), _ptr(log["t"]), _ptr(log["q"]), _ptr(log["v"]), _ptr(log["ddq"]), _ptr(log["ref"]),
        _ptr(log["tau_cmd"]), _ptr(log["tau"]), log["sat"].ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)),
        _ptr(log["dist"]), _ptr(log["int"]), err, len(err),
    )  # fmt: skip
    if ret == -1000000000:
        raise PtpinError(f"the compiled kernel failed: {err.value.decode()}")
    k = ret if ret >= 0 else -ret
    result = _result(plant, controller, log, k, dt, duration)
    if ret < 0:
        raise _diverged(state, nq, n, k * dt, dt, max_velocity, result)
    return result


def _diverged(state, nq, n, t, dt, max_velocity, result) -> SimulationDivergedError:
    """The divergence error of the single compiled run, as the Python simulator's."""
    qn, vn = state[:nq].copy(), state[nq : nq + n].copy()
    return SimulationDivergedError(
        f"simulation diverged at t = {t:.6g} s: q = {np.array2string(qn, precision=4)}, "
        f"v = {np.array2string(vn, precision=4)} (non-finite or |v| > {max_velocity} rad/s); "
        f"the result up to t = {t - dt:.6g} s is in .result",
        t=t, q=qn, v=vn, result=result,
    )  # fmt: skip


def _result(
    plant: Robot, controller: Any, log: dict[str, np.ndarray], k: int, dt: float, duration: float
) -> SimulationResult:
    from .simulator import Simulator

    robot = controller.robot
    q, ref = log["q"][:k], log["ref"][:k]
    theta = robot.joint_positions(q)
    meta = Simulator(plant, dt=dt, stops=False).metadata(dt, duration)  # no stops compiled
    meta["controller"] = controller.describe()
    meta["backend"] = "compiled"
    ints = {name: log["int"][:k, i].copy() for i, name in enumerate(INTERNALS)}
    return SimulationResult(
        t=log["t"][:k].copy(), q=q.copy(), v=log["v"][:k].copy(), ddq=log["ddq"][:k].copy(),
        q_ref=ref[:, 0].copy(), v_ref=ref[:, 1].copy(), a_ref=ref[:, 2].copy(),
        tau_cmd=log["tau_cmd"][:k].copy(), tau=log["tau"][:k].copy(), saturated=log["sat"][:k].astype(bool),
        disturbance=log["dist"][:k].copy(), joint_pos=theta, error=robot.joint_error(q, ref[:, 0]),
        internals=ints, meta=meta,
    )  # fmt: skip


def _check_inputs(
    plant: Robot, controller: Any, reference: Any, disturbance: Any, *, batch: bool
) -> None:
    """Refuse, by name, what the compiled loop does not run."""
    from .controllers.prescribed_time import PrescribedTimeController

    if (
        not isinstance(controller, PrescribedTimeController)
        or (controller.batch is not None) != batch
    ):
        want = "built with batch=B" if batch else "for one robot (not a batch)"
        raise ConfigurationError(
            f"ptpin.fast runs one PrescribedTimeController {want}, got {controller!r}"
        )
    if controller.params.saturate and controller.params.saturation != "scale":
        raise ConfigurationError('ptpin.fast supports saturation="scale" only')
    if not isinstance(reference, Sinusoid) or (not batch and reference.amplitude.ndim != 1):
        raise ConfigurationError(
            "ptpin.fast needs a Sinusoid reference" + ("" if batch else " with one value per joint")
        )
    if disturbance is not None and not isinstance(disturbance, SinusoidalDisturbance):
        raise ConfigurationError("ptpin.fast takes no disturbance or a SinusoidalDisturbance")
    robot = controller.robot
    if plant.nv != robot.nv or plant.nq != robot.nq:
        raise ConfigurationError(
            f"plant {plant.name!r} and controller model {robot.name!r} differ in size"
        )


def _initial_state(
    plant: Robot, q0: Any, v0: Any, batch: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """q0 [nq] and v0 [nv] (or (B, nq), (B, nv), broadcast), checked: shape, finite,
    continuous joints on the unit circle; a ConfigurationError naming what is wrong."""
    nq, nv = plant.nq, plant.nv
    out = []
    for name, value, size in (("q0", plant.q0 if q0 is None else q0, nq), ("v0", v0, nv)):
        value = np.zeros(size) if value is None else value
        shape = (size,) if batch is None else (batch, size)
        arr = np.asarray(value, dtype=float)
        if arr.shape not in ((size,), shape):
            raise ConfigurationError(
                f"{name} must have shape {shape if batch is None else f'({size},) or {shape}'}, "
                f"got {arr.shape}"
            )
        arr = np.array(np.broadcast_to(arr, shape), dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ConfigurationError(f"{name} must be finite, got {arr.tolist()}")
        out.append(arr)
    q = out[0]
    if plant.one_dof and not np.allclose(_round_trip(plant, q), q, atol=1e-6):
        raise ConfigurationError(
            "q0 of a continuous joint must be (cos, sin) of an angle; use robot.configuration(angles)"
        )
    return q, out[1]


def _round_trip(plant: Robot, q: np.ndarray) -> np.ndarray:
    theta = plant.joint_positions(q)
    rows = np.atleast_2d(theta)
    back = np.array([plant.configuration(th) for th in rows])
    return back.reshape(q.shape)


def _steps(duration: float, dt: float) -> int:
    duration = check_real("duration", duration, gt=0, unit="s")
    n_steps = round(duration / dt)
    if n_steps < 1:
        raise ConfigurationError(f"duration must be at least one step dt={dt} s, got {duration}")
    return n_steps


def _pack(plant, controller, reference, disturbance, saturate, friction_smoothing, max_velocity):
    """Scalars, per-joint blocks ((P, n), or (B, P, n) for a batch) and q indices for the kernel."""
    from .observer import PTESOParams

    p = controller.params
    robot = controller.robot
    n = robot.nv
    obs = p.observer
    if isinstance(obs, LinearESOParams):
        kind, G, C = 2.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        w = obs.bandwidth
        B = (3 * w, 3 * w * w, w**3)
    else:
        assert isinstance(obs, PTESOParams)
        kind = 1.0 if obs.after_t_F == "linear" else 0.0
        G = (obs.G1, obs.G2, obs.G3)
        C = (obs.k1 * obs.K ** (1 / 3), obs.k2 * obs.K ** (2 / 3), obs.k3 * obs.K)
        B = (0.0, 0.0, 0.0)
    cf = controller.friction
    pf = JointFriction(damping=plant.damping, coulomb=plant.friction, smoothing=friction_smoothing)
    w_after = controller.observer.w_after if isinstance(obs, PTESOParams) else 1.0
    comp = {"none": 0.0, "gravity": 1.0, "full": 2.0}[p.compensation]
    rho_max = np.broadcast_to(
        np.asarray(controller.rho_max, dtype=float), (controller.batch or 1, 1)
    )
    if np.ptp(rho_max) > 0:
        raise ConfigurationError(
            "ptpin.fast needs one rho_max for the whole batch (give the items equal bounds)"
        )
    scal = np.array(
        [p.T, p.m, float(rho_max.flat[0]), controller.w_max, w_after, controller.t_F if np.isfinite(controller.t_F) else 1e300,
         kind, *G, *C, *B, p.barrier_margin, comp, cf.smoothing, pf.smoothing,
         float(controller.saturates), float(saturate and np.isfinite(plant.effort_limit).any()), max_velocity,
         float(cf.has_coulomb), float(pf.has_coulomb), float(cf.active), float(pf.active)],
        dtype=float,
    )  # fmt: skip
    g = controller.gains.as_dict()
    zero = np.zeros(n)
    dist = (
        (disturbance.amplitude, disturbance.angular_frequency, disturbance.offset)
        if disturbance is not None
        else (zero, zero, zero)
    )
    per = np.stack(
        [np.broadcast_to(np.asarray(x, dtype=float), controller.shape) for x in (
            controller.performance.eta0, g["eta_T"], g["k_eta"], g["c_eta"], g["k_alpha"], g["c_alpha"],
            g["k_u"], g["c_u"], g["L2"], g["r1"], cf.damping, cf.coulomb, pf.damping, pf.coulomb,
            robot.effort_limit, plant.effort_limit,
            reference.amplitude, 2 * np.pi * reference.frequency, reference.phase, reference.offset,
            *dist, robot.continuous.astype(float),
            np.asarray(robot.model.armature, dtype=float), np.asarray(plant.model.armature, dtype=float),
        )],
        axis=-2,
    )  # fmt: skip
    per = np.ascontiguousarray(np.where(np.isfinite(per), per, 1e300))
    qidx = np.zeros(n, dtype=np.intc)
    for jid in range(1, robot.model.njoints):
        j = robot.model.joints[jid]
        qidx[j.idx_v] = j.idx_q
    return scal, per, qidx


def _batch_kernel(plant, controller, n_steps, packed, state, T, threads) -> dict[str, np.ndarray]:
    """Run the compiled batch in place on ``state``; its running scores by name."""
    robot, Bn, dt = controller.robot, controller.batch, controller.dt
    n = robot.nv
    scal, per, qidx = packed
    lo, hi = robot.position_limits
    lo = np.where(np.isfinite(lo), lo, -1e300)
    hi = np.where(np.isfinite(hi), hi, 1e300)
    bound, limits, n_after = np.zeros(Bn, np.int64), np.zeros(Bn, np.int64), np.zeros(Bn, np.int64)
    max_e, sum_e2, max_tau, sat = (np.zeros((Bn, n)) for _ in range(4))
    diverged = np.full(Bn, np.nan)
    err = ctypes.create_string_buffer(2048)
    lp = ctypes.POINTER(ctypes.c_longlong)
    ret = _load().ptpin_simulate_batch(
        robot.model.saveToString().encode(), plant.model.saveToString().encode(), Bn,
        threads, n_steps, dt, _ptr(scal), _ptr(per),
        qidx.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), _ptr(state), _ptr(lo), _ptr(hi), T,
        bound.ctypes.data_as(lp), limits.ctypes.data_as(lp), n_after.ctypes.data_as(lp),
        _ptr(max_e), _ptr(sum_e2), _ptr(max_tau), _ptr(sat), _ptr(diverged), err, len(err),
    )  # fmt: skip
    if ret < 0:
        raise PtpinError(f"the compiled kernel failed: {err.value.decode()}")
    return {
        "bound": bound, "limits": limits, "max_e": max_e, "sum_e2": sum_e2, "n_after": n_after,
        "max_tau": max_tau, "sat_count": sat, "diverged_at": diverged,
    }  # fmt: skip


def simulate_batch(
    plant: Robot,
    controller: Any,
    reference: Sinusoid,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: SinusoidalDisturbance | None = None,
    T: float | None = None,
    saturate: bool = True,
    friction_smoothing: float = 0.01,
    max_velocity: float = 1e3,
    num_threads: int | None = None,
) -> Any:
    """B runs at once, compiled, scored as :meth:`ptpin.batch.BatchSimulator.run` scores them.

    The controller is built with ``batch=B``; reference and disturbance
    parameters may have shape (B, n). Items run in parallel (OpenMP, one
    item per thread at a time). Returns a :class:`~ptpin.batch.BatchResult`
    (without a log; a diverged item keeps its state at divergence).

    No hard stops: joints pass their position limits, as in
    ``BatchSimulator(plant, B, stops=False)`` (the numpy batch's default
    models them); ``stop_contacts`` is ``nan`` here.
    """
    from .batch import BatchResult
    from .dynamics import default_threads

    _check_inputs(plant, controller, reference, disturbance, batch=True)
    robot, Bn = controller.robot, controller.batch
    n, nq, dt = robot.nv, robot.nq, controller.dt
    q, v = _initial_state(plant, q0, v0, Bn)
    controller.reset(0.0, q.copy(), v.copy(), ref=reference(0.0))
    scal, per, qidx = _pack(
        plant, controller, reference, disturbance, saturate, friction_smoothing, max_velocity
    )
    o, lt = controller.observer, controller.ltd
    state = np.ascontiguousarray(
        np.concatenate(
            [q, v, *(np.broadcast_to(x, (Bn, n)) for x in (o.z1, o.z2, o.z3, lt.value, lt.rate))],
            axis=1,
        )
    )
    n_steps = _steps(duration, dt)
    T = float(controller.params.T) if T is None else float(T)
    threads = int(num_threads or default_threads())
    scores = _batch_kernel(plant, controller, n_steps, (scal, per, qidx), state, T, threads)
    return BatchResult.from_scores(
        t_end=n_steps * dt,
        n_steps=n_steps,
        **scores,
        q=state[:, :nq].copy(),
        v=state[:, nq : nq + n].copy(),
    )
