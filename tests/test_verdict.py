"""Every promise in the verdict (issue 23, points 1, 4 and 5): the error bound, the
position, velocity and effort limits held or VIOLATED with the worst joint against its
limit, runs shorter than T not evaluated, every controller scored against the same
bound, and what a run reduced of what it was asked recorded and printed."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.cli import main
from ptpin.tracking import parse_trajectory, run_tracking, start_configuration
from ptpin.verdict import HELD, NOT_EVALUATED, VIOLATED, blend_bound, judge


def _result(t, *, pos, v, tau, tau_cmd=None, error=None, v_ref=None):
    """A hand-made two-joint log: limits [-1, 1] rad, 2 rad/s, 10 N·m."""
    n = len(t)
    z = np.zeros((n, 2))
    tau_cmd = tau if tau_cmd is None else tau_cmd
    meta = {
        "joint_names": ["hip", "knee"],
        "position_lower": [-1.0, -1.0],
        "position_upper": [1.0, 1.0],
        "velocity_limit": [2.0, 2.0],
        "effort_limit": [10.0, 10.0],
    }
    return ptpin.SimulationResult(
        t=np.asarray(t, dtype=float),
        q=pos,
        v=v,
        ddq=z,
        q_ref=z,
        v_ref=z if v_ref is None else v_ref,
        a_ref=z,
        tau_cmd=tau_cmd,
        tau=tau,
        saturated=np.abs(tau_cmd) > np.abs(tau),
        disturbance=z,
        joint_pos=pos,
        error=z if error is None else error,
        meta=meta,
    )


def test_each_promise_counts_its_samples_and_names_the_worst_joint_against_its_limit():
    t = np.arange(6) * 0.5  # 0 .. 2.5 s
    pos = np.zeros((6, 2))
    pos[2, 1], pos[3, 1], pos[4, 0] = 1.2, 1.05, -1.1  # knee past +1 twice, hip past -1 once
    v = np.zeros((6, 2))
    v[1, 0], v[5, 1] = 2.5, -3.0  # both joints too fast, the knee more (1.5x)
    tau_cmd = np.zeros((6, 2))
    tau_cmd[3] = [12.0, 25.0]  # the command beyond the limit, clipped by the plant
    tau = np.clip(tau_cmd, -10.0, 10.0)
    error = np.zeros((6, 2))
    error[4, 0] = 0.2  # outside eta = 0.1 once
    res = _result(t, pos=pos, v=v, tau=tau, tau_cmd=tau_cmd, error=error)
    verdict = judge(res, bound=np.full(2, 0.1), T=1.0)

    pos_p, vel_p, eff_p, bound_p = (
        verdict["position_limits"],
        verdict["velocity_limits"],
        verdict["effort_limits"],
        verdict["bound"],
    )
    assert (pos_p.status, pos_p.samples, pos_p.joint) == (VIOLATED, 3, "knee")
    assert (pos_p.value, pos_p.limit, pos_p.side) == (1.2, 1.0, "upper")
    assert (vel_p.status, vel_p.samples, vel_p.joint, vel_p.value) == (VIOLATED, 2, "knee", 3.0)
    assert (bound_p.status, bound_p.samples, bound_p.joint, bound_p.value) == (
        VIOLATED,
        1,
        "hip",
        0.2,
    )
    # the applied torque never passes the limit: saturation is counted, no violation
    assert eff_p.status == HELD and eff_p.samples == 0 and verdict.saturated_samples == 1
    assert "clipped at the limit in 1 samples, most on knee: 25 N·m asked vs 10 N·m" in eff_p.line()
    assert not verdict.held and verdict.evaluated
    assert verdict.headline() == "verdict: VIOLATED (error bound, position limits, velocity limits)"
    assert vel_p.line() == (
        "velocity limits VIOLATED in 2 samples (worst joint knee: 3 rad/s vs 2 rad/s)"
    )
    assert pos_p.line().startswith(
        "position limits VIOLATED in 3 samples (worst joint knee: 1.2 rad vs upper limit 1 rad"
    )
    keys = verdict.to_dict()
    assert keys["bound_held"] is keys["position_limits_held"] is keys["velocity_limits_held"]
    assert keys["bound_held"] is False and keys["effort_limits_held"] is True
    assert keys["held"] is False and keys["saturated_samples"] == 1
    assert keys["promises"]["velocity_limits"]["samples"] == 2

    # without saturation the applied torque is the command: the effort promise breaks
    unclipped = _result(t, pos=np.zeros((6, 2)), v=np.zeros((6, 2)), tau=tau_cmd)
    eff = judge(unclipped, bound=np.full(2, 0.1), T=1.0)["effort_limits"]
    assert (eff.status, eff.samples, eff.joint, eff.value, eff.limit) == (
        VIOLATED,
        1,
        "knee",
        25.0,
        10.0,
    )


def test_a_run_that_ends_before_T_is_not_evaluated_unless_it_already_left_its_bound():
    t = np.arange(5) * 0.1  # ends at 0.4 s
    still = np.zeros((5, 2))
    res = _result(t, pos=still, v=still, tau=still)
    v = judge(res, bound=np.full(2, 0.1), T=1.0)
    assert v["bound"].status == NOT_EVALUATED and v["bound"].held is None
    assert not v.held and not v.evaluated
    assert v.headline() == "verdict: not evaluated (the run ends at t = 0.4 s, before T = 1 s)"
    assert v.to_dict()["bound_held"] is None and v.to_dict()["evaluated"] is False
    error = np.zeros((5, 2))
    error[2, 1] = 0.5
    broke = judge(_result(t, pos=still, v=still, tau=still, error=error), bound=0.1, T=1.0)
    assert broke["bound"].status == VIOLATED and broke.headline().startswith("verdict: VIOLATED")
    # a baseline's short run: the same words, and the same keys in its metrics
    run = run_tracking(ptpin.load_robot("planar_2dof"), controller="pd-gravity", duration=0.2)
    assert run.verdict.headline() == (
        "verdict: not evaluated (the run ends at t = 0.199 s, before T = 1 s)"
    )
    assert run.metrics["evaluated"] is False and run.metrics["bound_held"] is None
    assert run.metrics["verdict"] == "not evaluated (the run ends at t = 0.199 s, before T = 1 s)"


def test_the_blend_bound_is_eta_T_plus_the_quintic_offset_from_the_first_sample():
    t = np.linspace(0.0, 2.0, 41)
    e0 = np.array([0.3, -0.2])
    s = np.clip(t / 1.5, 0.0, 1.0)[:, None]
    beta = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5  # the start at rest: no gamma term
    error = e0 * beta
    zeros = np.zeros((41, 2))
    res = _result(t, pos=zeros, v=zeros, tau=zeros, error=error)
    bound = blend_bound(res, [0.05, 0.02], 1.5)
    assert bound == pytest.approx(np.array([0.05, 0.02]) + np.abs(e0) * beta, abs=1e-12)
    assert bound[t >= 1.5] == pytest.approx(np.broadcast_to([0.05, 0.02], (11, 2)))


class _PD:
    """A user's controller: gravity compensation and a PD at omega [rad/s], no feed-forward."""

    def __init__(self, robot, omega):
        self.robot, self.kp, self.kd = robot, omega**2, 2.0 * omega
        self.model = robot.model.copy()
        self.data = self.model.createData()

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        e = -self.robot.joint_error(q, ref.q)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return g + self.kp * e + self.kd * (ref.v - v)


def test_a_users_controller_is_scored_against_the_bound_ptc_sets_from_the_same_start():
    robot = ptpin.load_robot("planar_2dof")
    ptc = run_tracking(robot, duration=1.2, initial_error=0.1)
    eta_set = ptc.result.internals["eta"] - ptc.result.internals["eta_relaxation"]
    eta_T = ptc.metrics["eta_T"]
    # the scoring bound, built from the log alone, is the one ptc set itself
    assert blend_bound(ptc.result, eta_T, 1.0) == pytest.approx(eta_set, abs=1e-9)

    slow = run_tracking(robot, controller=_PD(robot, 1.0), duration=1.2, initial_error=0.1)
    m = slow.metrics
    bound = blend_bound(slow.result, eta_T, 1.0)
    outside = int(np.any(np.abs(slow.result.error) >= bound, axis=1).sum())
    assert max(m["max_abs_e1_after_T"]) > 0.05  # the slow PD lags outside eta_T after T
    assert isinstance(m["bound_violations"], int) and m["bound_violations"] == outside > 0
    assert m["unrelaxed_bound_violations"] == outside
    assert m["bound_held"] is False and m["held"] is False
    assert slow.verdict["bound"].line().startswith(f"error bound VIOLATED in {outside} samples")
    assert "eta_T + |delta(t)| of the prescribed-time controller, eta_T = 0.05, T = 1 s" in (
        slow.verdict["bound"].note
    )
    stiff = run_tracking(robot, controller=_PD(robot, 40.0), duration=1.2, initial_error=0.0)
    assert stiff.metrics["bound_violations"] == 0 and stiff.metrics["bound_held"] is True


class _Push:
    """A user's controller that asks 1.1 x the shoulder's effort limit [N·m]."""

    def __init__(self, limit):
        self.tau = np.array([1.1 * limit, 0.0])

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return self.tau


def test_effort_clipped_by_the_plant_is_saturation_applied_beyond_the_limit_a_violation():
    robot = ptpin.load_robot("planar_2dof")
    limit = float(robot.effort_limit[0])
    run = dict(controller=_Push(limit), duration=0.1, check=False)
    clipped = run_tracking(robot, **run)
    m = clipped.metrics
    n = len(clipped.result)
    assert m["effort_limits_held"] is True and m["saturated_samples"] == n
    line = clipped.verdict["effort_limits"].line()
    assert f"clipped at the limit in {n} samples, most on shoulder: {1.1 * limit:.3g} N·m" in line
    free = run_tracking(robot, saturate=False, **run)
    eff = free.verdict["effort_limits"]
    assert free.metrics["effort_limits_held"] is False and eff.samples == n
    assert (eff.joint, eff.value, eff.limit) == ("shoulder", pytest.approx(1.1 * limit), limit)


def test_track_prints_every_promise_and_exits_3_on_a_velocity_limit(tmp_path, capsys):
    """pd-gravity from the default start error swings the elbow past its velocity limit:
    the bound held, the verdict still says VIOLATED and the exit status is 3."""
    out = tmp_path / "run"
    args = [
        "track",
        "--robot",
        "planar_2dof",
        "--controller",
        "pd-gravity",
        "--duration",
        "1.5",
        "--no-plots",
    ]
    assert main([*args, "--out", str(out), "--quiet"]) == 3
    text, err = capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    n, top, vmax = m["velocity_limit_violations"], m["max_abs_velocity"][1], m["velocity_limit"][1]
    assert n > 0 and top > vmax
    assert "verdict: VIOLATED (velocity limits)" in text
    assert (
        f"velocity limits VIOLATED in {n} samples (worst joint elbow: {top:.3g} rad/s vs " in text
    )
    assert "error bound held at every sample" in text
    assert "position limits held at every sample" in text and "effort limits held" in text
    assert "ptpin: VIOLATED (velocity limits) (exit 3)" in err
    assert m["verdict"] == "VIOLATED (velocity limits)"
    assert m["velocity_limits_held"] is False and m["bound_held"] is True and m["held"] is False
    assert m["promises"]["velocity_limits"] == {
        "status": "VIOLATED",
        "samples": n,
        "joint": "elbow",
        "value": pytest.approx(top),
        "limit": vmax,
        "unit": "rad/s",
        "side": "",
        "note": "",
    }


def test_track_shorter_than_T_is_not_evaluated_with_exit_3_and_no_nan(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["track", "--robot", "planar_2dof", "--duration", "0.4", "--no-plots"]
    assert main([*args, "--out", str(out), "--quiet"]) == 3
    text, err = capsys.readouterr()
    assert "verdict: not evaluated (the run ends at t = 0.399 s, before T = 1 s)" in text
    assert "error bound NOT EVALUATED" in text and "held at every sample" in text  # the limits
    assert "error bound held" not in text and "nan" not in text
    assert "ptpin: not evaluated (the run ends at t = 0.399 s, before T = 1 s) (exit 3)" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["evaluated"] is False and m["held"] is False and m["bound_held"] is None


def test_track_held_exits_0_with_every_promise_held(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "track",
                "--robot",
                "planar_2dof",
                "--duration",
                "1.2",
                "--no-plots",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "verdict: every promise held" in text
    for label in ("error bound", "position limits", "velocity limits", "effort limits"):
        assert f"{label} held at every sample" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["held"] is True and m["evaluated"] is True
    assert all(m[f"{k}_held"] for k in ("bound", "position_limits", "velocity_limits"))


def test_a_short_T_shrinks_the_default_initial_error_and_says_so(tmp_path, capsys):
    """--T 0.05: the default 5 eta_T is capped at 0.2 v_max T."""
    out = tmp_path / "run"
    args = ["track", "--robot", "planar_2dof", "--T", "0.05", "--duration", "0.3", "--no-plots"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    robot = ptpin.load_robot("planar_2dof")
    m = json.loads((out / "metrics.json").read_text())
    (adj,) = [a for a in m["adjustments"] if a["what"] == "initial error"]
    eta_T = np.array(m["eta_T"])
    assert adj["asked"] == pytest.approx(5 * eta_T)
    assert adj["ran"] == pytest.approx(0.2 * robot.velocity_limit * 0.05)
    assert adj["unit"] == "rad" and adj["joints"] == list(robot.joint_names)
    text = capsys.readouterr().out
    line = f"adjusted: initial error asked {5 * eta_T[0]:.3g} rad, ran {adj['ran'][0]:.3g} rad on"
    assert line in text and "at most 0.2 x velocity limit x T (T = 0.05 s)" in text
    # the run started where the record says
    res = ptpin.SimulationResult.load(out / "result.npz")
    assert np.abs(res.error[0]) == pytest.approx(adj["ran"])


def test_a_sine_amplitude_clipped_to_the_limits_is_reported(tmp_path, capsys):
    robot = ptpin.load_robot("planar_2dof")
    made = []
    ref = parse_trajectory("sine:3", robot, q_start=start_configuration(robot), adjustments=made)
    (amp,) = [a for a in made if a.what == "trajectory amplitude"]
    assert amp.asked == (3.0, 3.0) and amp.ran == pytest.approx(2 * np.abs(ref.amplitude))
    assert max(amp.ran) < 3.0
    out = tmp_path / "run"
    args = [
        "track",
        "--robot",
        "planar_2dof",
        "--trajectory",
        "sine:3",
        "--duration",
        "1.2",
        "--no-plots",
    ]
    main([*args, "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert f"adjusted: trajectory amplitude asked 3 rad, ran {min(amp.ran):.3g} rad on" in text
    assert "the position limits leave less room" in text
    m = json.loads((out / "metrics.json").read_text())
    rec = next(a for a in m["adjustments"] if a["what"] == "trajectory amplitude")
    assert rec["asked"] == [3.0, 3.0] and rec["ran"] == pytest.approx(list(amp.ran))
    # nothing reduced, nothing reported
    made = []
    parse_trajectory("sine:0.1:0.2", robot, adjustments=made)
    assert made == []


def test_auto_T_records_the_T_it_ran():
    robot = ptpin.load_robot("planar_2dof")
    run = run_tracking(
        robot, controller_params={"T": 0.1}, initial_error=0.3, auto_T=True, duration=0.6
    )
    (adj,) = [a for a in run.adjustments if a.what == "T"]
    assert adj.asked == 0.1 and adj.ran == run.metrics["T"] > 0.1 and adj.unit == "s"
    assert run.metrics["adjustments"] == [a.to_dict() for a in run.adjustments]
    assert adj.line().startswith(f"adjusted: T asked 0.1 s, ran {adj.ran:.3g} s: auto_T")


def _matches_counts(m, text):
    """The verdict says what the counts say; the velocity line names the fastest joint."""
    counts = {
        "bound": m["unrelaxed_bound_violations"],
        "position_limits": m["position_limit_violations"],
        "velocity_limits": m["velocity_limit_violations"],
    }
    for key, n in counts.items():
        assert m[f"{key}_held"] is (n == 0) and m["promises"][key]["samples"] == n
    assert m["held"] is (not any(counts.values()) and m["effort_limits_held"])
    n = counts["velocity_limits"]
    share = np.array(m["max_abs_velocity"]) / np.array(m["velocity_limit"])
    j = int(np.argmax(share))
    joint, top = m["joints"][j], m["max_abs_velocity"][j]
    word = f"VIOLATED in {n} samples (worst" if n else "held at every sample (closest"
    assert f"velocity limits {word} joint {joint}: {top:.3g} rad/s vs " in text


def test_light_arms_with_a_payload_get_a_verdict_that_matches_their_counts(tmp_path, capsys):
    """The issue's cases (the so100's gripper at 2.84 rad/s against 1 rad/s, the Kinova at
    1.09x, used to pass for held): whether or not the governor keeps the limits, the
    verdict says what the counts say and the exit status follows it."""
    out = tmp_path / "run"
    args = ["track", "--robot", "so100", "--payload", "0.3", "--disturbance", "sine", "--no-plots"]
    code = main([*args, "--duration", "1.2", "--out", str(out), "--quiet"])
    if code == 4:  # refused before the start (the feasibility check rolls the start out)
        assert "joint 'gripper', velocity limit" in capsys.readouterr().err
        assert not (out / "metrics.json").exists()
    else:
        m = json.loads((out / "metrics.json").read_text())
        _matches_counts(m, capsys.readouterr().out)
        assert code == (0 if m["held"] else 3)
    # run anyway (no check): the verdict still says what the counts say
    so100 = ptpin.load_robot("so100")
    run = run_tracking(so100, payload=0.3, disturbance="sine", duration=1.2, check=False)
    _matches_counts(run.metrics, "\n".join(run.verdict.lines()))
    assert run.metrics["velocity_limits_held"] is False and run.metrics["held"] is False
    kinova = ptpin.load_robot("kinova")
    run = run_tracking(
        kinova, payload=0.5, disturbance="sine", duration=1.2, initial_error=None, check=False
    )
    _matches_counts(run.metrics, "\n".join(run.verdict.lines()))


def test_the_papers_laws_are_held_to_their_own_bound_with_the_same_count_everywhere():
    """ptc-paper logs no relaxation: the bound set is its eta(t), and the verdict, the
    metric and the summary's count agree (a 30 N·m step just after T pushes it out)."""
    robot = ptpin.load_robot("planar_2dof")
    run = run_tracking(
        robot,
        controller="ptc-paper",
        duration=1.1,
        initial_error=0.02,
        check=False,
        disturbance="step:30:1.02",
    )
    m, res = run.metrics, run.result
    outside = int(np.any(np.abs(res.error) >= res.internals["eta"], axis=1).sum())
    assert outside > 0 and m["bound_violations"] == m["unrelaxed_bound_violations"] == outside
    assert run.verdict["bound"].samples == outside and m["bound_held"] is False


def test_an_initial_error_beyond_half_the_room_to_a_limit_is_halved_and_recorded():
    from ptpin.tracking import initial_configuration

    robot = ptpin.load_robot("planar_2dof")
    q_start = start_configuration(robot)
    theta = robot.joint_positions(q_start)
    lo, hi = robot.position_limits
    made = []
    q0 = initial_configuration(robot, q_start, 5.0, adjustments=made)
    (adj,) = made
    room = np.array([hi[0] - theta[0], theta[1] - lo[1]])  # + on joint 0, - on joint 1
    assert adj.what == "initial error" and adj.asked == (5.0, 5.0)
    assert adj.ran == pytest.approx(0.5 * room)
    assert np.abs(robot.joint_positions(q0) - theta) == pytest.approx(adj.ran)
    assert "at most half the room to the position limit" in adj.line()
    made = []
    initial_configuration(robot, q_start, 0.01, adjustments=made)
    assert made == []
