"""The ``ptpin`` command line: ``ptpin robots``, ``ptpin simulate``,
``ptpin paper``, ``ptpin track``, ``ptpin compare``, ``ptpin sweep``.

Exit status: 0 when everything ran and every bound held; 2 for a usage or
input error (one line on stderr; ``--debug`` adds the traceback); 3 when a
run left its bound or diverged (the outputs, or the log up to the
divergence, are still written); 4 when a run is refused as infeasible; 130
after an interrupt (a sweep writes what is done first); 1 for an internal
error (a bug: please report it with the ``--debug`` traceback).

Outputs never overwrite: ``--out`` must be a new or empty folder unless
``--force``; the default folder is new and unique (``ptpin-<command>-<time>-XXXX``
in the current folder); every file is written under a temporary name and
renamed into place.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from .constraints import DEFAULT_VARIANT
from .controllers.prescribed_time import VARIANTS
from .errors import (
    ConfigurationError,
    InfeasibleError,
    OutputExistsError,
    PtpinError,
    SimulationDivergedError,
)

__all__ = ["main"]

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_BOUND, EXIT_INFEASIBLE, EXIT_INTERRUPT = 0, 1, 2, 3, 4, 130


def _fresh_dir(out: str | None, prefix: str, args: argparse.Namespace | None = None) -> Path:
    """The run's output folder: ``out`` if it is new or empty (or ``--force``), else a
    new unique folder in the current one. Recorded in ``args.run_dir``."""
    force = bool(getattr(args, "force", False))
    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path = Path(tempfile.mkdtemp(prefix=f"ptpin-{prefix}-{stamp}-", dir=Path.cwd()))
        os.chmod(path, 0o777 & ~_umask())
        created = True
    else:
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise OutputExistsError(f"--out {str(path)!r} is a file; give a folder")
        if path.is_dir() and any(path.iterdir()) and not force:
            raise OutputExistsError(
                f"--out {str(path)!r} is not empty ({len(list(path.iterdir()))} entries); "
                "choose a new folder, or pass --force to replace the files ptpin writes there"
            )
        created = not path.exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"cannot create --out {str(path)!r}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ConfigurationError(f"output folder {str(path)!r} is not writable")
    if args is not None:
        args.run_dir, args.run_dir_created = path, created
    return path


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

    robot = load_robot(args.robot, package_dirs=args.mesh_dir or ())
    sim = Simulator(
        robot, dt=args.dt, integrator=args.integrator, stops=not args.no_stops, plant=args.plant
    )
    out = _fresh_dir(args.out, "simulate", args)
    res = sim.run(None, None, args.duration, progress=not args.quiet and sys.stderr.isatty())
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

    robot = load_robot(args.robot, package_dirs=args.mesh_dir or ())
    q0 = start_configuration(robot)
    reference = parse_trajectory(args.trajectory, robot, q_start=q0)
    _check_html_target(args)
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
        progress=_progress_wanted(args) and long_run and viewer is None,
        on_sample=viewer.live() if viewer is not None else None,
        compiled=args.compiled,
        initial_error=args.initial_error,
        controller_params={**_ptc_options(args), **_parts(args)},
        auto_T=args.auto_T,
        stops=not args.no_stops,
        engine=args.plant,
    )
    res, m = run.result, run.metrics
    if not args.quiet:
        print(f"loop: {res.meta.get('loop', 'Python')}", file=sys.stderr)
    _dump_json(out / "metrics.json", _json_safe(m))
    files = ["metrics.json", *_write_result(res, out, csv=args.csv, full=args.full_log)]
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


def _check_html_target(args: argparse.Namespace) -> None:
    """Refuse an --html path before the run: a missing folder, or a file not to overwrite."""
    if not args.html:
        return
    if not Path(args.html).resolve().parent.is_dir():
        raise ConfigurationError(f"--html {args.html!r}: its folder does not exist")
    if Path(args.html).exists() and not args.force:
        raise OutputExistsError(f"--html {args.html!r} exists; pass --force to replace it")


def _track_exit(m: dict) -> int:
    """EXIT_BOUND (with one line on stderr) if the run diverged or left its bound (the one
    set, before any relaxation), else EXIT_OK."""
    relaxed = m.get("unrelaxed_bound_violations")
    if not (m.get("diverged") or m.get("bound_violations") or relaxed):
        return EXIT_OK
    what = (
        "diverged"
        if m.get("diverged")
        else f"the bound was violated in {m['bound_violations']} samples"
        if m.get("bound_violations")
        else f"the bound held only relaxed (by up to {m['eta_relaxation_max']:.3g}): the error "
        f"left the bound set in {relaxed} samples"
    )
    print(f"ptpin: {what} (exit {EXIT_BOUND})", file=sys.stderr)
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
    if "z3" in res.internals:
        figs["observer"] = plots.plot_observer(res)
    if "xi1" in res.internals:  # computed torque + ESO logs z3 but has no barriers
        figs["barriers"] = plots.plot_barriers(res)
    for name, fig in figs.items():
        _savefig(fig, out / f"{name}.png")
    return [f"{name}.png" for name in figs]


def _na(x: object, fmt: str = "{}") -> str:
    """A value for people: ``n/a`` for None (a metric that does not apply)."""
    return "n/a" if x is None else fmt.format(x)


def _track_summary(robot, args: argparse.Namespace, run) -> list[str]:
    """What happened: bounds held or not, the worst joint, limits, per-joint table."""
    import numpy as np

    m, names = run.metrics, run.result.joint_names
    lines = [
        f"{robot.name}: {robot.nv} joints, controller {m['controller']}, {args.duration} s at "
        f"dt = {args.dt} s, disturbance {args.disturbance or 'none'}, payload {args.payload} kg, "
        f"{args.plant} plant"
    ]
    err = np.asarray(m["max_abs_e1_after_T"], dtype=float)
    worst = int(np.nanargmax(err)) if np.isfinite(err).any() else 0
    wu = robot.joint_units[worst][0]
    bv = m["bound_violations"]
    verdict = (
        "error bound: n/a (this controller imposes none; scored against the prescribed-time bound in compare)"
        if bv is None
        else (
            f"error bound held at every sample, RELAXED by up to {m['eta_relaxation_max']:.3g} "
            f"(outside the bound set in {m['unrelaxed_bound_violations']} samples)"
            if bv == 0 and m.get("unrelaxed_bound_violations")
            else "error bound held at every sample"
            if bv == 0
            else f"error bound VIOLATED in {bv} samples"
        )
    )
    lines.append(f"{verdict}; worst joint after T: {names[worst]} ({err[worst]:.3g} {wu})")
    lines.append(
        f"bound violations: {_na(bv)}   position-limit violations: {m['position_limit_violations']}   "
        f"velocity-limit violations: {m['velocity_limit_violations']}   stop contacts: {m['stop_contacts']}"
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
            f"{n:<{width}}  {m['max_abs_e1_after_T'][j]:>14.3g} {pu:<3}  "
            f"{m['rms_e1_after_T'][j]:>14.3g} {pu:<3}  {m['max_abs_tau'][j]:>10.3g} {eu:<3}  "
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
    bw = m["bandwidth"]
    return [
        f"T = {m['T']:.3g} s, eta_T = {min(m['eta_T']):.3g}..{max(m['eta_T']):.3g}, "
        f"bandwidth {min(bw):.3g}..{max(bw):.3g} rad/s, variant {m['variant']}; "
        f"diverged: {m['diverged']}, eta relaxation max: {m['eta_relaxation_max']:.3g}"
    ]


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


def _cmd_compare(args: argparse.Namespace) -> int:
    from .comparison import CompareParams, compare, to_markdown, write
    from .robot import load_robot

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
        **_parts(args),
    )
    robot = load_robot(args.robot)
    out = _fresh_dir(args.out, "compare", args)
    if not args.quiet:
        print(f"loop: {_loop_notice()}", file=sys.stderr)
    ev = compare(robot, params, progress=not args.quiet)
    write(ev, out, params)
    print(to_markdown(ev, params))
    print(f"wrote comparison.csv, comparison.md and comparison.png to {out}")
    return EXIT_OK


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
    from .sweep import Journal, read_config, write_csv

    path = Path(args.config)
    cfg, scenarios = read_config(path)
    out = Path(args.out or cfg.get("out", "sweep.csv"))
    journal = Journal(out.with_name(out.name + ".journal"))
    _check_sweep_out(out, journal.path, args)
    from .robot import load_robot

    load_robot(cfg.get("robot", "panda"))  # a bad robot is an input error, found before any work
    records = journal.load(scenarios) if args.resume else {}
    journal.path.touch()  # marks the sweep unfinished until the full CSV is written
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
    executor = client = None
    if "dask" in cfg:
        from dask.distributed import Client

        client = Client(cfg["dask"]["scheduler"])
        executor = client.get_executor()
    try:
        sweep(
            cfg.get("robot", "panda"),
            scenarios,
            duration=float(cfg.get("duration", 3.0)),
            dt=float(cfg.get("dt", 1e-3)),
            batch_size=int(cfg.get("batch_size", 64)),
            executor=executor,
            max_workers=cfg.get("workers"),
            progress=_progress_bar_tasks(not args.quiet),
            timeout=timeout,
            on_record=on_record,
        )
    finally:
        if client is not None:
            client.close()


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
        epilog="exit status: 0 all bounds held, 2 usage or input error, 3 a bound was violated "
        "or a run diverged, 4 refused as infeasible, 130 interrupted",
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
        description="Exit status: 0 every bound held, 3 the bound was violated or the run "
        "diverged, 4 refused as infeasible (ptpin.check_feasibility), 2 bad input.",
    )
    _track_run_options(t)
    _track_output_options(t)
    _add_common(t)
    _track_gain_options(t)
    _physics_options(t)
    t.set_defaults(func=_cmd_track)


def _track_run_options(t: argparse.ArgumentParser) -> None:
    """What ``ptpin track`` runs: robot, trajectory, controller, durations, disturbance."""
    from .tracking import CONTROLLERS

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
        "--controller", default="ptc", choices=CONTROLLERS, help="controller (default ptc)"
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
    c.set_defaults(func=_cmd_compare)

    k = sub.add_parser("kernel", help="build the compiled loop's kernel, or show its status")
    k.add_argument("action", choices=("build", "status"), help="build it now, or show its status")
    k.set_defaults(func=_cmd_kernel)


def _add_sweep(sub: Any) -> None:
    """``ptpin sweep``: a grid or Monte-Carlo sweep."""
    w = sub.add_parser("sweep", help="run a grid or Monte-Carlo sweep from a TOML file, write CSV")
    w.add_argument(
        "config",
        help="TOML file: robot, duration, [grid] / [monte_carlo], optional [dask] scheduler",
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
        "--timeout",
        type=float,
        default=None,
        help="wall-clock limit per scenario [s]; a scenario over it is recorded as timed out",
    )
    _add_common(w)
    w.set_defaults(func=_cmd_sweep)


def _compare_options(c: argparse.ArgumentParser) -> None:
    """The options of ``ptpin compare`` (:class:`ptpin.comparison.CompareParams`)."""
    from .evaluation import CONTROLLERS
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
        "--controllers", default=None, help=f"comma-separated subset of {','.join(CONTROLLERS)}"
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
    c.add_argument("--quiet", action="store_true", help="no progress bar, no loop notice")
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


def _physics_options(p: argparse.ArgumentParser) -> None:
    """Options shared by simulate and track: plant, hard stops, CSV, meshes."""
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
    debug = bool(getattr(args, "debug", False))
    try:
        _check_times(args)
        return int(args.func(args))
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
    except OSError as exc:  # disk full, permission denied... while writing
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
    _print_error(text, debug)
    result = getattr(exc, "result", None)
    folder = getattr(args, "run_dir", None)
    if result is not None and folder is not None:
        path = result.save(Path(folder) / "partial_result.npz")
        print(f"ptpin: the log up to the failure is in {path}", file=sys.stderr)
    else:
        _cleanup_run_dir(args)
    if isinstance(exc, InfeasibleError):
        return EXIT_INFEASIBLE
    if isinstance(exc, SimulationDivergedError):
        return EXIT_BOUND
    return EXIT_INPUT


def _cleanup_run_dir(args: argparse.Namespace) -> None:
    """Remove the output folder this run created if nothing was written into it."""
    folder = getattr(args, "run_dir", None)
    if folder is not None and getattr(args, "run_dir_created", False):
        try:
            folder.rmdir()  # only if empty
        except OSError:
            pass


def _dump_json(path: Path, data: object) -> None:
    from .result import atomic_write

    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
