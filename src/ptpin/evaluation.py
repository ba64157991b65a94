"""The fair comparison: every controller, every scenario, seeds, matched
tuning, statistics and verdicts (``/shared/spec/evaluation.md``).

:func:`evaluate` tunes each controller (:func:`tune_all`: ``bandwidth``, every
one at the same omega; ``peak-torque``, each baseline's omega matched to the
reference controller's peak |tau| on the ``disturbance`` scenario, each
peak the median over the first ``match_seeds`` seeds (default: all the
run's seeds, so that the reported medians are the matched ones: a baseline's
peak grows with each seed's initial error); ``none``, every controller's own defaults), runs every
(controller, scenario, seed) cell of :mod:`ptpin.scenarios` (on a process
pool when ``workers`` > 1, or on any ``concurrent.futures.Executor`` such as a
Dask client's, the executors of :func:`ptpin.sweep.sweep`), scores each run with
:func:`ptpin.scores.score_result` and reduces the seeds to medians and bootstrap
intervals (:mod:`ptpin.statistics`). Given a :class:`ptpin.sweep.Journal`, each
finished matching and cell is appended to it as it arrives and those it holds are
not run again: an interrupted evaluation resumed gives the same result.

Peak-torque matching departs from ``evaluation.md`` where the reference
saturates: if, in any matching seed, the reference's peak |tau| is within
2 % of the effort limit of the joint where it peaks
(:func:`~ptpin.matching.saturation_note`), the target is refused and every
baseline runs at the reference's bandwidth, marked ``unmatched`` with the
reason. A capped peak is no target: every bandwidth at which a baseline
reaches the same limit matches it (the search used to end at its upper
bound). Matching the feedback torque |tau - tau_id(reference)| instead does
not help: at the saturated samples it is capped too (limit - tau_id), so the
target would understate the reference's demand and handicap the baselines.
A baseline whose bisection finds no clean crossing (target only at the
bound, a peak that jumps across the target, a match at its own
effort limit) is ``unmatched`` the same way. Each tuned entry says what was
matched (``matched_on``: :data:`MATCHED_ON` or "none") and the achieved
``deviation`` (peak / target - 1).

Scoring: every controller is scored against the same bound, the
prescribed-time controller's default eta(t)
(:func:`~ptpin.constraints.default_performance`) and its eta_T, "after T"
from T = 1 s. A run that diverges is scored on its log up to divergence,
``diverged`` = 1, and its error metrics are +inf (the worst value, so a
diverging controller cannot win on them; the interval's ends stay defined,
see :func:`~ptpin.statistics.bootstrap_median`).

:func:`write` saves ``comparison.csv`` (one row per controller and
scenario), ``comparison.md`` (:func:`to_markdown`: the tuning table and, per
scenario, the median [95 % interval] per metric and the verdict) and
``comparison.png`` (:func:`plot`: a box plot per metric; matplotlib is
imported only there).
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError, SimulationDivergedError, UnknownNameError
from .matching import TUNABLE, linearised_values, match_peak_torque, saturation_note, tune
from .registry import names, specs
from .robot import Robot
from .scenarios import SCENARIOS, Scenario, get_scenario
from .scores import EVALUATION_METRICS, row, score_result
from .statistics import (
    MIN_SEEDS,
    VERDICT_METHOD,
    Interval,
    best,
    columns,
    compare,
    paired_difference,
    summarise,
)

__all__ = [
    "ABLATION",
    "CONTROLLERS",
    "DEFAULT_BANDWIDTH",
    "MATCHED_ON",
    "MATCHES",
    "METRICS",
    "PART_COLUMNS",
    "Evaluation",
    "evaluate",
    "parts_of",
    "plot",
    "to_markdown",
    "tune_all",
    "write",
]

#: Controllers of a full comparison (the reference first).
CONTROLLERS = TUNABLE
#: Tuning rules.
MATCHES = ("bandwidth", "peak-torque", "none")
#: Metrics per run (the protocol's; ``diverged_at`` is in the per-run records only). The
#: saturated fraction is the protocol's, samples where any joint was limited
#: (``saturated_any_fraction``), not the worst joint's share (``saturated_fraction``).
METRICS = tuple(m for m in EVALUATION_METRICS if m not in ("diverged_at", "saturated_fraction"))
#: Metrics that mean nothing after a divergence: +inf there.
_ERROR_METRICS = (
    "rms_e1_after_T",
    "max_abs_e1_after_T",
    "time_to_enter_final_bound",
    "time_to_1mrad",
)
#: Each controller's own default bandwidth [rad/s] (``match="none"``; None: the controller's
#: own design), from its declaration (:mod:`ptpin.registry`).
DEFAULT_BANDWIDTH: dict[str, float | None] = {s.name: s.default_bandwidth for s in specs()}
#: What ``peak-torque`` matches (``matched_on`` in the tuned values; "none" where unmatched).
MATCHED_ON = "max_abs_tau"
#: The parts of each row (:func:`parts_of`).
PART_COLUMNS = ("arrival", "observer", "feedback", "governor")
#: Start of the "after T" metrics [s] (the prescribed-time controller's default T).
T_AFTER = 1.0


@dataclass(frozen=True)
class Setup:
    """What every cell of one evaluation shares (sent once to each worker)."""

    robot: Robot
    dt: float
    duration: float
    k_o: float
    zeta: float
    eta: Any  # the bound eta(t): a PerformanceFunction
    eta_T: np.ndarray
    bounds: dict[tuple[int, float], np.ndarray] = field(default_factory=dict)  # eta on run grids
    parts: dict[str, bool] = field(default_factory=dict)  # arrival, governor: on/off for all
    # name -> ptc's build parameters of a composition (:mod:`ptpin.ablation`)
    compositions: dict[str, dict[str, Any]] = field(default_factory=dict)


def _setup(robot: Robot, dt: float, duration: float, k_o: float, zeta: float) -> Setup:
    from .constraints import default_performance

    funnel = default_performance(robot, dt=dt)
    eta_T = np.broadcast_to(np.asarray(funnel.eta_T, dtype=float), (robot.nv,)).copy()
    return Setup(robot, dt, duration, k_o, zeta, funnel, eta_T)


def _make(
    setup: Setup,
    name: str,
    omega: float | None,
    model: Robot,
    dt: float,
    eta_T: float | None = None,
) -> tuple:
    """(controller, tuned values) at omega, or the controller's own default if omega is None,
    with the setup's arrival and governor (``parts``, :func:`ptpin.composition.with_parts`);
    a composition of the setup (``compositions``) is ptc built with its parts; ``eta_T``
    [rad]: the final bound of a prescribed-time controller (a ``tight-bound`` scenario)."""
    if name in setup.compositions:
        from .ablation import tuned_parts
        from .registry import spec

        kw = {"bandwidth": omega, "damping": setup.zeta, "observer_ratio": setup.k_o}
        parts = tuned_parts(setup.compositions[name], omega, setup.k_o)  # at this omega
        ctrl = spec("ptc").build(model, dt, **kw, **parts)
        values = linearised_values(ctrl)
    elif omega is not None:
        ctrl, values = tune(name, model, omega, dt=dt, k_o=setup.k_o, zeta=setup.zeta)
    else:
        from .tracking import make_controller

        ctrl = make_controller(name, model, dt=dt)
        values = linearised_values(ctrl)
    if eta_T is not None:
        ctrl = _with_bound(ctrl, eta_T)
    if setup.parts and name not in setup.compositions:
        from .composition import with_parts

        ctrl = with_parts(ctrl, **setup.parts)
    return ctrl, values


def _with_bound(ctrl: Any, eta_T: float) -> Any:
    """A prescribed-time controller rebuilt with the final bound eta_T [rad]; any other
    controller as it is (it has no bound; it is scored against it)."""
    from .controllers.prescribed_time import PrescribedTimeController

    if not isinstance(ctrl, PrescribedTimeController):
        return ctrl
    p = ctrl.params.with_(eta_T=float(eta_T))
    return PrescribedTimeController(ctrl.robot, p, dt=ctrl.dt, reference=ctrl.reference)


def parts_of(setup: Setup, name: str) -> dict[str, str]:
    """The CSV's part columns of ``name`` as the setup runs it: ``arrival`` (on/off),
    ``observer`` (none, eso, pteso), ``feedback`` (the law: barrier, pd, ...) and
    ``governor`` (on/off), from the registry's ``parts`` (:mod:`ptpin.registry`) with the
    setup's --arrival/--governor, or a composition's own."""
    from .registry import spec

    if name in setup.compositions:
        c = setup.compositions[name]
        kinds = {"NoObserverParams": "none", "PTESOParams": "pteso"}
        obs = c.get("observer")  # by name (ptpin.ablation.tuned_parts), or its parameters
        observer = obs if isinstance(obs, str) else kinds.get(type(obs).__name__, "eso")
        law = c.get("law", "barrier")
        on = {"arrival": c.get("arrival", True), "governor": c.get("governor", True)}
    else:
        p = spec(name).parts
        observer, law = p["observer"], p["law"]
        on = {"arrival": p["shaping"] == "arrival", "governor": p["governor"] == "on"}
        on.update(setup.parts)
    onoff = {k: "on" if v else "off" for k, v in on.items()}
    return {"arrival": onoff["arrival"], "observer": observer, "feedback": law,
            "governor": onoff["governor"]}  # fmt: skip


def run_cell(
    setup: Setup, scenario: Scenario, seed: int, name: str, omega: float | None
) -> dict[str, Any]:
    """One run scored: the metric values (worst joint) plus controller, scenario,
    seed, ``seconds``, the CPU time of building, running and scoring it [s], and
    ``warnings``, those it raised (as plain data; the runner takes them out)."""
    start = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        out = _score_cell(setup, scenario, seed, name, omega)
    return {**out, "seconds": time.process_time() - start, "warnings": _recorded(caught)}


def _recorded(caught: Sequence[warnings.WarningMessage]) -> list[dict[str, str]]:
    """The distinct warnings of a job as plain data (they travel back from a worker and
    into the journal): ``category`` (module.qualname) and ``message`` (one line)."""
    out: list[dict[str, str]] = []
    for w in caught:
        c = w.category
        item = {"category": f"{c.__module__}.{c.__qualname__}", "message": _line(w.message)}
        if item not in out:
            out.append(item)
    return out


def _line(message: Any) -> str:
    return " ".join(str(message).split())


def _score_cell(
    setup: Setup, scenario: Scenario, seed: int, name: str, omega: float | None
) -> dict[str, Any]:
    def make(model: Robot, dt: float) -> Any:
        return _make(setup, name, omega, model, dt, scenario.eta_T)[0]

    head = {"controller": name, "scenario": scenario.name, "seed": int(seed)}
    if scenario.bound_scale is not None and scenario.eta_T is None:
        raise ConfigurationError(
            f"scenario {scenario.name!r}: its bound (bound_scale = {scenario.bound_scale:g}) "
            "is not calibrated; run it through evaluate()"
        )
    try:
        cell = scenario.build(setup.robot, seed, make, dt=setup.dt, duration=setup.duration)
    except ConfigurationError as exc:  # e.g. a control step too coarse for the gains
        return {**head, **{m: math.nan for m in EVALUATION_METRICS}, "error": str(exc)}
    diverged_at = math.nan
    try:
        result = cell.run()
    except SimulationDivergedError as exc:
        result, diverged_at = exc.result, float(exc.t)
    eta, eta_T = _bound(setup, result.t, scenario.eta_T), setup.eta_T
    if scenario.eta_T is not None:
        eta_T = np.full_like(setup.eta_T, scenario.eta_T)
    values = row(score_result(result, T_AFTER, final_bound=eta_T, eta=eta), EVALUATION_METRICS)
    if math.isfinite(diverged_at):
        values.update({m: math.inf for m in _ERROR_METRICS}, diverged=True, diverged_at=diverged_at)
    values["diverged"] = float(values["diverged"])
    return {**head, **values, "error": ""}


def _bound(setup: Setup, t: np.ndarray, eta_T: float | None = None) -> np.ndarray:
    """eta(t) on the run's time grid (N, nv), cached in the setup per grid; with ``eta_T``
    [rad], the same funnel ending at that bound (a ``tight-bound`` scenario)."""
    key = (len(t), float(t[-1]) if len(t) else 0.0, eta_T)
    if key not in setup.bounds:
        funnel = setup.eta
        if eta_T is not None:
            from dataclasses import replace

            funnel = replace(funnel, eta_T=float(eta_T))
        setup.bounds[key] = np.array([funnel.value(float(x)) for x in t]).reshape(len(t), -1)
    return setup.bounds[key]


class _PeakProbe:
    """omega -> the median over ``seeds`` of the peak |tau| [N·m] on the
    disturbance scenario; per omega run it remembers whether a seed's peak
    was an effort limit (:func:`~ptpin.matching.saturation_note`)."""

    def __init__(self, setup: Setup, name: str, seeds: tuple[int, ...]) -> None:
        self.setup, self.name, self.seeds = setup, name, seeds
        self.notes: dict[float, str] = {}

    def __call__(self, omega: float) -> float:
        setup, sc = self.setup, get_scenario("disturbance")

        def make(model: Robot, dt: float) -> Any:
            return _make(setup, self.name, omega, model, dt)[0]

        peaks, notes = [], []
        for seed in self.seeds:
            res = sc.build(setup.robot, seed, make, dt=setup.dt, duration=setup.duration).run()
            peaks.append(float(np.max(np.abs(res.tau))))
            notes.append(saturation_note(res.tau, setup.robot.effort_limit))
        self.notes[omega] = next((f"seed {s}: {n}" for s, n in zip(self.seeds, notes) if n), "")
        return float(np.median(peaks))

    def saturation(self, omega: float) -> str:
        """Why the peak at omega (already run) is an effort limit, or ""."""
        return self.notes[omega]


def _match_one(
    setup: Setup, name: str, target: float, seeds: tuple[int, ...], omega: float
) -> dict[str, Any]:
    """The matched tuning, or (where no bandwidth reaches the target) the
    tuning at the reference's ``omega`` with the reason in ``"unmatched"``;
    ``seconds``: the CPU time of the matching runs [s]."""
    start = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        out = _match(setup, name, target, seeds, omega)
    return {**out, "seconds": time.process_time() - start, "warnings": _recorded(caught)}


def _unmatched(setup: Setup, name: str, omega: float, target: float, why: str) -> dict[str, Any]:
    """The tuning at the reference's omega, marked unmatched with the reason."""
    values = _make(setup, name, omega, setup.robot, setup.dt)[1]
    return {**values, "peak": math.nan, "target": target, "matched_on": "none", "unmatched": why}


def _match(
    setup: Setup, name: str, target: float, seeds: tuple[int, ...], omega: float
) -> dict[str, Any]:
    probe = _PeakProbe(setup, name, seeds)
    try:
        m = match_peak_torque(
            name,
            setup.robot,
            target,
            probe,
            dt=setup.dt,
            k_o=setup.k_o,
            zeta=setup.zeta,
            start=omega,
        )
    except ConfigurationError as exc:
        return _unmatched(setup, name, omega, target, str(exc))
    note = probe.saturation(m.omega)
    if note:
        why = f"{name}: at the matched omega = {m.omega:.4g} rad/s {note}: a match at a limit"
        return _unmatched(setup, name, omega, target, why)
    deviation = m.peak / m.target - 1.0
    return {
        **m.tuned,
        "peak": m.peak,
        "target": m.target,
        "evaluations": m.evaluations,
        "matched_on": MATCHED_ON,
        "deviation": deviation,
    }


# ---- process pool: the setup is sent once per worker ---------------------------------
_WORKER: dict[str, Setup] = {}


def _init_worker(setup: Setup, parent: int) -> None:  # pragma: no cover - runs in the workers
    from ._workers import init_worker

    init_worker(parent)  # Ctrl-C to the main process; die with it
    _WORKER["setup"] = setup


def _cell_job(args: tuple) -> dict[str, Any]:
    return run_cell(_WORKER["setup"], *args)


def _match_job(args: tuple) -> dict[str, Any]:
    return _match_one(_WORKER["setup"], *args)


def _remote_job(local: Callable, setup: Setup, args: tuple) -> dict[str, Any]:
    """A job on another executor (a Dask client's): the setup travels with it."""
    return local(setup, *args)


class _Runner:
    """Runs jobs in this process (workers <= 1 and no executor), on an own process
    pool (workers > 1), or on any ``concurrent.futures.Executor`` (a Dask client's),
    the executors of :func:`ptpin.sweep.sweep`. With a journal
    (:class:`ptpin.sweep.Journal`), each finished job is appended to it as it
    arrives, and the jobs it already holds are not run again."""

    def __init__(
        self, setup: Setup, workers: int, executor: Any = None, journal: Any = None
    ) -> None:
        self.setup, self.pool, self.executor, self.journal = setup, None, executor, journal
        # (controller, where, warning) of every job's result, journaled ones included
        self.warnings: list[tuple[str, str, dict[str, str]]] = []
        # the journal's place claimed for the whole run, before any job (re-entered under
        # ``ptpin compare``'s own claim); given up by close()
        self.claim = None if journal is None else journal.claim("ptpin.evaluation.evaluate")
        if executor is None and workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            self.pool = ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=_init_worker, initargs=(setup, os.getpid())
            )

    def map(
        self,
        job: Callable,
        local: Callable,
        jobs: Sequence[tuple],
        tick: Callable[[], None],
        kind: str = "",
    ) -> list:
        """Every job's result, in the order of ``jobs``; ``kind`` names them in the journal."""
        results: dict[int, Any] = {}
        keys = [self._key(args) for args in jobs]
        if self.journal is not None:
            results = self.journal.load(keys, kind=kind)
            for _ in results:
                tick()
        todo = [i for i in range(len(jobs)) if i not in results]

        def done(i: int, result: Any) -> None:
            results[i] = result
            if self.journal is not None:
                self.journal.append(i, keys[i], result, kind=kind)
            tick()

        if self.pool is None and self.executor is None:
            for i in todo:
                done(i, local(self.setup, *jobs[i]))
        else:
            self._submit(job, local, {i: jobs[i] for i in todo}, done)
        for i in range(len(jobs)):  # out of the records (the journal keeps them)
            self._note(results[i], jobs[i], kind)
        return [results[i] for i in range(len(jobs))]

    def _note(self, result: Any, args: tuple, kind: str) -> None:
        """Take a job's ``warnings`` out of its result, noted with its controller and
        scenario (a tuning job: its controller, ``peak-torque matching``)."""
        if not isinstance(result, dict):
            return
        found = result.pop("warnings", None) or []
        name = result.get("controller", args[0] if kind == "tuning" else "")
        where = result.get("scenario", "peak-torque matching" if kind == "tuning" else "")
        self.warnings += [(str(name), str(where), w) for w in found]

    def _submit(self, job: Callable, local: Callable, jobs: dict, done: Callable) -> None:
        from concurrent.futures import as_completed

        if self.executor is not None:
            futures = {
                self.executor.submit(_remote_job, local, self.setup, a): i for i, a in jobs.items()
            }
        else:
            futures = {self.pool.submit(job, a): i for i, a in jobs.items()}  # type: ignore[union-attr]
        try:
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
        except BaseException:  # an interrupt, or a job that raised: stop the others
            if self.pool is not None:
                self._kill()
            else:
                for fut in futures:
                    fut.cancel()
            raise

    def _key(self, args: tuple) -> dict[str, Any]:
        """A job as the journal knows it: its arguments and what the setup runs."""
        s = self.setup
        what = f"{s.robot.name} nv={s.robot.nv} mass={s.robot.total_mass!r} dt={s.dt!r} "
        what += f"duration={s.duration!r} k_o={s.k_o!r} zeta={s.zeta!r}"
        if s.compositions:
            what += f" compositions={sorted((k, repr(v)) for k, v in s.compositions.items())}"
        return {"args": [repr(a) if isinstance(a, Scenario) else a for a in args], "setup": what}

    def _kill(self) -> None:
        """The own pool shut down, its workers killed (the jobs they were running are
        not journaled: they run again). The pool cancels what has not started."""
        if self.pool is None:
            return
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            try:
                proc.kill()
            except (OSError, AttributeError):
                pass
        self.pool = None

    def close(self) -> None:
        try:
            if self.pool is not None:
                self.pool.shutdown()
        finally:
            if self.claim is not None:
                self.claim.release()


def tune_all(
    runner: _Runner,
    controllers: Sequence[str],
    *,
    match: str,
    bandwidth: float,
    reference: str,
    seeds: tuple[int, ...],
    tick: Callable[[], None] = lambda: None,
) -> dict[str, dict[str, Any]]:
    """Per controller, the bandwidth it runs at and its tuned values (module doc)."""
    setup = runner.setup
    robot, dt = setup.robot, setup.dt
    if match == "none":
        return {n: _make(setup, n, DEFAULT_BANDWIDTH.get(n), robot, dt)[1] for n in controllers}
    tuned = {n: _make(setup, n, bandwidth, robot, dt)[1] for n in controllers}
    if match == "peak-torque":
        tuned.update(_match_all(runner, controllers, bandwidth, reference, seeds, tick))
    return tuned


def _match_all(runner, controllers, bandwidth, reference, seeds, tick) -> dict[str, dict]:
    """The reference's peak (the target) and every other controller matched to it;
    a saturated target is refused (:data:`MATCHED_ON`, module doc)."""
    setup = runner.setup
    start = time.process_time()
    probe = _PeakProbe(setup, reference, seeds)
    target = probe(bandwidth)
    note = probe.saturation(bandwidth)
    ref = _make(setup, reference, bandwidth, setup.robot, setup.dt)[1]
    ref |= {"peak": target, "target": target, "evaluations": 1, "deviation": 0.0}
    ref |= {"matched_on": "none", "unmatched": f"target refused: {reference} saturates, {note}"}
    if not note:
        del ref["unmatched"]
        ref["matched_on"] = MATCHED_ON
    out = {reference: {**ref, "seconds": time.process_time() - start}}
    others = [n for n in controllers if n != reference]
    if note:
        why = (
            f"target refused: the reference {reference} saturates on the disturbance scenario "
            f"({note}); every bandwidth at which a baseline reaches that limit too would match "
            "it, so the peak torque identifies no bandwidth"
        )
        for n in others:
            out[n] = _unmatched(setup, n, bandwidth, target, why)
            tick()
        return out
    jobs = [(n, target, seeds, bandwidth) for n in others]
    out.update(zip(others, runner.map(_match_job, _match_one, jobs, tick, kind="tuning")))
    return out


@dataclass
class Evaluation:
    """The outcome of :func:`evaluate`, as plain data.

    Attributes:
        rows: One per (controller, scenario): controller, scenario, match,
            bandwidth [rad/s], zeta, k_o, the :func:`~ptpin.statistics.columns`
            (``seeds`` counts the runs made) and ``error`` (why runs were refused).
        runs: One per run: controller, scenario, seed, the metric values and
            ``error`` (non-empty where the controller refused the cell).
        tuned: Per controller, its tuned values (omega, zeta, k_o, kp, kd...).
        match: The tuning rule.
        robot: The robot's name.
        seconds: Wall time of the whole evaluation [s].
        match_seeds: ``peak-torque``: the seeds each matched peak is the median over.
        calibration: The ``tight-bound`` calibration (:func:`evaluate`), {} if none ran.
        ablation: For an ablation (:mod:`ptpin.ablation`): its ``cells``, ``skipped``,
            ``omega`` and ``k_o``; {} otherwise.
        warnings: Each kind of warning the runs raised, once: ``category``
            (module.qualname), ``controller``, ``message`` (one example), ``runs`` and
            ``scenarios``; :func:`evaluate` also warns each once, after the runs.
    """

    rows: list[dict[str, Any]]
    runs: list[dict[str, Any]]
    tuned: dict[str, dict[str, Any]]
    match: str
    robot: str
    seconds: float = 0.0
    metrics: tuple[str, ...] = field(default=METRICS)
    match_seeds: int = 1
    calibration: dict[str, Any] = field(default_factory=dict)
    ablation: dict[str, Any] = field(default_factory=dict)
    warnings: list[dict[str, Any]] = field(default_factory=list)


def _check_parts(setup: Setup, controllers: Sequence[str], omega: float) -> None:
    """Refuse, before any run, an arrival or governor asked for every controller that
    some of them cannot compose (each is built once, on the setup's robot, at omega):
    the message names them, why, and the way out."""
    if not setup.parts:
        return
    refused = {}
    for name in controllers:
        if name in setup.compositions:
            continue
        try:
            _make(setup, name, omega, setup.robot, setup.dt)
        except ConfigurationError as exc:
            refused[name] = str(exc)
    if refused:
        asked = ", ".join(f"{k} {'on' if v else 'off'}" for k, v in setup.parts.items())
        keep = ",".join(c for c in controllers if c not in refused)
        by_reason: dict[str, list[str]] = {}
        for k, v in refused.items():
            by_reason.setdefault(v, []).append(k)
        why = "; ".join(f"{', '.join(ks)}: {v}" for v, ks in by_reason.items())
        raise ConfigurationError(
            f"{asked} for every controller: {', '.join(refused)} cannot compose it ({why}); "
            f"leave them out (--controllers {keep}) or keep each controller's own parts"
        )


def _check(
    controllers: Sequence[str],
    scenarios: Sequence[Scenario],
    seeds: Sequence[int],
    matching: tuple[str, str, int | None],
    compositions: Any = (),
) -> int:
    """Refuse a bad request; the number of matching seeds (None: all, ``len(seeds)``)."""
    match, reference, match_seeds = matching
    if match_seeds is None:
        match_seeds = len(seeds)
    for c in controllers:
        if c not in names() and c not in compositions:
            raise UnknownNameError("controller", c, (*names(), *compositions))
    if match not in MATCHES:
        raise UnknownNameError("match", match, MATCHES)
    if not controllers or not scenarios or not seeds:
        raise ConfigurationError(
            f"an evaluation needs controllers, scenarios and seeds, got {len(controllers)}, "
            f"{len(scenarios)} and {len(seeds)}"
        )
    if not (isinstance(match_seeds, int) and 1 <= match_seeds <= len(seeds)):
        raise ConfigurationError(
            f"match_seeds must be an integer in [1, {len(seeds)}], got {match_seeds!r}"
        )
    if match == "peak-torque" and reference not in controllers:
        raise ConfigurationError(
            f"the peak-torque reference {reference!r} must be one of the controllers"
        )
    return match_seeds


def evaluate(
    robot: Robot,
    controllers: Sequence[str] | None = None,
    scenarios: Sequence[Scenario] = SCENARIOS,
    seeds: Sequence[int] = tuple(range(10)),
    *,
    match: str = "bandwidth",
    bandwidth: float | None = None,
    reference: str = "ptc",
    dt: float = 1e-3,
    duration: float = 5.0,
    k_o: float = 4.0,
    zeta: float = 1.0,
    workers: int | None = None,
    resamples: int = 2000,
    match_seeds: int | None = None,
    progress: bool | Callable[[int, int], None] = False,
    executor: Any = None,
    journal: Any = None,
    arrival: bool | None = None,
    governor: bool | None = None,
    compositions: dict[str, dict[str, Any]] | None = None,
) -> Evaluation:
    """Run and reduce the comparison (module doc).

    Args:
        robot: The robot.
        controllers: Names of declared controllers (:func:`ptpin.registry.names`); ``None``:
            every one.
        scenarios: :class:`~ptpin.scenarios.Scenario` objects.
        seeds: Seeds (integers >= 0), the same for every controller.
        match: ``"bandwidth"``, ``"peak-torque"`` or ``"none"``.
        bandwidth: omega [rad/s]; default :func:`ptpin.tuning.default_bandwidth` of dt.
        reference: The controller whose peak torque the others match.
        dt: Physics step [s] (and control period, unless a scenario sets its own).
        duration: Simulated time per run [s].
        k_o: Observer poles at k_o omega.
        zeta: Damping ratio.
        workers: Processes; default min(2, cpu count).
        resamples: Bootstrap resamples.
        match_seeds: ``peak-torque``: each peak matched is the median over the
            first this many seeds; default None, all of ``seeds``, so that
            the medians reported are at the matched peak. Fewer cost fewer
            runs (each bisection step runs this many) but match a median the
            table does not report.
        progress: True for a bar with ETA on stderr, or a callable (done, total).
        executor: Any ``concurrent.futures.Executor`` (a Dask client's
            ``get_executor()``) to run the cells on; None: ``workers`` local processes.
        journal: A :class:`ptpin.sweep.Journal`: each finished tuning and cell is
            appended to it as it arrives, and those it already holds are not run
            again (the result is the same as an uninterrupted run's).
        arrival, governor: The prescribed-time arrival and the limit governor on (True) or
            off (False) for every controller, or each controller's own (None: ptc has both,
            the others neither; ``evaluation.md``, "Same reference, same limits").
        compositions: Name -> the build parameters of a composition of ptc (its parts:
            ``arrival``, ``governor``, ``law``, ``observer``; :mod:`ptpin.ablation`; an
            observer named ``"none"`` or ``"pteso"`` is tuned at the bandwidth each cell runs
            at, :func:`ptpin.ablation.tuned_parts`); these names may be among
            ``controllers``, and ``arrival``/``governor`` leave them as they are.

    A scenario with a ``bound_scale`` (``tight-bound``) is calibrated first
    (:data:`~ptpin.scenarios.CALIBRATION`: computed torque + ESO at omega under
    ``disturbance``, every seed): its eta_T is bound_scale x the max over the seeds of
    ``max_abs_e1_after_T``; ``Evaluation.calibration`` keeps the runs and the bound.
    """
    from .tuning import default_bandwidth

    compositions = dict(compositions or {})
    controllers = names() if controllers is None else tuple(controllers)
    match_seeds = _check(
        controllers, scenarios, seeds, (match, reference, match_seeds), compositions
    )
    start = time.perf_counter()
    omega = float(bandwidth) if bandwidth is not None else default_bandwidth(dt)
    setup = _setup(robot, dt, duration, k_o, zeta)
    setup.compositions.update(compositions)
    setup.parts.update(
        {k: bool(v) for k, v in (("arrival", arrival), ("governor", governor)) if v is not None}
    )
    _check_parts(setup, controllers, omega)
    workers = min(2, os.cpu_count() or 1) if workers is None else int(workers)
    runner = _Runner(setup, workers, executor, journal)
    with warnings.catch_warnings(record=True) as here:  # this process's own (tuning builds)
        try:
            scenarios, calibration = _calibrate(runner, scenarios, seeds, omega)
            tuned, runs = _run(
                runner, controllers, scenarios, seeds, match, (omega, reference, match_seeds),
                progress,
            )  # fmt: skip
        finally:
            runner.close()

        def retune(name: str, omega: float) -> dict[str, Any]:  # a scenario's own bandwidth
            values = _make(setup, name, omega, robot, dt)[1]
            return {**values, "omega": omega}

        rows = _reduce(runs, tuned, controllers, scenarios, match, resamples, retune)
    for r in rows:
        r.update(parts_of(setup, r["controller"]))
    kinds = _warning_kinds(runner.warnings, _recorded(here))
    for k in kinds:  # each kind once, after the runs
        warnings.warn(_category(k["category"])(_summary(k)), stacklevel=2)
    seconds = time.perf_counter() - start
    return Evaluation(
        rows, runs, tuned, match, robot.name, seconds, match_seeds=match_seeds,
        calibration=calibration, warnings=kinds,
    )  # fmt: skip


# ---- warnings: each kind once, with the runs that raised it ---------------------------
#: A number in a warning's text (not one inside a name such as 'panda_joint2').
_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?!\w)|\b(?:nan|inf)\b")


def _masked(message: str) -> str:
    """The message with its numbers masked: what runs of one kind of warning share."""
    return _NUMBER.sub("#", message)


def _warning_kinds(
    noted: Sequence[tuple[str, str, dict[str, str]]], here: Sequence[dict[str, str]] = ()
) -> list[dict[str, Any]]:
    """The distinct kinds of warning of an evaluation, in the order first seen.

    A kind is a category, a controller and a message with its numbers masked
    (:func:`_masked`); each is ``category`` (module.qualname), ``controller``, ``message``
    (its first example), ``runs`` (how many jobs raised it) and ``scenarios`` (where, in
    order). ``here``: the warnings raised in this process outside the jobs (controllers
    built to be tuned); those of a kind some job raised too are left out, the others are
    kinds of their own (controller "", ``runs`` 0).

    Args:
        noted: (controller, scenario, warning) per job and warning (``_Runner.warnings``).
        here: Warnings (:func:`_recorded`) of this process.
    """
    kinds: dict[tuple[str, str, str], dict[str, Any]] = {}
    for name, where, w in noted:
        key = (w["category"], name, _masked(w["message"]))
        first = {"category": w["category"], "controller": name, "message": w["message"]}
        k = kinds.setdefault(key, {**first, "runs": 0, "scenarios": []})
        k["runs"] += 1
        if where and where not in k["scenarios"]:
            k["scenarios"].append(where)
    seen = {(c, m) for c, _, m in kinds}
    for w in here:
        key = (w["category"], "", _masked(w["message"]))
        if (key[0], key[2]) not in seen and key not in kinds:
            kinds[key] = {**w, "controller": "", "runs": 0, "scenarios": []}
    return list(kinds.values())


def _summary(kind: dict[str, Any]) -> str:
    """A kind of warning as one message: its example and where it was raised."""
    n, scen = kind["runs"], kind["scenarios"]
    if not n:
        return kind["message"]
    where = f"controller {kind['controller']}" if kind["controller"] else ""
    if scen:
        where += f"{', ' if where else ''}scenario{'s' * (len(scen) > 1)} {', '.join(scen)}"
    return f"{kind['message']} ({n} run{'s' * (n != 1)}: {where})"


def _category(path: str) -> type[Warning]:
    """The warning class named ``module.qualname`` (UserWarning if it cannot be found)."""
    import importlib

    module, _, name = path.rpartition(".")
    try:
        found = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        return UserWarning
    return found if isinstance(found, type) and issubclass(found, Warning) else UserWarning


def _warning_lines(ev: Evaluation) -> list[str]:
    """The ``Warnings`` section of ``comparison.md`` ([] if no run warned): per kind its
    category, runs, controller, scenarios and one example."""
    if not ev.warnings:
        return []
    out = [
        "## Warnings",
        "",
        "Each kind of warning once (numbers in the message vary between its runs):",
        "",
        "| kind | runs | controller | scenarios | example |",
        "|---|---:|---|---|---|",
    ]
    for k in ev.warnings:
        cells = [k["category"].rpartition(".")[2], str(k["runs"] or "-"), k["controller"] or "-",
                 ", ".join(k["scenarios"]) or "-", k["message"]]  # fmt: skip
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return out


def _calibrate(runner, scenarios, seeds, omega) -> tuple[list[Scenario], dict[str, Any]]:
    """The scenarios with every ``bound_scale`` resolved into ``eta_T`` (module doc of
    :mod:`ptpin.scenarios`), and the calibration: controller, scenario, the max error
    after T per seed [rad], its max and the bound per scenario [rad] ({} if none)."""
    scaled = [sc for sc in scenarios if sc.bound_scale is not None and sc.eta_T is None]
    if not scaled:
        return list(scenarios), {}
    from .scenarios import CALIBRATION

    where, name = CALIBRATION
    jobs = [(get_scenario(where), s, name, omega) for s in seeds]
    runs = runner.map(_cell_job, run_cell, jobs, lambda: None, kind="calibration")
    errors = {int(r["seed"]): float(r["max_abs_e1_after_T"]) for r in runs}
    worst = max(errors.values())
    if not math.isfinite(worst) or worst <= 0:
        raise ConfigurationError(
            f"the tight-bound calibration ({name} on {where}) left a max error after T of "
            f"{worst!r} rad: no finite bound to scale"
        )
    bounds = {sc.name: sc.bound_scale * worst for sc in scaled}
    out = [sc.with_(eta_T=bounds[sc.name]) if sc in scaled else sc for sc in scenarios]
    cal = {"controller": name, "scenario": where, "omega": omega, "errors": errors}
    return out, {**cal, "max_error": worst, "eta_T": bounds}


def _run(runner, controllers, scenarios, seeds, match, matching, progress) -> tuple:
    """(tuned values, per-run records): the tuning, then every cell."""
    omega, reference, match_seeds = matching
    n_match = len(controllers) - 1 if match == "peak-torque" else 0
    tick = _progress(progress, n_match + len(controllers) * len(scenarios) * len(seeds))
    tuned = tune_all(
        runner,
        controllers,
        match=match,
        bandwidth=omega,
        reference=reference,
        seeds=tuple(seeds[:match_seeds]),
        tick=tick,
    )
    jobs = [
        (sc, s, n, _omega(sc, tuned, match, n))
        for sc in scenarios
        for n in controllers
        for s in seeds
    ]
    return tuned, runner.map(_cell_job, run_cell, jobs, tick, kind="cell")


def _tunable(match: str, name: str) -> bool:
    return match != "none" or DEFAULT_BANDWIDTH.get(name) is not None


def _omega(sc: Scenario, tuned: dict[str, dict], match: str, name: str) -> float | None:
    """The bandwidth ``name`` runs at in ``sc``: the scenario's own (``low-bandwidth``),
    else the tuned one; None (its own defaults) where it is not tunable."""
    if not _tunable(match, name):
        return None
    if sc.bandwidth is not None:
        return sc.bandwidth
    return tuned[name].get("asked", tuned[name]["omega"])


def _reduce(runs, tuned, controllers, scenarios, match, resamples, retune) -> list[dict[str, Any]]:
    rows = []
    for sc in scenarios:
        for n in controllers:
            cell = [r for r in runs if r["controller"] == n and r["scenario"] == sc.name]
            t, own = tuned[n], {}
            if sc.bandwidth is not None and _tunable(match, n):
                t = own = {**t, **retune(n, sc.bandwidth), "unmatched": None}
            head = {
                "controller": n,
                "scenario": sc.name,
                "match": match,
                "bandwidth": t["omega"],
                "zeta": t["zeta"],
                "k_o": t["k_o"],
            }
            ran = [r for r in cell if not r["error"]]
            errors = sorted({r["error"] for r in cell if r["error"]})
            if t.get("unmatched"):
                errors.insert(0, f"not matched, run at the reference bandwidth: {t['unmatched']}")
            stats = summarise(ran, METRICS, resamples=resamples)
            row = {**head, **stats, "error": "; ".join(errors)}
            rows.append({**row, "tuned": own} if own else row)
    return rows


def _progress(progress: bool | Callable[[int, int], None], total: int) -> Callable[[], None]:
    done = [0]
    start = time.perf_counter()

    def tick() -> None:
        done[0] += 1
        if callable(progress):
            progress(done[0], total)
        elif progress:
            frac = done[0] / total
            el = time.perf_counter() - start
            eta = el * (1 - frac) / frac if frac else math.inf
            bar = "#" * round(30 * frac)
            sys.stderr.write(f"\r[{bar:<30}] {done[0]}/{total} runs, {el:5.0f} s, ETA {eta:4.0f} s")
            if done[0] == total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    return tick


# ---- outputs -------------------------------------------------------------------------
def csv_columns() -> list[str]:
    """The columns of ``comparison.csv``."""
    return [
        "controller",
        "scenario",
        "match",
        "bandwidth",
        "zeta",
        "k_o",
        *PART_COLUMNS,
        *columns(METRICS),
        "error",
    ]


def _fmt(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.3g}"


#: The ablation pair (``evaluation.md``, "The ablation"): a column where both ran.
ABLATION = ("ptc", "computed-torque-eso")


def to_markdown(ev: Evaluation, metrics: Sequence[str] = METRICS) -> str:
    """The tuning table, then per scenario the median [95 % interval] per
    metric and controller, the verdict (the best controller where its
    interval separates from every other's, else "no difference (tied...)"),
    the ablation :data:`ABLATION` compared alone, and why runs were refused."""
    out = [
        f"# Comparison on {ev.robot} (match: {ev.match})\n",
        "| controller | omega [rad/s] | zeta | k_o | kp [1/s²] | kd [1/s] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for n, t in ev.tuned.items():
        out.append(
            f"| {n} | {_fmt(t['omega'])} | {_fmt(t['zeta'])} | {_fmt(t['k_o'])} | {_fmt(t['kp'])} | {_fmt(t['kd'])} |"
        )
    seeds = max((int(r["seeds"]) for r in ev.rows), default=0)
    out += ["", f"Verdicts: {VERDICT_METHOD}."]
    if seeds < MIN_SEEDS:
        out.append(
            f"With {seeds} seed{'s' if seeds != 1 else ''} per cell no verdict is made: the "
            f"values are shown, and a verdict needs --seeds {MIN_SEEDS} or more."
        )
    for sc in dict.fromkeys(r["scenario"] for r in ev.rows):
        out += _scenario_table(ev, sc, metrics)
    if ev.warnings:
        out += ["", *_warning_lines(ev)]
    return "\n".join(out) + "\n"


def _samples(ev: Evaluation, scenario: str, metric: str) -> dict[str, dict[int, float]]:
    """Per controller, seed -> value of ``metric`` in ``scenario`` (runs that ran)."""
    out: dict[str, dict[int, float]] = {}
    for r in ev.runs:
        if r["scenario"] == scenario and not r.get("error"):
            out.setdefault(r["controller"], {})[int(r["seed"])] = float(r[metric])
    return out


def _scenario_table(ev: Evaluation, scenario: str, metrics: Sequence[str]) -> list[str]:
    names = list(ev.tuned)
    cells = {r["controller"]: r for r in ev.rows if r["scenario"] == scenario}
    pair = all(n in cells for n in ABLATION)
    extra = f" {ABLATION[0]} vs {ABLATION[1]} |" if pair else ""
    out = [
        "",
        f"## {scenario}",
        "",
        "| metric | verdict |" + extra + " " + " | ".join(names) + " |",
        "|---|---|" + ("---|" if pair else "") + "---:|" * len(names),
    ]
    for m in metrics:
        iv = {n: _interval(cells[n], m) for n in names if n in cells}
        shown = " | ".join(_shown(iv[n]) for n in iv)
        samples = _samples(ev, scenario, m)
        ablation = ""
        if pair:
            a, b = ABLATION
            d = paired_difference(samples.get(a, {}), samples.get(b, {}))
            ablation = f" {compare(a, iv[a], b, iv[b], m, paired=d)} |"
        out.append(f"| {m} | {best(iv, m, samples=samples)} |{ablation} {shown} |")
    notes = [f"- {n}: {cells[n]['error']}" for n in names if n in cells and cells[n]["error"]]
    cal = ev.calibration
    if scenario in cal.get("eta_T", {}):
        notes.insert(
            0,
            f"- eta_T = {_fmt(cal['eta_T'][scenario])} rad for every controller here: "
            f"{cal['eta_T'][scenario] / cal['max_error']:g} x the max error after T "
            f"({_fmt(cal['max_error'])} rad, max over the seeds) of {cal['controller']} at "
            f"omega = {_fmt(cal['omega'])} rad/s on {cal['scenario']}",
        )
    own = sorted({r["tuned"]["omega"] for r in cells.values() if r.get("tuned")})
    if own:
        notes.insert(0, f"- every tunable controller runs at omega = {_fmt(own[0])} rad/s here")
    return out + (["", *notes] if notes else [])


def _shown(iv: Interval) -> str:
    """The median and its interval; the median alone below :data:`MIN_SEEDS` seeds (the
    interval of one or two samples is no interval)."""
    if iv.n < MIN_SEEDS:
        return _fmt(iv.median)
    return f"{_fmt(iv.median)} [{_fmt(iv.low)}, {_fmt(iv.high)}]"


def _interval(r: dict[str, Any], m: str) -> Interval:
    return Interval(r[f"{m}_median"], r[f"{m}_ci_low"], r[f"{m}_ci_high"], int(r["seeds"]))


def plot(ev: Evaluation, path: str | os.PathLike[str], metrics: Sequence[str] = METRICS) -> Path:
    """A box plot per metric: per scenario one box per controller over the seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(ev.tuned)
    scen = list(dict.fromkeys(r["scenario"] for r in ev.runs))
    cols = 3
    rows_n = -(-len(metrics) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(6 * cols, 3.2 * rows_n), squeeze=False)
    colours = plt.cm.tab10(np.arange(len(names)) % 10)
    width = len(names) + 1
    for ax, m in zip(axes.flat, metrics):
        for j, n in enumerate(names):
            data = [
                [
                    r[m]
                    for r in ev.runs
                    if r["controller"] == n and r["scenario"] == s and math.isfinite(r[m])
                ]
                for s in scen
            ]
            pos = [i * width + j for i in range(len(scen))]
            keep = [(p, d) for p, d in zip(pos, data) if d]
            if keep:
                bp = ax.boxplot(
                    [d for _, d in keep],
                    positions=[p for p, _ in keep],
                    widths=0.8,
                    patch_artist=True,
                    showfliers=False,
                )
                for box in bp["boxes"]:
                    box.set_facecolor(colours[j])
        finite = [r[m] for r in ev.runs if math.isfinite(r[m]) and r[m] > 0]
        if finite and max(finite) / min(finite) > 100:
            ax.set_yscale("log")
        ax.set_title(m, fontsize=9)
        ax.set_xticks(
            [i * width + (len(names) - 1) / 2 for i in range(len(scen))],
            scen,
            rotation=60,
            fontsize=7,
        )
    for ax in axes.flat[len(metrics) :]:
        ax.axis("off")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[j]) for j in range(len(names))]
    fig.legend(handles, names, loc="upper center", ncol=min(len(names), 9), fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write(
    ev: Evaluation, folder: str | os.PathLike[str], *, picture: bool = True
) -> dict[str, Path]:
    """comparison.csv, comparison.md and (``picture``) comparison.png in ``folder``, under
    the folder's claim (:func:`ptpin.outdir.claim`).

    Raises:
        OutputLockedError: Another live process holds ``folder`` (the holder named);
            nothing is written.
    """
    from .outdir import claim

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with claim(folder, command=f"ptpin.evaluation.write({str(folder)!r})"):
        return _write(ev, folder, picture)


def _write(ev: Evaluation, folder: Path, picture: bool) -> dict[str, Path]:
    import csv

    paths = {"csv": folder / "comparison.csv", "md": folder / "comparison.md"}
    with paths["csv"].open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=csv_columns())
        w.writeheader()
        for r in ev.rows:
            w.writerow({k: r.get(k, "") for k in csv_columns()})
    paths["md"].write_text(to_markdown(ev))
    if picture:
        paths["png"] = plot(ev, folder / "comparison.png")
    return paths
