"""Issue 23, points 2 and 3: the disturbance in the feasibility check, and the
velocity limits of light arms carrying a payload (kept, or the run refused)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.cli import main
from ptpin.errors import LateArrivalWarning
from ptpin.feasibility import ARRIVED_SHARE, check_disturbance_bound, check_feasibility
from ptpin.plant import SinusoidalDisturbance
from ptpin.tracking import run_tracking

ROD = Path(__file__).resolve().parents[1] / "robots" / "single_link.urdf"
G = 9.81


@pytest.fixture(scope="module")
def rod():
    return ptpin.load_robot(str(ROD))


def _hold(rod, theta: float):
    """The rod held at rest at theta, started on the reference (the blend's path is then
    the hold itself: q'' = q' = 0)."""
    ref = ptpin.Constant(np.array([theta]))
    return ref, rod.configuration(np.array([theta]))


def test_disturbance_bound_refuses_where_the_nominal_accepts(rod):
    """Single link (robots/single_link.urdf: M = 1 kg, COM at l = 0.25 m, effort 50 N·m)
    held at 0.3 rad: the path asks G = M g l cos(0.3) alone; with a stated bound D the
    check needs G + D <= 0.9 x 50, so it accepts D = 42 and refuses D = 43.5, its finding
    the hand-computed G + D."""
    theta = 0.3
    ref, q0 = _hold(rod, theta)
    p = ptpin.tracking_params(rod, T=1.0)
    gravity = 1.0 * G * 0.25 * math.cos(theta)  # 2.3433 N·m
    room = 0.9 * 50.0 - gravity  # 42.657 N·m
    assert check_feasibility(rod, p, ref, q0, search=False).feasible
    assert check_feasibility(rod, p, ref, q0, search=False, disturbance_bound=42.0).feasible
    rep = check_feasibility(rod, p, ref, q0, search=False, disturbance_bound=room + 0.85)
    assert not rep.feasible
    (f,) = [f for f in rep.findings if f.condition == "torque"]
    assert f.joint == "theta"
    assert f.needed == pytest.approx(gravity + room + 0.85, rel=1e-6)
    assert f.available == pytest.approx(45.0)
    with pytest.raises(ptpin.InfeasibleError, match=r"'theta', torque"):
        rep.raise_if_infeasible()


def test_the_given_disturbance_adds_to_the_path_torque(rod):
    """A constant tau_d = c given to the check (a sine of frequency 0): the controller must
    supply G + c (the plant is M q'' + G + tau_d = tau), refused once that passes 45 N·m."""
    theta = 0.3
    ref, q0 = _hold(rod, theta)
    p = ptpin.tracking_params(rod, T=1.0)
    gravity = G * 0.25 * math.cos(theta)
    c = 45.0 - gravity + 0.5
    rep = check_feasibility(
        rod, p, ref, q0, search=False, plant=rod, disturbance=SinusoidalDisturbance(0.0, 0.0, c)
    )
    (f,) = [f for f in rep.findings if f.condition == "torque"]
    assert f.needed == pytest.approx(gravity + c, rel=1e-6)
    assert check_feasibility(
        rod, p, ref, q0, search=False, disturbance=SinusoidalDisturbance(0.0, 0.0, -c)
    ).feasible  # pushing against gravity: the controller needs |G - c| < 45


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (-1.0, r"disturbance_bound must be finite and >= 0 \[N·m or N\], got -1.0"),
        (float("nan"), r"disturbance_bound must be finite and >= 0 .*got nan"),
        (
            [1.0, 2.0],
            r"disturbance_bound must be a scalar or have 1 entries \(one per joint\), got 2",
        ),
        ([[1.0]], r"disturbance_bound must be a scalar or one value per joint"),
    ],
)
def test_bad_disturbance_bound_is_refused_naming_the_range(rod, value, message):
    ref, q0 = _hold(rod, 0.3)
    p = ptpin.tracking_params(rod, T=1.0)
    with pytest.raises(ptpin.ConfigurationError, match=message) as info:
        check_feasibility(rod, p, ref, q0, search=False, disturbance_bound=value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(ptpin.ConfigurationError, match=message):
        run_tracking(rod, duration=0.01, disturbance_bound=value)
    assert check_disturbance_bound(rod, 2.5).tolist() == [2.5]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("-1", r"--disturbance-bound must be finite and >= 0 \[N·m or N\], got -1.0"),
        ("nan", r"--disturbance-bound must be finite and >= 0 .*got nan"),
        ("1,2", r"--disturbance-bound must be a scalar or have 7 entries \(one per joint\), got 2"),
        ("1;2", r"--disturbance-bound must be one number or 7 comma-separated numbers"),
    ],
)
def test_cli_refuses_a_bad_disturbance_bound_before_any_output(tmp_path, capsys, text, message):
    out = tmp_path / "run"
    code = main(
        [
            "track",
            "--robot",
            "panda",
            f"--disturbance-bound={text}",
            "--no-plots",
            "--out",
            str(out),
        ]
    )
    assert code == 2 and not out.exists()
    assert re.search(message, capsys.readouterr().err)


@pytest.mark.parametrize(
    ("name", "payload", "joint", "peak"),
    [("so100", 0.3, "gripper", 2.84), ("kinova", 0.5, "j2s6s200_joint_6", 0.913)],
)
def test_light_arm_with_payload_is_refused_on_the_joint_it_would_overspeed(
    name, payload, joint, peak
):
    """ptpin track's default start with the payload and the sine: the start, rolled out on
    the plant, passes the joint's velocity limit (the governor predicts u + z3; the observer
    has not yet estimated the payload and the disturbance), so the run is refused naming
    the joint and the limit; run anyway, it does pass that limit there, and only there."""
    robot = ptpin.load_robot(name)
    kw = dict(payload=payload, disturbance="sine", initial_error=None, duration=0.3)
    with pytest.raises(ptpin.InfeasibleError, match=rf"{joint!r}, velocity limit") as info:
        run_tracking(robot, **kw)
    j = list(robot.joint_names).index(joint)
    assert info.value.joint == joint
    assert info.value.available == pytest.approx(robot.velocity_limit[j])
    assert info.value.needed == pytest.approx(peak, rel=0.01)
    m = run_tracking(robot, check=False, **kw).metrics
    counts = m["velocity_limit_violations_per_joint"]
    assert counts[j] > 0 and sum(counts) == counts[j]
    assert m["max_abs_velocity"][j] == pytest.approx(info.value.needed, rel=1e-6)


def test_so101_with_payload_keeps_its_limits_and_is_refused_for_its_bound():
    """SO-101 with 0.2 kg and the sine, ptpin track's default start: the start rolled out
    on the plant leaves the bound as set on the wrist roll (|e| > eta_T + |delta| while
    the observer catches up), so the run is refused with that joint and those values; run
    anyway, it keeps its velocity and position limits, and its verdict's error bound is
    VIOLATED on that joint at the value the check named."""
    robot = ptpin.load_robot("so101")
    kw = dict(payload=0.2, disturbance="sine", initial_error=None, duration=1.2)
    match = r"joint 'wrist_roll', bound, at t = "
    with pytest.raises(ptpin.InfeasibleError, match=match) as info:
        run_tracking(robot, **kw)
    run = run_tracking(robot, check=False, **kw)
    m = run.metrics
    assert m["velocity_limit_violations"] == 0 and m["position_limit_violations"] == 0
    assert m["velocity_limit_violations_per_joint"] == [0] * robot.nv
    bound = run.verdict["bound"]
    assert bound.status == "VIOLATED" and bound.joint == "wrist_roll"
    assert bound.value == pytest.approx(info.value.needed, rel=0.01)
    assert bound.limit == pytest.approx(info.value.available, rel=0.01)


def _promises(run, robot, T):
    """Samples that broke each promise, from the result alone (independent of the metrics)."""
    res = run.result
    after = res.t >= T - 5e-4
    eta_T = np.asarray(run.metrics["eta_T"])
    lo, hi = robot.position_limits
    relax = res.internals["eta_relaxation"]
    user = res.internals["eta"] - relax
    return {
        "bound": int(np.sum(np.abs(res.error[after]) > eta_T)),
        "bound before T": int(np.sum(np.abs(res.error[~after]) > user[~after] * (1 + 1e-9))),
        "position": int(np.sum((res.joint_pos < lo) | (res.joint_pos > hi))),
        "velocity": int(np.sum(np.abs(res.v) > robot.velocity_limit)),
        "effort": int(np.sum(np.abs(res.tau_cmd) > robot.effort_limit * (1 + 1e-9))),
        "relaxed after T": int(np.sum(relax[after] > ARRIVED_SHARE * eta_T)),
    }


def test_auto_T_picks_a_T_the_run_then_meets():
    """ASR two-DOF arm, 0.2 rad off, the sine: T = 0.2 s is refused, --auto-T raises it to
    the check's min_T, and the run at that T keeps every promise of its verdict, its
    relaxation over by T (under ARRIVED_SHARE of eta_T)."""
    robot = ptpin.load_robot("asr_twodof")
    kw = dict(initial_error=0.2, disturbance="sine", controller_params={"T": 0.2})
    with pytest.raises(ptpin.InfeasibleError, match="smallest feasible T is"):
        run_tracking(robot, duration=0.3, **kw)
    run = run_tracking(robot, duration=1.3, auto_T=True, **kw)
    T = run.metrics["T"]
    assert 0.2 < T < 1.0
    assert _promises(run, robot, T) == dict.fromkeys(_promises(run, robot, T), 0)
    assert run.verdict.held


def test_at_min_T_the_relaxation_is_over_by_T_and_below_it_is_not():
    """Panda 0.1 rad off: at the check's min_T the governor cuts nothing that is left
    after T (before issue 23 the old min_T, 0.106 s, kept a relaxation of 6.8 mrad after
    T); at 0.8 min_T the check accepts (every promise kept) with a late-arrival note
    naming min_T, and the run is indeed still relaxed after T by more than
    ARRIVED_SHARE of eta_T, yet keeps every promise of its verdict."""
    from ptpin.tracking import (
        default_reference,
        initial_configuration,
        make_controller,
        start_configuration,
    )

    robot = ptpin.load_robot("panda")
    qs = start_configuration(robot)
    ref = default_reference(robot, q_start=qs)
    q0 = initial_configuration(robot, qs, 0.1)
    p = make_controller("ptc", robot).params
    min_T = check_feasibility(robot, p, ref, q0, plant=robot).min_T  # as run_tracking
    assert 0.106 < min_T < 0.2
    low = check_feasibility(robot, p.with_(T=0.8 * min_T), ref, q0, plant=robot)
    assert low.feasible and low.findings == () and low.min_T == pytest.approx(min_T, rel=0.03)
    assert {f.condition for f in low.notes} == {"late arrival"}
    f = max(low.notes, key=lambda x: x.needed / x.available)
    with pytest.warns(LateArrivalWarning) as seen:
        low.raise_if_infeasible()  # accepted: no error, the note as a warning
    (w,) = seen
    T = 0.8 * min_T
    assert str(w.message).startswith(
        f"late arrival at T = {T:g} s: joint {f.joint!r} is predicted still relaxed by "
        f"{f.needed:.3g} after T, more than {f.available:.3g} (2% of eta_T, with a margin of 1.5)"
    )
    assert str(w.message).endswith(f"T = {low.min_T:.3g} s arrives on time (--auto-T)")

    def relaxed_after_T(T):
        run = run_tracking(
            robot, reference=ref, initial_error=0.1, controller_params={"T": T},
            duration=T + 0.3, check=False,
        )  # fmt: skip
        res = run.result
        share = res.internals["eta_relaxation"][res.t >= T].max(axis=0) / run.metrics["eta_T"]
        return float(share.max()), run.verdict.held

    share, held = relaxed_after_T(min_T)
    assert share <= ARRIVED_SHARE and held
    share, held = relaxed_after_T(0.8 * min_T)
    assert share > ARRIVED_SHARE and held


def test_refused_where_the_relaxation_after_T_would_break_the_bound_as_set():
    """UR5 0.1 rad off at 0.8 x min_T: the predicted relaxation after T is beyond the room
    the error leaves in eta_T, so the check refuses ("arrival", naming the joint, the
    relaxation and that room); run anyway, the verdict's error bound is VIOLATED after T
    on that joint, the relaxation there as large as predicted."""
    from ptpin.tracking import (
        default_reference,
        initial_configuration,
        make_controller,
        start_configuration,
    )

    robot = ptpin.load_robot("ur5")
    qs = start_configuration(robot)
    ref = default_reference(robot, q_start=qs)
    q0 = initial_configuration(robot, qs, 0.1)
    p = make_controller("ptc", robot).params
    min_T = check_feasibility(robot, p, ref, q0, plant=robot).min_T
    T = 0.8 * min_T
    rep = check_feasibility(robot, p.with_(T=T), ref, q0, plant=robot, search=False)
    f = rep.findings[0]
    assert f.condition == "arrival" and 0.5 * 0.05 <= f.available < 0.05 < f.needed
    with pytest.raises(ptpin.InfeasibleError, match=rf"joint {f.joint!r}, arrival, at t = "):
        rep.raise_if_infeasible()
    run = run_tracking(
        robot, reference=ref, initial_error=0.1, controller_params={"T": T},
        duration=T + 0.5, check=False,
    )  # fmt: skip
    bound = run.verdict["bound"]
    assert bound.status == "VIOLATED" and bound.samples > 0
    res, j = run.result, list(robot.joint_names).index(f.joint)
    after = res.t >= T
    assert np.max(np.abs(res.error[after, j])) > 0.05  # past eta_T after T
    relaxed = np.max(res.internals["eta_relaxation"][after, j])
    assert relaxed == pytest.approx(f.needed, rel=0.15)


def test_feasibility_grid_cell_has_no_false_accept():
    """One (robot, start error, disturbance) of benchmarks/feasibility_grid.py: SO-100,
    0.4 rad, the sine; at min_T and 1.25 min_T accepted and every promise kept, at
    0.8 min_T refused (and, run anyway, still relaxed after T)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "feasibility_grid.py"
    spec = importlib.util.spec_from_file_location("feasibility_grid", path)
    grid = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(grid)
    rows = {r["factor"]: r for r in grid.cells_for("so100", 0.4, "sine")}
    assert rows[1.0]["accepted"] and rows[1.0]["kept"] and rows[1.25]["kept"]
    assert rows[1.0]["arrived"] and rows[1.0]["note"] is None
    assert rows[0.8]["accepted"] and rows[0.8]["kept"] and not rows[0.8]["arrived"]
    assert rows[0.8]["note"].startswith("late arrival at T = ")
    total = grid.totals(list(rows.values()))
    assert total["false_accepts"] == 0 and total["false_refusals"] == 0
    assert total["accepted_late"] == total["accepted_late_noted"] == 1


def test_the_disturbance_lag_is_that_of_the_observer_the_controller_runs(rod):
    """The part of the disturbance the observer has not yet estimated (what the feedback
    must supply along the path) is the controller's own observer's: the linear ESO at 80
    rad/s follows a 0.5 Hz sine from the start, the PTESO tuned to the same poles after T
    starts at W = 1 (poles at 0.33 to 4.2 rad/s) and follows it only as W(t) rises."""
    from ptpin.feasibility import _observer_lag
    from ptpin.observer import pteso_from_bandwidth

    dist = SinusoidalDisturbance(1.0, 0.5)
    t = np.linspace(0.0, 1.0, 201)
    theta, v = np.full((t.size, 1), 0.3), np.zeros((t.size, 1))
    q = rod.configuration(theta[0])
    inertia = pin.crba(rod.model, rod.model.createData(), q)[0, 0]
    x3 = -np.array([dist(float(s), q, v[0]) for s in t]) / inertia
    drift = np.abs(x3 - x3[0])
    early = t <= 0.3
    lags = {}
    for name, obs in (("eso", None), ("pteso", pteso_from_bandwidth(20.0, 4.0))):
        p = ptpin.tracking_params(rod, T=1.0, bandwidth=20.0, observer=obs)
        lags[name] = np.abs(
            _observer_lag(ptpin.PrescribedTimeController(rod, p), t, theta, v, dist)
        )
    assert lags["eso"][early].max() < 0.2 * drift[early].max()  # a ramp's lag, 3 x3' / w_o
    assert lags["pteso"][early].max() > 0.9 * drift[early].max()  # barely moved
    assert lags["pteso"][-1, 0] < 0.2 * drift.max()  # W at its cap by T: caught up
