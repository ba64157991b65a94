"""Parameter sweeps over many scenarios, on any ``concurrent.futures.Executor``.

A scenario is a dict of the knobs below; :func:`grid` and :func:`monte_carlo`
build lists of them, :func:`sweep` runs them and returns one plain record per
scenario (its knobs, its metrics, and ``error`` if it failed).

Knobs (all optional):

- ``payload`` [kg]: point mass at the end effector of the plant, unknown to
  the controller;
- ``disturbance`` [N·m]: amplitude A of A sin(2 pi f t) + 0.4 A on every joint;
- ``frequency`` [Hz]: f (default 0.5);
- ``initial_error`` [rad]: offset of the start configuration on every joint;
- ``variant``: the prescribed-time law, ``"blend"`` or ``"paper"`` (default
  :data:`~ptpin.constraints.DEFAULT_VARIANT`, what ``ptpin track`` runs);
- any field of :class:`~ptpin.controllers.PrescribedTimeParams` that is a gain
  or bound (``eta_T``, ``k_alpha``, ``L2``...), applied on every joint; for
  another controller (``sweep(..., controller=name)``), any numeric field of
  its parameter dataclass (``kp``, ``bandwidth``...), and no ``variant``.

The controller is built by its declaration (:mod:`ptpin.registry`, the name given,
default ``ptc``), as ``ptpin track --controller`` builds it: a registered controller
can be swept; one that declares a batch (``ptc``, ``ptc-paper``) runs its tasks as
batches, any other scenario by scenario.

Before it runs, each scenario of a prescribed-time controller is put to
:func:`ptpin.check_feasibility` (as a single run's controller would be; a batch
controller skips it), given the
scenario's plant and disturbance (payload included, so the paper law's start
transient is rolled out on the arm it will drive, under the disturbance it
will meet): a refused one is
not run, and its record says so (``status`` "infeasible", the report's ``min_T``
and first ``finding``); the others have ``status`` "ran".

Scenarios are grouped into tasks of up to ``batch_size`` that share a plant
(same payload); each task runs them as one batch
(:mod:`ptpin.batch`, hard stops on as in a single run; the compiled batch of
:mod:`ptpin.fast` when its kernel is built, else numpy: the same numbers)
when the robot allows it, else one after another, so
the engine's per-task overhead is paid per batch, not per run. A failing
task is rerun scenario by scenario so that only the failing ones are marked;
finished results are never lost.

Nothing is lost: every record is handed to ``on_record`` as soon as its
scenario finishes (``ptpin sweep`` appends it to a journal, flushed, and
``--resume`` skips what the journal holds). With the default process pool a
worker that dies (out of memory, a segfault) breaks only its own task: the
scenarios it was running are retried once, each alone on a fresh pool, and
the other tasks are rerun untouched; a scenario that crashes its worker
twice is recorded with an error. ``timeout`` bounds each scenario [s] (a
task of k scenarios gets k times it, counted from its start): on the default
pool a task that overruns has its worker killed and is recorded as timed
out (its scenarios are retried one by one first when it held several); on
another executor it is recorded as timed out and abandoned (its future
cancelled; a thread cannot be killed), and without a shared temporary folder
(a remote Dask worker) the start is unknown and no timeout applies. An interrupt (Ctrl-C) stops the workers and
propagates; the records delivered so far stay delivered.

Engines: ``executor=None`` uses a local process pool on this machine. For a
cluster, pass a Dask distributed client's executor::

    from dask.distributed import Client
    client = Client("tcp://scheduler:8786")          # or Client(LocalCluster())
    records = sweep("panda", scenarios, executor=client.get_executor())
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import json
import os
import shutil
import signal
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._workers import init_worker
from .controllers.prescribed_time import JOINT_PARAMETERS
from .errors import ConfigurationError, InputFileNotFoundError, UnknownNameError
from .scores import EVALUATION_METRICS
from .scores import row as metric_row

__all__ = [
    "KNOBS",
    "Journal",
    "grid",
    "monte_carlo",
    "read_config",
    "run_scenarios",
    "sweep",
    "to_dataframe",
    "write_csv",
]

#: Scenario knobs besides controller gains.
KNOBS = ("payload", "disturbance", "frequency", "initial_error", "variant")
_GAINS = JOINT_PARAMETERS  # the per-joint fields of PrescribedTimeParams


def grid(**axes: Sequence[Any]) -> list[dict[str, Any]]:
    """The cartesian product of the given knob values: ``grid(payload=[0, 1], L2=[5, 10])``."""
    _check_knobs(axes)
    keys = list(axes)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(axes[k] for k in keys))]


def monte_carlo(n: int, *, seed: int = 0, **ranges: tuple[float, float]) -> list[dict[str, Any]]:
    """``n`` scenarios with each knob uniform in its (low, high) range."""
    _check_knobs(ranges)
    if not (isinstance(n, int) and n >= 1):
        raise ConfigurationError(f"n must be an integer >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    cols = {}
    for k, r in ranges.items():
        lo, hi = (
            (float(r[0]), float(r[1])) if isinstance(r, (list, tuple)) else (float(r), float(r))
        )
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ConfigurationError(
                f"range of {k!r} must be (low, high) of finite numbers with low <= high, got {r!r}"
            )
        cols[k] = rng.uniform(lo, hi, n)
    return [{k: float(cols[k][i]) for k in cols} for i in range(n)]


#: Test-only knob (honoured only with PTPIN_TEST_HOOKS=1 in the environment):
#: "exit" (os._exit), "kill" (SIGKILL itself), "hang" (sleep forever), "sleep:S".
_FAULT = "_fault"


def _knobs_of(controller: str | None) -> tuple[str, ...]:
    """The knobs a sweep of ``controller`` takes (``None``: of any registered controller)."""
    if controller is None:
        from .registry import names

        return tuple(dict.fromkeys(k for name in names() for k in _knobs_of(name)))
    s = _spec(controller)
    if s.resolve is not None:  # a prescribed-time composition: its per-joint gains
        return (*KNOBS, *_GAINS)
    return (*(k for k in KNOBS if k != "variant"), *_numeric_fields(s.params))


def _spec(controller: str) -> Any:
    from .registry import spec

    return spec(controller)


def _numeric_fields(params: type) -> tuple[str, ...]:
    """The fields of a parameter dataclass that are one number by default."""
    import dataclasses

    return tuple(
        f.name
        for f in dataclasses.fields(params)
        if isinstance(f.default, (int, float)) and not isinstance(f.default, bool)
    )


def _check_knobs(knobs: Iterable[str], controller: str | None = None) -> None:
    valid = _knobs_of(controller)
    for k in knobs:
        if k == _FAULT and os.environ.get("PTPIN_TEST_HOOKS") == "1":
            continue
        if k not in valid:
            of = "" if controller is None else f" of controller {controller!r}"
            raise ConfigurationError(f"unknown sweep knob {k!r}{of}; valid: {', '.join(valid)}")


def _options(robot: Any, scenario: dict[str, Any], controller: str) -> dict[str, Any]:
    """The scenario's keyword parameters of the controller's declared build: the
    prescribed-time gains on every joint (and its ``variant``), another controller's
    numeric fields as they are."""
    if _spec(controller).resolve is None:
        return {k: float(v) for k, v in scenario.items() if k not in KNOBS and k != _FAULT}
    gains = {
        k: tuple(np.full(robot.nv, float(scenario[k])).tolist()) for k in _GAINS if k in scenario
    }
    variant = _variant(scenario)
    return gains if variant is None else {**gains, "variant": variant}


def _variant(scenario: dict[str, Any], default: str | None = None) -> str | None:
    """The scenario's ``variant`` knob (``default`` when it has none)."""
    return str(scenario["variant"]) if "variant" in scenario else default


def _metrics_row(scenario: dict[str, Any], metrics: dict[str, Any]) -> dict[str, Any]:
    return {**scenario, **metrics, "status": "ran", "error": ""}


def _refusal(
    robot: Any,
    arm: tuple[Any, Any],
    scenario: dict[str, Any],
    params: Any,
    ref: Any,
    q0: Any,
    dt: float,
):
    """The record of a scenario :func:`ptpin.check_feasibility` refuses (``status``
    "infeasible", its ``min_T`` and first ``finding``; every metric nan), or None.
    ``arm``: the scenario's plant (its payload, unknown to the controller) and
    disturbance, both given to the check; ``min_T`` is searched only for a refused one."""
    from .feasibility import check_feasibility

    known = {"dt": dt, "plant": arm[0], "disturbance": arm[1]}
    if check_feasibility(robot, params, ref, q0, search=False, **known).feasible:
        return None
    rep = check_feasibility(robot, params, ref, q0, **known)
    f = rep.findings[0]
    finding = f"{f.joint}: {f.condition} at t = {f.time:.3g} s, needs {f.needed:.4g}, has {f.available:.4g}"
    nan = metric_row({}, EVALUATION_METRICS)  # the metrics' keys, nan: nothing ran
    return {
        **scenario,
        **nan,
        "status": "infeasible",
        "min_T": rep.min_T,
        "finding": finding,
        "error": "",
    }


def run_scenarios(
    robot_name: str,
    scenarios: Sequence[dict[str, Any]],
    duration: float,
    dt: float,
    check: bool = True,
    controller: str = "ptc",
) -> list[dict[str, Any]]:
    """Run scenarios that share a plant (one task); a batch when possible.

    The controller is the registered one of that name, built by its declaration
    (:mod:`ptpin.registry`). With ``check``, each scenario of a prescribed-time
    controller is first put to :func:`ptpin.check_feasibility` (the single-run
    controller's start check, which a batch skips); a refused one is not run and its
    record says so (``status`` "infeasible", ``min_T``, ``finding``).

    This is the function the executor runs; it must stay importable and
    picklable (top level, plain arguments).
    """
    from .batch import BatchSimulator
    from .model_error import with_payload
    from .plant import SinusoidalDisturbance
    from .robot import load_robot
    from .tracking import default_reference, start_configuration

    for s in scenarios:
        _test_fault(s.get(_FAULT))
    robot = load_robot(robot_name)
    payloads = {float(s.get("payload", 0.0)) for s in scenarios}
    if len(payloads) != 1:
        raise ConfigurationError("scenarios of one task must share their payload")
    payload = payloads.pop()
    plant = with_payload(robot, payload) if payload else robot
    q0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q0)
    B, n = len(scenarios), robot.nv
    amp = np.array([float(s.get("disturbance", 0.0)) for s in scenarios])[:, None] * np.ones(n)
    freq = np.array([float(s.get("frequency", 0.5)) for s in scenarios])[:, None]
    offset = np.array([float(s.get("initial_error", 0.0)) for s in scenarios])[:, None]
    theta0 = robot.joint_positions(q0) + offset
    decl = _spec(controller)
    options = [_options(robot, s, controller) for s in scenarios]
    params = None if decl.resolve is None else [decl.resolve(robot, dt, **o) for o in options]
    if check and params is not None:
        refused = [
            _refusal(robot, (plant, dist), s, p, ref, robot.configuration(th), dt)
            for s, p, th, dist in zip(scenarios, params, theta0, _disturbances(amp, freq))
        ]
        if any(refused):
            kept = [s for s, r in zip(scenarios, refused) if r is None]
            ran = iter(
                run_scenarios(robot_name, kept, duration, dt, check=False, controller=controller)
                if kept
                else []
            )
            return [r if r is not None else next(ran) for r in refused]
    sim = None
    if decl.batch is not None and params is not None:
        try:
            sim = BatchSimulator(plant, B, dt=dt)
            ctrl = decl.batch(robot, dt, params)
        except ConfigurationError:
            sim = None  # e.g. a batch controller refusing Coulomb friction: run them one by one
    if sim is not None:
        q0s = np.array([robot.configuration(th) for th in theta0])
        dist = SinusoidalDisturbance(amp, freq, 0.4 * amp)  # amp sin(2 pi f t) + 0.4 amp
        res = sim.run(ctrl, ref, duration, q0=q0s, disturbance=dist)
        return [_metrics_row(s, m) for s, m in zip(scenarios, res.records())]
    return _run_one_by_one(
        robot, plant, scenarios, controller, options, ref, theta0, amp, freq, duration, dt
    )


def _disturbances(amp: np.ndarray, freq: np.ndarray) -> list[Any]:
    """Each scenario's disturbance, amp sin(2 pi f t) + 0.4 amp, as one tau_d(t, q, v)."""
    from .plant import SinusoidalDisturbance

    return [SinusoidalDisturbance(a, f, 0.4 * a) for a, f in zip(amp, freq)]


def _run_one_by_one(
    robot: Any,
    plant: Any,
    scenarios: Sequence[dict[str, Any]],
    controller: str,
    options: list[dict[str, Any]],
    ref: Any,
    theta0: np.ndarray,
    amp: np.ndarray,
    freq: np.ndarray,
    duration: float,
    dt: float,
) -> list[dict[str, Any]]:
    """The scenarios of a task one after another (a robot or a controller the batch path
    does not run), each controller built as ``ptpin track`` builds it
    (:func:`ptpin.tracking.make_controller`), each started where the batch path starts
    it (``theta0``: the start positions offset by its ``initial_error``, [B, nv])."""
    from .tracking import make_controller, run_tracking

    rows = []
    for b, (s, dist) in enumerate(zip(scenarios, _disturbances(amp, freq))):
        ctrl = make_controller(controller, robot, dt=dt, **options[b])
        run = run_tracking(
            robot,
            controller=ctrl,
            reference=ref,
            duration=duration,
            dt=dt,
            plant=plant,
            disturbance=dist,  # the batch path's, so the compiled loop can run it
            check=False,
            q0=robot.configuration(theta0[b]),
        )
        rows.append(_metrics_row(s, metric_row(run.metrics, EVALUATION_METRICS)))
    return rows


def _test_fault(fault: Any) -> None:
    """The test-only fault hook (see ``_FAULT``); nothing unless PTPIN_TEST_HOOKS=1."""
    if fault is None or os.environ.get("PTPIN_TEST_HOOKS") != "1":
        return
    kind, _, arg = str(fault).partition(":")
    if kind == "exit":
        os._exit(7)
    if kind == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if kind == "hang":
        while True:
            time.sleep(1.0)
    if kind == "sleep":
        time.sleep(float(arg))


def _run_isolated(
    robot_name: str,
    scenarios: Sequence[dict[str, Any]],
    duration: float,
    dt: float,
    controller: str = "ptc",
) -> list[dict[str, Any]]:
    """Run a task; if it fails, run its scenarios one at a time and mark only the failing ones."""
    try:
        return run_scenarios(robot_name, scenarios, duration, dt, controller=controller)
    except Exception:
        rows = []
        for s in scenarios:
            try:
                rows += run_scenarios(robot_name, [s], duration, dt, controller=controller)
            except Exception as exc:
                rows.append(
                    {
                        **s,
                        "error": f"{type(exc).__name__}: {exc}".splitlines()[0]
                        or traceback.format_exc(limit=1),
                    }
                )
        return rows


def _run_task(
    markers: str,
    task_id: int,
    robot_name: str,
    scenarios: Sequence[dict[str, Any]],
    duration: float,
    dt: float,
    controller: str = "ptc",
) -> list[dict[str, Any]]:
    """The executor's entry point: leave a start marker (pid, time), then run the task;
    each row carries the task's ``warnings`` (taken out by :func:`sweep`)."""
    from .evaluation import _recorded

    try:
        Path(markers, str(task_id)).write_text(f"{os.getpid()} {time.time()}")
    except OSError:  # a remote worker without the folder: no marker, no timeout
        pass
    with warnings.catch_warnings(record=True) as caught:
        rows = _run_isolated(robot_name, scenarios, duration, dt, controller)
    found = _recorded(caught)
    return [{**r, "warnings": found} for r in rows]


@dataclass
class _Task:
    id: int
    idx: list[int]
    final: bool = False  # a retry: a crash or a timeout now is recorded, not retried


@dataclass
class _Scheduler:
    """Runs tasks on an executor, delivering each row as it arrives (see the module doc)."""

    robot: str
    scenarios: list[dict[str, Any]]
    duration: float
    dt: float
    executor: cf.Executor | None
    max_workers: int | None
    timeout: float | None
    deliver: Callable[[int, dict[str, Any]], None]
    controller: str = "ptc"
    markers: str = field(default_factory=lambda: tempfile.mkdtemp(prefix="ptpin-sweep-"))
    _next_id: int = 0

    def task(self, idx: list[int], final: bool = False) -> _Task:
        self._next_id += 1
        return _Task(self._next_id, idx, final)

    def run(self, tasks: list[_Task]) -> None:
        try:
            if self.executor is not None:
                self._round(self.executor, tasks)
                return
            alone: list[_Task] = []
            while tasks:
                tasks, suspects = self._own_round(tasks, self.max_workers)
                alone += [self.task([i], final=True) for t in suspects for i in t.idx]
            while alone:  # one at a time: a crash now is this scenario's own
                alone, _ = self._own_round(alone, 1)
        finally:
            shutil.rmtree(self.markers, ignore_errors=True)

    def _own_round(
        self, tasks: list[_Task], workers: int | None
    ) -> tuple[list[_Task], list[_Task]]:
        ex = cf.ProcessPoolExecutor(
            max_workers=workers, initializer=init_worker, initargs=(os.getpid(),)
        )
        try:
            return self._round(ex, tasks)
        finally:
            ex.shutdown(wait=True, cancel_futures=True)

    def _round(self, ex: cf.Executor, tasks: list[_Task]) -> tuple[list[_Task], list[_Task]]:
        """Run ``tasks``; returns (tasks to rerun as they are, suspects to retry alone)."""
        futures = {
            ex.submit(
                _run_task, self.markers, t.id, self.robot, [self.scenarios[i] for i in t.idx],
                self.duration, self.dt, self.controller,
            ): t
            for t in tasks
        }  # fmt: skip
        pending, lost, killed = set(futures), set(), None
        try:
            while pending and not (lost or killed):
                done, pending = cf.wait(
                    pending, timeout=0.1 if self.timeout else None, return_when=cf.FIRST_COMPLETED
                )
                lost |= {fut for fut in done if self._collect(fut, futures[fut])}
                if not lost and self.timeout is not None:
                    killed = self._enforce_timeout(pending, futures)
        except BaseException:
            self._stop(pending, futures)
            raise
        if not (lost or killed):
            return [], []
        return self._after_break(pending | lost, futures, killed)

    def _collect(self, fut: cf.Future, task: _Task) -> bool:
        """Deliver a finished task's rows; True when the pool broke under it."""
        try:
            rows = fut.result()
        except cf.BrokenExecutor:
            if self.executor is None:
                return True
            rows = [self._failed(i, "worker crashed (BrokenProcessPool)") for i in task.idx]
        except cf.CancelledError:
            return False
        except Exception as exc:
            rows = [self._failed(i, f"{type(exc).__name__}: {exc}") for i in task.idx]
        for i, row in zip(task.idx, rows):
            self.deliver(i, row)
        return False

    def _failed(self, i: int, error: str) -> dict[str, Any]:
        return {**self.scenarios[i], "error": error.splitlines()[0] if error else "failed"}

    def _started(self, task: _Task) -> tuple[int, float] | None:
        try:
            pid, t0 = Path(self.markers, str(task.id)).read_text().split()
            return int(pid), float(t0)
        except (OSError, ValueError):
            return None

    def _enforce_timeout(self, pending: set, futures: dict) -> _Task | None:
        """Kill (own pool) or abandon (other executors) the first task over its time."""
        assert self.timeout is not None
        now = time.time()
        for fut in list(pending):
            task = futures[fut]
            start = self._started(task)
            if start is None or now - start[1] <= self.timeout * len(task.idx):
                continue
            if self.executor is None:
                _kill(start[0])
                return task
            fut.cancel()
            pending.discard(fut)
            self._timed_out(task)
        return None

    def _timed_out(self, task: _Task) -> None:
        budget = self.timeout * len(task.idx)  # type: ignore[operator]
        for i in task.idx:
            self.deliver(i, self._failed(i, f"timed out after {budget:g} s"))

    def _after_break(
        self, pending: set, futures: dict, killed: _Task | None
    ) -> tuple[list[_Task], list[_Task]]:
        """Sort the unfinished tasks of a broken pool: rerun, retry alone, or record."""
        rerun, suspects = [], []
        for fut in pending:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                self._collect(fut, futures[fut])
                continue
            task = futures[fut]
            if task is killed:
                if task.final or len(task.idx) == 1:
                    self._timed_out(task)
                else:
                    suspects.append(task)
            elif killed is None and self._started(task) is not None:
                if task.final:
                    for i in task.idx:
                        self.deliver(
                            i, self._failed(i, "worker crashed (BrokenProcessPool), twice")
                        )
                else:
                    suspects.append(task)
            else:
                rerun.append(task)
        if not suspects and killed is None and rerun:  # no marker: suspect them all
            suspects, rerun = [t for t in rerun if not t.final], [t for t in rerun if t.final]
        return rerun, suspects

    def _stop(self, pending: set, futures: dict) -> None:
        """On an interrupt: cancel what has not started, kill the own pool's running workers."""
        for fut in pending:
            fut.cancel()
            start = self._started(futures[fut])
            if start is not None and self.executor is None:
                _kill(start[0])


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def sweep(
    robot: str,
    scenarios: Sequence[dict[str, Any]],
    *,
    duration: float = 3.0,
    dt: float = 1e-3,
    batch_size: int = 64,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    timeout: float | None = None,
    on_record: Callable[[int, dict[str, Any]], None] | None = None,
    controller: str = "ptc",
) -> list[dict[str, Any]]:
    """Run every scenario and return one record per scenario, in input order.

    Args:
        robot: A robot name or URDF path (tasks load it themselves).
        scenarios: Dicts of knobs (see the module documentation).
        duration: Simulated time per run [s].
        dt: Step [s].
        batch_size: Scenarios per task.
        executor: Any ``concurrent.futures.Executor``; default a local
            process pool (``max_workers`` processes) that survives a worker's death.
        progress: Called with (scenarios done, scenarios) as records arrive.
        timeout: Wall-clock limit per scenario [s] (``None``: none).
        on_record: Called with (index, record) as each scenario finishes, in
            the calling process (e.g. to append it to a :class:`Journal`).
        controller: A registered controller's name (:func:`ptpin.registry.names`).

    Raises:
        ConfigurationError: A bad knob (for that controller), batch size or timeout.
        UnknownNameError: An unknown controller or variant.
        KeyboardInterrupt: Interrupted; the records delivered so far went to ``on_record``.
    """
    from ._validation import check_real

    scenarios = [dict(s) for s in scenarios]
    _spec(controller)  # an unknown name is refused before any run
    for s in scenarios:
        _check_knobs(s, controller)
        if "variant" in s:
            _check_variant(s["variant"])
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ConfigurationError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if timeout is not None:
        timeout = check_real("timeout", timeout, gt=0, unit="s")
    duration = check_real("duration", duration, gt=0, unit="s")
    dt = check_real("dt", dt, gt=0, unit="s")
    out: list[dict[str, Any] | None] = [None] * len(scenarios)
    noted: list[tuple[str, str, dict[str, str]]] = []  # each scenario's warnings

    def deliver(i: int, row: dict[str, Any]) -> None:
        noted.extend((controller, "", w) for w in row.pop("warnings", None) or [])
        out[i] = row
        if on_record is not None:
            on_record(i, row)
        if progress is not None:
            progress(sum(r is not None for r in out), len(out))

    sched = _Scheduler(
        robot, scenarios, duration, dt, executor, max_workers, timeout, deliver, controller
    )
    sched.run([sched.task(idx) for idx in _group(scenarios, batch_size)])
    _warn_once(noted, len(scenarios))
    return [r if r is not None else {**scenarios[i], "error": "not run"} for i, r in enumerate(out)]


def _warn_once(noted: Sequence[tuple[str, str, dict[str, str]]], n: int) -> None:
    """Each kind of warning the ``n`` scenarios raised, once, with how many raised it
    (kinds as :func:`ptpin.evaluation.evaluate` groups them)."""
    from .evaluation import _category, _warning_kinds

    for k in _warning_kinds(noted):
        text = f"{k['message']} ({k['runs']} of the {n} scenarios this sweep ran)"
        warnings.warn(_category(k["category"])(text), stacklevel=3)


def _group(scenarios: Sequence[dict[str, Any]], batch_size: int) -> list[list[int]]:
    """Scenario indices in tasks of up to ``batch_size`` that share a payload and a variant."""
    groups: dict[tuple[float, str | None], list[int]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault((float(s.get("payload", 0.0)), _variant(s)), []).append(i)
    return [
        idx[k : k + batch_size] for idx in groups.values() for k in range(0, len(idx), batch_size)
    ]


class Journal:
    """An append-only record of finished scenarios (JSON lines), flushed as it grows.

    Each line holds a scenario's index, its knobs and its record (and, for a journal
    holding several kinds of job, e.g. ``ptpin compare``'s tunings and cells, its
    ``kind``). A line that cannot be read (cut short by a crash, bytes that are not
    UTF-8, fields of the wrong type) is skipped with a
    :class:`~ptpin.errors.DamagedJournalWarning` naming its line number: its
    scenario runs again.

    It is written under the claim of its output place (:attr:`place`,
    :func:`ptpin.outdir.claim`): a journal another live process is writing is refused.

    Args:
        path: The journal file.
        of: What it journals, for messages (``"sweep"``, ``"comparison"``).
    """

    def __init__(self, path: str | os.PathLike[str], *, of: str = "sweep") -> None:
        self.path = Path(path)
        self.of = of

    @property
    def place(self) -> tuple[Path, bool]:
        """(the output place it belongs to, whether that is a folder): a sweep's CSV
        (``X.csv.journal`` -> ``X.csv``, claimed as ``ptpin sweep --out X.csv`` claims
        it), any other journal's folder (``ptpin compare --out X``'s)."""
        if self.of != "sweep":
            return self.path.parent, True
        name = self.path.name
        return self.path.with_name(name.removesuffix(".journal") or name), False

    def claim(self, command: str | None = None) -> Any:
        """Claim :attr:`place` for this process (:func:`ptpin.outdir.claim`: re-entering
        a claim this process holds); a :class:`~ptpin.outdir.Claim` to release.

        Raises:
            OutputLockedError: Another live process holds it (the holder named).
        """
        from .outdir import claim

        target, folder = self.place
        return claim(
            target,
            folder=folder,
            command=command or f"a {self.of} journaling to {str(self.path)!r}",
        )

    def load(
        self, scenarios: Sequence[dict[str, Any]], *, kind: str | None = None
    ) -> dict[int, dict[str, Any]]:
        """The records already finished, by scenario index (of ``kind`` only, if given).

        Raises:
            ConfigurationError: The journal was written for other scenarios.
        """
        done: dict[int, dict[str, Any]] = {}
        if not self.path.is_file():
            return done
        for n, raw in enumerate(self.path.read_bytes().splitlines(), start=1):
            entry = self._entry(raw, n)
            if entry is None or entry.get("kind") != kind:
                continue
            i, knobs, record = entry["i"], entry["scenario"], entry["record"]
            if i >= len(scenarios) or knobs != json.loads(json.dumps(scenarios[i])):
                raise ConfigurationError(
                    f"journal {str(self.path)!r} was written for another {self.of} (scenario {i} "
                    f"differs: {knobs} vs {scenarios[i] if i < len(scenarios) else 'none'}); "
                    "remove it or write to another out"
                )
            done[i] = record
        return done

    def _entry(self, raw: bytes, n: int) -> dict[str, Any] | None:
        """Line ``n`` as a checked entry, or None (with a warning) if it cannot be read."""
        import warnings

        from .errors import DamagedJournalWarning

        if not raw.strip():
            return None
        try:
            entry = json.loads(raw.decode("utf-8"))
            ok = (
                isinstance(entry, dict)
                and type(entry.get("i")) is int
                and entry["i"] >= 0
                and isinstance(entry.get("scenario"), dict)
                and isinstance(entry.get("record"), dict)
                and isinstance(entry.get("kind", ""), str)
            )
        except ValueError:  # UnicodeDecodeError and JSONDecodeError alike
            ok = False
        if not ok:
            warnings.warn(
                f"journal {str(self.path)!r}: line {n} is damaged or cut short; skipped "
                "(its scenario runs again)",
                DamagedJournalWarning,
                stacklevel=3,
            )
            return None
        return entry

    def append(
        self, i: int, scenario: dict[str, Any], record: dict[str, Any], *, kind: str | None = None
    ) -> None:
        """Add one finished scenario, flushed and synced to disk.

        Raises:
            OutputLockedError: Another live process holds the journal's place.
            OutputWriteError: The journal could not be written (disk full...); the lines
                already in it are kept.
        """
        from .errors import OutputWriteError

        entry = {"i": i, "scenario": scenario, "record": record}
        if kind is not None:
            entry["kind"] = kind
        line = json.dumps(entry, default=float)
        with self.claim():  # an OutputLockedError as it is, not as a write error
            try:
                with self.path.open("a+b") as fh:
                    cut = False
                    if fh.seek(0, os.SEEK_END) > 0:
                        fh.seek(-1, os.SEEK_END)
                        cut = fh.read(1) != b"\n"
                    # after a cut line: a new one
                    fh.write((b"\n" if cut else b"") + line.encode() + b"\n")
                    fh.flush()
                    os.fsync(fh.fileno())
            except OSError as exc:
                err = OutputWriteError.of(self.path, exc)
                err.kept = f"the records already in {str(self.path)!r}"
                raise err from exc


def write_csv(records: Sequence[dict[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write records as CSV (columns: every key, in first-seen order), atomically, under
    the claim of ``path`` (:func:`ptpin.outdir.claim`, ``<csv>.lock``, as ``ptpin sweep``
    claims it).

    Raises:
        OutputLockedError: Another live process holds ``path`` (the holder named).
    """
    import csv

    from .outdir import claim
    from .result import atomic_write

    path = Path(path)
    keys = list(dict.fromkeys(k for r in records for k in r))
    command = f"ptpin.sweep.write_csv({str(path)!r})"
    with (
        claim(path, folder=False, command=command),
        atomic_write(path) as tmp,
        tmp.open("w", newline="") as fh,
    ):
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(records)
    return path


#: Keys of a sweep TOML file and the types their values may have.
CONFIG_KEYS: dict[str, tuple[type, ...]] = {
    "robot": (str,),
    "controller": (str,),  # a registered controller's name (ptpin.registry.names()); default ptc
    "duration": (int, float),
    "dt": (int, float),
    "batch_size": (int,),
    "workers": (int,),
    "out": (str,),
    "timeout": (int, float),
    "grid": (dict,),
    "monte_carlo": (dict,),
    "dask": (dict,),
}


def _check_variant(value: Any, what: str = "variant") -> None:
    """Refuse a ``variant`` knob that is not a prescribed-time variant."""
    from .controllers.prescribed_time import VARIANTS

    if value not in VARIANTS:
        raise UnknownNameError(what, str(value), VARIANTS)


def _type_name(types: tuple[type, ...]) -> str:
    return {(str,): "a string", (int,): "an integer", (dict,): "a table"}.get(types, "a number")


def _check_config(cfg: dict, name: str) -> None:
    """Refuse unknown keys and values of the wrong type, naming the key and the type."""
    unknown = set(cfg) - set(CONFIG_KEYS)
    if unknown:
        raise ConfigurationError(
            f"unknown keys in {name}: {sorted(unknown)}; valid: {sorted(CONFIG_KEYS)}"
        )
    for key, val in cfg.items():
        types = CONFIG_KEYS[key]
        if isinstance(val, bool) or not isinstance(val, types):
            raise ConfigurationError(
                f"{name}: {key} must be {_type_name(types)}, got {type(val).__name__} {val!r}"
            )
    if "controller" in cfg and cfg["controller"] not in _controller_names():
        raise UnknownNameError(f"{name}: controller", cfg["controller"], _controller_names())
    for key, val in cfg.get("grid", {}).items():
        if key == "_fault" and os.environ.get("PTPIN_TEST_HOOKS") == "1":
            continue  # the sweep's test-only fault knob (a string)
        if key == "variant":
            for x in val if isinstance(val, list) else [val]:
                _check_variant(x, f"{name}: grid.variant")
            continue
        if not (isinstance(val, list) and val and all(_is_number(x) for x in val)):
            raise ConfigurationError(f"{name}: grid.{key} must be a list of numbers, got {val!r}")
    for key, val in cfg.get("monte_carlo", {}).items():
        if key in ("n", "seed"):
            if not isinstance(val, int) or isinstance(val, bool):
                raise ConfigurationError(
                    f"{name}: monte_carlo.{key} must be an integer, got {val!r}"
                )
        elif not (isinstance(val, list) and len(val) == 2 and all(_is_number(x) for x in val)):
            raise ConfigurationError(
                f"{name}: monte_carlo.{key} must be a [low, high] pair of numbers, got {val!r}"
            )
    for key in ("batch_size", "workers"):
        if key in cfg and cfg[key] < 1:
            raise ConfigurationError(f"{name}: {key} must be an integer >= 1, got {cfg[key]}")
    if "dask" in cfg and not isinstance(cfg["dask"].get("scheduler"), str):
        raise ConfigurationError(f"{name}: dask.scheduler must be a string (an address)")


def _controller_names() -> tuple[str, ...]:
    """The registered controllers' names (a config's ``controller``)."""
    from .registry import names

    return names()


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def read_config(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A ``ptpin sweep`` TOML file: its settings and its scenarios ([grid] and
    [monte_carlo]), every key and value checked; the knobs against its ``controller``
    (any registered one, :func:`ptpin.registry.names`; default ``ptc``).

    Raises:
        InputFileNotFoundError: The file does not exist.
        UnknownNameError: An unknown ``controller`` or variant (with "did you mean").
        ConfigurationError: Invalid TOML, an unknown key, or a value of the wrong
            type (naming the key and the type expected), a knob the controller does
            not have, or no scenarios.
    """
    path = Path(path)
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    if not path.is_file():
        raise InputFileNotFoundError(f"sweep config {str(path)!r} does not exist")
    try:
        cfg = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigurationError(
            f"sweep config {str(path)!r} is not UTF-8 text (byte {exc.start}): TOML is UTF-8"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"sweep config {str(path)!r} is not valid TOML: {exc}") from None
    _check_config(cfg, str(path))  # errors name the file as given
    try:
        return cfg, _config_scenarios(cfg, str(path))
    except ConfigurationError as exc:  # a knob's own error (grid, monte_carlo): name the file
        if str(path) in str(exc):
            raise
        raise ConfigurationError(f"sweep config {str(path)!r}: {exc}") from None


def _config_scenarios(cfg: dict, name: str) -> list[dict]:
    scenarios = []
    if "grid" in cfg:
        scenarios += grid(**cfg["grid"])
    if "monte_carlo" in cfg:
        mc = dict(cfg["monte_carlo"])
        n, seed = mc.pop("n", 100), mc.pop("seed", 0)
        scenarios += monte_carlo(n, seed=seed, **{k: tuple(v) for k, v in mc.items()})
    if not scenarios:
        raise ConfigurationError(
            f"{name} defines no scenarios: add a [grid] or [monte_carlo] table"
        )
    if "controller" in cfg:  # else sweep() checks them against its default, before any run
        try:
            for s in scenarios:
                _check_knobs(s, cfg["controller"])
        except ConfigurationError as exc:
            raise ConfigurationError(f"{name}: {exc}") from None
    return scenarios


def to_dataframe(records: Sequence[dict[str, Any]]) -> Any:
    """The records as a pandas DataFrame (pandas is optional; records are plain dicts)."""
    try:
        import pandas as pd
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_dataframe needs pandas: pip install pandas") from exc
    return pd.DataFrame.from_records(list(records))
