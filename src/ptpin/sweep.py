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
- any field of :class:`~ptpin.controllers.PrescribedTimeParams` that is a gain
  or bound (``eta_T``, ``k_alpha``, ``L2``...), applied on every joint.

Scenarios are grouped into tasks of up to ``batch_size`` that share a plant
(same payload); each task runs them as one batch
(:mod:`ptpin.batch`) when the robot allows it, else one after another, so
the engine's per-task overhead is paid per batch, not per run. A failing
task is rerun scenario by scenario so that only the failing ones are marked;
finished results are never lost.

Engines: ``executor=None`` uses a local process pool on this machine. For a
cluster, pass a Dask distributed client's executor::

    from dask.distributed import Client
    client = Client("tcp://scheduler:8786")          # or Client(LocalCluster())
    records = sweep("panda", scenarios, executor=client.get_executor())
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
import traceback
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .controllers.prescribed_time import JOINT_PARAMETERS
from .errors import ConfigurationError
from .scores import EVALUATION_METRICS
from .scores import row as metric_row

__all__ = ["KNOBS", "grid", "monte_carlo", "run_scenarios", "sweep", "to_dataframe"]

#: Scenario knobs besides controller gains.
KNOBS = ("payload", "disturbance", "frequency", "initial_error")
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
        if hi < lo:
            raise ConfigurationError(
                f"range of {k!r} must be (low, high) with low <= high, got {r!r}"
            )
        cols[k] = rng.uniform(lo, hi, n)
    return [{k: float(cols[k][i]) for k in cols} for i in range(n)]


def _check_knobs(knobs: Iterable[str]) -> None:
    for k in knobs:
        if k not in KNOBS and k not in _GAINS:
            raise ConfigurationError(
                f"unknown sweep knob {k!r}; valid: {', '.join((*KNOBS, *_GAINS))}"
            )


def _params(robot: Any, scenario: dict[str, Any], dt: float) -> Any:
    from .constraints import tracking_params

    gains = {
        k: tuple(np.full(robot.nv, float(scenario[k])).tolist()) for k in _GAINS if k in scenario
    }
    return tracking_params(robot, dt=dt, **gains)


def _metrics_row(scenario: dict[str, Any], metrics: dict[str, Any]) -> dict[str, Any]:
    return {**scenario, **metrics, "error": ""}


def run_scenarios(
    robot_name: str, scenarios: Sequence[dict[str, Any]], duration: float, dt: float
) -> list[dict[str, Any]]:
    """Run scenarios that share a plant (one task); a batch when possible.

    This is the function the executor runs; it must stay importable and
    picklable (top level, plain arguments).
    """
    from .batch import BatchSimulator
    from .controllers import PrescribedTimeController
    from .model_error import with_payload
    from .plant import SinusoidalDisturbance
    from .robot import load_robot
    from .tracking import default_reference, start_configuration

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
    params = [_params(robot, s, dt) for s in scenarios]
    try:
        sim = BatchSimulator(plant, B, dt=dt)
        ctrl = PrescribedTimeController(robot, params, dt=dt, batch=B)
    except ConfigurationError:
        sim = None  # e.g. a batch controller refusing Coulomb friction: run them one by one below
    if sim is not None:
        q0s = np.array([robot.configuration(th) for th in theta0])
        dist = SinusoidalDisturbance(amp, freq, 0.4 * amp)  # amp sin(2 pi f t) + 0.4 amp
        res = sim.run(ctrl, ref, duration, q0=q0s, disturbance=dist)
        return [_metrics_row(s, m) for s, m in zip(scenarios, res.records())]
    from .tracking import run_tracking

    rows = []
    for b, s in enumerate(scenarios):
        ctrl = PrescribedTimeController(robot, params[b], dt=dt)
        a, wb = amp[b], 2 * math.pi * float(freq[b, 0])
        run = run_tracking(
            robot,
            controller=ctrl,
            reference=ref,
            duration=duration,
            dt=dt,
            plant=plant,
            disturbance=lambda t, q, v, a=a, wb=wb: a * np.sin(wb * t) + 0.4 * a,
            check=False,
        )
        rows.append(_metrics_row(s, metric_row(run.metrics, EVALUATION_METRICS)))
    return rows


def _run_isolated(
    robot_name: str, scenarios: Sequence[dict[str, Any]], duration: float, dt: float
) -> list[dict[str, Any]]:
    """Run a task; if it fails, run its scenarios one at a time and mark only the failing ones."""
    try:
        return run_scenarios(robot_name, scenarios, duration, dt)
    except Exception:
        rows = []
        for s in scenarios:
            try:
                rows += run_scenarios(robot_name, [s], duration, dt)
            except Exception as exc:
                rows.append(
                    {
                        **s,
                        "error": f"{type(exc).__name__}: {exc}".splitlines()[0]
                        or traceback.format_exc(limit=1),
                    }
                )
        return rows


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
) -> list[dict[str, Any]]:
    """Run every scenario and return one record per scenario, in input order.

    Args:
        robot: A robot name or URDF path (tasks load it themselves).
        scenarios: Dicts of knobs (see the module documentation).
        duration: Simulated time per run [s].
        dt: Step [s].
        batch_size: Scenarios per task.
        executor: Any ``concurrent.futures.Executor``; default a local
            process pool (``max_workers`` processes).
        progress: Called with (tasks done, tasks) as tasks finish.
    """
    scenarios = [dict(s) for s in scenarios]
    for s in scenarios:
        _check_knobs(s)
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ConfigurationError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    groups: dict[float, list[int]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault(float(s.get("payload", 0.0)), []).append(i)
    tasks = [
        idx[k : k + batch_size] for idx in groups.values() for k in range(0, len(idx), batch_size)
    ]
    own = executor is None
    ex = executor or cf.ProcessPoolExecutor(max_workers=max_workers)
    out: list[dict[str, Any] | None] = [None] * len(scenarios)
    try:
        futures = {
            ex.submit(_run_isolated, robot, [scenarios[i] for i in task], duration, dt): task
            for task in tasks
        }
        done = 0
        for fut in cf.as_completed(futures):
            task = futures[fut]
            try:
                rows = fut.result()
            except Exception as exc:
                rows = [{**scenarios[i], "error": f"{type(exc).__name__}: {exc}"} for i in task]
            for i, row in zip(task, rows):
                out[i] = row
            done += 1
            if progress is not None:
                progress(done, len(tasks))
    finally:
        if own:
            ex.shutdown()
    return [r if r is not None else {**scenarios[i], "error": "not run"} for i, r in enumerate(out)]


def to_dataframe(records: Sequence[dict[str, Any]]) -> Any:
    """The records as a pandas DataFrame (pandas is optional; records are plain dicts)."""
    try:
        import pandas as pd
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_dataframe needs pandas: pip install pandas") from exc
    return pd.DataFrame.from_records(list(records))
