"""The ``ptpin compare`` job: the fair comparison of ``/shared/spec/evaluation.md``
on one robot, written as ``comparison.csv``, ``comparison.md`` and ``comparison.png``.

:class:`CompareParams` names what is compared (controllers, scenarios, seeds,
the tuning rule and bandwidth, the noise of the ``noise`` scenario, run length
and step, processes) and validates it before any run; :func:`compare` runs
:func:`ptpin.evaluation.evaluate` on it; :func:`write` saves the three files
through :func:`ptpin.result.atomic_write` (a reader never sees half a file):

- ``comparison.csv``: one row per (controller, scenario) with
  :func:`csv_columns`: the :func:`ptpin.evaluation.csv_columns` (controller,
  scenario, match, bandwidth, zeta, k_o, ``<metric>_median``,
  ``<metric>_ci_low``, ``<metric>_ci_high``, seeds, error), then the other
  tuned values :data:`TUNED_COLUMNS` (empty where the rule does not set them);
- ``comparison.md`` (:func:`to_markdown`): the run's set-up, the tuning table,
  per scenario the median [95 % interval] per metric with the verdict (the
  best controller where the intervals separate, "no difference" where they
  overlap), for ``peak-torque`` the peaks matched, and a note on any default
  scenario left out (``mujoco-plant`` without the ``mujoco`` package);
- ``comparison.png``: :func:`ptpin.evaluation.plot`, a box plot per metric.

:func:`gravity_effort_limits` sets the effort limits of the
``effort-limited`` scenario (:mod:`ptpin.scenarios`).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._validation import check_real
from .errors import ConfigurationError, UnknownNameError
from .model_error import gravity_effort_limits
from .robot import Robot

if TYPE_CHECKING:  # evaluation imports scenarios, which imports this module
    from .evaluation import Evaluation
    from .scenarios import Scenario

__all__ = [
    "MATCHES",
    "PROTOCOL_NOTES",
    "TUNED_COLUMNS",
    "CompareParams",
    "ablation_markdown",
    "compare",
    "csv_columns",
    "csv_rows",
    "gravity_effort_limits",
    "time_lines",
    "to_markdown",
    "write",
]

#: Tuning rules (:data:`ptpin.evaluation.MATCHES`).
MATCHES = ("bandwidth", "peak-torque", "none")
#: Tuned values beside bandwidth, zeta and k_o: CSV column -> key of ``Evaluation.tuned``.
#: kp [1/s²], kd [1/s] (the linearised gains after T), and for ``peak-torque``
#: the controller's peak |tau| on the disturbance scenario [N·m], the reference's
#: (the target) [N·m], the number of bisection runs, what was matched
#: (``max_abs_tau``, or "none"), the achieved deviation (peak / target - 1) and
#: why a controller is unmatched (empty where it is matched).
TUNED_COLUMNS = {
    "kp": "kp",
    "kd": "kd",
    "matched_peak_torque": "peak",
    "target_peak_torque": "target",
    "match_evaluations": "evaluations",
    "matched_on": "matched_on",
    "match_deviation": "deviation",
    "unmatched": "unmatched",
}


#: How this comparison reads ``/shared/spec/evaluation.md`` where it leaves a
#: choice, or departs from it (printed under the set-up line of ``comparison.md``).
PROTOCOL_NOTES = (
    "Protocol notes: ptc is the prescribed-time controller `ptpin track` runs (the blend "
    "variant, full model compensation, a linear ESO at k_o omega), ptc-paper the paper's "
    "laws with full compensation and its PTESO tuned from the bandwidth (after t_F the "
    "product of its poles is (k_o omega)^3, the ESO's), ptc-paper-section4 the same laws "
    "with the Section-4 PTESO (after t_F W = W_max / 4; its k_o below is what that gives); "
    "max_abs_tau_before_T and saturated_fraction_before_T are the start transient's (t < T); "
    "omega, zeta, k_o, kp, kd below are each "
    "controller's linearised loop after T (ptc's from `linearised_gains()`: its omega_n and "
    "zeta, not the bandwidth asked for); pid keeps its three poles together, so at omega_n = omega its "
    "zeta is sqrt(3)/2; adrc (no model) has zeta = 1 built in; every controller is scored "
    "against the same bound, ptc's default eta(t), after T = 1 s; initial-error adds the "
    "alternating 0.1 rad to the seeded U(±0.02) draw; peak-torque matches medians over "
    "the first match_seeds seeds; saturated_any_fraction counts the samples where any "
    "joint was limited.",
    "",
    "Departure from the protocol (peak-torque): a saturated target is refused. Where, in any "
    "matching seed, the reference's peak |tau| is within 2 % of the effort limit of the joint "
    "where it peaks, every bandwidth at which a baseline reaches that limit too matches it, so "
    "the peak identifies no bandwidth; the baselines then run at the reference's bandwidth, "
    "marked unmatched with the reason (matched_on = none). The feedback torque "
    "|tau - tau_id(reference)| is no way out: it is capped at the saturated samples too, so it "
    "would understate the reference's demand. A bisection without a clean crossing (target met "
    "only at the search bound, a peak that jumps across the target, a match at the "
    "baseline's own limit) is reported unmatched the same way, never as the bracket's edge.",
    "",
    "time_to_enter_final_bound is 0 wherever the seeded U(±0.02 rad) start already lies inside "
    "eta_T: it is informative only in initial-error.",
)


def csv_columns() -> tuple[str, ...]:
    """The header of ``comparison.csv`` (module doc)."""
    from .evaluation import csv_columns as evaluation_columns

    return (*evaluation_columns(), *TUNED_COLUMNS)


@dataclass(frozen=True, kw_only=True)
class CompareParams:
    """What one comparison runs (validated on construction).

    Attributes:
        controllers: Names from :data:`ptpin.evaluation.CONTROLLERS`; None: all.
        scenarios: Names of :mod:`ptpin.scenarios` (``mujoco-plant`` too); None:
            :data:`ptpin.scenarios.SCENARIOS`.
        seeds: Number of seeds (0, 1, ..., seeds - 1), the same for every controller.
        match: ``"bandwidth"``, ``"peak-torque"`` or ``"none"``.
        bandwidth: omega [rad/s]; None: :func:`ptpin.tuning.default_bandwidth` of dt.
        sigma_q: Position noise of the ``noise`` scenario [rad]; None: the protocol's.
        sigma_v: Velocity noise of the ``noise`` scenario [rad/s]; None: the protocol's.
        duration: Simulated time per run [s].
        dt: Physics step (and control period unless the scenario sets one) [s].
        workers: Processes; None: min(2, cpu count).
        match_seeds: ``peak-torque``: the peaks matched (the reference's, the
            target, and each baseline's in the bisection) are medians over the
            first this many seeds; at most ``seeds``; None: all ``seeds``
            (what :func:`~ptpin.evaluation.evaluate` defaults to).
        arrival, governor: The arrival and the limit governor on or off for every
            controller; None: each controller's own (:func:`~ptpin.evaluation.evaluate`).
        ablation: Run the factorial grid of :mod:`ptpin.ablation` as the controllers
            (at ``bandwidth``, match ``bandwidth``; no ``controllers``, ``arrival`` or
            ``governor``: the grid sets them) and write ``ablation.md``, ``ablation.png``.
    """

    controllers: tuple[str, ...] | None = None
    scenarios: tuple[str, ...] | None = None
    seeds: int = 10
    match: str = "bandwidth"
    bandwidth: float | None = None
    sigma_q: float | None = None
    sigma_v: float | None = None
    duration: float = 5.0
    dt: float = 1e-3
    workers: int | None = None
    match_seeds: int | None = None
    arrival: bool | None = None
    governor: bool | None = None
    ablation: bool = False

    def __post_init__(self) -> None:
        from .registry import names

        s = object.__setattr__
        if self.match not in MATCHES:
            raise UnknownNameError("match", str(self.match), MATCHES)
        if self.ablation:
            given = [
                k
                for k, v in (
                    ("controllers", self.controllers),
                    ("arrival", self.arrival),
                    ("governor", self.governor),
                )
                if v is not None
            ]
            if self.match != "bandwidth":
                given.append(f"match={self.match!r}")
            if given:
                raise ConfigurationError(
                    "the ablation runs its own grid of parts at one matched bandwidth: "
                    f"drop {', '.join(given)} (--controllers, --arrival, --governor, --match)"
                )
        if self.controllers is not None:
            s(self, "controllers", tuple(self.controllers))
            if not self.controllers:
                raise ConfigurationError("controllers: give at least one name, got none")
            for c in self.controllers:
                if c not in names():
                    raise UnknownNameError("controller", c, names())
        _check_count("seeds", self.seeds)
        if self.workers is not None:
            _check_count("workers", self.workers)
        if self.match_seeds is not None:
            _check_count("match_seeds", self.match_seeds)
        if self.match_seeds is not None and self.match_seeds > self.seeds:
            raise ConfigurationError(
                f"match_seeds must be at most seeds ({self.seeds}), got {self.match_seeds}"
            )
        if self.bandwidth is not None:
            s(self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s"))
        s(self, "duration", check_real("duration", self.duration, gt=0, unit="s"))
        s(self, "dt", check_real("dt", self.dt, gt=0, unit="s"))
        if self.scenarios is not None:
            s(self, "scenarios", tuple(self.scenarios))
        self.selected_scenarios()  # names and noise checked here

    def selected_scenarios(self) -> tuple[Scenario, ...]:
        """The scenarios to run, the ``noise`` one with sigma_q / sigma_v applied.

        Raises:
            UnknownNameError: A scenario name is not known.
            ConfigurationError: A noise level is given but ``noise`` is not run.
        """
        from .scenarios import SCENARIOS, get_scenario

        chosen = SCENARIOS if self.scenarios is None else tuple(map(get_scenario, self.scenarios))
        if not chosen:
            raise ConfigurationError("scenarios: give at least one scenario name, got none")
        noise = {
            k: check_real(k, v, ge=0, unit=u)
            for k, v, u in (("sigma_q", self.sigma_q, "rad"), ("sigma_v", self.sigma_v, "rad/s"))
            if v is not None
        }
        if noise and "noise" not in [sc.name for sc in chosen]:
            raise ConfigurationError(
                "the noise levels (--noise-q, --noise-v) set the 'noise' scenario, which is "
                f"not among the scenarios run ({', '.join(sc.name for sc in chosen)})"
            )
        return tuple(sc.with_(**noise) if sc.name == "noise" else sc for sc in chosen)


def _check_count(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigurationError(f"{name} must be an integer >= 1, got {value!r}")


def compare(
    robot: Robot,
    params: CompareParams | None = None,
    *,
    progress: bool | Callable[[int, int], None] = False,
    executor: Any = None,
    journal: Any = None,
) -> Evaluation:
    """Tune, run and reduce the comparison (:func:`ptpin.evaluation.evaluate`).

    Args:
        robot: The robot.
        params: What to compare; default :class:`CompareParams` ().
        progress: True for a bar with ETA on stderr, or a callable (done, total).
        executor: A ``concurrent.futures.Executor`` to run the cells on (a Dask
            client's); None: ``params.workers`` local processes.
        journal: A :class:`ptpin.sweep.Journal` keeping each finished tuning and cell;
            the ones it holds are not run again (``ptpin compare --resume``).

    Returns:
        The :class:`~ptpin.evaluation.Evaluation` (rows, per-run records, tuned values).
    """
    from .evaluation import evaluate
    from .registry import names

    p = CompareParams() if params is None else params
    controllers, extra, ablation = p.controllers or names(), {}, {}
    if p.ablation:
        from . import ablation as abl
        from .tuning import default_bandwidth

        omega = p.bandwidth if p.bandwidth is not None else default_bandwidth(p.dt)
        chosen, skipped = abl.grid(robot, omega, dt=p.dt)
        controllers = tuple(c.name for c in chosen)
        extra = {"compositions": abl.compositions(chosen)}
        ablation = {"cells": chosen, "skipped": skipped, "omega": omega, "k_o": 4.0}
    ev = evaluate(
        robot,
        controllers,
        p.selected_scenarios(),
        tuple(range(p.seeds)),
        match=p.match,
        bandwidth=p.bandwidth,
        dt=p.dt,
        duration=p.duration,
        workers=p.workers,
        match_seeds=p.match_seeds,
        progress=progress,
        executor=executor,
        journal=journal,
        arrival=p.arrival,
        governor=p.governor,
        **extra,
    )
    ev.ablation = ablation
    return ev


def csv_rows(ev: Evaluation) -> list[dict[str, Any]]:
    """The rows of ``comparison.csv``: each evaluation row with its tuned values."""
    out = []
    for r in ev.rows:
        tuned = r.get("tuned") or ev.tuned[r["controller"]]  # a scenario's own bandwidth
        extra = {col: tuned.get(key, "") for col, key in TUNED_COLUMNS.items()}
        out.append({**r, **extra})
    return out


def to_markdown(ev: Evaluation, params: CompareParams | None = None) -> str:
    """``comparison.md``: :func:`ptpin.evaluation.to_markdown` after a line on
    the set-up, with the peaks matched (``peak-torque``) after the tuning table."""
    from .evaluation import to_markdown as tables

    head, _, rest = tables(ev).partition("\n")
    tuning, _, scenarios = rest.partition("\n\n## ")
    peaks = ["", *_peak_lines(ev)] if ev.match == "peak-torque" else []
    lines = [head, "", _setup_line(ev, params), *_skipped(params), "", *PROTOCOL_NOTES]
    lines += [tuning, *peaks]
    lines += ["", "## " + scenarios.rstrip("\n"), "", *time_lines(ev)]
    return "\n".join(lines) + "\n"


def time_lines(ev: Evaluation) -> list[str]:
    """Where the CPU time went [s]: per scenario and per controller (the runs'
    ``seconds``), and the peak-torque matching; the sum over 2 cores is the
    wall time a free 2-core machine needs, at best."""
    cpu = [float(r.get("seconds", math.nan)) for r in ev.runs]
    match = sum(float(t.get("seconds", 0.0)) for t in ev.tuned.values())
    total = math.fsum(cpu) + match
    out = [
        "## Where the time went",
        "",
        f"{total:.0f} CPU-s in all ({total / 2:.0f} s on 2 free cores), {ev.seconds:.0f} s wall"
        + (f"; the peak-torque matching {match:.0f} CPU-s." if ev.match == "peak-torque" else "."),
        "",
        "| scenario | CPU-s | controller | CPU-s |",
        "|---|---:|---|---:|",
    ]
    per = [_cpu_by(ev.runs, cpu, key) for key in ("scenario", "controller")]
    rows = max(len(p) for p in per)
    cells = [list(p.items()) + [("", None)] * (rows - len(p)) for p in per]
    for (a, ta), (b, tb) in zip(*cells):
        out.append(f"| {a} | {_num(ta) if a else ''} | {b} | {_num(tb) if b else ''} |")
    return out


def _cpu_by(runs: list[dict[str, Any]], cpu: list[float], key: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for r, c in zip(runs, cpu):
        out[r[key]] = out.get(r[key], 0.0) + c
    return out


def _skipped(params: CompareParams | None) -> list[str]:
    """The one-line notes on default scenarios left out (mujoco-plant without mujoco)."""
    from . import scenarios

    if params is None or params.scenarios is not None or not scenarios.SKIPPED:
        return []
    return ["", *scenarios.SKIPPED]


def _setup_line(ev: Evaluation, params: CompareParams | None) -> str:
    seeds = max((int(r["seeds"]) for r in ev.rows), default=0)
    text = f"{seeds} seeds per cell, {len(ev.runs)} runs in {ev.seconds:.0f} s"
    if params is not None:
        text += f"; {params.duration:g} s per run at dt = {params.dt:g} s"
    return text + "; medians [95 % bootstrap interval], worst joint."


def _peak_lines(ev: Evaluation) -> list[str]:
    """The peak-torque matching: per controller its peak, the target and the runs it took."""
    seeds = ev.match_seeds
    which = f"all {seeds}" if seeds == len({r["seed"] for r in ev.runs}) else f"the first {seeds}"
    out = [
        f"Peak |tau| on the disturbance scenario (median over {which} "
        f"seed{'s' * (seeds != 1)}), matched by bisection on omega to the target ±2 %:",
        "",
        "| controller | omega [rad/s] | peak tau [N·m] | target [N·m] | achieved | runs "
        "| matched on | note |",
        "|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for n, t in ev.tuned.items():
        cells = [_num(t.get(k)) for k in ("omega", "peak", "target")]
        cells += [_deviation(t.get("peak"), t.get("target")), _num(t.get("evaluations"))]
        cells += [str(t.get("matched_on", "")), t.get("unmatched", "")]
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    return out


def _deviation(peak: Any, target: Any) -> str:
    """peak / target - 1 [%], or "-"."""
    if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (peak, target)):
        return "-"
    return f"{100.0 * (peak / target - 1.0):+.1f} %"


def _num(x: Any) -> str:
    if not isinstance(x, (int, float)) or math.isnan(x):
        return "-"
    return f"{x:.4g}"


def write(
    ev: Evaluation,
    folder: str | os.PathLike[str],
    params: CompareParams | None = None,
    *,
    picture: bool = True,
) -> dict[str, Path]:
    """Write comparison.csv, comparison.md and (``picture``) comparison.png into
    ``folder`` (which must exist), each atomically, under the folder's claim
    (:func:`ptpin.outdir.claim`, as ``ptpin compare --out`` claims it); returns their paths.

    Raises:
        OutputLockedError: Another live process holds ``folder`` (the holder named);
            nothing is written.
    """
    from .outdir import claim

    folder = Path(folder)
    with claim(folder, command=f"ptpin.comparison.write({str(folder)!r})"):
        return _write(ev, folder, params, picture)


def _write(
    ev: Evaluation, folder: Path, params: CompareParams | None, picture: bool
) -> dict[str, Path]:
    from .evaluation import plot
    from .result import atomic_write

    paths = {k: folder / f"comparison.{k}" for k in ("csv", "md", "png")}
    cols = csv_columns()
    with atomic_write(paths["csv"]) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cols))
        w.writeheader()
        w.writerows({k: r.get(k, "") for k in cols} for r in csv_rows(ev))
    with atomic_write(paths["md"]) as tmp:
        tmp.write_text(to_markdown(ev, params))
    if ev.ablation:
        paths["ablation_md"] = folder / "ablation.md"
        with atomic_write(paths["ablation_md"]) as tmp:
            tmp.write_text(ablation_markdown(ev))
    if not picture:
        del paths["png"]
        return paths
    figures = [(paths["png"], plot)]
    if ev.ablation:
        from .ablation import effects
        from .ablation import plot as ablation_plot

        paths["ablation_png"] = folder / "ablation.png"
        found = effects(ev.runs, ev.ablation["cells"])
        figures.append((paths["ablation_png"], lambda _ev, path: ablation_plot(found, path)))
    for path, draw in figures:
        with atomic_write(path) as tmp:
            png = tmp.with_name(tmp.name + ".png")  # matplotlib reads the format from the suffix
            try:
                draw(ev, png)
                png.replace(tmp)
            finally:
                png.unlink(missing_ok=True)
    return paths


def ablation_markdown(ev: Evaluation) -> str:
    """``ablation.md`` of an ablation's evaluation (:func:`ptpin.ablation.to_markdown`)."""
    from .ablation import effects
    from .ablation import to_markdown as effects_markdown

    a = ev.ablation
    found = effects(ev.runs, a["cells"])
    seeds = len({int(r["seed"]) for r in ev.runs})
    return effects_markdown(
        found, a["cells"], a["skipped"], robot=ev.robot, omega=a["omega"], k_o=a["k_o"],
        seeds=seeds, calibration=ev.calibration, runs=ev.runs,
    )  # fmt: skip
