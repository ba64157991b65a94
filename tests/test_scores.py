"""One scorer for every backend: the metrics against formulas applied directly
to a full log, in a single run, a numpy batch and the compiled batch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin.batch import BatchSimulator
from ptpin.metrics import summary
from ptpin.scores import (
    EVALUATION_METRICS,
    METRIC_NAMES,
    SCHEMA,
    Scorer,
    hf_torque_share,
    metric,
    row,
    start_effort,
)


def _enter(t: np.ndarray, abs_e: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Per joint: first t after which |e| < bound for good (0 never out, inf out at the end)."""
    out = np.empty(abs_e.shape[1])
    for j in range(abs_e.shape[1]):
        outside = [k for k in range(len(t)) if not abs_e[k, j] < bound[j]]
        if not outside:
            out[j] = 0.0
        elif outside[-1] == len(t) - 1:
            out[j] = math.inf
        else:
            out[j] = t[outside[-1] + 1]
    return out


def _direct(t, e, tau, theta, v, eta, T, eta_T, lo, hi, vmax):
    """The streaming metrics, computed directly from a whole log of one run."""
    after = t >= T
    return {
        "rms_e1_after_T": np.sqrt(np.mean(e[after] ** 2, axis=0)),
        "max_abs_e1_after_T": np.max(np.abs(e[after]), axis=0),
        "time_to_enter_final_bound": _enter(t, np.abs(e), eta_T),
        "time_to_1mrad": _enter(t, np.abs(e), np.full(e.shape[1], 1e-3)),
        "max_abs_tau": np.max(np.abs(tau), axis=0),
        "torque_total_variation": np.sum(np.abs(np.diff(tau, axis=0)), axis=0),
        "bound_violations": sum(bool(np.any(np.abs(e[k]) >= eta[k])) for k in range(len(t))),
        "position_limit_violations": sum(
            bool(np.any((theta[k] < lo) | (theta[k] > hi))) for k in range(len(t))
        ),
        "velocity_limit_violations": sum(bool(np.any(np.abs(v[k]) > vmax)) for k in range(len(t))),
    }


def _panda():
    robot = ptpin.load_robot("panda")
    q0 = ptpin.start_configuration(robot)
    return robot, q0, ptpin.default_reference(robot, q_start=q0)


def _tight_limits(robot):
    """A copy of the robot with velocity limits its default run exceeds (to count violations)."""
    import dataclasses

    model = robot.model.copy()
    model.velocityLimit = np.full(robot.nv, 0.05)
    return dataclasses.replace(robot, model=model)


def test_single_run_scores_equal_the_formulas_on_its_log():
    robot, q0, ref = _panda()
    plant = _tight_limits(robot)
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    res = ptpin.Simulator(plant, dt=1e-3).run(ctrl, ref, 1.5, q0=q0)
    eta_T = ctrl.gains.eta_T
    lo, hi = plant.position_limits
    want = _direct(
        res.t, res.error, res.tau, res.joint_pos, res.v, res.internal("eta"), 1.0, eta_T,
        lo, hi, plant.velocity_limit,
    )  # fmt: skip
    got = summary(res, 1.0, eta_T)
    assert want["velocity_limit_violations"] > 0  # the check can fail
    for name, value in want.items():
        np.testing.assert_allclose(got[name], value, rtol=1e-12, atol=0, err_msg=name)
    assert got["diverged"] is False and math.isnan(got["diverged_at"])
    assert set(METRIC_NAMES) <= set(got)


def test_batch_scores_equal_the_formulas_on_its_log():
    robot, q0, ref = _panda()
    plant = _tight_limits(robot)
    B = 3
    rng = np.random.default_rng(3)
    q0s = q0 + rng.uniform(-0.03, 0.03, (B, robot.nq))
    ctrl = ptpin.PrescribedTimeController(
        robot, ptpin.tracking_params(robot, variant="paper"), batch=B
    )
    res = BatchSimulator(plant, B).run(ctrl, ref, 1.2, q0=q0s, log_every=1)
    lo, hi = plant.position_limits
    log = res.log
    for b in range(B):
        # the bound: the one the controller imposed, recomputed per sample for this item
        perf = ctrl.performance
        eta = np.array([np.broadcast_to(perf.value(float(t)), (B, robot.nv))[b] for t in log["t"]])
        want = _direct(
            log["t"], log["error"][:, b], log["tau"][:, b], log["q"][:, b], log["v"][:, b], eta,
            1.0, ctrl.gains.eta_T, lo, hi, plant.velocity_limit,
        )  # fmt: skip
        for name, value in want.items():
            np.testing.assert_allclose(
                getattr(res, name)[b], value, rtol=1e-12, atol=0, err_msg=name
            )
    assert np.all(res.velocity_limit_violations > 0)
    assert np.all(np.isnan(res.hf_torque_share))  # needs the full log: not in a batch
    rows = res.records()
    assert list(rows[0]) == list(EVALUATION_METRICS)
    assert rows[1]["torque_total_variation"] == pytest.approx(np.sum(res.torque_total_variation[1]))


def test_no_sample_after_T_gives_nan_in_every_backend(request):
    robot, q0, ref = _panda()

    def make(B=None):
        return ptpin.PrescribedTimeController(
            robot, ptpin.tracking_params(robot, variant="paper"), batch=B
        )

    single = summary(ptpin.Simulator(robot).run(make(), ref, 0.3, q0=q0), T=1.0)
    assert np.all(np.isnan(single["rms_e1_after_T"])) and np.all(
        np.isnan(single["max_abs_e1_after_T"])
    )
    batch = BatchSimulator(robot, 2).run(make(2), ref, 0.3, q0=q0)
    assert np.all(np.isnan(batch.rms_e1_after_T)) and np.all(np.isnan(batch.max_abs_e1_after_T))
    assert np.all(batch.max_abs_tau > 0)  # the rest is scored
    if fast.available():
        request.getfixturevalue("kernel")  # built once per session
        comp = fast.simulate_batch(robot, make(2), ref, 0.3, q0=q0)
        assert np.all(np.isnan(comp.rms_e1_after_T)) and np.all(np.isnan(comp.max_abs_e1_after_T))


def test_streaming_in_chunks_equals_one_pass():
    rng = np.random.default_rng(0)
    N, B, n = 200, 3, 2
    t = np.arange(N) * 0.01
    e = rng.normal(0, 0.02, (N, B, n)) * np.exp(-t)[:, None, None]
    tau = rng.normal(0, 1, (N, B, n))
    lim = (np.full(n, -0.03), np.full(n, 0.03))

    def make():
        vmax = np.full(n, 2.0)
        return Scorer((B, n), T=0.5, position_limits=lim, velocity_limit=vmax, final_bound=0.01)

    whole, parts = make(), make()
    kw = lambda sl: dict(theta=e[sl], v=tau[sl], saturated=tau[sl] > 1.5, eta=np.full(n, 0.03))  # noqa: E731
    whole.update(t, e, tau, **kw(slice(None)))
    for k in range(N):
        parts.update(t[k], e[k], tau[k], **kw(k))
    a, b = whole.values(), parts.values()
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, err_msg=name)


def test_hf_torque_share_of_two_tones():
    t = np.arange(2000) * 1e-3  # 2 s at 1 kHz: whole periods of both tones
    tau = np.column_stack(
        [2.0 * np.sin(2 * np.pi * 5 * t) + 1.0 * np.sin(2 * np.pi * 120 * t), 0 * t + 3]
    )
    share = hf_torque_share(t, tau, 0.0)
    assert share[0] == pytest.approx(1.0 / (1.0 + 4.0), rel=1e-9)  # power ~ amplitude^2
    assert share[1] == 0.0  # constant: no power at all
    assert np.all(np.isnan(hf_torque_share(t[::20], tau[::20], 0.0)))  # Nyquist 25 Hz < 50 Hz


def test_schema_is_the_one_table_of_names():
    names = [m.name for m in SCHEMA]
    assert len(names) == len(set(names))
    assert {"rms_e1_after_T", "max_abs_tau", "position_limit_violations", "diverged"} <= set(names)
    r = row({"max_abs_tau": [1.0, 3.0], "torque_total_variation": [1.0, 3.0], "diverged": True})
    assert r["max_abs_tau"] == 3.0 and r["torque_total_variation"] == 4.0 and r["diverged"] is True
    assert math.isnan(r["rms_e1_after_T"])
    with pytest.raises(ptpin.UnknownNameError, match="unknown metric 'peak_torque'"):
        ptpin.scores.metric("peak_torque")


def test_saturated_any_fraction_counts_samples_with_some_joint_clipped():
    # 5 samples, 2 joints; clipped: (j0 at k=0, 1), (j1 at k=1, 3): any joint at k = 0, 1, 3
    sat = np.array([[1, 0], [1, 1], [0, 0], [0, 1], [0, 0]], dtype=bool)
    t, z = np.arange(5) * 0.1, np.zeros((5, 2))
    lim = (np.full(2, -np.inf), np.full(2, np.inf))
    for chunked in (False, True):
        sc = Scorer((2,), T=0.0, position_limits=lim, velocity_limit=np.full(2, np.inf))
        if chunked:
            sc.update(t, z, z, theta=z, v=z, saturated=sat)
        else:
            for k in range(5):
                sc.update(t[k], z[k], z[k].copy(), theta=z[k], v=z[k], saturated=sat[k])
        got = sc.values()
        assert got["saturated_any_fraction"] == pytest.approx(3 / 5)  # not max(2, 2) / 5
        np.testing.assert_allclose(got["saturated_fraction"], [2 / 5, 2 / 5])
        assert row(got)["saturated_any_fraction"] == pytest.approx(0.6)
    # a batch: item 1 dead from sample 2 on is not counted there
    sc = Scorer((2, 2), T=0.0, position_limits=lim, velocity_limit=np.full(2, np.inf))
    for k in range(5):
        both = np.stack([sat[k], sat[k]])
        alive = np.array([True, k < 2])
        zz = np.zeros((2, 2))
        sc.update(t[k], zz, zz.copy(), theta=zz, v=zz, saturated=both, alive=alive)
    np.testing.assert_allclose(sc.values()["saturated_any_fraction"], [3 / 5, 2 / 5])


def test_start_transient_peak_and_saturation_before_T_by_hand():
    # 6 samples at 0.2 s, T = 0.5: samples 0, 1, 2 are before T. The overall peaks (9, -7)
    # and most clipped samples come after T, so a metric that did not stop at T would show
    t = np.arange(6) * 0.2
    tau = np.array([[1.0, 0.5], [-4.0, 0.5], [2.0, -3.0], [9.0, -7.0], [0.0, 1.0], [0.0, 1.0]])
    sat = np.array([[0, 1], [1, 0], [0, 1], [1, 1], [1, 1], [1, 1]], dtype=bool)
    got = start_effort(t, tau, sat, 0.5)
    np.testing.assert_allclose(got["max_abs_tau_before_T"], [4.0, 3.0])  # |-4|, |-3|
    np.testing.assert_allclose(got["saturated_fraction_before_T"], [1 / 3, 2 / 3])
    r = row(got)
    assert r["max_abs_tau_before_T"] == 4.0
    assert r["saturated_fraction_before_T"] == pytest.approx(2 / 3)  # the worst joint
    late = start_effort(t, tau, sat, 0.0)  # no sample before T: nan, not 0
    assert np.all(np.isnan(late["max_abs_tau_before_T"]))
    assert np.all(np.isnan(late["saturated_fraction_before_T"]))


def test_a_run_is_scored_on_its_start_transient_as_its_log_says():
    """score_result's before-T effort is the log's, samples t < T only; a batch (no log)
    leaves it nan, as the schema says (not streaming)."""
    robot = ptpin.load_robot("planar_2dof")
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=q0)
    plant = dataclasses.replace(robot, model=robot.model.copy())
    plant.model.effortLimit = np.full(robot.nv, 15.0)  # the start transient reaches it
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    res = ptpin.Simulator(plant, dt=1e-3).run(ctrl, ref, 1.3, q0=q0 + 0.05)
    got = summary(res, 1.0)
    before = res.t < 1.0
    want_peak = [max(abs(x) for x in res.tau[before, j]) for j in range(robot.nv)]
    want_sat = [sum(res.saturated[before, j]) / before.sum() for j in range(robot.nv)]
    np.testing.assert_allclose(got["max_abs_tau_before_T"], want_peak, rtol=0, atol=0)
    np.testing.assert_allclose(got["saturated_fraction_before_T"], want_sat, rtol=1e-12)
    assert 0 < max(want_sat) < 1 and max(want_peak) == 15.0  # clipped in part of [0, T)
    assert {"max_abs_tau_before_T", "saturated_fraction_before_T"} <= set(EVALUATION_METRICS)
    assert metric("max_abs_tau_before_T").streaming is False
    batch = BatchSimulator(robot, 1).run(
        ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), batch=1),
        ref, 1.1, q0=q0[None],
    )  # fmt: skip
    assert np.all(np.isnan(batch.max_abs_tau_before_T))
