"""The ``ptpin`` command line: ``ptpin robots``, ``ptpin simulate``,
``ptpin paper``, ``ptpin track``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from .errors import ConfigurationError, PtpinError

__all__ = ["main"]


def _fresh_dir(out: str | None, prefix: str) -> Path:
    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out = f"ptpin-{prefix}-{stamp}"
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path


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
    res = sim.run(None, None, args.duration, progress=not args.quiet and sys.stderr.isatty())
    out = _fresh_dir(args.out, "simulate")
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

    out = _fresh_dir(args.out, "paper")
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
    return 0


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
    out = _fresh_dir(args.out, "track")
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
        fig.savefig(out / f"{name}.png", dpi=100)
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
    print(
        f"bound violations: {m['bound_violations']}   limit violations: {m['position_limit_violations']}"
    )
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
    return 0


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
    out = _fresh_dir(args.out, "compare")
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
    write_csv(rows, out / "comparison.csv")
    import matplotlib

    matplotlib.use("Agg")
    from .plots import plot_comparison

    finite = [r for r in rows if not r["error"]]
    if finite:
        plot_comparison(finite, "rms_e1_after_T").savefig(out / "comparison.png", dpi=100)
    md = to_markdown(rows)
    (out / "comparison.md").write_text(
        f"# {robot.name}: {args.duration} s at dt = {args.dt} s\n\n" + md
    )
    print(md)
    print(f"wrote comparison.csv, comparison.md and comparison.png to {out}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    import csv

    from .sweep import grid, monte_carlo, sweep

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    path = Path(args.config)
    if not path.is_file():
        raise ConfigurationError(f"sweep config {str(path)!r} does not exist")
    try:
        cfg = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"sweep config {str(path)!r} is not valid TOML: {exc}") from None
    allowed = {
        "robot",
        "duration",
        "dt",
        "batch_size",
        "workers",
        "out",
        "grid",
        "monte_carlo",
        "dask",
    }
    unknown = set(cfg) - allowed
    if unknown:
        raise ConfigurationError(
            f"unknown keys in {path.name}: {sorted(unknown)}; valid: {sorted(allowed)}"
        )
    scenarios = []
    if "grid" in cfg:
        scenarios += grid(**cfg["grid"])
    if "monte_carlo" in cfg:
        mc = dict(cfg["monte_carlo"])
        n, seed = int(mc.pop("n", 100)), int(mc.pop("seed", 0))
        scenarios += monte_carlo(n, seed=seed, **{k: tuple(v) for k, v in mc.items()})
    if not scenarios:
        raise ConfigurationError(
            f"{path.name} defines no scenarios: add a [grid] or [monte_carlo] table"
        )
    executor = None
    client = None
    if "dask" in cfg:
        from dask.distributed import Client

        client = Client(cfg["dask"]["scheduler"])
        executor = client.get_executor()
    bar = _progress_bar_tasks(not args.quiet)
    try:
        records = sweep(
            cfg.get("robot", "panda"),
            scenarios,
            duration=float(cfg.get("duration", 3.0)),
            dt=float(cfg.get("dt", 1e-3)),
            batch_size=int(cfg.get("batch_size", 64)),
            executor=executor,
            max_workers=cfg.get("workers"),
            progress=bar,
        )
    finally:
        if client is not None:
            client.close()
    out = Path(args.out or cfg.get("out", "sweep.csv"))
    keys = list(dict.fromkeys(k for r in records for k in r))
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(records)
    failed = sum(1 for r in records if r.get("error"))
    print(f"{len(records)} scenarios, {failed} failed; wrote {out}")
    return 0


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
            bar = state.setdefault("bar", tqdm(total=total, unit="task", file=sys.stderr))
            bar.update(done - bar.n)
            if done == total:
                bar.close()
        else:
            sys.stderr.write(f"\r{done}/{total} tasks")
            if done == total:
                sys.stderr.write("\n")

    return update


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ptpin",
        description="Prescribed-time, constrained, disturbance-rejecting joint tracking on Pinocchio.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("robots", help="list the robots available by name")
    r.set_defaults(func=_cmd_robots)

    s = sub.add_parser("simulate", help="simulate a robot under zero torque (passive)")
    s.add_argument("--robot", default="double_pendulum", help="robot name or URDF path")
    s.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    s.add_argument("--dt", type=float, default=1e-3, help="physics step [s]")
    s.add_argument("--integrator", default="euler", help="euler or rk4")
    s.add_argument("--out", default=None, help="output folder (default: a fresh one)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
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
    w.set_defaults(func=_cmd_sweep)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except PtpinError as exc:
        print(f"ptpin: error: {exc}", file=sys.stderr)
        result = getattr(exc, "result", None)
        if result is not None and getattr(args, "out", None):
            path = Path(args.out) / "partial_result.npz"
            path.parent.mkdir(parents=True, exist_ok=True)
            result.save(path)
            print(f"ptpin: the log up to the failure is in {path}", file=sys.stderr)
        return 2


def _dump_json(path: Path, data: object) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
