"""check_feasibility and the controller's refusal (issue 12, point 1)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import ptpin
from ptpin.controllers import PrescribedTimeController
from ptpin.feasibility import check_feasibility
from ptpin.tracking import default_reference, start_configuration


@pytest.fixture(scope="module")
def panda():
    robot = ptpin.load_robot("panda")
    qs = start_configuration(robot)
    return robot, qs, default_reference(robot, q_start=qs)


def _off(robot, qs, e):
    return robot.configuration(robot.joint_positions(qs) + e)


def test_paper_velocity_half_of_a2_is_checked_and_refused(panda):
    robot, qs, ref = panda
    q0 = _off(robot, qs, 0.15)
    p = ptpin.tracking_params(robot, T=0.5, variant="paper")
    rep = check_feasibility(robot, p, ref, q0)
    assert not rep.feasible
    f = rep.findings[0]
    assert f.condition == "A2 xi2" and f.time == 0.0
    assert f.needed == pytest.approx(14.66, abs=0.02) and f.available == pytest.approx(
        8.944, abs=1e-3
    )
    ctrl = PrescribedTimeController(robot, p.with_(auto_eta0=True), reference=ref)
    with pytest.raises(ptpin.InfeasibleError, match=r"'panda_joint1', A2 xi2") as info:
        ptpin.Simulator(robot).run(ctrl, ref, 0.1, q0=q0)
    assert isinstance(info.value, ValueError)
    assert info.value.joint == "panda_joint1" and info.value.needed == pytest.approx(f.needed)


def test_paper_torque_budget_is_what_the_law_commands_at_the_start(panda):
    robot, qs, ref = panda
    q0 = _off(robot, qs, 0.15)
    p = ptpin.tracking_params(robot, T=1.0, saturate=False, variant="paper")
    rep = check_feasibility(robot, p, ref, q0)
    torque = {f.joint: f for f in rep.findings if f.condition == "torque"}
    assert torque and math.isnan(rep.min_T)  # the barrier terms, not rho: no T helps
    ctrl = PrescribedTimeController(robot, p)
    ctrl.reset(0.0, q0, np.zeros(robot.nv), ref(0.0))
    tau = ctrl.step(0.0, q0, np.zeros(robot.nv), ref(0.0))  # the command, not limited
    for j, name in enumerate(robot.joint_names):
        if name in torque:
            assert torque[name].needed == pytest.approx(abs(tau[j]), rel=0.02)
            assert torque[name].available == pytest.approx(0.9 * robot.effort_limit[j])


def test_blend_min_T_is_the_boundary_of_the_torque_budget(panda):
    robot, qs, ref = panda
    from ptpin.model_error import with_effort_limits

    weak = with_effort_limits(robot, 0.5 * robot.effort_limit)
    q0 = _off(weak, qs, 0.3)
    p = ptpin.tracking_params(weak, variant="blend", T=0.3)
    rep = check_feasibility(weak, p, ref, q0)
    assert not rep.feasible and any(f.condition == "torque" for f in rep.findings)
    assert rep.min_T > 0.3
    assert check_feasibility(weak, p.with_(T=rep.min_T), ref, q0).feasible
    assert not check_feasibility(weak, p.with_(T=0.95 * rep.min_T), ref, q0).feasible


def test_blend_meets_a2_by_construction_and_is_feasible_from_a_large_error(panda):
    robot, qs, ref = panda
    q0 = _off(robot, qs, np.where(np.arange(7) % 2 == 0, 0.2, -0.2))
    p = ptpin.tracking_params(robot, variant="blend", T=1.0)
    rep = check_feasibility(robot, p, ref, q0)
    assert rep.feasible and rep.findings == () and rep.notes == () and rep.min_T < 1.0
    low = check_feasibility(robot, p.with_(T=0.9 * rep.min_T), ref, q0)
    assert not (low.feasible and not low.notes)  # below min_T: refused, or arriving late


def test_track_cli_refuses_an_infeasible_T_with_exit_4_and_auto_T_runs(tmp_path, capsys):
    import json

    from ptpin.cli import main

    args = ["track", "--robot", "panda", "--initial-error", "0.3", "--quiet", "--no-plots"]
    # T = 0.3 s keeps every promise but arrives late: run, with one warning line
    assert main([*args, "--T", "0.3", "--duration", "0.5", "--out", str(tmp_path / "l")]) == 0
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "late arrival" in x]
    assert line.startswith("ptpin: warning: late arrival at T = 0.3 s: joint 'panda_joint")
    assert "its promises hold" in line and re.search(r"T = 0\.3\d* s arrives on time", line)
    assert line.endswith("(--auto-T or the T it names fixes it)")
    # T = 0.15 s: the relaxation after T would be past the room the error leaves in eta_T
    args = [*args, "--T", "0.15"]
    assert main([*args, "--duration", "0.5", "--out", str(tmp_path / "a")]) == 4
    err = capsys.readouterr().err
    assert "refused as infeasible" in err and "smallest feasible T is" in err
    min_T = float(err.split("smallest feasible T is ")[1].split(" s")[0])
    out = tmp_path / "b"
    assert main([*args, "--auto-T", "--duration", "1.5", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["T"] == pytest.approx(min_T, rel=0.01)
    assert m["T"] > 0.3 and max(m["time_to_enter_final_bound"]) <= m["T"]
    assert m["held"] is True  # every promise of the verdict
    for key in (
        "diverged",
        "position_limit_violations",
        "velocity_limit_violations",
        "eta_relaxation_max",
    ):
        assert key in m
    assert m["diverged"] is False and m["velocity_limit_violations"] == 0
    assert len(m["max_abs_feedback_torque"]) == 7
    text = capsys.readouterr().out
    assert "entered eta_T" in text and "peak feedback tau" in text


def test_position_and_velocity_findings_name_the_joint_and_the_values(panda):
    robot, qs, _ = panda
    _, hi = robot.position_limits
    theta = robot.joint_positions(qs).copy()
    theta[3] = hi[3] - 0.004  # joint 4 held 0.004 rad from its upper limit
    hold = ptpin.Constant(theta)
    p = ptpin.tracking_params(robot, variant="blend", eta_T=0.01, eta0=0.04)
    rep = check_feasibility(robot, p, hold, robot.configuration(theta))
    (f,) = [f for f in rep.findings if f.condition == "position limit"]
    assert f.joint == "panda_joint4"
    assert f.needed == pytest.approx(hi[3] + 0.006) and f.available == pytest.approx(hi[3])
    assert math.isnan(rep.min_T)  # no T moves a band that is outside already
    fast = ptpin.Sinusoid(  # starts at rest, on the reference: the path is x_d itself
        amplitude=0.3, frequency=np.full(7, 2.0), phase=-np.pi / 2, offset=robot.joint_positions(qs)
    )
    rep = check_feasibility(robot, p, fast, robot.configuration(fast(0.0).q))
    speed = {f.joint: f for f in rep.findings if f.condition == "velocity limit"}
    assert set(speed) == set(robot.joint_names)  # 2 pi 2 0.3 = 3.8 rad/s > every limit
    f = speed["panda_joint1"]
    assert f.needed == pytest.approx(2 * np.pi * 2.0 * 0.3, rel=2e-3)  # |v_d|
    # against the limit (below it, the governor's cuts are judged by what they relax)
    assert f.available == pytest.approx(robot.velocity_limit[0])
    slower = ptpin.Sinusoid(  # 0.35 rad/s at most: inside 0.9 of every limit (2.175 rad/s)
        amplitude=0.03,
        frequency=np.full(7, 2.0),
        phase=-np.pi / 2,
        offset=robot.joint_positions(qs),
    )
    rep = check_feasibility(robot, p, slower, robot.configuration(slower(0.0).q))
    assert not [f for f in rep.findings if f.condition == "velocity limit"]


def test_feasibility_resolves_eta0_exactly_as_the_controller_does(panda):
    """One auto_eta0 policy: the report's A2 check uses the eta(0) the controller starts with."""
    import numpy as np

    from ptpin.controllers.prescribed_time import raised_eta0

    eta0 = np.array([0.1, 0.1, 0.1])
    e1 = np.array([0.05, -0.2, 0.1])  # inside, outside, on the bound
    assert raised_eta0(eta0, e1, 1.25) == pytest.approx([0.1, 0.25, 0.125])
    assert raised_eta0(eta0, np.zeros(3), 1.25) is eta0  # A2 holds: kept as given
    robot, qs, ref = panda
    e = 0.3 * np.where(np.arange(robot.nv) % 2, 1.0, -1.0)  # beyond eta0 on every joint
    params = ptpin.tracking_params(robot, compensation="full", auto_eta0=True, variant="paper")
    ctrl = ptpin.PrescribedTimeController(robot, params, dt=1e-3)
    with pytest.warns(ptpin.GainResolutionWarning, match="A2 fails on the velocity half"):
        ctrl.reset(0.0, _off(robot, qs, e), np.zeros(robot.nv), ref(0.0))
    assert ctrl.eta0_used == pytest.approx(raised_eta0(ctrl.gains.eta0, e, params.eta0_margin))
    report = check_feasibility(robot, params, ref, _off(robot, qs, e))
    a2 = [f for f in report.findings if f.condition == "A2 e1"]
    assert a2 == []  # raised eta0 admits the start, as in the controller


@pytest.fixture(scope="module")
def ur5():
    robot = ptpin.load_robot("ur5")
    qs = start_configuration(robot)
    return robot, qs, default_reference(robot, q_start=qs)


def _disturbed_run(robot, plant, p, ref, q0, duration):
    """The sweep's run: sine disturbance 1.5 sin(pi t) + 0.6 N·m on every joint."""
    from ptpin.plant import SinusoidalDisturbance

    amp = 1.5 * np.ones(robot.nv)
    dist = SinusoidalDisturbance(amp, 0.5, 0.4 * amp)
    ctrl = PrescribedTimeController(robot, p)
    return ptpin.Simulator(plant).run(ctrl, ref, duration, q0=q0, disturbance=dist)


def _law_torque(robot, ctrl, r):
    """|tau| the law asked for at each logged sample (before the limiter), full compensation."""
    import pinocchio as pin

    data = robot.model.createData()
    u = r.internals["u"]
    return np.abs(
        [
            pin.rnea(robot.model, data, r.q[k], r.v[k], u[k]) + ctrl.friction.torque(r.v[k])
            for k in range(len(r.t))
        ]
    )


def test_paper_start_transient_the_limiter_absorbs_is_accepted(ur5):
    """UR5, 18 mrad below the reference on every joint: the law's first command is several
    times the effort limits (the torque-at-t=0 rule refused it), yet the saturated run holds
    its bound under the sweep's disturbance; the rollout of the start transient accepts it."""
    robot, qs, ref = ur5
    q0 = _off(robot, qs, -0.018)
    p = ptpin.tracking_params(robot, variant="paper")
    raw = PrescribedTimeController(robot, p.with_(saturate=False))
    raw.reset(0.0, q0, np.zeros(robot.nv), ref(0.0))
    tau0 = raw.step(0.0, q0, np.zeros(robot.nv), ref(0.0))
    assert np.max(np.abs(tau0) / (0.9 * robot.effort_limit)) > 3.0
    assert check_feasibility(robot, p, ref, q0, search=False).feasible
    r = _disturbed_run(robot, robot, p, ref, q0, 1.0)
    assert r.saturated.any()  # the limiter did cut the start
    assert not np.any(np.abs(r.error) >= r.internals["eta"])


def test_paper_start_transient_refuses_a_start_that_leaves_the_bound(ur5):
    """The same arm carrying 2 kg the controller does not know, 19 mrad below: the check,
    given that plant, refuses; its finding's needed torque is the peak the run's law asks for
    (to 2 %), and the run does leave the bound. Without the plant the model alone accepts."""
    from ptpin.model_error import with_payload

    robot, qs, ref = ur5
    q0 = _off(robot, qs, -0.019)
    p = ptpin.tracking_params(robot, variant="paper")
    plant = with_payload(robot, 2.0)
    assert check_feasibility(robot, p, ref, q0, search=False).feasible
    rep = check_feasibility(robot, p, ref, q0, plant=plant)
    assert not rep.feasible and rep.min_T > p.T
    f = rep.findings[0]
    j = list(robot.joint_names).index(f.joint)
    assert f.condition == "torque" and f.available == pytest.approx(0.9 * robot.effort_limit[j])
    ctrl = PrescribedTimeController(robot, p)
    nominal = ptpin.Simulator(plant).run(ctrl, ref, f.time + 0.002, q0=q0)
    peak = _law_torque(robot, ctrl, nominal)[: round(f.time / 1e-3) + 1, j].max()
    assert f.needed == pytest.approx(peak, rel=0.02) and f.needed > f.available
    with pytest.raises(ptpin.InfeasibleError, match=rf"{f.joint!r}, torque, at t = .* smallest"):
        rep.raise_if_infeasible()
    r = _disturbed_run(robot, plant, p, ref, q0, 0.6)
    assert np.any(np.abs(r.error) >= r.internals["eta"])


def test_paper_start_transient_is_rolled_out_under_a_known_disturbance(panda):
    """Panda carrying 1 kg it does not know, 26 mrad above: undisturbed, the start transient
    keeps its room and the check accepts; under the sweep's 2.9 N·m sine (given to the check)
    the wrist leaves the funnel, the check refuses, and so does the run."""
    from ptpin.model_error import with_payload
    from ptpin.plant import SinusoidalDisturbance

    robot, qs, ref = panda
    q0 = _off(robot, qs, 0.026)
    p = ptpin.tracking_params(robot, variant="paper")
    plant = with_payload(robot, 1.0)
    amp = 2.9 * np.ones(robot.nv)
    dist = SinusoidalDisturbance(amp, 0.5, 0.4 * amp)
    assert check_feasibility(robot, p, ref, q0, plant=plant, search=False).feasible
    rep = check_feasibility(robot, p, ref, q0, plant=plant, disturbance=dist, search=False)
    assert not rep.feasible and rep.findings[0].condition == "torque" and math.isnan(rep.min_T)
    ctrl = PrescribedTimeController(robot, p)
    r = ptpin.Simulator(plant).run(ctrl, ref, 0.3, q0=q0, disturbance=dist)
    assert np.any(np.abs(r.error) >= r.internals["eta"])
