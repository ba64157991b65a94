"""The compiled kernel's build: compiler, flags, cache and loading.

The kernel (``_fast/*.cpp``) is compiled on first use or by ``ptpin kernel build``
into ``$PTPIN_CACHE`` (default ``~/.cache/ptpin``) and reused; it needs a C++17
compiler and the Eigen headers (``pip install cmeel-eigen``, in the ``fast``
extra). :func:`available` says whether it can be built here, :func:`is_built`
whether it is. The cache is keyed by the kernel's sources (not their folder),
the generated layout header, the compiler (path and version), the flags, the
Python and the Pinocchio install (prefix and version), so installs that share
a cache never load each other's kernel; a build holds a file lock (one compile
per key, however many processes start at once); a file whose bytes differ from
what was built (damaged, or put there by something else) is rebuilt; a cache
that cannot be written falls back to a private temporary folder with a
:class:`~ptpin.errors.KernelCacheWarning`. Failures are a
:class:`~ptpin.errors.KernelBuildError` carrying the compiler's output.

The C entries' ctypes signatures come from one table (:data:`SIGNATURES`).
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

import pinocchio as pin

from ..errors import KernelBuildError, KernelCacheWarning

__all__ = ["NOT_BUILT", "available", "build", "is_built", "load", "status"]

_SOURCE = Path(__file__).parent / "kernel.cpp"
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
    """``ptpin_layout.hpp``, the C++ views of every layout and the enums of every set of
    dispatch codes (:mod:`ptpin._fast.schema`)."""
    from . import controller_layouts, plant_layouts
    from .schema import render_header

    return render_header(
        plant_layouts.LAYOUTS + controller_layouts.LAYOUTS,
        plant_layouts.CODES + controller_layouts.CODES,
    )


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
    (``_fast/pin_util.hpp``), which keeps the build under a minute (docs/benchmarks.md)."""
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
        print("ptpin: compiling the kernel (under a minute)...", file=sys.stderr)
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
SIGNATURES = {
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
    """Set every entry's ctypes signature from :data:`SIGNATURES`."""
    for name, sig in SIGNATURES.items():
        ret, args = sig.split(":")
        fn = getattr(lib, name)
        fn.restype = _CTYPES[ret]
        fn.argtypes = [_CTYPES[c] for c in args]


def load() -> Any:
    """The kernel, built if need be, loaded once per process with its signatures set."""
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


def status() -> str:
    """The kernel's state here: built (and where), buildable, or not buildable (why)."""
    if not available():
        return "cannot be built here (needs g++ and Eigen's headers: pip install 'ptpin[fast]')"
    if is_built():
        return f"built ({_cached_path()})"
    return "not built (ptpin kernel build: under a minute, makes runs ~10x faster)"
