"""Where the limits bind, the blend controller degrades gracefully (issue 12, point 3)."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.comparison import gravity_effort_limits
from ptpin.model_error import with_effort_limits
from ptpin.tracking import default_reference, run_tracking, start_configuration
from ptpin.trajectories import Sinusoid


class _ComputedTorqueESO:
    """The reference: tau = M (a_d - kd e' - kp e - z3) + C v + G + friction, a linear ESO
    at k_o omega on the acceleration channel (b0 = 1), torque clipped at the effort limits
    and the ESO fed the acceleration the clipped torque gives (anti-windup)."""

    def __init__(self, robot, omega=50.0, k_o=4.0, dt=1e-3):
        self.r, self.h = robot, dt
        self.kp, self.kd = omega**2, 2.0 * omega
        wo = k_o * omega
        self.b = (3 * wo, 3 * wo**2, wo**3)
        self.m, self.d = robot.model, robot.model.createData()

    def _friction(self, v):
        return self.r.damping * v + self.r.friction * np.tanh(v / 0.1)

    def reset(self, t, q, v, ref=None):
        self.z = [self.r.joint_positions(q), np.array(v, dtype=float), np.zeros(len(v))]
        self.u = None

    def step(self, t, q, v, ref):
        if self.u is not None:
            z1, z2, z3 = self.z
            phi = self.r.joint_error(q, z1)
            b1, b2, b3 = self.b
            h = self.h
            self.z = [
                z1 + h * (z2 + b1 * phi),
                z2 + h * (z3 + self.u + b2 * phi),
                z3 + h * b3 * phi,
            ]
        e = self.r.joint_error(q, ref.q)
        u = ref.a - self.kd * (v - ref.v) - self.kp * e - self.z[2]
        tau = pin.rnea(self.m, self.d, q, v, u) + self._friction(v)
        lim = self.r.effort_limit
        clipped = np.clip(tau, -lim, lim)
        self.u = (
            u
            if np.array_equal(clipped, tau)
            else pin.aba(self.m, self.d, q, v, clipped - self._friction(v))
        )
        return clipped


def _ur5_effort_limited():
    robot = ptpin.load_robot("ur5")
    ref0 = default_reference(robot, q_start=start_configuration(robot))
    ref = Sinusoid(
        amplitude=ref0.amplitude, frequency=2 * ref0.frequency, phase=ref0.phase, offset=ref0.offset
    )
    return with_effort_limits(robot, gravity_effort_limits(robot, ref, 5.0, 0.2)), ref


def test_ur5_effort_limited_relaxes_the_bound_instead_of_spinning_off():
    robot, ref = _ur5_effort_limited()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ptc = run_tracking(
            robot, reference=ref, duration=5.0, check=False, controller_params={"variant": "blend"}
        )
        ct = run_tracking(
            robot, controller=_ComputedTorqueESO(robot), reference=ref, duration=5.0, check=False
        )
    m, res = ptc.metrics, ptc.result
    assert max(m["saturated_fraction"]) > 0.1  # the limits do bind
    assert m["diverged"] is False
    assert m["position_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert m["eta_relaxation_max"] > 0.01  # the bound was relaxed...
    assert m["bound_violations"] < 0.02 * len(res)  # the relaxed bound holds (nearly)
    # ...and the error is no worse than twice computed torque + ESO at the same bandwidth
    assert max(m["rms_e1_after_T"]) <= 2.0 * max(ct.metrics["rms_e1_after_T"])


def test_relaxation_is_zero_when_nothing_binds_and_recovers_after_a_push():
    robot = ptpin.load_robot("talos_arm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = run_tracking(
            robot,
            duration=3.0,
            payload=0.5,
            disturbance="sine",
            controller_params={"variant": "blend"},
        )
    m = run.metrics
    assert m["diverged"] is False and m["bound_violations"] == 0
    assert m["position_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert m["eta_relaxation_max"] < 0.03


def test_bound_relaxes_while_a_push_exceeds_the_limits_and_recovers_after():
    robot = ptpin.load_robot("panda")
    lim = robot.effort_limit

    def push(t, q, v):  # 1.1 x the effort limit of joints 1 and 4 for 0.1 s
        on = 1.5 <= t < 1.6
        return np.where(on & np.isin(np.arange(7), [0, 3]), 1.1 * lim, 0.0)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = run_tracking(
            robot, duration=3.2, disturbance=push, controller_params={"variant": "blend"}
        )
    res, m = run.result, run.metrics
    relax = res.internal("eta_relaxation").max(axis=1)
    t = res.t
    assert relax[t < 1.5].max() < 1e-6  # nothing binds before
    assert relax[(t >= 1.5) & (t < 1.6)].max() > 0.05  # the bound relaxes while it binds
    assert relax[t >= 2.9].max() < 2e-3  # and recovers once torque is available
    assert np.abs(res.error[t >= 2.9]).max() < 0.05  # back inside eta_T
    assert m["diverged"] is False and m["position_limit_violations"] == 0
    assert m["bound_violations"] <= 5  # the relaxed bound held (it trails the excess by a step)


def test_track_cli_refuses_a_run_whose_bound_would_hold_only_relaxed(tmp_path, capsys):
    """SO-101 with 0.5 kg (most of its own mass, ten times its wrist's inertia) at the
    gripper: the blend stays inside every limit but only by relaxing its bound. The
    feasibility check's start rollout sees the bound as set break (issue 23.3), so the
    CLI refuses it before it starts (exit 4, naming the joint); run anyway (the API,
    ``check=False``), its verdict is VIOLATED, the bound relaxed."""
    from ptpin.cli import main

    out = tmp_path / "so"
    args = ["track", "--robot", "so101", "--payload", "0.5", "--disturbance", "sine", "--no-plots"]
    assert main([*args, "--duration", "1.5", "--quiet", "--out", str(out)]) == 4
    assert "joint 'wrist_roll', bound, at t = " in capsys.readouterr().err
    robot = ptpin.load_robot("so101")
    run = run_tracking(
        robot, payload=0.5, disturbance="sine", initial_error=None, duration=1.5, check=False
    )
    m = run.metrics
    assert m["unrelaxed_bound_violations"] > 0 and m["eta_relaxation_max"] > 0.05
    assert m["position_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert m["verdict"] == "VIOLATED (error bound)"
    assert "RELAXED by up to" in run.verdict["bound"].line()


# ---- issue 12, point 3: the cases that must hold ------------------------------------


def _both(robot, duration, *, T=1.0, check=True, **run):
    """(ptc blend metrics, computed torque + ESO metrics at the blend's bandwidth); ptc
    checked before the start unless ``check`` is False."""
    from ptpin.matching import tune

    ptc = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="blend", T=T))
    omega = float(np.max(ptc.gains.bandwidth))
    ct = tune("computed-torque-eso", robot, omega)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = run_tracking(robot, controller=ptc, duration=duration, check=check, **run)
        b = run_tracking(robot, controller=ct, duration=duration, check=False, **run)
    return a, b


def _held(a, b, T=1.0):
    """Zero limit violations, no divergence, RMS error after T within 2x computed torque."""
    from ptpin.metrics import rms_after

    m = a.metrics
    assert m["diverged"] is False
    assert m["position_limit_violations"] == 0
    assert m["velocity_limit_violations"] == 0
    rms = rms_after(a.result.error, a.result, T).max()
    assert rms <= 2.0 * rms_after(b.result.error, b.result, T).max()


def test_kinova_with_payload_stays_inside_its_velocity_limits():
    """Without the velocity governor its wrist (model inertia 7.8e-4 kg m², four times that
    with the payload) overshoots its 0.84 rad/s limit in the first 0.1 s; computed torque +
    ESO does too."""
    robot = ptpin.load_robot("kinova")
    a, b = _both(robot, 1.5, payload=0.5, disturbance="sine", initial_error=0.05)
    _held(a, b)
    assert b.metrics["velocity_limit_violations"] > 0  # the case is not trivial


def test_so101_with_payload_stays_inside_its_limits():
    """G(q0) with the payload is 1.75 N·m against 10 N·m: holdable; the model's wrist is a
    tenth of the plant's, which spun the barrier law off (velocities near 20 rad/s)."""
    robot = ptpin.load_robot("so101")
    kw = dict(payload=0.5, disturbance="sine", initial_error=0.05)
    # the start leaves the bound as set (issue 23.3): refused before it starts...
    with pytest.raises(ptpin.InfeasibleError, match=r"joint 'wrist_roll', bound, at t = "):
        run_tracking(robot, duration=1.5, **kw)
    a, b = _both(robot, 1.5, check=False, **kw)  # ...run anyway, inside its limits
    _held(a, b)
    assert a.metrics["verdict"] == "VIOLATED (error bound)"
    assert b.metrics["velocity_limit_violations"] > 0


def test_talos_arm_with_payload_saturating_tracks_within_twice_computed_torque():
    """The shoulder saturates from t = 2.4 s; the relaxation stays on the joints cut
    (saturation "clip")."""
    robot = ptpin.load_robot("talos_arm")
    a, b = _both(robot, 3.0, payload=0.5, disturbance="sine", initial_error=0.05)
    _held(a, b)
    assert max(a.metrics["saturated_fraction"]) > 0.01  # the limits do bind


def test_panda_from_far_at_short_T_stays_inside_its_limits():
    robot = ptpin.load_robot("panda")
    a, b = _both(robot, 1.0, T=0.5, initial_error=0.4)
    _held(a, b, T=0.5)


def test_ur5_effort_limited_scenario_holds_its_limits():
    from ptpin.matching import tune
    from ptpin.metrics import rms_after

    robot = ptpin.load_robot("ur5")
    scenario = ptpin.scenarios.get_scenario("effort-limited")

    def ptc(model, dt):
        return ptpin.PrescribedTimeController(
            model, ptpin.tracking_params(model, dt=dt, variant="blend"), dt=dt
        )

    def ct(model, dt):
        return tune("computed-torque-eso", model, 50.0, dt=dt)[0]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = scenario.build(robot, 0, ptc, duration=2.0).run()
        b = scenario.build(robot, 0, ct, duration=2.0).run()
    assert np.all(np.isfinite(a.q))
    assert ptpin.metrics.position_limit_violations(a) == 0
    assert ptpin.metrics.velocity_limit_violations(a) == 0
    assert np.abs(a.tau).max() > 0.99 * np.min(a.tau.max(axis=0))  # some joint saturates
    assert rms_after(a.error, a, 1.0).max() <= 2.0 * rms_after(b.error, b, 1.0).max()


def test_a_payload_beyond_the_effort_limits_is_refused_before_the_run_with_the_numbers():
    """SO-101 (10 N·m per joint) with 5 kg: G(q) with the payload, computed here by
    Pinocchio on the loaded model, exceeds the shoulder's limit; track says so first."""
    from ptpin.errors import InfeasibleError
    from ptpin.model_error import with_payload

    robot = ptpin.load_robot("so101")
    loaded = with_payload(robot, 5.0)
    q = start_configuration(robot)
    g0 = np.abs(pin.computeGeneralizedGravity(loaded.model, loaded.model.createData(), q))
    assert g0.max() > robot.effort_limit.max()  # the premise, independently
    try:
        run_tracking(robot, payload=5.0, duration=1.0)
    except InfeasibleError as exc:
        assert exc.available == robot.effort_limit[robot.joint_names.index(exc.joint)]
        assert exc.needed > exc.available and exc.needed >= 0.99 * g0.max()
        assert "payload 5 kg is beyond the effort limits" in str(exc) and exc.joint in str(exc)
    else:
        raise AssertionError("a 5 kg payload on SO-101 was not refused")
    # a holdable one runs (0.5 kg is holdable too, but its run leaves its bound as set on
    # the wrist roll, 0.255 rad against 0.05: check_feasibility refuses that one, issue 23.3)
    run_tracking(robot, payload=0.1, duration=0.01)


def test_clip_saturation_and_governor_run_as_a_batch_exactly_as_single_runs():
    """The blend's per-joint clip, velocity governor and hold in a batch: item by item the
    single run, with the limits binding (Panda, effort limits at a third, a 1 rad/s cap)."""
    from ptpin.batch import BatchSimulator
    from ptpin.model_error import with_effort_limits

    base = ptpin.load_robot("panda")
    robot = with_effort_limits(base, base.effort_limit / 3.0)
    robot.model.velocityLimit[:] = 1.0
    q0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q0)
    starts = [
        robot.configuration(robot.joint_positions(q0) + s * np.array([0.3, -0.3] * 3 + [0.3]))
        for s in (1.0, -0.5)
    ]
    p = ptpin.tracking_params(robot, variant="blend", T=0.3)
    assert p.saturation == "clip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ptpin.PrescribedTimeController(robot, [p, p], batch=2)
        res = BatchSimulator(robot, 2, dt=1e-3).run(
            ctrl, ref, 0.4, q0=np.array(starts), log_every=1
        )
        for b, q in enumerate(starts):
            single = ptpin.Simulator(robot, stops=False).run(
                ptpin.PrescribedTimeController(robot, p), ref, 0.4, q0=q
            )
            np.testing.assert_allclose(res.log["error"][:, b], single.error, atol=1e-9)
            assert single.internal("eta_relaxation").max() > 1e-3  # the limits did bind
