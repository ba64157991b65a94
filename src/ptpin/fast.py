"""The compiled closed loop: the built-in controllers and the simulator in C++.

:class:`~ptpin.simulator.Simulator` and :class:`~ptpin.batch.BatchSimulator`
run their loop here (``backend="auto"``, the default, when the kernel is
already built and supports the run; ``backend="compiled"`` to require it)
with the same arithmetic as their Python loops, on Pinocchio's C++ API, so
that a step costs a few ``pin.aba`` calls instead of some forty numpy
operations. Results equal the Python ones to floating-point tolerance
(``tests/test_fast*.py``): the same log (:class:`~ptpin.result.SimulationResult`,
with the controller's compiled internals), the same scores
(:data:`ptpin.scores.SCHEMA`, streaming metrics) and the same divergence
semantics (a single run raises
:class:`~ptpin.errors.SimulationDivergedError` with the log so far; a batch
item keeps its state at divergence and is no longer scored).

Supported (:func:`unsupported` names what is not):

- every built-in controller that :mod:`ptpin._fast.controller_layouts` packs
  (its C++ twin in ``_fast/controllers.cpp``); a user's own controller or an
  unsupported option runs in Python;
- the measurement models :class:`~ptpin.measurement.Noisy` and
  :class:`~ptpin.measurement.Delayed`, nested either way, in single runs (the
  noise drawn in Python by the wrapper's own stream, so runs equal the Python
  ones; a batch has no measurement wrappers); another wrapper runs in Python;
- every reference: it is sampled in Python at the control instants
  (``sample_many``, vectorised for the built-in trajectories) into a table;
- no disturbance, a sinusoidal one (:class:`~ptpin.plant.SinusoidalDisturbance`,
  :class:`~ptpin.scenarios.PhasedSinusoid`: parameters, per item in a batch)
  or any marked ``time_only = True`` (sampled at the physics instants, e.g.
  :class:`~ptpin.plant.StepDisturbance`); one that may read (q, v) runs in Python;
- the Pinocchio plant with semi-implicit Euler: effort saturation, URDF
  damping and Coulomb friction (also in batches), armature, the hard stops of
  :mod:`ptpin.joint_stops`, mimic joints, continuous joints; a control period
  that is a multiple of the physics step (zero-order hold), ``log_every``.
  Not compiled: RK4, the MuJoCo plant, live views (``on_sample``), batch logs.

The kernel is compiled on first use or by ``ptpin kernel build`` (about
40 s with g++) into ``$PTPIN_CACHE`` (default ``~/.cache/ptpin``) and reused; it
needs a C++17 compiler and the Eigen headers (``pip install cmeel-eigen``, in
the ``fast`` extra). :func:`available` says whether it can be built here,
:func:`is_built` whether it is. The cache is keyed by the kernel's sources
(not their folder), the generated layout header, the compiler (path and
version), the flags, the Python and the Pinocchio install (prefix and
version), so installs that share a cache never load each other's kernel; a
build holds a file lock (one compile per key, however many processes start
at once); a file whose bytes differ from what was built (damaged, or put
there by something else) is rebuilt; a cache that cannot be written falls
back to a private temporary folder with a
:class:`~ptpin.errors.KernelCacheWarning`. Failures are a
:class:`~ptpin.errors.KernelBuildError` carrying the compiler's output.

Every block of numbers that crosses into the kernel has one definition
(:mod:`ptpin._fast.schema`: ``plant_layouts``, ``controller_layouts``), and
the C entries' ctypes signatures come from one table (:data:`_SIGNATURES`).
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
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ._fast.controller_layouts import INTERNALS as _LAW_INTERNALS
from .errors import ConfigurationError, KernelBuildError, KernelCacheWarning, PtpinError
from .joint_friction import SMOOTHING
from .result import SimulationResult
from .robot import Robot

__all__ = [
    "INTERNALS",
    "NOT_BUILT",
    "CompiledRun",
    "available",
    "build",
    "is_built",
    "loop_line",
    "loop_notice",
    "plant_step",
    "run_batch_loop",
    "run_loop",
    "simulate",
    "simulate_batch",
    "status",
    "unsupported",
]

_SOURCE = Path(__file__).parent / "_fast" / "kernel.cpp"
_DEFINES = (
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
    "-DNDEBUG",
    # call Pinocchio's algorithms as compiled in libpinocchio_default (see _fast/pin_util.hpp)
    "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
)
#: Compiler options besides the defines: no fused multiply-adds, so that the kernel's
#: arithmetic rounds as numpy's does on every target (tests compare them bit for bit).
_FP = ("-ffp-contract=off",)
_lib: Any = None

#: Internals the compiled prescribed-time law logs (the keys of its report()).
INTERNALS: tuple[str, ...] = _LAW_INTERNALS["ptc"]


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
    if _lib is not None:  # loaded already (no look-up of the compiler on every run)
        return True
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
    """The flags of the build, as one command line (``gen``: the folder of the generated
    header); :func:`_run_compiler` runs it on one unity translation unit.
    No RPATH: the kernel finds libboost_serialization through the copy the running
    Pinocchio loaded (see :func:`_preload`), never through the folder of whichever
    install built it."""
    return [cxx, *_compile_flags(gen), *map(str, _sources()), "-o", str(out), *_link_flags()]


def _compile_flags(gen: Path) -> list[str]:
    prefix = _prefix()
    return [
        "-O2", "-std=c++17", "-fPIC", *_FP, *_DEFINES, f"-I{prefix / 'include'}",
        f"-I{prefix / 'include' / 'eigen3'}", f"-I{gen}", f"-I{_SOURCE.parent}", "-fopenmp",
    ]  # fmt: skip


def _link_flags() -> list[str]:
    lib = f"-L{_prefix() / 'lib'}"
    return ["-shared", "-fopenmp", lib, "-lpinocchio_default", "-lboost_serialization"]


def _run_compiler(cxx: str, out: Path, gen: Path) -> subprocess.CompletedProcess:
    """Compile the sources as one translation unit (``gen/unity.cpp`` includes each) and
    link it into ``out``. One unit parses Pinocchio's headers and instantiates the model's
    (de)serialisation once; the algorithms come compiled from libpinocchio_default
    (``_fast/pin_util.hpp``): 35 s here, where instantiating them in the kernel took 2.5 min."""
    unity = gen / "unity.cpp"
    unity.write_text("".join(f'#include "{src.name}"\n' for src in _sources()))
    command = [cxx, *_compile_flags(gen), str(unity), "-o", str(out), *_link_flags()]
    return subprocess.run(command, capture_output=True, text=True)


#: How the sources become one library (part of the cache key): one unity unit.
_BUILD = "unity-1"


def _key(cxx: str) -> str:
    """Cache key: kernel source, compiler (path and version), flags, Python, and the
    Pinocchio install (prefix and version) the kernel is compiled against."""
    h = hashlib.sha256()
    # the sources' bytes are hashed, not their folder: every checkout of one commit
    # shares one kernel
    skip = {str(p) for p in _sources()} | {f"-I{_SOURCE.parent}"}
    flags = [a for a in _command(cxx, Path("OUT")) if a not in skip]
    texts = [p.read_bytes() for p in sorted(_SOURCE.parent.glob("*.[ch]pp"))]
    parts = (
        _BUILD.encode(),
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
        print("ptpin.fast: compiling the kernel (under a minute)...", file=sys.stderr)
    try:
        gen = Path(tempfile.mkdtemp(prefix="ptpin-gen-"))
        (gen / "ptpin_layout.hpp").write_text(_generated_header())
        proc = _run_compiler(cxx, tmp, gen)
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
    """Load the Pinocchio install's libboost_serialization and libpinocchio_default
    globally, so that the kernel (built without RPATH) binds to the running install's
    copies (the ones ``import pinocchio`` loaded)."""
    for pattern in ("libboost_serialization.so*", "libpinocchio_default.so*"):
        for lib in sorted((_prefix() / "lib").glob(pattern)):
            try:
                ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                break
            except OSError:
                continue


#: The kernel's C entries: return type, then argument types, one letter each
#: (s char*, d double*, D double, i int, n int*, b unsigned char*, l long long*).
_SIGNATURES = {
    "ptpin_plant_step": "i:sdddddddddbbsi",
    "ptpin_controller_run": "i:sidi" + "d" * 8 + "si",
    "ptpin_simulate": "i:ssi" + "d" * 18 + "bbdsi",
    "ptpin_simulate_batch": "i:ssiiidi" + "d" * 7 + "si",
}
_CTYPES = {
    "s": ctypes.c_char_p, "d": ctypes.POINTER(ctypes.c_double), "D": ctypes.c_double,
    "i": ctypes.c_int, "n": ctypes.POINTER(ctypes.c_int), "b": ctypes.POINTER(ctypes.c_ubyte),
    "l": ctypes.POINTER(ctypes.c_longlong),
}  # fmt: skip


def _bind(lib: Any) -> None:
    """Set every entry's ctypes signature from :data:`_SIGNATURES`."""
    for name, sig in _SIGNATURES.items():
        ret, args = sig.split(":")
        fn = getattr(lib, name)
        fn.restype = _CTYPES[ret]
        fn.argtypes = [_CTYPES[c] for c in args]


def _load() -> Any:
    global _lib
    if _lib is None:
        path = build(verbose=True)
        _preload()
        try:
            lib = ctypes.CDLL(str(path))
            _bind(lib)
        except (OSError, AttributeError) as exc:
            raise KernelBuildError(
                f"the compiled kernel {str(path)!r} cannot be loaded: {exc}; delete it to rebuild",
                output=str(exc),
            ) from exc
        _lib = lib
    return _lib


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def is_built() -> bool:
    """Whether the kernel for this install is already compiled (in the cache), so
    that using it starts no compilation."""
    if _lib is not None:
        return True
    try:
        out = _cached_path()
    except (KernelBuildError, OSError):
        return False
    return _valid(out, out.stem.removeprefix("kernel-"))


#: Why "auto" does not use a kernel that is not built yet (the CLI prints it).
NOT_BUILT = "kernel not built: ptpin kernel build, under a minute, makes runs ~10x faster"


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
    from ._fast import inputs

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
    if need_built and not is_built():
        return NOT_BUILT
    return None


def _measurement_reason(sim: Any, controller: Any) -> str | None:
    """Why the controller's measurement model is not compiled (``None``: it is, or it has none)."""
    from ._fast import inputs
    from .measurement import Noisy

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
    from ._fast.controller_layouts import pack_controller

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
    from ._fast import inputs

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
    contiguous array the result keeps as it is (kernel.cpp, Log)."""
    rows = n_log
    return {
        "t": np.zeros(rows), "q": np.zeros((rows, nq)), "v": np.zeros((rows, n)),
        "ddq": np.zeros((rows, n)), "ref": np.zeros((3, rows, n)), "tau_cmd": np.zeros((rows, n)),
        "tau": np.zeros((rows, n)), "dist": np.zeros((rows, n)),
        "int": np.zeros((max(n_int, 1), rows, n)),
        "sat": np.zeros((rows, n), dtype=np.uint8), "contact": np.zeros((rows, n), dtype=np.uint8),
    }  # fmt: skip


def _ubytes(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte))


def _call_simulate(sim, model, packed, blocks, tables, state, log) -> int:
    """ptpin_simulate with the controller's model ``model`` (a Robot) and ``blocks`` =
    (run, item, scores, measure blocks, noise tables)."""
    from ._fast import inputs

    err = ctypes.create_string_buffer(2048)
    params = np.ascontiguousarray(packed.params, dtype=float).reshape(-1)
    plant, (run, item, scores, measure, noise) = inputs.plant_block(sim), blocks
    dist = None if tables.dist is None else _ptr(tables.dist)
    ret = _load().ptpin_simulate(
        *_model_texts(model, sim.robot), int(packed.kind), _ptr(params), _ptr(plant),
        _ptr(run), _ptr(item), _ptr(tables.ref), dist, _ptr(measure), _ptr(noise), _ptr(state),
        *(_ptr(log[k]) for k in ("t", "q", "v", "ddq", "ref", "tau_cmd", "tau", "dist", "int")),
        _ubytes(log["sat"]), _ubytes(log["contact"]), _ptr(scores), err, len(err),
    )  # fmt: skip
    if ret == -1000000000:
        raise PtpinError(f"the compiled kernel failed: {err.value.decode()}")
    return ret


def _model_text(robot: Robot) -> bytes:
    return robot.model.saveToString().encode()


def _model_texts(controller_robot: Robot, plant: Robot) -> tuple[bytes, bytes]:
    """The two models' texts, serialised once when they are the same model."""
    text = _model_text(controller_robot)
    return text, (text if plant.model is controller_robot.model else _model_text(plant))


def _internals(values: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The logged internals by name, (N, nv), or (N,) for those the Python controller
    reports once per run (the kernel writes them broadcast over the joints)."""
    from ._fast import controller_layouts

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
    from ._fast import inputs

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
    from ._fast import inputs
    from .batch import BatchResult
    from .dynamics import default_threads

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
    ret = _load().ptpin_simulate_batch(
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


def simulate(
    plant: Robot,
    controller: Any,
    reference: Any,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Any = None,
    saturate: bool = True,
    friction_smoothing: float = SMOOTHING,
    max_velocity: float = 1e3,
    dt: float | None = None,
    control_dt: float | None = None,
    stops: Any = True,
    log_every: int = 1,
) -> SimulationResult:
    """Run the closed loop compiled: ``Simulator(plant, dt=..., saturate=...,
    stops=..., backend="compiled").run(controller, reference, duration, ...)``.

    ``dt`` (the physics step) defaults to the controller's control period;
    the other arguments mean what they mean for :class:`~ptpin.simulator.Simulator`
    and its ``run``.

    Raises:
        ConfigurationError: Something the compiled loop does not run (named).
        SimulationDivergedError: As the Python simulator, with the log so far.
    """
    from .simulator import Simulator

    if dt is None:
        dt = getattr(controller, "control_dt", None) or 1e-3
    sim = Simulator(
        plant, dt=dt, saturate=saturate, friction_smoothing=friction_smoothing,
        max_velocity=max_velocity, stops=stops, backend="compiled",
    )  # fmt: skip
    return sim.run(
        controller, reference, duration, q0=q0, v0=v0, disturbance=disturbance,
        control_dt=control_dt, log_every=log_every,
    )  # fmt: skip


def simulate_batch(
    plant: Robot,
    controller: Any,
    reference: Any,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Any = None,
    T: float | None = None,
    saturate: bool = True,
    friction_smoothing: float = SMOOTHING,
    max_velocity: float = 1e3,
    num_threads: int | None = None,
    stops: Any = True,
) -> Any:
    """B runs at once, compiled: ``BatchSimulator(plant, B, ..., backend="compiled").run(...)``.

    The controller is built with ``batch=B``; reference and disturbance
    parameters may have shape (B, n). Items run in parallel (OpenMP, one
    item per thread at a time). Returns a :class:`~ptpin.batch.BatchResult`
    (without a log), equal to the numpy batch's.
    """
    from .batch import BatchSimulator

    sim = BatchSimulator(
        plant, controller.batch, dt=getattr(controller, "control_dt", None) or 1e-3,
        saturate=saturate, num_threads=num_threads, max_velocity=max_velocity,
        friction_smoothing=friction_smoothing, stops=stops, backend="compiled",
    )  # fmt: skip
    return sim.run(controller, reference, duration, q0=q0, v0=v0, disturbance=disturbance, T=T)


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
    from ._fast.inputs import plant_block

    robot = sim.robot
    n, nq = robot.nv, robot.nq
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (q, v, tau_cmd)]
    dist = None if tau_d is None else np.ascontiguousarray(tau_d, dtype=float)
    out = {"q": np.zeros(nq), "v": np.zeros(n), "a": np.zeros(n), "tau": np.zeros(n)}
    flags = {"saturated": np.zeros(n, np.uint8), "contact": np.zeros(n, np.uint8)}
    err = ctypes.create_string_buffer(2048)
    ret = _load().ptpin_plant_step(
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
    if not is_built():
        return loop_line(NOT_BUILT)
    return "compiled (ptpin.fast) for the runs it supports, Python for the others"


def status() -> str:
    """The kernel's state here: built (and where), buildable, or not buildable (why)."""
    if not available():
        return "cannot be built here (needs g++ and Eigen's headers: pip install 'ptpin[fast]')"
    if is_built():
        return f"built ({_cached_path()})"
    return "not built (ptpin kernel build: under a minute, makes runs ~10x faster)"
