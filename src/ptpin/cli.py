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
    import numpy as np

    from .robot import load_robot
    from .simulator import Simulator

    robot = load_robot(args.robot)
    sim = Simulator(robot, dt=args.dt, integrator=args.integrator)
    out = _fresh_dir(args.out, "simulate", args)
    res = sim.run(None, None, args.duration, progress=not args.quiet and sys.stderr.isatty())
    res.to_csv(out / "trajectory.csv")
    res.save(out / "result.npz")
    q_range = np.ptp(res.joint_pos, axis=0) if robot.one_dof else np.ptp(res.q, axis=0)
    print(
        f"passive {robot.name} ({robot.nv} DOF), {args.duration} s at dt={args.dt} s ({args.integrator})"
    )
    print("joint travel [rad]: " + ", ".join(f"{x:.3f}" for x in q_range))
    print(f"wrote {out}/trajectory.csv and {out}/result.npz")
    return 0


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
        metrics = _json_safe(write_paper_outputs(result, folder))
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
    import numpy as np

    matplotlib.use("Agg")
    from . import plots
    from .robot import load_robot
    from .tracking import parse_trajectory, run_tracking, start_configuration

    robot = load_robot(args.robot)
    q0 = start_configuration(robot)
    reference = parse_trajectory(args.trajectory, robot, q_start=q0)
    if args.html and not Path(args.html).resolve().parent.is_dir():
        raise ConfigurationError(f"--html {args.html!r}: its folder does not exist")
    out = _fresh_dir(args.out, "track", args)
    long_run = args.duration / args.dt > 2000
    viewer = None
    if args.viz:
        from .viz import Viewer

        viewer = Viewer(robot)
        print(f"meshcat (live, real time): open {viewer.url}", file=sys.stderr)
    run = run_tracking(
        robot,
        controller=args.controller,
        reference=reference,
        duration=args.duration,
        dt=args.dt,
        disturbance=args.disturbance,
        payload=args.payload,
        progress=_progress_wanted(args) and long_run and viewer is None,
        on_sample=viewer.live() if viewer is not None else None,
        compiled=args.compiled,
    )
    res, m = run.result, run.metrics
    _dump_json(out / "metrics.json", _json_safe(m))
    res.to_csv(out / "trajectory.csv")
    res.save(out / "result.npz")
    figs = {
        "tracking": plots.plot_tracking(res),
        "errors": plots.plot_errors(
            res, eta=None if "eta" in res.internals else _funnel(robot, res)
        ),
        "torques": plots.plot_torques(res),
    }
    if "z3" in res.internals:
        figs["observer"] = plots.plot_observer(res)
        figs["barriers"] = plots.plot_barriers(res)
    for name, fig in figs.items():
        _savefig(fig, out / f"{name}.png")
    if args.html:
        from .viz import export_html

        print(f"wrote {export_html(robot, res, args.html)}")
    if viewer is not None:
        if sys.stdin.isatty():
            input(f"meshcat still serving {viewer.url}; press Enter to close it ")
        viewer.close()
    names = res.joint_names
    print(
        f"{robot.name}: {robot.nv} joints, controller {m['controller']}, {args.duration} s at dt = {args.dt} s, "
        f"disturbance {args.disturbance or 'none'}, payload {args.payload} kg"
    )
    print(f"bound violations: {m['bound_violations']}   limit violations: {m['limit_violations']}")
    width = max(len(n) for n in names)
    print(
        f"{'joint':<{width}}  max|e| after T [rad]  rms e after T [rad]  max|tau| [N·m]  saturated"
    )
    for j, n in enumerate(names):
        print(
            f"{n:<{width}}  {m['max_abs_e1_after_T'][j]:>20.3g}  {m['rms_e1_after_T'][j]:>19.3g}  "
            f"{m['max_abs_tau'][j]:>14.3g}  {100 * m['saturated_fraction'][j]:>8.1f}%"
        )
    if run.velocity_bound is not None:
        vb = run.velocity_bound
        ok = "within" if np.all(vb.within_limit_after_T) else "NOT within"
        print(
            f"speed bound implied by L2 after T: max {vb.after_T.max():.3g} rad/s ({ok} the URDF velocity limits)"
        )
    print(f"wrote metrics.json, trajectory.csv, result.npz and plots to {out}")
    if m["bound_violations"]:
        print(
            f"ptpin: the bound was violated in {m['bound_violations']} samples (exit {EXIT_BOUND})",
            file=sys.stderr,
        )
        return EXIT_BOUND
    return EXIT_OK


def _savefig(fig: object, path: Path) -> None:
    from .result import atomic_write

    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=100, format=path.suffix.lstrip("."))  # type: ignore[attr-defined]


def _funnel(robot, res):
    """The bound eta(t) the prescribed-time controller would impose, for a baseline's error plot."""
    import numpy as np

    from .constraints import default_performance

    f = default_performance(robot, dt=res.meta["control_dt"])
    return np.array([f.value(float(t)) for t in res.t]).reshape(len(res), -1)


def _cmd_compare(args: argparse.Namespace) -> int:
    from .comparison import SCENARIOS, compare, to_markdown, write_csv
    from .robot import load_robot
    from .tracking import CONTROLLERS

    robot = load_robot(args.robot)
    out = _fresh_dir(args.out, "compare", args)
    controllers = args.controllers.split(",") if args.controllers else list(CONTROLLERS)
    scenarios = [s for s in SCENARIOS if not args.scenarios or s.name in args.scenarios.split(",")]
    total = len(controllers) * len(scenarios)
    done = [0]

    def tick(row: dict) -> None:
        done[0] += 1
        if not args.quiet:
            print(
                f"[{done[0]}/{total}] {row['scenario']:<15} {row['controller']:<16} {row['error'] or 'ok'}",
                file=sys.stderr,
            )

    rows = compare(
        robot,
        controllers=controllers,
        scenarios=scenarios,
        duration=args.duration,
        dt=args.dt,
        on_row=tick,
    )
    from .result import atomic_write

    with atomic_write(out / "comparison.csv") as tmp:
        write_csv(rows, tmp)
    import matplotlib

    matplotlib.use("Agg")
    from .plots import plot_comparison

    finite = [r for r in rows if not r["error"]]
    if finite:
        _savefig(plot_comparison(finite, "rms_e_after_T"), out / "comparison.png")
    md = to_markdown(rows)
    with atomic_write(out / "comparison.md") as tmp:
        tmp.write_text(f"# {robot.name}: {args.duration} s at dt = {args.dt} s\n\n" + md)
    print(md)
    print(f"wrote comparison.csv, comparison.md and comparison.png to {out}")
    return 0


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

    r = sub.add_parser("robots", help="list the robots available by name")
    _add_common(r, out=False)
    r.set_defaults(func=_cmd_robots)

    s = sub.add_parser("simulate", help="simulate a robot under zero torque (passive)")
    s.add_argument("--robot", default="double_pendulum", help="robot name or URDF path")
    s.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    s.add_argument("--dt", type=float, default=1e-3, help="physics step [s]")
    s.add_argument("--integrator", default="euler", help="euler or rk4")
    s.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_common(s)
    s.set_defaults(func=_cmd_simulate)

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
    _add_common(pa)
    pa.set_defaults(func=_cmd_paper)

    from .tracking import CONTROLLERS

    t = sub.add_parser(
        "track", help="track a trajectory on any robot and write metrics, CSV and plots"
    )
    t.add_argument("--robot", default="panda", help="robot name (ptpin robots) or URDF path")
    t.add_argument(
        "--trajectory",
        default="default",
        help="default, sine[:A[:F]], minjerk[:A[:D]], or a CSV file (t, one column per joint)",
    )
    t.add_argument(
        "--controller", default="ptc", choices=CONTROLLERS, help="controller (default ptc)"
    )
    t.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    t.add_argument("--dt", type=float, default=1e-3, help="control and physics step [s]")
    t.add_argument("--disturbance", default="none", help="none, sine[:A[:F]], step[:A[:T0]], paper")
    t.add_argument(
        "--payload",
        type=float,
        default=0.0,
        help="end-effector payload unknown to the controller [kg]",
    )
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
        help="run the loop compiled (ptpin.fast: ptc or ptc-paper, sinusoid reference; built on first use)",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_common(t)
    t.set_defaults(func=_cmd_track)

    c = sub.add_parser(
        "compare", help="every controller on the same scenarios: comparison.csv and a table"
    )
    c.add_argument("--robot", default="panda", help="robot name or URDF path")
    c.add_argument(
        "--controllers", default=None, help=f"comma-separated subset of {','.join(CONTROLLERS)}"
    )
    c.add_argument(
        "--scenarios",
        default=None,
        help="comma-separated subset of nominal,disturbance,payload,effort-limited",
    )
    c.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s]")
    c.add_argument("--dt", type=float, default=1e-3, help="control and physics step [s]")
    c.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    c.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    _add_common(c)
    c.set_defaults(func=_cmd_compare)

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
    return p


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
