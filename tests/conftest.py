"""Shared fixtures and small URDF builders for the tests."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import ptpin

G = 9.81
M_ROD, L_HALF, D_ROD = 1.0, 0.25, 2.0
I_ROD = 4.0 / 3.0 * M_ROD * L_HALF**2


def one_joint_urdf(
    path: Path,
    *,
    axis: str = "0 0 1",
    joint_type: str = "revolute",
    lower: float = -3.0,
    upper: float = 3.0,
    effort: float = 10.0,
    damping: float = 0.0,
    friction: float = 0.0,
    izz: float = 0.1,
    mesh: str | None = None,
) -> Path:
    """A single rotor (inertia izz about z, COM on the axis) written to ``path``."""
    visual = f'<visual><geometry><mesh filename="{mesh}"/></geometry></visual>' if mesh else ""
    limit = (
        f'<limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="5"/>'
        if joint_type != "continuous"
        else f'<limit effort="{effort}" velocity="5"/>'
    )
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="rotor">
  <link name="base"/>
  <link name="wheel">
    <inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="{izz}" iyy="{izz}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>
    {visual}
  </link>
  <joint name="j" type="{joint_type}">
    <parent link="base"/><child link="wheel"/><axis xyz="{axis}"/>
    {limit}
    <dynamics damping="{damping}" friction="{friction}"/>
  </joint>
</robot>
"""
    )
    return path


@pytest.fixture(scope="session")
def single_link() -> ptpin.Robot:
    return ptpin.load_robot("single_link")


def without_damping(robot: ptpin.Robot) -> ptpin.Robot:
    model = robot.model.copy()
    model.damping = np.zeros(model.nv)
    model.friction = np.zeros(model.nv)
    return dataclasses.replace(robot, model=model)


def rod_energy(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Independent energy of the paper's rod: kinetic + potential (theta from horizontal)."""
    return 0.5 * I_ROD * omega**2 + M_ROD * G * L_HALF * np.sin(theta)


_EARLY: dict[str, object] = {}  # the head-start build: its process and private cache


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (the README's ``-n 2``) each worker's parallel kernels (the numpy
    batch's ``rneaInParallel`` / ``abaInParallel``, the compiled batch's OpenMP loop) get
    the worker's share of the cores, ``PTPIN_THREADS`` = cores // workers (at least 1),
    as :func:`ptpin.dynamics.default_threads` gives a sweep's pool workers: two workers
    on two cores each running two threads oversubscribe them, and their kernels then wait
    for each other (test_arrival's batch test: 6.3 CPU-s on two threads, 2.4 on one, on
    a loaded machine). A ``PTPIN_THREADS`` already set is kept; tests/test_threads.py
    checks that the thread count changes no result."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if os.environ.get("PYTEST_XDIST_WORKER") and workers and "PTPIN_THREADS" not in os.environ:
        os.environ["PTPIN_THREADS"] = str(max(1, (os.cpu_count() or 1) // int(workers)))


@pytest.hookimpl(tryfirst=True)  # under xdist: before its workers start (its hook is trylast)
def pytest_sessionstart(session: pytest.Session) -> None:
    """Start compiling a missing kernel at once, in the background and into a private
    cache, so that the compile overlaps the tests that come before the first one asking
    for :func:`kernel`. Until it is published, ``backend="auto"`` sees no
    kernel; it is published between two tests once built (:func:`pytest_runtest_setup`).
    ``PTPIN_NO_EARLY_BUILD=1`` turns it off.

    Under pytest-xdist (the README's ``-n 2``) a kernel published while the other
    worker is inside a test would change that test's ``backend="auto"`` midway: there
    the controlling process starts building a missing kernel into the shared cache as
    the workers start, and each worker waits for that build after collecting and
    before its first test (:func:`pytest_collection_finish`), so the workers'
    start-up and collection overlap the compile and every test finds it built."""
    from ptpin import fast

    if not os.environ.get("PYTEST_XDIST_WORKER") and getattr(
        session.config.option, "numprocesses", None
    ):
        _start_docs_build()
    if os.environ.get("PYTEST_XDIST_WORKER") or not fast.available() or fast.is_built():
        return
    if getattr(session.config.option, "numprocesses", None):  # the xdist controller
        done = Path(tempfile.mkdtemp(prefix="ptpin-xdist-kernel-")) / "done"
        os.environ[_XDIST_BUILD] = str(done)  # the workers, started after this, inherit it
        _EARLY["xdist"] = subprocess.Popen(
            [sys.executable, "-c", _BUILD_THEN_MARK, str(done)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        print("ptpin.fast: compiling the kernel while the workers start", file=sys.stderr)
        return
    if os.environ.get("PTPIN_NO_EARLY_BUILD"):
        return
    private = tempfile.mkdtemp(prefix="ptpin-early-kernel-")
    _EARLY["dir"] = private
    _EARLY["proc"] = subprocess.Popen(
        [sys.executable, "-c", "from ptpin import fast; fast.build()"],
        env={**os.environ, "PTPIN_CACHE": private},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


#: The environment variable naming the folder of the xdist controller's Sphinx build of the
#: docs (tests/test_docs.py's ``site``): ``html/``, then ``rc`` (its exit code) and ``log``.
DOCS_SITE = "PTPIN_TEST_DOCS_SITE"
_DOCS_BUILD = (
    "import json, pathlib, subprocess, sys\n"
    "out, cmd = pathlib.Path(sys.argv[1]), json.loads(sys.argv[2])\n"
    "try:\n"
    "    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=sys.argv[3])\n"
    "    (out / 'log').write_text(p.stdout + p.stderr); rc = p.returncode\n"
    "except Exception as exc:\n"
    "    (out / 'log').write_text(repr(exc)); rc = -1\n"
    "(out / 'rc').write_text(str(rc))\n"
)


def sphinx_command(out: Path) -> list[str]:
    """The docs' HTML build into ``out/html`` (warnings are errors), run from the checkout."""
    docs = Path(__file__).resolve().parents[1] / "docs"
    return [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
            "-d", str(out / "doctrees"), str(docs), str(out / "html")]  # fmt: skip


def _start_docs_build() -> None:
    """The xdist controller: build the docs' HTML once, in the background, for every
    worker (each would otherwise build its own copy for tests/test_docs.py, 20 CPU-s)."""
    import importlib.util

    if not all(importlib.util.find_spec(m) for m in ("sphinx", "myst_nb")):
        return
    root = Path(__file__).resolve().parents[1]
    out = Path(tempfile.mkdtemp(prefix="ptpin-docs-site-"))
    os.environ[DOCS_SITE] = str(out)  # the workers, started after this, inherit it
    _EARLY["docs"] = subprocess.Popen(
        [sys.executable, "-c", _DOCS_BUILD, str(out), json.dumps(sphinx_command(out)), str(root)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


#: The environment variable naming the file the xdist controller's build writes when done.
_XDIST_BUILD = "PTPIN_TEST_KERNEL_BUILD_DONE"
#: The controller's build: the kernel into the shared cache, then the mark (a failed
#: build marks too: the tests needing the kernel then build it themselves and say why).
_BUILD_THEN_MARK = (
    "import pathlib, sys\n"
    "try:\n"
    "    from ptpin import fast\n"
    "    fast.build()\n"
    "finally:\n"
    "    pathlib.Path(sys.argv[1]).write_text('done')\n"
)


def pytest_collection_finish(session: pytest.Session) -> None:
    """An xdist worker: wait for the controller's kernel build before the first test
    (at most 15 minutes; then the tests needing the kernel build it)."""
    done = os.environ.get(_XDIST_BUILD)
    if not (os.environ.get("PYTEST_XDIST_WORKER") and done):
        return
    deadline = time.monotonic() + 900
    while not Path(done).exists() and time.monotonic() < deadline:
        time.sleep(0.2)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests that ask for :func:`kernel` last (otherwise in their order), so that a
    head-start build has the rest of the suite to overlap."""
    items.sort(key=lambda item: "kernel" in getattr(item, "fixturenames", ()))


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Publish the head-start build between two tests once it is done (never during one)."""
    proc = _EARLY.get("proc")
    if isinstance(proc, subprocess.Popen) and proc.poll() is not None:
        _publish_early_build()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    docs = _EARLY.pop("docs", None)
    if isinstance(docs, subprocess.Popen):
        if docs.poll() is None:
            docs.kill()
        docs.wait()
        shutil.rmtree(os.environ.pop(DOCS_SITE), ignore_errors=True)
    build = _EARLY.pop("xdist", None)
    if isinstance(build, subprocess.Popen):
        if build.poll() is None:
            build.kill()  # the session ended before the build did (interrupted)
        build.wait()
        shutil.rmtree(Path(os.environ.pop(_XDIST_BUILD)).parent, ignore_errors=True)
    proc = _EARLY.pop("proc", None)
    if isinstance(proc, subprocess.Popen) and proc.poll() is None:
        proc.kill()  # no test asked for the kernel: do not leave a compiler running
        proc.wait()
    if "dir" in _EARLY:
        shutil.rmtree(str(_EARLY.pop("dir")), ignore_errors=True)


def _publish_early_build() -> None:
    """Wait for the head-start build and move its kernel (and manifest) into the shared
    cache; :func:`ptpin.fast.build` then finds it valid (or rebuilds, if it is not)."""
    proc = _EARLY.pop("proc", None)
    if not isinstance(proc, subprocess.Popen):
        return
    proc.wait()
    cache = Path(os.environ.get("PTPIN_CACHE", Path.home() / ".cache" / "ptpin")).expanduser()
    cache.mkdir(parents=True, exist_ok=True)
    private = Path(str(_EARLY["dir"]))
    for built in [*private.glob("kernel-*.so"), *private.glob("kernel-*.json")]:  # manifest last
        if not (cache / built.name).exists():
            tmp = cache / f".{built.name}.{os.getpid()}.early"
            shutil.copy2(built, tmp)
            os.replace(tmp, cache / built.name)


@pytest.fixture(scope="session")
def kernel():
    """The compiled kernel (``ptpin.fast``), built at most once per test session, into
    the shared cache (``$PTPIN_CACHE``, default ``~/.cache/ptpin``); skips without a compiler."""
    from ptpin import fast

    if not fast.available():
        pytest.skip("needs g++ and cmeel-eigen (the fast extra)")
    _publish_early_build()
    return fast.build(verbose=True)
