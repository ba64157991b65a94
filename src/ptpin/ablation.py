"""The factorial ablation of the prescribed-time controller's parts
(``/shared/spec/evaluation.md``, "The factorial ablation").

The grid is reference shaping {none, arrival} x observer {none, linear ESO,
PTESO} x feedback {linear PD on the model-compensated error, BLF barrier}
x governor {off, on}: 24 compositions of
:class:`~ptpin.controllers.prescribed_time.PrescribedTimeController` (``ptc``'s
build with the parts ``arrival``, ``observer``, ``law`` and ``governor``), all
at the same bandwidth omega, the same damping and every observer's poles at
k_o omega: the ESO is ``ptc``'s own (all poles at k_o omega, with its start
window at gain_step / dt, :mod:`ptpin.observer`), the PTESO (10) is
:func:`~ptpin.observer.pteso_from_bandwidth`'s, matched to it after T (the
linear phase kept after t_F = T with W^3 G3 = (k_o omega)^3), and runs its own
schedule before T: W(t) = 1 / cos^2(pi t / 2T) from W = 1 at the start up to the
cap w_max the control step allows. :func:`grid` builds each on the robot and
keeps those that run as asked; the others are skipped with the reason
(:class:`Skipped`: a build refused, or a controller that runs another observer
than the one asked). A cell a scenario refuses (the PTESO at a 4 ms control step:
its fastest pole after T, 3.34 k_o omega, is beyond explicit Euler's 2 / h) has no
run there and no pair; :func:`to_markdown` lists such runs with the reason.

:func:`effects` reduces the runs of a comparison over the grid (the cells
as ``controllers`` of :func:`ptpin.evaluation.evaluate`, names
:func:`Cell.name`) to the paired effect of each switch of :data:`OFF` with the
other parts fixed (two for the observer: none -> ESO, and ESO -> PTESO at
matched poles): per (switch, scenario, metric), over every (other parts, seed)
pair where both cells ran, the per-pair ratio on / off (a difference on - off
for the counts :data:`COUNTS`, where 0 / 0 has no ratio), its median and the
95 % bootstrap interval of the median (:func:`ptpin.statistics.bootstrap_median`).
Every metric here is better lower: a part is "worth it" in a scenario where
the interval lies wholly below 1 (below 0 for a count), "costs" where wholly
above, and "buys nothing" where it holds 1 (0). :func:`to_markdown` and
:func:`plot` write ``ablation.md`` and ``ablation.png``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError
from .robot import Robot
from .statistics import MIN_SEEDS, Interval, bootstrap_median

__all__ = [
    "COUNTS",
    "EFFECT_METRICS",
    "OFF",
    "PARTS",
    "Cell",
    "Effect",
    "Skipped",
    "cells",
    "compositions",
    "effects",
    "grid",
    "part_of",
    "plot",
    "to_markdown",
    "tuned_parts",
    "verdict",
]

#: The parts and their values; the first value of each is "off".
PARTS: dict[str, tuple[str, ...]] = {
    "arrival": ("off", "on"),
    "observer": ("none", "eso", "pteso"),
    "feedback": ("pd", "blf"),
    "governor": ("off", "on"),
}
#: Per switch, the (off, on) pair of values whose switch :func:`effects` measures; a
#: switch is named for its part (:func:`part_of`), ``"observer:pteso"`` being the second
#: observer contrast, the linear ESO -> the PTESO at matched poles.
OFF: dict[str, tuple[str, str]] = {
    "arrival": ("off", "on"),
    "observer": ("none", "eso"),
    "observer:pteso": ("eso", "pteso"),
    "feedback": ("pd", "blf"),
    "governor": ("off", "on"),
}
#: Counts: their paired effect is the difference on - off [samples], not a ratio.
COUNTS = ("bound_violations", "position_limit_violations", "velocity_limit_violations")
#: The metrics of the paired effects (all better lower).
EFFECT_METRICS = (
    "rms_e1_after_T",
    "max_abs_e1_after_T",
    "max_abs_tau",
    "max_abs_tau_before_T",
    "torque_total_variation",
    *COUNTS,
)
#: Name prefix of the grid's cells among a comparison's controllers.
PREFIX = "ablation"


def part_of(switch: str) -> str:
    """The part (a key of :data:`PARTS`) a switch of :data:`OFF` changes: its name up to
    ``":"`` (``"observer:pteso"`` -> ``"observer"``)."""
    return switch.split(":", 1)[0]


@dataclass(frozen=True)
class Cell:
    """One composition of the grid (:data:`PARTS`)."""

    arrival: str
    observer: str
    feedback: str
    governor: str

    @property
    def name(self) -> str:
        """``ablation:<arrival>/<observer>/<feedback>/<governor>`` e.g. ``ablation:arrival/eso/blf/gov``."""
        shaping = "arrival" if self.arrival == "on" else "x_d"
        gov = "gov" if self.governor == "on" else "nogov"
        return f"{PREFIX}:{shaping}/{self.observer}/{self.feedback}/{gov}"

    @property
    def parts(self) -> dict[str, str]:
        return {p: getattr(self, p) for p in PARTS}

    def composition(self) -> dict[str, Any]:
        """ptc's build parameters of this composition, its observer by name (``"none"``,
        ``"pteso"``; absent for the ESO, ptc's own), tuned by :func:`tuned_parts` at the
        bandwidth the cell runs at."""
        out: dict[str, Any] = {
            "arrival": self.arrival == "on",
            "governor": self.governor == "on",
            "law": "barrier" if self.feedback == "blf" else "pd",
        }
        if self.observer != "eso":
            out["observer"] = self.observer
        return out

    def params(self, omega: float, k_o: float) -> dict[str, Any]:
        """ptc's build parameters of this composition at bandwidth omega [rad/s], the
        observer's poles at k_o omega (:func:`tuned_parts`)."""
        return tuned_parts(self.composition(), omega, k_o)


def tuned_parts(parts: dict[str, Any], omega: float | None, k_o: float) -> dict[str, Any]:
    """ptc's build parameters of a composition (:meth:`Cell.composition`) at the bandwidth
    omega [rad/s] its cell runs at: an observer named ``"none"`` is
    :class:`~ptpin.observer.NoObserverParams`, ``"pteso"`` the PTESO
    :func:`~ptpin.observer.pteso_from_bandwidth` (omega, k_o), matched after T to the ESO
    at k_o omega (ptc's own, which ptc tunes from its bandwidth and ``observer_ratio``);
    every other entry as given. :mod:`ptpin.evaluation` builds each composition so, at
    the bandwidth of the scenario it runs in (``low-bandwidth``: its own)."""
    from .errors import UnknownNameError
    from .observer import NoObserverParams, pteso_from_bandwidth

    name = parts.get("observer")
    if not isinstance(name, str):
        return dict(parts)
    if name not in ("none", "pteso"):
        raise UnknownNameError("composition observer", name, ("none", "pteso"))
    if name == "pteso" and omega is None:
        raise ConfigurationError(
            "a composition with the observer 'pteso' is tuned from the bandwidth it runs at; "
            "got none (give the comparison a bandwidth)"
        )
    observer = NoObserverParams() if name == "none" else pteso_from_bandwidth(omega, k_o)
    return {**parts, "observer": observer}


@dataclass(frozen=True)
class Skipped:
    """A cell of the grid that cannot run as asked, and why."""

    cell: Cell
    reason: str


def cells() -> tuple[Cell, ...]:
    """All 24 cells of the grid, in a fixed order."""
    import itertools

    return tuple(Cell(*values) for values in itertools.product(*PARTS.values()))


def grid(
    robot: Robot, omega: float, *, dt: float = 1e-3, k_o: float = 4.0, zeta: float = 1.0
) -> tuple[tuple[Cell, ...], tuple[Skipped, ...]]:
    """(the cells that run as asked, the skipped ones with the reason): each cell built on
    ``robot`` at omega [rad/s]; a cell whose build is refused, or whose controller runs
    another observer than the one asked, is skipped."""
    from .controllers.prescribed_time import PrescribedTimeController
    from .observer import LinearESOParams, NoObserverParams, PTESOParams
    from .registry import spec

    kinds = {"none": NoObserverParams, "eso": LinearESOParams, "pteso": PTESOParams}
    run, skipped = [], []
    for c in cells():
        try:
            ctrl = spec("ptc").build(
                robot, dt, bandwidth=omega, damping=zeta, observer_ratio=k_o, **c.params(omega, k_o)
            )
        except ConfigurationError as exc:
            skipped.append(Skipped(c, f"refused: {exc}"))
            continue
        assert isinstance(ctrl, PrescribedTimeController)
        got = type(ctrl.observer_params)
        if got is not kinds[c.observer]:  # a guard: every cell runs its own observer today
            why = f"asked {kinds[c.observer].__name__}, runs {got.__name__}"
            skipped.append(Skipped(c, why))
            continue
        run.append(c)
    return tuple(run), tuple(skipped)


def compositions(chosen: Sequence[Cell]) -> dict[str, dict[str, Any]]:
    """Name -> ptc's build parameters with the observer by name (:meth:`Cell.composition`),
    for :func:`ptpin.evaluation.evaluate`'s ``compositions``."""
    return {c.name: c.composition() for c in chosen}


@dataclass(frozen=True)
class Effect:
    """The paired effect of switching ``part`` on in ``scenario`` on ``metric``.

    Attributes:
        part, scenario, metric: What is measured; ``part`` is the switch (a key of
            :data:`OFF`, e.g. ``"observer:pteso"``).
        kind: ``"ratio"`` (on / off) or ``"difference"`` (on - off, :data:`COUNTS`).
        interval: The median over the pairs and its 95 % bootstrap interval.
        pairs: The number of (other parts x seed) pairs it is over.
    """

    part: str
    scenario: str
    metric: str
    kind: str
    interval: Interval
    pairs: int


def pair_values(on: float, off: float, kind: str) -> float:
    """One pair's effect: on / off (1 where both are 0, inf where only off is 0, nan
    where both are inf), or on - off for a count."""
    if kind == "difference":
        return float(on - off) if math.isfinite(on) and math.isfinite(off) else math.nan
    if off == 0.0:
        return 1.0 if on == 0.0 else math.inf
    if math.isinf(on) and math.isinf(off):
        return math.nan
    return float(on / off)


def effects(
    runs: Sequence[dict[str, Any]],
    chosen: Sequence[Cell],
    *,
    metrics: Sequence[str] = EFFECT_METRICS,
    resamples: int = 2000,
) -> list[Effect]:
    """Per switch (:data:`OFF`), scenario and metric, the paired effect of the switch
    (module doc), from the per-run records of an evaluation over ``chosen``."""
    by_name = {c.name: c for c in chosen}
    value: dict[tuple[str, str, int], dict[str, float]] = {}
    for r in runs:
        if r["controller"] in by_name and not r.get("error"):
            value[(r["controller"], r["scenario"], int(r["seed"]))] = r
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    seeds = sorted({int(r["seed"]) for r in runs})
    out = []
    for switch, (off, on) in OFF.items():
        part = part_of(switch)
        pairs = [
            (c, Cell(**{**c.parts, part: on}))
            for c in chosen
            if getattr(c, part) == off and Cell(**{**c.parts, part: on}).name in by_name
        ]
        for sc in scenarios:
            for m in metrics:
                kind = "difference" if m in COUNTS else "ratio"
                xs = []
                for c_off, c_on in pairs:
                    for s in seeds:
                        a = value.get((c_on.name, sc, s))
                        b = value.get((c_off.name, sc, s))
                        if a is not None and b is not None:
                            xs.append(pair_values(float(a[m]), float(b[m]), kind))
                iv = bootstrap_median(xs, resamples=resamples)
                out.append(Effect(switch, sc, m, kind, iv, iv.n))
    return out


def verdict(e: Effect) -> str:
    """``"worth it"`` (the interval wholly below 1, or 0 for a count), ``"costs"``
    (wholly above), ``"buys nothing"`` (it holds the neutral value), or ``"no verdict"``
    (fewer than :data:`~ptpin.statistics.MIN_SEEDS` pairs, or no interval)."""
    iv, neutral = e.interval, (0.0 if e.kind == "difference" else 1.0)
    if iv.n < MIN_SEEDS or math.isnan(iv.low) or math.isnan(iv.high):
        return "no verdict"
    if iv.high < neutral:
        return "worth it"
    if iv.low > neutral:
        return "costs"
    return "buys nothing"


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"


def to_markdown(
    found: Sequence[Effect],
    chosen: Sequence[Cell],
    skipped: Sequence[Skipped],
    *,
    robot: str,
    omega: float,
    k_o: float,
    seeds: int,
    calibration: dict[str, Any] | None = None,
    runs: Sequence[dict[str, Any]] = (),
) -> str:
    """``ablation.md``: the grid, the skipped cells and why, the runs of ``runs`` (the
    per-run records) that were refused or failed, per scenario and reason, and per switch
    a table of the paired effects per scenario and metric with the verdict (module doc)."""
    out = [
        f"# Factorial ablation on {robot}",
        "",
        f"{len(chosen)} of {len(cells())} compositions of the prescribed-time controller, "
        f"all at omega = {omega:g} rad/s, every observer's poles at k_o omega (k_o = {k_o:g}), "
        f"{seeds} seeds each (the same seeds).",
        "",
        "Paired effect of switching a part on with the other parts fixed: over every "
        "(other parts x seed) pair where both cells ran, the median of the per-pair ratio "
        "on / off [95 % bootstrap interval]; for the violation counts "
        f"({', '.join(COUNTS)}) the difference on - off [samples] instead (a ratio of counts "
        "that are mostly 0 is undefined). All metrics are better lower: a part is **worth it** "
        "where its interval lies wholly below 1 (0 for a count), **costs** where wholly "
        "above, and **buys nothing** where the interval holds 1 (0).",
        "",
        "Switches: " + "; ".join(f"{part_of(p)}: {a} -> {b}" for p, (a, b) in OFF.items()) + ".",
        "",
        "The observer has two: none -> eso (what an observer buys) and eso -> pteso (the "
        "paper's PTESO (10) in place of the linear ESO, at matched poles). The ESO is ptc's "
        f"own: all three poles at k_o omega = {k_o * omega:g} rad/s, with its start window (it "
        "starts at gain_step / dt and slows to k_o omega). The PTESO is "
        "pteso_from_bandwidth(omega, k_o): before T its schedule W(t) = 1 / cos^2(pi t / 2T), "
        "from W = 1 at the start (poles at W x the roots of s^3 + G1 s^2 + G2 s + G3) up to "
        "the cap w_max the control step allows; after T its linear phase at W^3 G3 = "
        "(k_o omega)^3, the ESO's gain on the disturbance estimate. max_abs_tau is the peak "
        "over the whole run, the start transient included.",
    ]
    if calibration:
        for sc, eta in calibration.get("eta_T", {}).items():
            out += [
                "",
                f"{sc}: eta_T = {_fmt(eta)} rad for every cell, {eta / calibration['max_error']:g}"
                f" x the max error after T ({_fmt(calibration['max_error'])} rad, the max over "
                f"the seeds) of {calibration['controller']} at omega = {calibration['omega']:g} "
                f"rad/s on {calibration['scenario']}.",
            ]
    out += ["", "## Cells", ""]
    out += [f"- {c.name}" for c in chosen]
    if skipped:
        out += ["", "Skipped:", ""]
        out += [f"- {s.cell.name}: {s.reason}" for s in skipped]
    names = {c.name for c in chosen}
    failed: dict[tuple[str, str], list[str]] = {}
    for r in runs:
        if r["controller"] in names and r.get("error"):
            cells_of = failed.setdefault((r["scenario"], str(r["error"])), [])
            if r["controller"] not in cells_of:
                cells_of.append(r["controller"])
    if failed:
        out += ["", "Runs that did not run (no pair for the effects):", ""]
        out += [
            f"- {sc}, {len(cs)} cells ({', '.join(cs)}): {why}" for (sc, why), cs in failed.items()
        ]
    metrics = list(dict.fromkeys(e.metric for e in found))
    for switch in OFF:
        mine = [e for e in found if e.part == switch]
        if not mine:
            continue
        a, b = OFF[switch]
        out += [
            "",
            f"## {part_of(switch)}: {a} -> {b}",
            "",
            "| scenario | pairs | " + " | ".join(metrics) + " |",
            "|---|---:|" + "---|" * len(metrics),
        ]
        for sc in dict.fromkeys(e.scenario for e in mine):
            row = {e.metric: e for e in mine if e.scenario == sc}
            n = max(e.pairs for e in row.values())
            shown = [_effect_cell(row[m]) for m in metrics]
            out.append(f"| {sc} | {n} | " + " | ".join(shown) + " |")
    return "\n".join(out) + "\n"


def _effect_cell(e: Effect) -> str:
    iv = e.interval
    sign = "Δ " if e.kind == "difference" else "× "
    return f"{sign}{_fmt(iv.median)} [{_fmt(iv.low)}, {_fmt(iv.high)}] {verdict(e)}"


def plot(found: Sequence[Effect], path: str | os.PathLike[str]) -> Path:
    """``ablation.png``: per part (a row) and metric (a column), the paired effect's median
    and interval per scenario; the neutral value (1, or 0 for a count) dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parts = list(dict.fromkeys(e.part for e in found))
    metrics = list(dict.fromkeys(e.metric for e in found))
    scen = list(dict.fromkeys(e.scenario for e in found))
    fig, axes = plt.subplots(
        len(parts), len(metrics), figsize=(2.6 * len(metrics), 2.4 * len(parts) + 0.6),
        squeeze=False,
    )  # fmt: skip
    y = np.arange(len(scen))
    for i, part in enumerate(parts):
        for j, m in enumerate(metrics):
            ax = axes[i][j]
            es = {e.scenario: e for e in found if e.part == part and e.metric == m}
            kind = next(iter(es.values())).kind if es else "ratio"
            neutral = 0.0 if kind == "difference" else 1.0
            for k, sc in enumerate(scen):
                e = es.get(sc)
                if e is None or not np.isfinite([e.interval.median, e.interval.low]).all():
                    continue
                hi = e.interval.high if math.isfinite(e.interval.high) else e.interval.median
                colour = {"worth it": "tab:green", "costs": "tab:red"}.get(verdict(e), "grey")
                ax.plot([e.interval.low, hi], [k, k], color=colour, lw=2)
                ax.plot([e.interval.median], [k], "o", color=colour, ms=3)
            ax.axvline(neutral, ls="--", color="k", lw=0.8)
            if kind == "ratio":
                ax.set_xscale("log")
            ax.set_yticks(y, scen if j == 0 else [""] * len(scen), fontsize=6)
            ax.tick_params(axis="x", labelsize=6)
            if i == 0:
                ax.set_title(m + (" (on - off)" if kind == "difference" else " (on / off)"),
                             fontsize=7)  # fmt: skip
            if j == 0:
                ax.set_ylabel(f"{part_of(part)}: {' -> '.join(OFF[part])}", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
