"""Property-based tests (hypothesis): on random robots, parameters and inputs the
public API returns finite results or raises a PtpinError, never a NaN torque."""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import ptpin  # noqa: E402
from ptpin.trajectories import from_csv  # noqa: E402

SETTINGS = settings(
    max_examples=int(os.environ.get("PTPIN_HYPOTHESIS_EXAMPLES", "25")),  # more to hunt bugs
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

nasty = st.sampled_from([0.0, -1.0, -1e-9, 1e-300, 1e300, math.inf, -math.inf, math.nan])
positive = st.floats(1e-3, 10.0)
mass = st.one_of(positive, nasty)
moment = st.one_of(st.floats(1e-4, 1.0), nasty)


@st.composite
def chain(draw: st.DrawFn) -> str:
    """URDF text of a serial chain of 1-3 joints with random, sometimes bad, data."""
    n = draw(st.integers(1, 3))
    links, joints = ['<link name="base"/>'], []
    for i in range(n):
        kind = draw(st.sampled_from(["revolute", "prismatic", "continuous"]))
        ixx, iyy, izz = (draw(moment) for _ in range(3))
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="{draw(st.floats(-0.5, 0.5))} 0 0"/>'
            f'<mass value="{draw(mass)}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" '
            'ixy="0" ixz="0" iyz="0"/></inertial></link>'
        )
        lo = draw(st.one_of(st.floats(-3, 0), nasty))
        hi = draw(st.one_of(st.floats(0, 3), nasty))
        effort = draw(st.one_of(st.floats(0.1, 200), nasty))
        velocity = draw(st.one_of(st.floats(0.1, 20), nasty))
        limit = (
            f'<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{velocity}"/>'
            if kind != "continuous"
            else f'<limit effort="{effort}" velocity="{velocity}"/>'
        )
        axis = draw(st.sampled_from(["0 0 1", "0 1 0", "1 0 0", "0 0 0"]))
        damping = draw(st.one_of(st.floats(0, 2), nasty))
        joints.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{"base" if i == 0 else f"l{i - 1}"}"/>'
            f'<child link="l{i}"/><origin xyz="0.3 0 0"/><axis xyz="{axis}"/>{limit}'
            f'<dynamics damping="{damping}"/></joint>'
        )
    return f'<?xml version="1.0"?><robot name="r">{"".join(links + joints)}</robot>'


def _load(tmp_path: Path, text: str):
    path = tmp_path / "r.urdf"
    path.write_text(text)
    try:
        return ptpin.load_robot(path)
    except ptpin.PtpinError:
        return None


def _assert_finite(result: ptpin.SimulationResult) -> None:
    for key in ("q", "v", "tau", "tau_cmd", "disturbance"):
        assert np.all(np.isfinite(getattr(result, key))), key


@SETTINGS
@given(text=chain(), duration=st.floats(1e-3, 0.05))
def test_random_chains_load_or_are_refused_and_simulate_finitely(tmp_path, text, duration):
    robot = _load(tmp_path, text)
    if robot is None:
        return
    assert np.all(np.isfinite(robot.model.inertias[1].inertia))
    try:
        res = ptpin.Simulator(robot, dt=1e-3).run(None, None, duration)
    except ptpin.PtpinError:
        return
    _assert_finite(res)


@SETTINGS
@given(
    text=chain(),
    controller=st.sampled_from(ptpin.tracking.CONTROLLERS),
    dt=st.one_of(st.floats(2e-4, 5e-3), nasty),
)
def test_random_chains_track_or_refuse_never_a_nan_torque(tmp_path, text, controller, dt):
    robot = _load(tmp_path, text)
    if robot is None:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            run = ptpin.run_tracking(robot, controller=controller, duration=0.05, dt=dt)
        except ptpin.PtpinError:
            return
    _assert_finite(run.result)


gain = st.one_of(st.floats(1e-3, 1e3), nasty, st.just("x"), st.just(None))


@SETTINGS
@given(
    overrides=st.dictionaries(
        st.sampled_from(["eta_T", "eta0", "L2", "k_alpha", "c_alpha", "k_u", "c_u", "T", "m"]),
        gain,
        max_size=3,
    ),
    dt=st.one_of(st.floats(1e-4, 1e-2), nasty),
)
def test_random_parameters_build_a_controller_or_raise_a_ptpin_error(planar, overrides, dt):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
        try:
            params = ptpin.tracking_params(planar, dt=dt, **overrides, variant="paper")
            ctrl = ptpin.PrescribedTimeController(planar, params, dt=dt)
        except ptpin.PtpinError:
            return
    q0 = ptpin.start_configuration(planar)
    ctrl.reset(0.0, q0, np.zeros(2), ref=ptpin.default_reference(planar)(0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = ptpin.Simulator(planar, dt=ctrl.dt).run(ctrl, None, 5 * ctrl.dt, q0=q0)
        except ptpin.PtpinError:
            return
    _assert_finite(res)


cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "t", "j0", "x", "1e999", " 2 ", "nan"]),
)


@SETTINGS
@pytest.mark.filterwarnings("ignore::ptpin.PositionalColumnsWarning")  # headers like "x"
@given(rows=st.lists(st.lists(cell, min_size=1, max_size=4), min_size=0, max_size=5))
def test_random_csv_files_give_a_finite_spline_or_a_ptpin_error(tmp_path, rows):
    path = tmp_path / "ref.csv"
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")
    try:
        sp = from_csv(path, joint_names=("j0", "j1"))
    except ptpin.PtpinError:
        return
    for t in (sp.times[0] - 1, float(np.mean(sp.times)), sp.times[-1] + 1):
        s = sp(t)
        assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.v)) and np.all(np.isfinite(s.a))


spec = st.one_of(
    st.text(max_size=12),
    st.builds(
        lambda k, a, b: f"{k}:{a}:{b}",
        st.sampled_from(["sine", "step", "minjerk", "paper", "none", "default"]),
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("q")),
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("")),
    ),
)


@SETTINGS
@given(text=spec)
def test_random_disturbance_and_trajectory_texts(planar, text):
    from ptpin.tracking import parse_disturbance, parse_trajectory

    try:
        d = parse_disturbance(text, planar)
    except ptpin.PtpinError:
        pass
    else:
        if d is not None:
            assert np.all(np.isfinite(d(0.5, planar.q0, np.zeros(2))))
    try:
        ref = parse_trajectory(text, planar)
    except ptpin.PtpinError:
        return
    s = ref(0.5)
    assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.v)) and np.all(np.isfinite(s.a))


@pytest.fixture(scope="module")
def planar():
    return ptpin.load_robot("planar_2dof")
