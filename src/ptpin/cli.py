"""The ``ptpin`` command line: ``ptpin robots``, ``ptpin simulate``,
``ptpin paper``, ``ptpin track``, ``ptpin compare``, ``ptpin sweep``.

Exit status: 0 when everything ran and every promise held; 2 for a usage or
input error (one line on stderr; ``--debug`` adds the traceback); 3 when a
run broke a promise (``track``: the error bound, the position, velocity or
effort limits VIOLATED, :mod:`ptpin.verdict`), was not evaluated (it ends
before T) or diverged (the outputs, or the log up to the divergence, are
still written); 4 when a run is refused as infeasible; 130
after an interrupt (a sweep writes what is done first); 1 for an internal
error (a bug: please report it with the ``--debug`` traceback).

Outputs never overwrite: ``--out`` must be a new or empty folder unless
``--force``; the default folder is new and unique (``ptpin-<command>-<time>-XXXX``
in the current folder); every file is written under a temporary name and
renamed into place. Every output place is claimed by one run at a time
(:mod:`ptpin.outdir`: a second run is refused, naming the holder) and marked
``INCOMPLETE`` until its outputs are complete; ``compare`` and ``sweep`` keep
their finished work in a journal that ``--resume`` continues from. A write that
fails (a full disk...) names its file and what was kept.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from .constraints import DEFAULT_VARIANT
from .controllers.prescribed_time import VARIANTS
from .errors import (
    ConfigurationError,
    InfeasibleError,
    OutputExistsError,
    OutputWriteError,
    PtpinError,
    SimulationDivergedError,
)

__all__ = ["main"]

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_BOUND, EXIT_INFEASIBLE, EXIT_INTERRUPT = 0, 1, 2, 3, 4, 130


#: What each command with an output folder writes (named by its mark of an unfinished run).
_OUTPUTS = {
    "compare": "comparison.csv, comparison.md and comparison.png",
    "track": "metrics.json, result.npz and the plots",
    "paper": "figures 2-8 and metrics.json",
    "simulate": "result.npz",
}


#: What an unfinished run of a command keeps (named by its mark).
_KEPT = {"compare": "Finished cells are kept in compare.journal.\n"}


def _fresh_dir(out: str | None, prefix: str, args: argparse.Namespace | None = None) -> Path:
    """The run's output folder, claimed for this run (:class:`ptpin.outdir.OutputLock`)
    and marked incomplete until the run is done: ``out`` if it is new or empty (or
    ``--force``; or, with ``--resume``, an unfinished run's), else a new unique folder
    in the current one. Recorded in ``args.run_dir``."""
    from .outdir import LOCK_NAME, marker_path

    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path = Path(tempfile.mkdtemp(prefix=f"ptpin-{prefix}-{stamp}-", dir=Path.cwd()))
        os.chmod(path, 0o777 & ~_umask())
        created = True
    else:
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise OutputExistsError(f"--out {str(path)!r} is a file; give a folder")
        created = not path.exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"cannot create --out {str(path)!r}: {exc.strerror}") from None
    if args is None:
        args = argparse.Namespace()
    args.run_dir, args.run_dir_created = path, created
    _claim(args, path, folder=True)
    try:
        entries = [e for e in path.iterdir() if e.name != LOCK_NAME]
        _check_reuse(path, entries, marker_path(path).exists(), prefix, args)
        if not os.access(path, os.W_OK):
            raise ConfigurationError(f"output folder {str(path)!r} is not writable")
        _mark(args, marker_path(path), prefix, done=_KEPT.get(prefix, ""))
    except BaseException:
        _cleanup_run_dir(args)
        raise
    return path


def _check_reuse(
    path: Path, entries: list[Path], unfinished: bool, prefix: str, args: argparse.Namespace
) -> None:
    """Refuse to write into a non-empty folder unless --force (or --resume of an unfinished
    run, for a command that has it)."""
    force, resume = bool(getattr(args, "force", False)), bool(getattr(args, "resume", False))
    if force or not entries:
        return
    if unfinished:
        if resume:
            return
        how = "--resume to finish it, or " if hasattr(args, "resume") else ""
        raise OutputExistsError(
            f"--out {str(path)!r} holds an unfinished run (see {str(path / 'INCOMPLETE')!r}): "
            f"pass {how}--force to start again"
        )
    raise OutputExistsError(
        f"--out {str(path)!r} is not empty ({len(entries)} entries)"
        + ("; it is complete (nothing to resume)" if resume else "")
        + "; choose a new folder, or pass --force to replace the files ptpin writes there"
    )


def _command_line(args: argparse.Namespace, *, resume: bool = False) -> str:
    """The command line of this run (for a lock's holder); with ``resume``, the one that
    finishes it (``--resume`` added, ``--force`` dropped)."""
    import shlex

    argv = list(getattr(args, "argv", None) or [])
    if resume:
        argv = [a for a in argv if a != "--force"] + ([] if "--resume" in argv else ["--resume"])
    return shlex.join(["ptpin", *argv])


def _claim(args: argparse.Namespace, target: Path, *, folder: bool) -> None:
    """Claim ``target`` (a folder, or a sweep's CSV) for this run, or refuse (the
    holder named); the claim is given up when the command ends (:func:`main`)."""
    from .outdir import claim

    try:
        lock = claim(target, folder=folder, command=_command_line(args))
    except BaseException:
        if folder and getattr(args, "run_dir_created", False):
            try:
                target.rmdir()
            except OSError:
                pass
        raise
    args.claim = lock
    if lock.note:
        print(f"ptpin: {lock.note}", file=sys.stderr)


def _mark(
    args: argparse.Namespace, marker: Path, command: str, *, missing: str = "", done: str = ""
) -> None:
    """Mark the run unfinished (:func:`ptpin.outdir.mark_incomplete`): what is missing
    and how to finish it; removed by :func:`main` when the run completes."""
    from .errors import OutputWriteError
    from .outdir import mark_incomplete

    resumable = hasattr(args, "resume")
    how = (
        f"{done}Finish it with:\n    {_command_line(args, resume=True)}"
        if resumable
        else f"Run it again with --force:\n    {_command_line(args)}"
    )
    text = (
        f"This `ptpin {command}` run has not finished (started "
        f"{datetime.now().isoformat(timespec='seconds')}, pid {os.getpid()}).\n"
        f"Missing: {missing or _OUTPUTS.get(command, 'its outputs')}.\n{how}"
    )
    try:
        mark_incomplete(marker, text)
    except OSError as exc:
        raise OutputWriteError.of(marker, exc) from exc
    args.marker = marker


def _check_times(args: argparse.Namespace) -> None:
    """--dt and --duration: finite and > 0, or a ConfigurationError naming the option."""
    from ._validation import check_real

    for name in ("dt", "duration"):
        if hasattr(args, name):
            check_real(name, getattr(args, name), gt=0, unit="s")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _cmd_robots(args: argparse.Namespace) -> int:
    from .robot import available_robots, load_robot

    rows = []
    for name, info in available_robots().items():
        try:
            r = load_robot(name)
            dof = str(r.nv)
        except PtpinError as exc:  # pragma: no cover - depends on installed data
            dof = f"unavailable ({exc})"
        rows.append((name, dof, info.source, info.description))
    width = max(len(r[0]) for r in rows)
    print(f"{'robot':<{width}}  DOF  source              description")
    for name, dof, src, desc in rows:
        print(f"{name:<{width}}  {dof:>3}  {src:<18}  {desc}")
    print("\nAny URDF path is accepted too: ptpin track --robot path/to/robot.urdf")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .robot import load_robot
    from .simulator import Simulator

    robot = load_robot(args.robot, package_dirs=args.mesh_dir or (), lock_joints=args.lock_joints)
    sim = Simulator(
        robot, dt=args.dt, integrator=args.integrator, stops=not args.no_stops, plant=args.plant
    )
    out = _fresh_dir(args.out, "simulate", args)
    res = sim.run(None, None, args.duration, progress=_progress_wanted(args))
    files = _write_result(res, out, csv=args.csv, full=args.full_log)
    print(
        f"passive {robot.name} ({robot.nv} DOF), {args.duration} s at dt = {args.dt} s "
        f"({args.integrator}, {args.plant} plant, hard stops {'off' if args.no_stops else 'on'})"
    )
    for line in _limit_lines(robot, res, sim.stops):
        print(line)
    print(f"wrote {', '.join(files)} to {out}")
    return 0


#: Sample rate of the written log unless --full-log [Hz] (metrics use every sample).
SAVED_RATE = 200.0


def _write_result(res, out: Path, *, csv: bool, full: bool) -> list[str]:
    """result.npz (compressed; at SAVED_RATE unless ``full``) always,
    trajectory.csv (every sample) on request; the names written."""
    every = 1
    if not full and len(res) > 1:
        every = max(1, round(1.0 / (SAVED_RATE * float(res.t[1] - res.t[0]))))
    res.decimated(every).save(out / "result.npz")
    if csv:
        res.to_csv(out / "trajectory.csv")
    return ["result.npz", *(["trajectory.csv"] if csv else [])]


def _limit_lines(robot, res, stops) -> list[str]:
    """Per joint: travel, how far past a limit, top speed against the limit, stop contacts."""
    import numpy as np

    from . import metrics

    pos = res.joint_pos if robot.one_dof else res.q[:, : robot.nv]
    lo, hi = robot.position_limits
    past = np.maximum(pos - hi, lo - pos).max(axis=0) if len(res) else np.zeros(robot.nv)
    speed = np.abs(res.v).max(axis=0) if len(res) else np.zeros(robot.nv)
    contact = res.stop_contact.sum(axis=0) if res.stop_contact is not None else None
    names = robot.joint_names
    width = max(len(n) for n in names)
    lines = [
        f"{'joint':<{width}}  {'travel':>10}  {'past limit':>11}  {'top speed/limit':>16}  contacts"
    ]
    for j, n in enumerate(names):
        pu, vu, _ = robot.joint_units[j]
        beyond = f"{past[j]:.2g} {pu}" if np.isfinite(past[j]) and past[j] > 0 else "-"
        vlim = robot.velocity_limit[j]
        top = f"{speed[j]:.3g}/{vlim:.3g} {vu}" if np.isfinite(vlim) else f"{speed[j]:.3g} {vu}"
        count = int(contact[j]) if contact is not None else "off"
        lines.append(
            f"{n:<{width}}  {np.ptp(pos[:, j]):>7.3g} {pu:<3}{'':>0}  {beyond:>11}  {top:>16}  {count}"
        )
    lines.append(
        f"position-limit violations: {metrics.position_limit_violations(res)} samples, "
        f"velocity-limit violations: {metrics.velocity_limit_violations(res)} samples, "
        f"stop contacts: {metrics.stop_contacts(res)} samples"
    )
    if stops is not None and stops.active:
        worst = float(np.max(stops.stated_penetration))
        held = bool(np.all(past <= stops.stated_penetration + 1e-12))
        lines.append(
            f"hard stops: stated penetration <= {worst:.2g} rad or m (impact at 50 rad/s or m/s); "
            + ("held" if held else "EXCEEDED")
        )
    return lines


def _json_safe(x: object) -> object:
    """Replace non-finite floats by None so that the output is strict JSON."""
    import math

    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


_PAPER_ROWS = (
    ("bound_violations", "samples with |e1| >= eta", "{:d}"),
    ("max_abs_e1_after_T", "max |e1| after T [rad]", "{:.3g}"),
    ("rms_e1_after_T", "rms e1 after T [rad]", "{:.3g}"),
    ("max_abs_xi1", "max |xi1|", "{:.3g}"),
    ("max_abs_xi2", "max |xi2| [rad/s]", "{:.3g}"),
    ("max_abs_tau", "max |tau| [N·m]", "{:.3g}"),
    ("max_abs_phi3_after_T", "max |phi3| after T [rad/s²]", "{:.3g}"),
)


def _cmd_paper(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from .paper import PaperCase, run_paper, write_paper_outputs

    out = _fresh_dir(args.out, "paper", args)
    modes = ["paper", "compensated"] if args.mode == "both" else [args.mode]
    all_metrics = {}
    for mode in modes:
        case = PaperCase(mode=mode, dt=args.dt, duration=args.duration)
        result = run_paper(case)
        folder = out / mode if len(modes) > 1 else out
        metrics = _json_safe(write_paper_outputs(result, folder, csv=args.csv))
        _dump_json(folder / "metrics.json", metrics)
        all_metrics[mode] = metrics
    width = max(len(r[1]) for r in _PAPER_ROWS)
    print(f"Section 4 of Wang, Zheng, Zhang (2025): dt = {args.dt} s, {args.duration} s, T = 1 s")
    print(f"{'metric':<{width}}  " + "  ".join(f"{m:>12}" for m in modes))
    for key, label, fmt in _PAPER_ROWS:
        cells = []
        for m in modes:
            val = all_metrics[m].get(key)
            cells.append(f"{fmt.format(val) if val is not None else '-':>12}")
        print(f"{label:<{width}}  " + "  ".join(cells))
    print(f"wrote figures 2-8, metrics.json and trajectory.csv to {out}")
    held = all(not all_metrics[m].get("bound_violations") for m in modes)
    return EXIT_OK if held else EXIT_BOUND


def _progress_wanted(args: argparse.Namespace) -> bool:
    if getattr(args, "quiet", False):
        return False
    return bool(getattr(args, "progress", False)) or sys.stderr.isatty()


def _cmd_track(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from .robot import load_robot
    from .tracking import parse_trajectory, run_tracking, start_configuration

    robot = load_robot(args.robot, package_dirs=args.mesh_dir or (), lock_joints=args.lock_joints)
    q0 = start_configuration(robot)
    adjustments: list = []  # what the CLI and the run reduce of what was asked
    reference = parse_trajectory(
        args.trajectory, robot, q_start=q0, by_position=args.by_position, adjustments=adjustments
    )
    _check_html_target(args)
    bound = _disturbance_bound(robot, args.disturbance_bound)  # refused before any output
    out = _fresh_dir(args.out, "track", args)
    long_run = args.duration / args.dt > 2000
    viewer = None
    if args.viz:
        from .viz import Viewer

        viewer = Viewer(robot)
        print(f"meshcat (live, real time): open {viewer.url}", file=sys.stderr)
    run = run_tracking(
        robot=robot,
        controller=args.controller,
        reference=reference,
        duration=args.duration,
        dt=args.dt,
        disturbance=args.disturbance,
        payload=args.payload,
        payload_frame=args.payload_frame,
        progress=_progress_wanted(args) and long_run and viewer is None,
        on_sample=viewer.live() if viewer is not None else None,
        compiled=args.compiled,
        initial_error=args.initial_error,
        controller_params={**_ptc_options(args), **_parts(args)},
        auto_T=args.auto_T,
        stops=not args.no_stops,
        engine=args.plant,
        adjustments=adjustments,
        disturbance_bound=bound,
    )
    res, m = run.result, run.metrics
    if not args.quiet:
        print(f"loop: {res.meta.get('loop', 'Python')}", file=sys.stderr)
    _dump_json(out / "metrics.json", _json_safe(m))
    files = ["metrics.json", *_write_result(res, out, csv=args.csv, full=args.full_log)]
    if not args.no_plots:
        files += _track_plots(robot, res, out)
    if args.html:
        from .viz import export_html

        try:
            files.append(str(export_html(robot, res, args.html)))
        except ImportError as exc:  # the viz extra is missing: the run is still written
            print(f"ptpin: no HTML animation: {exc}", file=sys.stderr)
    if viewer is not None:
        if sys.stdin.isatty():
            input(f"meshcat still serving {viewer.url}; press Enter to close it ")
        viewer.close()
    for line in _track_summary(robot, args, run):
        print(line)
    print(f"wrote {', '.join(files)} to {out}")
    return _track_exit(m)


def _disturbance_bound(robot, text: str | None):
    """``--disturbance-bound`` as one value per joint [N·m or N], or None if not given."""
    if text is None:
        return None
    from .feasibility import check_disturbance_bound

    name = "--disturbance-bound"
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigurationError(
            f"{name} must be one number or {robot.nv} comma-separated numbers (one per joint), "
            f"each finite and >= 0 [N·m or N], got {text!r}"
        ) from None
    return check_disturbance_bound(robot, values[0] if len(values) == 1 else values, name=name)


def _check_html_target(args: argparse.Namespace) -> None:
    """Refuse an --html path before the run: a missing folder (other than the --out folder
    the run creates), or a file not to overwrite."""
    if not args.html:
        return
    folder = Path(args.html).resolve().parent
    made_by_run = args.out is not None and folder == Path(args.out).resolve()
    if not (folder.is_dir() or made_by_run):
        raise ConfigurationError(f"--html {args.html!r}: its folder does not exist")
    if Path(args.html).exists() and not args.force:
        raise OutputExistsError(f"--html {args.html!r} exists; pass --force to replace it")


def _track_exit(m: dict) -> int:
    """EXIT_OK if every promise held (``m["held"]``: the error bound set, before any
    relaxation, and the position, velocity and effort limits; :mod:`ptpin.verdict`), else
    EXIT_BOUND with the verdict on stderr: the run diverged, a promise was VIOLATED, or the
    bound was not evaluated (the run ends before T)."""
    if m.get("held"):
        return EXIT_OK
    print(f"ptpin: {m.get('verdict', 'VIOLATED')} (exit {EXIT_BOUND})", file=sys.stderr)
    return EXIT_BOUND


def _track_plots(robot, res, out: Path) -> list[str]:
    from . import plots

    figs = {
        "tracking": plots.plot_tracking(res),
        "errors": plots.plot_errors(
            res, eta=None if "eta" in res.internals else _funnel(robot, res), log=True
        ),
        "torques": plots.plot_torques(res),
    }
    if "z3" in res.internals:  # an ESO: ptc, computed-torque-eso, adrc-ff
        figs["observer"] = plots.plot_observer(res)
    if {"xi1", "xi2"} <= res.internals.keys():  # the barrier variables: ptc only
        figs["barriers"] = plots.plot_barriers(res)
    for name, fig in figs.items():
        _savefig(fig, out / f"{name}.png")
    return [f"{name}.png" for name in figs]


def _na(x: object, fmt: str = "{}") -> str:
    """A value for people: ``n/a`` for None (a metric that does not apply)."""
    return "n/a" if x is None else fmt.format(x)


def _cell(x: float | None, unit: str, width: int) -> str:
    """A table cell: the value and its unit, or ``n/a`` (no sample after T: nan)."""
    import math

    if x is None or not math.isfinite(x):
        return f"{'n/a':>{width}} {'':<3}"
    return f"{x:>{width}.3g} {unit:<3}"


def _track_summary(robot, args: argparse.Namespace, run) -> list[str]:
    """What happened: bounds held or not, the worst joint, limits, per-joint table."""
    import numpy as np

    m, names = run.metrics, run.result.joint_names
    lines = [
        f"{robot.name}: {robot.nv} joints{_locked_text(robot)}, controller {m['controller']}, "
        f"{args.duration} s at dt = {args.dt} s, disturbance {args.disturbance or 'none'}, "
        f"{_payload_text(m)}, {args.plant} plant"
    ]
    lines += [a.line() for a in run.adjustments]
    lines += run.verdict.lines()
    lines.append(
        f"bound violations: {_na(m['unrelaxed_bound_violations'])}   position-limit violations: "
        f"{m['position_limit_violations']}   velocity-limit violations: "
        f"{m['velocity_limit_violations']}   saturated: {m['saturated_samples']}   "
        f"stop contacts: {m['stop_contacts']}"
    )
    lines += _arrival_lines(m)
    width = max(len(n) for n in names)
    arrival = "eta_T" in m  # the prescribed-time controller: when each joint entered eta_T
    lines.append(
        f"{'joint':<{width}}  {'max|e| after T':>18}  {'rms e after T':>18}  {'max|tau|':>14}  saturated"
        + (f"  {'entered eta_T':>13}  {'peak feedback tau':>17}" if arrival else "")
    )
    for j, n in enumerate(names):
        pu, _, eu = robot.joint_units[j]
        row = (
            f"{n:<{width}}  {_cell(m['max_abs_e1_after_T'][j], pu, 14)}  "
            f"{_cell(m['rms_e1_after_T'][j], pu, 14)}  {m['max_abs_tau'][j]:>10.3g} {eu:<3}  "
            f"{100 * m['saturated_fraction'][j]:>8.1f}%"
        )
        if arrival:
            row += (
                f"  {m['time_to_enter_final_bound'][j]:>11.3g} s  "
                f"{m['max_abs_feedback_torque'][j]:>13.3g} {eu:<3}"
            )
        lines.append(row)
    if run.velocity_bound is not None and m.get("variant") != "blend":
        vb = run.velocity_bound
        ok = "within" if np.all(vb.within_limit_after_T) else "NOT within"
        j = int(np.argmax(vb.after_T))
        lines.append(
            f"speed bound implied by L2 after T: max {vb.after_T[j]:.3g} {robot.joint_units[j][1]} "
            f"({ok} the URDF velocity limits)"
        )
    return lines


def _locked_text(robot) -> str:
    """`` (a, b locked)`` for the summary, or nothing."""
    locked = getattr(robot, "locked_joints", ())
    return f" ({', '.join(locked)} locked)" if locked else ""


def _payload_text(m: dict) -> str:
    """``payload 1.5 kg at <frame>`` (or ``payload none``) for the summary."""
    if not m.get("payload_kg"):
        return "payload none"
    return f"payload {m['payload_kg']:g} kg at {m.get('payload_frame')}"


def _savefig(fig: object, path: Path) -> None:
    from .result import atomic_write

    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=100, format=path.suffix.lstrip("."))  # type: ignore[attr-defined]


def _ptc_options(args: argparse.Namespace) -> dict:
    """Prescribed-time parameters from --T, --eta-T, --bandwidth, --variant (ptc only)."""
    if not args.controller.startswith("ptc"):
        return {}
    out: dict = {} if args.variant is None else {"variant": args.variant}
    if args.T is not None:
        out["T"] = args.T
    if args.eta_T is not None:
        out["eta_T"] = args.eta_T
        out["eta0"] = 4.0 * args.eta_T
    if args.bandwidth is not None:
        out["bandwidth"] = args.bandwidth
    return out


def _arrival_lines(m: dict) -> list[str]:
    """T, eta_T, bandwidth and variant of a prescribed-time run, and what it held."""
    if "eta_T" not in m:
        return []
    from .metrics import above_noise

    relaxation = above_noise(m["eta_relaxation_max"], min(m["eta_T"]))
    return [
        f"T = {m['T']:.3g} s, eta_T = {_span(m['eta_T'])}, "
        f"bandwidth {_span(m['bandwidth'])} rad/s, variant {m['variant']}; "
        f"diverged: {m['diverged']}, eta relaxation max: {relaxation:.3g}"
    ]


def _span(values: Sequence[float], fmt: str = "{:.3g}") -> str:
    """``lo..hi`` of per-joint values as printed, or one value when they print alike."""
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f"{lo}..{hi}"


def _funnel(robot, res):
    """The bound eta(t) the prescribed-time controller would impose, for a baseline's error plot."""
    import numpy as np

    from .constraints import default_performance

    f = default_performance(robot, dt=res.meta["control_dt"])
    return np.array([f.value(float(t)) for t in res.t]).reshape(len(res), -1)


def _loop_notice() -> str:
    """Which loop the runs of compare / sweep take (ptpin.fast.loop_notice)."""
    from . import fast

    return fast.loop_notice()


def _cmd_kernel(args: argparse.Namespace) -> int:
    """``ptpin kernel build`` compiles the kernel (under a minute, once); ``status`` says
    whether it is built, where, and whether it can be built here."""
    from . import fast

    if args.action == "build":
        path = fast.build(verbose=True)
        print(f"kernel built: {path}")
        return EXIT_OK
    print(f"kernel: {fast.status()}")
    return EXIT_OK


#: The journal of ``ptpin compare`` in its output folder (:class:`ptpin.sweep.Journal`).
COMPARE_JOURNAL = "compare.journal"


def _cmd_compare(args: argparse.Namespace) -> int:
    from .comparison import CompareParams, compare, to_markdown, write
    from .robot import load_robot
    from .sweep import Journal

    def names(text: str | None) -> tuple[str, ...] | None:
        return None if text is None else tuple(n.strip() for n in text.split(",") if n.strip())

    params = CompareParams(  # validated before any folder is made or run started
        controllers=names(args.controllers),
        scenarios=names(args.scenarios),
        seeds=args.seeds,
        match=args.match,
        bandwidth=args.bandwidth,
        sigma_q=args.noise_q,
        sigma_v=args.noise_v,
        duration=args.duration,
        dt=args.dt,
        workers=args.workers,
        match_seeds=args.match_seeds,
        ablation=args.ablation,
        **_parts(args),
    )
    robot = load_robot(args.robot, lock_joints=args.lock_joints)
    out = _fresh_dir(args.out, "compare", args)
    journal = Journal(out / COMPARE_JOURNAL, of="comparison")
    args.journal = journal.path
    if args.force:
        journal.path.unlink(missing_ok=True)  # start again
    if journal.path.is_file():
        kept = len(journal.path.read_bytes().splitlines())
        print(f"resuming: {kept} finished tunings and cells in {journal.path}", file=sys.stderr)
    if not args.quiet:
        print(f"loop: {_loop_notice()}", file=sys.stderr)
    try:
        with _dask_executor(args.dask) as executor:
            ev = compare(
                robot, params, progress=_progress_wanted(args), executor=executor, journal=journal
            )
    except KeyboardInterrupt:
        if journal.path.is_file():
            what = f"the finished cells are kept in {journal.path}; finish with: "
            what += _command_line(args, resume=True)
        else:
            what = "no cell had finished, nothing was kept"
            _cleanup_run_dir(args)
        print(f"ptpin: interrupted; {what}", file=sys.stderr)
        return EXIT_INTERRUPT
    write(ev, out, params)
    journal.path.unlink(missing_ok=True)  # the run is complete: its outputs hold it
    print(to_markdown(ev, params))
    if params.ablation:
        from .comparison import ablation_markdown

        print(ablation_markdown(ev))
        print(f"wrote ablation.md and ablation.png to {out}")
    print(f"wrote comparison.csv, comparison.md and comparison.png to {out}")
    return EXIT_OK


#: How long ``--dask`` waits for its scheduler to answer [s].
DASK_TIMEOUT = 30.0


@contextlib.contextmanager
def _dask_executor(scheduler: str | None) -> Iterator[Any]:
    """A Dask client's executor on ``scheduler`` (an address; the ``distributed``
    extra), closed on exit; None without a scheduler (the local process pool)."""
    if scheduler is None:
        yield None
        return
    try:
        from dask.distributed import Client
    except ImportError as exc:
        raise ConfigurationError(
            f"--dask {scheduler!r} needs dask.distributed: install the checkout with "
            '`pip install ".[distributed]"`'
        ) from exc
    try:
        client = Client(scheduler, timeout=DASK_TIMEOUT)
    except (OSError, ValueError) as exc:  # unreachable; a malformed address
        raise ConfigurationError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        yield client.get_executor()
    finally:
        client.close()


def _check_sweep_out(out: Path, journal: Path, args: argparse.Namespace) -> None:
    """Before any work: the CSV's folder exists and is writable, the CSV is no folder,
    and nothing is overwritten without --force (or continued without --resume)."""
    parent = out.parent
    if not parent.is_dir():
        raise ConfigurationError(
            f"sweep output {str(out)!r}: folder {str(parent)!r} does not exist"
        )
    if out.is_dir():
        raise ConfigurationError(f"sweep output {str(out)!r} is a folder; give a CSV file name")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ConfigurationError(f"sweep output {str(out)!r} is not writable")
    if args.force:
        journal.unlink(missing_ok=True)
    elif journal.exists() and not args.resume:
        raise OutputExistsError(
            f"{str(journal)!r} holds an unfinished sweep: pass --resume to continue it, "
            "or --force to start again"
        )
    elif out.exists() and not journal.exists():
        raise OutputExistsError(
            f"{str(out)!r} exists"
            + (" and is complete (nothing to resume)" if args.resume else "")
            + "; pass --force to overwrite it, or choose another --out"
        )


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .outdir import marker_path
    from .sweep import Journal, read_config, write_csv

    path = Path(args.config)
    cfg, scenarios = read_config(path)
    out = Path(args.out or cfg.get("out", "sweep.csv"))
    journal = Journal(out.with_name(out.name + ".journal"))
    if out.parent.is_dir():  # else _check_sweep_out names the missing folder
        _claim(args, out, folder=False)  # before --force or --resume touch the journal
    _check_sweep_out(out, journal.path, args)
    from .robot import load_robot

    load_robot(cfg.get("robot", "panda"))  # a bad robot is an input error, found before any work
    records = journal.load(scenarios) if args.resume else {}
    journal.path.touch()  # marks the sweep unfinished until the full CSV is written
    args.journal = journal.path
    _mark(
        args,
        marker_path(out, folder=False),
        "sweep",
        missing=f"the CSV {str(out)!r}",
        done=f"Finished scenarios are kept in {str(journal.path)!r}.\n",
    )
    todo = [i for i in range(len(scenarios)) if i not in records]
    if records:
        print(
            f"resuming: {len(records)} of {len(scenarios)} scenarios already done", file=sys.stderr
        )

    def on_record(j: int, record: dict) -> None:
        records[todo[j]] = record
        journal.append(todo[j], scenarios[todo[j]], record)

    timeout = args.timeout if args.timeout is not None else cfg.get("timeout")
    print(f"loop: {_loop_notice()}", file=sys.stderr)
    try:
        _run_sweep(cfg, [scenarios[i] for i in todo], on_record, args, timeout)
    except KeyboardInterrupt:
        if records:
            write_csv([records[i] for i in sorted(records)], out)
        print(
            f"ptpin: interrupted; {len(records)} of {len(scenarios)} scenarios done, written to "
            f"{out} (continue with --resume)",
            file=sys.stderr,
        )
        return EXIT_INTERRUPT
    except ConfigurationError:  # refused before any work (e.g. an unreachable --dask)
        if not records and not journal.path.stat().st_size:
            journal.path.unlink()
            _unmark(args)
        raise
    rows = [records[i] for i in range(len(scenarios))]
    write_csv(rows, out)
    journal.path.unlink(missing_ok=True)
    failed = sum(1 for r in rows if r.get("error"))
    broke = sum(1 for r in rows if not r.get("error") and _left_bound(r))
    for line in _sweep_table(rows, list(cfg.get("grid", {}))):
        print(line)
    print(
        f"{len(rows)} scenarios, {failed} failed, {broke} left their bound or diverged; wrote {out}"
    )
    return EXIT_BOUND if failed or broke else EXIT_OK


def _left_bound(row: dict) -> bool:
    import math

    diverged = row.get("diverged_at")
    return bool(row.get("bound_violations")) or (
        isinstance(diverged, float) and math.isfinite(diverged)
    )


def _run_sweep(cfg: dict, scenarios: list, on_record, args: argparse.Namespace, timeout) -> None:
    from .sweep import sweep

    if not scenarios:
        return
    scheduler = args.dask or cfg.get("dask", {}).get("scheduler")
    with _dask_executor(scheduler) as executor:
        sweep(
            cfg.get("robot", "panda"),
            scenarios,
            duration=float(cfg.get("duration", 3.0)),
            dt=float(cfg.get("dt", 1e-3)),
            batch_size=int(cfg.get("batch_size", 64)),
            executor=executor,
            max_workers=cfg.get("workers"),
            progress=_progress_bar_tasks(_progress_wanted(args)),
            timeout=timeout,
            on_record=on_record,
            **({"controller": cfg["controller"]} if "controller" in cfg else {}),
        )


def _number(x: object) -> float:
    """A sweep record's value as a float (records read back from a journal hold text)."""
    try:
        return float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return float("nan")


def _cell_value(v: object) -> str:
    if v is None or v == "":
        return "-"
    x = _number(v)
    return format(x, "g") if x == x else str(v)


def _sweep_table(records: list[dict], keys: list[str]) -> list[str]:
    """Statistics per grid cell (Monte-Carlo draws pooled in each cell): runs,
    failures, runs outside the bound, median and worst error, worst torque."""
    from collections import defaultdict

    import numpy as np

    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        cells[tuple(r.get(k) for k in keys)].append(r)
    head = "  ".join(f"{k:>12}" for k in keys)
    lines = [
        f"{head}  {'runs':>5}  {'failed':>6}  {'outside bound':>13}  "
        f"{'median max|e| after T':>21}  {'worst max|e|':>12}  {'worst max|tau|':>14}"
    ]
    for cell, rows in cells.items():
        ok = [r for r in rows if not r.get("error")]
        err = np.array([_number(r.get("max_abs_e1_after_T")) for r in ok], dtype=float)
        tau = np.array([_number(r.get("max_abs_tau")) for r in ok], dtype=float)
        outside = sum(1 for r in ok if _number(r.get("bound_violations")) > 0)
        fin = err[np.isfinite(err)]
        med = f"{np.median(fin):.3g}" if fin.size else "n/a"
        worst = f"{fin.max():.3g}" if fin.size else "n/a"
        top = f"{np.nanmax(tau):.3g}" if np.isfinite(tau).any() else "n/a"
        vals = "  ".join(f"{_cell_value(v):>12}" for v in cell)
        lines.append(
            f"{vals}  {len(rows):>5}  {len(rows) - len(ok):>6}  {outside:>13}  "
            f"{med:>21}  {worst:>12}  {top:>14}"
        )
    lines.append("(errors in rad or m, torques in N·m or N, each the worst joint of a run)")
    return lines


def _progress_bar_tasks(enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None
    state: dict = {}

    def update(done: int, total: int) -> None:
        if tqdm is not None:
            bar = state.setdefault("bar", tqdm(total=total, unit="scenario", file=sys.stderr))
            bar.update(done - bar.n)
            if done == total:
                bar.close()
        else:
            sys.stderr.write(f"\r{done}/{total} scenarios")
            if done == total:
                sys.stderr.write("\n")

    return update


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ptpin",
        description="Prescribed-time, constrained, disturbance-rejecting joint tracking on Pinocchio.",
        epilog="exit status: 0 every promise held, 2 usage or input error, 3 a promise VIOLATED "
        "(track: error bound, position, velocity or effort limits), a run not evaluated (it "
        "ends before T) or diverged, 4 refused as infeasible, 130 interrupted",
    )
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_robots, _add_simulate, _add_paper, _add_track, _add_compare, _add_sweep):
        add(sub)
    return p


def _add_robots(sub: Any) -> None:
    """``ptpin robots``."""
    r = sub.add_parser("robots", help="list the robots available by name")
    _add_common(r, out=False)
    r.set_defaults(func=_cmd_robots)


def _add_simulate(sub: Any) -> None:
    """``ptpin simulate``: a passive run."""
    s = sub.add_parser("simulate", help="simulate a robot under zero torque (passive)")
    s.add_argument("--robot", default="double_pendulum", help="robot name or URDF path")
    s.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    s.add_argument("--dt", type=float, default=1e-3, help="physics step [s]")
    s.add_argument("--integrator", default="euler", help="euler or rk4")
    s.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_common(s)
    _add_progress(s)
    _physics_options(s)
    s.set_defaults(func=_cmd_simulate)


def _add_paper(sub: Any) -> None:
    """``ptpin paper``: the paper's Section 4."""
    pa = sub.add_parser("paper", help="reproduce Section 4 of the paper: figures 2-8 and metrics")
    pa.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    pa.add_argument(
        "--mode",
        choices=["paper", "compensated", "both"],
        default="paper",
        help="paper: tau = M u; compensated: adds C v + G + damping from the model",
    )
    pa.add_argument("--dt", type=float, default=1e-3, help="control and integration step [s]")
    pa.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    pa.add_argument(
        "--csv", action="store_true", help="also write trajectory.csv (default: result.npz only)"
    )
    _add_common(pa)
    pa.set_defaults(func=_cmd_paper)


def _add_track(sub: Any) -> None:
    """``ptpin track``: the run, its outputs, the ptc gains, the plant."""
    t = sub.add_parser(
        "track",
        help="track a trajectory on any robot and write metrics, CSV and plots",
        description="Exit status: 0 every promise held (the error bound eta_T + |delta(t)| set, "
        "before any relaxation, whoever the controller; the position, velocity and effort "
        "limits: the torque applied, a command clipped at its limit is counted as saturated, "
        "not as a violation), 3 a promise VIOLATED, the run not evaluated (it ends before T) "
        "or diverged, 4 refused as infeasible (ptpin.check_feasibility), 2 bad input.",
    )
    _track_run_options(t)
    _track_output_options(t)
    _add_common(t)
    _track_gain_options(t)
    _physics_options(t)
    t.set_defaults(func=_cmd_track)


def _track_run_options(t: argparse.ArgumentParser) -> None:
    """What ``ptpin track`` runs: robot, trajectory, controller, durations, disturbance."""
    from .registry import names

    t.add_argument("--robot", default="panda", help="robot name (ptpin robots) or URDF path")
    t.add_argument(
        "--trajectory",
        default="default",
        help="default = sine:0.4. sine[:A[:F]] = a swing of A [rad or m] (not +-A) from the "
        "start pose towards the side with more room and back, q0 -> q0 +- A -> q0 in a 1 - cos "
        "shape, A reduced where the limits leave less room, at F [Hz] (default 0.2 + 0.05 j Hz "
        "for joint j, slowed to half the velocity limit). minjerk[:A[:D]] = a minimum-jerk move "
        "by A (default 0.3) in D [s] (default 2) and back. Or a CSV file: column t [s], one "
        "column per joint",
    )
    t.add_argument(
        "--by-position",
        action="store_true",
        help="read the --trajectory CSV's columns in file order (default: by the header's joint "
        "names; a header naming no joint is read by position with a warning)",
    )
    t.add_argument(
        "--controller",
        default="ptc",
        choices=names(),
        type=_controller_name,
        help="controller (default ptc)",
    )
    t.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    t.add_argument("--dt", type=float, default=1e-3, help="control and physics step [s]")
    t.add_argument(
        "--disturbance",
        default="none",
        help="none; sine[:A[:F]] = A sin(2 pi F t) + 0.4 A per joint [N·m or N] (default A: 5 %% "
        "of the effort limit or 10 rad/s² times the joint inertia, F = 0.5 Hz); step[:A[:T0]] = A "
        "from T0 [s] (default 2) on; paper = 0.5 sin t + 0.2",
    )
    t.add_argument(
        "--payload",
        type=float,
        default=0.0,
        help="end-effector payload unknown to the controller [kg]",
    )
    t.add_argument(
        "--payload-frame",
        dest="payload_frame",
        default=None,
        metavar="NAME",
        help="frame the --payload hangs from (default: the end effector; a robot branching "
        "from its base, legged or two-armed, needs one)",
    )

    t.add_argument(
        "--disturbance-bound",
        dest="disturbance_bound",
        default=None,
        metavar="D[,D...]",
        help="a bound |tau_d| <= D [N·m or N] on the disturbance the robot meets, one value or "
        "one per joint (comma-separated), each finite and >= 0: the feasibility check (ptc) "
        "refuses a run whose torque or start transient it would not cover",
    )


def _controller_name(text: str) -> str:
    """--controller's value, or argparse's error with the valid names and "did you mean"."""
    from .errors import UnknownNameError
    from .registry import names

    if text not in names():
        raise argparse.ArgumentTypeError(str(UnknownNameError("controller", text, names())))
    return text


def _track_output_options(t: argparse.ArgumentParser) -> None:
    """Where ``ptpin track`` writes and shows its run, and which loop runs it."""
    t.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    t.add_argument(
        "--viz", action="store_true", help="replay the run in meshcat (needs the viz extra)"
    )
    t.add_argument(
        "--html", default=None, help="write a self-contained HTML animation to this file"
    )
    t.add_argument(
        "--progress", action="store_true", help="show a progress bar even when not on a terminal"
    )
    t.add_argument(
        "--compiled",
        action="store_true",
        help="require the compiled loop (ptpin.fast; builds the kernel if needed, refuses what it "
        "cannot run); by default it is used when already built (ptpin kernel build) and supported",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar, no loop notice")
    t.add_argument(
        "--no-plots",
        dest="no_plots",
        action="store_true",
        help="write no figures (metrics.json and the log only; the figures take most of a short "
        "run's time)",
    )
    _part_options(t)


def _part_options(p: argparse.ArgumentParser) -> None:
    """--arrival and --governor (issue 21): parts every controller can be given."""
    for name, what in (
        ("arrival", "track the prescribed-time arrival blend (from the start state, at T)"),
        ("governor", "the limit governor: the reference relaxed by what the limits cut"),
    ):
        p.add_argument(
            f"--{name}",
            choices=["on", "off"],
            default=None,
            help=f"{what}; default: the controller's own (ptc on, ptc-paper and the baselines off)",
        )


def _parts(args: argparse.Namespace) -> dict:
    """The --arrival / --governor switches given, as make_controller's keywords."""
    from .composition import SWITCHES

    return {k: SWITCHES[v] for k in ("arrival", "governor") if (v := getattr(args, k)) is not None}


def _track_gain_options(t: argparse.ArgumentParser) -> None:
    """The prescribed-time controller's options of ``ptpin track``."""
    from .tracking import INITIAL_ERROR_BOUNDS

    t.add_argument("--T", type=float, default=None, help="prescribed time [s] (ptc; default 1)")
    t.add_argument(
        "--eta-T", dest="eta_T", type=float, default=None, help="final error bound [rad] (ptc)"
    )
    t.add_argument(
        "--initial-error",
        type=float,
        default=None,
        help=f"start error per joint, alternating signs [rad] (default {INITIAL_ERROR_BOUNDS:g} "
        "eta_T, at most 0.2 x velocity limit x T, halved near a position limit)",
    )
    t.add_argument(
        "--bandwidth", type=float, default=None, help="closed-loop bandwidth after T [rad/s] (ptc)"
    )
    t.add_argument(
        "--auto-T", dest="auto_T", action="store_true", help="use the smallest feasible T (ptc)"
    )
    t.add_argument(
        "--variant",
        default=None,
        choices=VARIANTS,
        help=f"ptc law: blend (arrival at T) or paper (the paper's laws); default {DEFAULT_VARIANT}",
    )


def _add_compare(sub: Any) -> None:
    """``ptpin compare``: the fair comparison."""
    c = sub.add_parser(
        "compare",
        help="the fair comparison: matched tuning, seeded scenarios, medians, intervals, verdicts",
    )
    _compare_options(c)
    _add_common(c)
    _add_progress(c)
    _add_lock_joints(c)
    c.set_defaults(func=_cmd_compare)

    k = sub.add_parser("kernel", help="build the compiled loop's kernel, or show its status")
    k.add_argument("action", choices=("build", "status"), help="build it now, or show its status")
    k.set_defaults(func=_cmd_kernel)


def _add_sweep(sub: Any) -> None:
    """``ptpin sweep``: a grid or Monte-Carlo sweep."""
    w = sub.add_parser("sweep", help="run a grid or Monte-Carlo sweep from a TOML file, write CSV")
    w.add_argument(
        "config",
        help="TOML file: robot, controller (any registered, default ptc), duration, "
        "[grid] / [monte_carlo], optional [dask] scheduler",
    )
    w.add_argument(
        "--out", default=None, help="CSV to write (default: the config's out, else sweep.csv)"
    )
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted sweep: skip the scenarios its journal (<out>.journal) holds",
    )
    w.add_argument(
        "--dask",
        default=None,
        metavar="SCHEDULER",
        help="run on a Dask cluster at this address (overrides the config's [dask] scheduler)",
    )
    w.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="wall-clock limit per scenario [s]; a scenario over it is recorded as timed out",
    )
    _add_common(w)
    _add_progress(w)
    w.set_defaults(func=_cmd_sweep)


def _compare_options(c: argparse.ArgumentParser) -> None:
    """The options of ``ptpin compare`` (:class:`ptpin.comparison.CompareParams`)."""
    from .registry import names
    from .scenarios import PROTOCOL_SCENARIOS

    c.add_argument("--robot", default="panda", help="robot name or URDF path")
    c.add_argument(
        "--match",
        default="bandwidth",
        help="tuning rule: bandwidth (all at one omega, default), peak-torque (each "
        "baseline's omega bisected to ptc's peak |tau| on disturbance; a target at an effort "
        "limit is refused, the baselines then run unmatched) or none (own defaults)",
    )
    c.add_argument(
        "--bandwidth",
        type=float,
        default=None,
        help="omega [rad/s] (default: ptpin.tuning.default_bandwidth of --dt)",
    )
    c.add_argument("--seeds", type=int, default=10, help="seeds per cell (default 10)")
    c.add_argument(
        "--match-seeds",
        dest="match_seeds",
        type=int,
        default=None,
        help="peak-torque: each matched peak is the median over the first this many seeds "
        "(default: all --seeds, so the reported medians are the matched ones; fewer save "
        "runs, each bisection step runs this many, but match a median the table does not show)",
    )
    c.add_argument(
        "--controllers", default=None, help=f"comma-separated subset of {','.join(names())}"
    )
    c.add_argument(
        "--scenarios",
        default=None,
        help=f"comma-separated subset of {','.join(s.name for s in PROTOCOL_SCENARIOS)},"
        "mujoco-plant (default: all; mujoco-plant where mujoco is installed)",
    )
    c.add_argument(
        "--noise-q", dest="noise_q", type=float, default=None, help="sigma_q of noise [rad]"
    )
    c.add_argument(
        "--noise-v", dest="noise_v", type=float, default=None, help="sigma_v of noise [rad/s]"
    )
    c.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s]")
    c.add_argument("--dt", type=float, default=1e-3, help="physics (and control) step [s]")
    c.add_argument(
        "--workers", type=int, default=None, help="processes (default: min(2, CPU count))"
    )
    c.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    c.add_argument(
        "--resume",
        action="store_true",
        help=f"finish an interrupted comparison in --out: skip the cells its journal "
        f"({COMPARE_JOURNAL}) holds",
    )
    c.add_argument(
        "--dask",
        default=None,
        metavar="SCHEDULER",
        help="run the cells on a Dask cluster at this address (e.g. tcp://host:8786; the "
        "distributed extra) instead of --workers local processes",
    )
    c.add_argument("--quiet", action="store_true", help="no progress bar, no loop notice")
    c.add_argument(
        "--ablation",
        action="store_true",
        help="run the factorial grid of ptc's parts (arrival x observer x feedback x governor, "
        "ptpin.ablation) at one bandwidth instead of --controllers, and write ablation.md and "
        "ablation.png: each part's paired effect per scenario",
    )
    _part_options(c)


def _add_common(sub: argparse.ArgumentParser, *, out: bool = True) -> None:
    """--debug on every command, --force where outputs are written."""
    sub.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback of an error",
    )
    if out:
        sub.add_argument(
            "--force", action="store_true", help="write into a non-empty --out (replacing files)"
        )


def _add_progress(p: argparse.ArgumentParser) -> None:
    """--progress: the bar also when stderr is no terminal (by default only on one)."""
    p.add_argument(
        "--progress", action="store_true", help="show a progress bar even when not on a terminal"
    )


def _add_lock_joints(p: argparse.ArgumentParser) -> None:
    """--lock-joints NAME[,NAME...]: joints held at their start position (load_robot)."""
    p.add_argument(
        "--lock-joints",
        dest="lock_joints",
        type=_joint_list,
        default=None,
        metavar="NAME[,NAME...]",
        help="joints to lock at their start position (default: the robot's own, e.g. Panda's "
        "fingers; an empty value locks none)",
    )


def _joint_list(text: str) -> tuple[str, ...]:
    """``"a, b"`` -> ("a", "b"); ``""`` -> () (lock nothing)."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _physics_options(p: argparse.ArgumentParser) -> None:
    """Options shared by simulate and track: plant, hard stops, CSV, meshes, locked joints."""
    _add_lock_joints(p)
    p.add_argument(
        "--plant",
        default="pinocchio",
        choices=["pinocchio", "mujoco"],
        help="physics engine of the plant (mujoco: the 'sim' extra; the controller keeps Pinocchio)",
    )
    p.add_argument(
        "--no-stops",
        action="store_true",
        help="let joints pass their URDF position limits (default: hard stops)",
    )
    p.add_argument(
        "--csv",
        action="store_true",
        help="also write trajectory.csv, every sample (default: result.npz only)",
    )
    p.add_argument(
        "--full-log",
        action="store_true",
        help=f"write every sample to result.npz (default: {SAVED_RATE:g} Hz; metrics always use every sample)",
    )
    p.add_argument(
        "--mesh-dir",
        action="append",
        default=None,
        metavar="DIR",
        help="a folder holding the package:// roots of the URDF's meshes (repeatable)",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module documentation)."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    debug = bool(getattr(args, "debug", False))
    try:
        with _one_line_warnings():
            _check_times(args)
            code = int(args.func(args))
        if code != EXIT_INTERRUPT:
            _unmark(args)  # the outputs are complete
        return code
    except KeyboardInterrupt:
        _cleanup_run_dir(args)
        print("ptpin: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    except PtpinError as exc:
        return _report(exc, args, debug)
    except MemoryError as exc:
        _cleanup_run_dir(args)
        _print_error(f"not enough memory for this run ({exc}); shorten --duration", debug)
        return EXIT_INPUT
    except OSError as exc:  # permission denied... outside the writers, which name their file
        _cleanup_run_dir(args)
        _print_error(f"{exc.strerror or exc}: {exc.filename}" if exc.filename else str(exc), debug)
        return EXIT_INPUT
    except Exception as exc:  # a bug: say so in one line, the traceback on request
        _cleanup_run_dir(args)
        _print_error(
            f"internal error {type(exc).__name__}: {exc} (please report it with the output of --debug)",
            debug,
        )
        return EXIT_INTERNAL
    finally:
        claim = getattr(args, "claim", None)
        if claim is not None:
            claim.release()


def _unmark(args: argparse.Namespace) -> None:
    from .outdir import unmark

    marker = getattr(args, "marker", None)
    if marker is not None:
        unmark(marker)
        args.marker = None


def _warning_hint(category: type[Warning], text: str = "") -> str:
    """The option that fixes or silences a kind of warning on the command line ("" where
    the message already says what fixes it: an A2 failure names its T, a flat rate cap
    says "use a smaller dt or a larger T")."""
    from .errors import (
        GainResolutionWarning,
        KernelCacheWarning,
        LateArrivalWarning,
        PositionalColumnsWarning,
        StartClippedWarning,
    )

    hints = {
        StartClippedWarning: "",  # its text names the T that meets A2
        GainResolutionWarning: "" if "smaller dt" in text else "a smaller --dt fixes it",
        LateArrivalWarning: "--auto-T or the T it names fixes it",
        KernelCacheWarning: "PTPIN_CACHE=<writable folder> fixes it",
        PositionalColumnsWarning: "--by-position silences it",
    }
    found = (h for c, h in hints.items() if issubclass(category, c))
    return next(found, "PYTHONWARNINGS=ignore silences it")


@contextlib.contextmanager
def _one_line_warnings() -> Iterator[None]:
    """While a command runs: each warning as one line on stderr, ``ptpin: warning: ...``,
    with the option that fixes or silences it (no Python source line)."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        hint = _warning_hint(category, text)
        print(f"ptpin: warning: {text}{f' ({hint})' if hint else ''}", file=file or sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def _print_error(message: str, debug: bool) -> None:
    if debug:
        import traceback

        traceback.print_exc()
    line = " ".join(message.split())
    print(f"ptpin: error: {line}", file=sys.stderr)


def _report(exc: PtpinError, args: argparse.Namespace, debug: bool) -> int:
    """One line for a ptpin error, the partial log saved, and the exit status for its kind."""
    text = str(exc)
    if getattr(exc, "output", "") and not debug:
        text = text.splitlines()[0] + " (--debug shows the compiler's output)"
    elif getattr(exc, "output", ""):
        print(exc.output, file=sys.stderr)  # type: ignore[attr-defined]
    if isinstance(exc, InfeasibleError):
        text = f"refused as infeasible: {text}"
    if isinstance(exc, OutputWriteError):
        if not exc.kept:
            exc.kept = _kept(args)
        text = str(exc)
    _print_error(text, debug)
    result = getattr(exc, "result", None)
    folder = getattr(args, "run_dir", None)
    if result is not None and folder is not None:
        try:
            path = result.save(Path(folder) / "partial_result.npz")
            print(f"ptpin: the log up to the failure is in {path}", file=sys.stderr)
        except OutputWriteError as err:
            _print_error(str(err), debug)
    elif not isinstance(exc, OutputWriteError):
        _cleanup_run_dir(args)
    if isinstance(exc, InfeasibleError):
        return EXIT_INFEASIBLE
    if isinstance(exc, SimulationDivergedError):
        return EXIT_BOUND
    return EXIT_INPUT


def _cleanup_run_dir(args: argparse.Namespace) -> None:
    """After a refusal or a failure: if the run wrote nothing (its folder holds only its
    lock and its mark), remove the mark, give up the claim and remove the folder if this
    run created it; else leave the folder marked incomplete, its files kept."""
    from .outdir import LOCK_NAME, MARKER_NAME

    folder = getattr(args, "run_dir", None)
    if folder is None:
        return
    try:
        written = [e for e in Path(folder).iterdir() if e.name not in (LOCK_NAME, MARKER_NAME)]
    except OSError:
        return
    if written:
        return
    _unmark(args)
    claim = getattr(args, "claim", None)
    if claim is not None:
        claim.release()
    if getattr(args, "run_dir_created", False):
        try:
            Path(folder).rmdir()  # only if empty
        except OSError:
            pass


def _kept(args: argparse.Namespace) -> str:
    """What a run that could not write all its outputs kept: its journal and its files."""
    from .outdir import LOCK_NAME, MARKER_NAME

    parts = []
    journal = getattr(args, "journal", None)
    if journal is not None and Path(journal).is_file() and Path(journal).stat().st_size:
        parts.append(
            f"the finished work in {str(journal)!r} (free some space, then finish with: "
            f"{_command_line(args, resume=True)})"
        )
    folder = getattr(args, "run_dir", None)
    if folder is not None:
        skip = (LOCK_NAME, MARKER_NAME, Path(journal).name if journal else "")
        files = sorted(
            e.name for e in Path(folder).iterdir() if e.name not in skip and e.name[:1] != "."
        )
        if files:
            parts.append(f"{', '.join(files)} in {str(folder)!r}")
    return "; ".join(parts) or "nothing"


def _dump_json(path: Path, data: object) -> None:
    from .result import atomic_write

    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
