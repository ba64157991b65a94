"""Controllers as compositions of parts (issue 21): ``ptc`` and ``ptc-paper`` as
composed reproduce the runs of the fused class they replaced.

``tests/data/composition_runs.npz`` holds runs made by the code before the
parts were split out (``python tests/test_composition.py`` with the old sources
first on the path writes it); the composed controllers must give the same
torques, states and internals to 1e-9.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ptpin
from ptpin.plant import SinusoidalDisturbance
from ptpin.registry import spec
from ptpin.tracking import (
    default_initial_error,
    default_reference,
    initial_configuration,
    make_controller,
    start_configuration,
)

DATA = Path(__file__).parent / "data" / "composition_runs.npz"
FIELDS = ("q", "v", "tau_cmd")
INTERNALS = ("e1", "eta", "z3", "u", "u_applied", "xi1", "eta_relaxation")
DURATION = 1.3  # past T = 1: the loop after the arrival too
EVERY = 10  # every 10th sample is stored (the file stays small)

# (name, robot, controller, payload [kg], disturbance amplitude [N·m] or 0)
CASES = (
    ("ptc-panda-sine", "panda", "ptc", 0.0, 2.0),
    ("ptc-ur5-payload", "ur5", "ptc", 2.0, 0.0),
    ("ptc-xarm7-friction", "xarm7", "ptc", 0.0, 1.0),
    ("ptc-kinova-continuous", "kinova", "ptc", 0.5, 0.0),
    ("ptc-so101-payload", "so101", "ptc", 0.3, 0.0),
    ("paper-panda-sine", "panda", "ptc-paper", 0.0, 2.0),
    ("paper-ur5", "ur5", "ptc-paper", 0.0, 0.0),
)


def _run(case: tuple) -> ptpin.SimulationResult:
    _, robot_name, controller, payload, amp = case
    robot = ptpin.load_robot(robot_name)
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    ctrl = make_controller(controller, robot, dt=1e-3)
    e0 = default_initial_error(robot)
    q0 = initial_configuration(robot, q_ref0, e0 if controller == "ptc" else 0.2 * e0)
    plant = ptpin.with_payload(robot, payload) if payload else robot
    dist = SinusoidalDisturbance(np.full(robot.nv, amp), 3.0, 0.3) if amp else None
    sim = ptpin.Simulator(plant, dt=1e-3, backend="python")
    return sim.run(ctrl, ref, DURATION, q0=q0, disturbance=dist)


def _store() -> None:
    arrays = {}
    for case in CASES:
        res = _run(case)
        arrays.update({f"{case[0]}__{f}": getattr(res, f)[::EVERY] for f in FIELDS})
        arrays.update({f"{case[0]}__internal__{k}": res.internals[k][::EVERY] for k in INTERNALS})
    np.savez_compressed(DATA, **arrays)


@pytest.fixture(scope="module")
def stored():
    with np.load(DATA) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_the_composed_controller_reproduces_the_fused_one(case, stored):
    res = _run(case)
    name = case[0]
    for f in FIELDS:
        want = stored[f"{name}__{f}"]
        np.testing.assert_allclose(getattr(res, f)[::EVERY], want, rtol=1e-9, atol=1e-9, err_msg=f)
    for k in INTERNALS:
        want = stored[f"{name}__internal__{k}"]
        np.testing.assert_allclose(res.internals[k][::EVERY], want, rtol=1e-9, atol=1e-9, err_msg=k)


if __name__ == "__main__":
    _store()


# ---- the parts --------------------------------------------------------------


def test_the_arrival_offset_starts_at_the_start_error_and_ends_at_T():
    from ptpin.shaping import ArrivalParams, ArrivalShaping, NoShaping

    s = ArrivalShaping(ArrivalParams(T=2.0))
    e0, de0 = np.array([0.1, -0.3]), np.array([0.5, 0.0])
    s.reset(e0, de0)
    d, dv, da = s.offset(0.0)
    np.testing.assert_allclose(d, e0)
    np.testing.assert_allclose(dv, de0)
    np.testing.assert_allclose(da, 0.0, atol=1e-15)
    d, dv, _ = s.offset(1.0)  # s = 1/2: beta = 1/2, gamma(1/2) = 1/2 - 6/8 + 8/16 - 3/32
    np.testing.assert_allclose(d, 0.5 * e0 + de0 * 2.0 * (0.5 - 0.75 + 0.5 - 3 / 32))
    assert not np.any(s.offset(2.0)[0]) and not np.any(NoShaping((2,)).offset(0.3)[2])


def test_the_governor_cuts_the_asked_acceleration_to_a_first_order_lag():
    from ptpin.governor import GovernorParams, LimitGovernor

    gov = LimitGovernor(
        GovernorParams(velocity_share=0.5), (2,), bandwidth=np.array([10.0, 10.0]),
        eta_T=np.array([0.01, 0.01]), position_limits=(np.full(2, -1.0), np.full(2, 1.0)),
        velocity_limit=np.array([2.0, 2.0]),
    )  # fmt: skip
    u = gov.govern(np.array([0.9, 0.0]), np.array([50.0, 3.0]), np.array([1.0, 1.0]))
    # v_bar = 1: joint 0 may ask 10 (1 - 0.9) = 1 of the plant, u + z3 = 1; joint 1 passes
    np.testing.assert_allclose(u, [0.0, 3.0], atol=1e-12)
    gov.relax(np.array([0.02, 0.001]), np.array([0.0, 0.995]))  # hold at 0.005, band 0.99
    np.testing.assert_allclose(gov.z, [0.015, -0.005])


def test_the_pd_law_is_computed_torques():
    from ptpin.feedback import PDLaw

    law = PDLaw(kp=np.array([400.0]), kd=np.array([40.0]), eta_T=np.array([0.01]))
    e1, off, v, v_r, a_r, z3 = (np.array([x]) for x in (0.03, 0.01, 0.2, 0.5, 1.0, 2.0))
    u = law.step(e1, off, v, v_r, a_r, z3)[3]
    np.testing.assert_allclose(u, 1.0 + 40.0 * (0.5 - 0.2) - 400.0 * 0.02 - 2.0)


def test_the_controllers_name_their_parts():
    robot = ptpin.load_robot("planar_2dof")
    assert make_controller("ptc", robot).params.parts == {
        "shaping": "arrival", "observer": "eso", "law": "barrier", "governor": "on"
    }  # fmt: skip
    assert make_controller("ptc-paper", robot).params.parts == {
        "shaping": "none", "observer": "pteso", "law": "barrier-paper", "governor": "off"
    }  # fmt: skip
    parts = make_controller("ptc", robot, law="pd", governor=False).params.parts
    assert parts["law"] == "pd" and parts["governor"] == "off"


def test_the_blend_runs_the_observer_asked_for_and_its_own_by_default():
    from ptpin.observer import LinearESOParams, PrescribedTimeESO, PTESOParams
    from ptpin.observer import pteso_from_bandwidth as pteso

    robot = ptpin.load_robot("planar_2dof")
    own = make_controller("ptc", robot, bandwidth=40.0)  # observer=None: the linear ESO
    assert own.params.observer is None
    assert own.observer_params == LinearESOParams(bandwidth=160.0, start_bandwidth=500.0)
    asked = make_controller("ptc", robot, bandwidth=40.0, observer=pteso(40.0, 4.0))
    assert asked.observer_params == pteso(40.0, 4.0) and asked.params.parts["observer"] == "pteso"
    lam = np.max(np.abs(np.roots([1.0, 6.0, 8.0, 2.0])))  # the cap: dt W lam = gain_step
    assert asked.t_F == asked.params.T and asked.w_max == pytest.approx(0.5 / (1e-3 * lam))
    q0, v0 = ptpin.start_configuration(robot), np.zeros(robot.nv)
    asked.reset(0.0, q0, v0)
    asked.step(0.0, q0, v0, default_reference(robot, q_start=q0)(0.0))
    assert isinstance(asked.observer, PrescribedTimeESO)
    from ptpin.registry import linearised_values  # k_o: the ratio the PTESO is matched to

    assert linearised_values(own)["k_o"] == 4.0
    slower = make_controller("ptc", robot, bandwidth=40.0, observer=pteso(40.0, 3.0))
    assert linearised_values(slower)["k_o"] == pytest.approx(3.0)
    paper = ptpin.PrescribedTimeParams()  # the paper variant's own: PTESOParams()
    assert paper.observer is None and paper.parts["observer"] == "pteso"
    assert ptpin.PrescribedTimeController(robot, paper).observer_params == PTESOParams()
    with pytest.raises(ptpin.ConfigurationError, match=r"observer must be PTESOParams, .* or None"):
        ptpin.PrescribedTimeParams(observer="eso")


def test_a_pteso_whose_linear_phase_the_step_cannot_resolve_is_refused_in_the_blend():
    from ptpin.observer import pteso_from_bandwidth

    robot = ptpin.load_robot("planar_2dof")
    obs = pteso_from_bandwidth(50.0, 4.0)  # after t_F: poles up to 3.34 x 200 = 669 rad/s
    lam = obs.w_after * np.max(np.abs(np.roots([1.0, 6.0, 8.0, 2.0])))
    assert lam == pytest.approx(669.0, rel=1e-3)
    with pytest.raises(ptpin.ConfigurationError, match=r"pole 669 rad/s\): need dt < 0.00299"):
        make_controller("ptc", robot, dt=4e-3, bandwidth=50.0, observer=obs)
    make_controller("ptc", robot, dt=2e-3, bandwidth=50.0, observer=obs)  # 1.34 < 2


def test_the_paper_law_composes_with_the_arrival_only():
    robot = ptpin.load_robot("planar_2dof")
    with pytest.raises(ptpin.ConfigurationError, match="paper variant composes only"):
        make_controller("ptc-paper", robot, governor=True)
    with pytest.raises(ptpin.UnknownNameError, match="feedback law"):
        make_controller("ptc", robot, law="sliding")


def test_the_compiled_law_runs_every_composition_the_controller_builds():
    from ptpin._fast.controller_layouts import pack_controller

    robot = ptpin.load_robot("planar_2dof")
    pack_controller(make_controller("ptc", robot))  # today's: compiled
    pack_controller(make_controller("ptc", robot, arrival=False, governor=False, law="pd"))
    # the paper's law with the arrival: its own kind (tests/test_fast_composition.py, parity)
    paper = pack_controller(make_controller("ptc-paper", robot, arrival=True))
    assert paper.name == "ptc" and paper.layout.unpack(paper.params, robot.nv)["arrival"] == 1.0
    with pytest.raises(ptpin.ConfigurationError, match=r"saturation='closest'"):
        pack_controller(make_controller("ptc-paper", robot, arrival=True, saturation="closest"))
    # a baseline with the arrival is the compiled composition (tests/test_fast_composition.py)
    assert pack_controller(ptpin.with_arrival(make_controller("computed-torque", robot))).name == (
        "composed"
    )


# ---- any controller with the arrival and the governor -------------------------


class _UserPD:
    """A user's computed-torque PD (docs/howto/controller.md), no robot attribute."""

    def __init__(self, robot, omega=20.0):
        import pinocchio as pin

        self._pin, self._robot = pin, robot
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.kp, self.kd = omega**2, 2.0 * omega

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        e = -self._robot.joint_error(q, ref.q)
        a = ref.a + self.kd * (ref.v - v) + self.kp * e
        return self._pin.rnea(self.model, self.data, q, v, a)


def _user_runs(controller_of, T=1.0, error=0.1):
    robot = ptpin.load_robot("ur5")
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    q0 = initial_configuration(robot, q_ref0, error)
    sim = ptpin.Simulator(robot, dt=1e-3, backend="python")
    return robot, [sim.run(c, ref, T + 0.3, q0=q0) for c in controller_of(robot)]


def test_a_users_controller_with_the_arrival_starts_gently_and_arrives_by_T():
    _, (plain, arriving) = _user_runs(lambda r: (_UserPD(r), ptpin.with_arrival(_UserPD(r), 1.0)))
    t = plain.t
    start = t < 0.1

    def jump(res):
        return np.max(np.abs(res.tau_cmd[start] - res.tau_cmd[0]))

    assert jump(arriving) < jump(plain) / 20  # the step of e0 is no longer the gains' to take
    e0 = plain.error[0]
    mid = np.searchsorted(t, 0.5)  # the blend's midpoint: beta(1/2) = 1/2 (de0 = 0)
    np.testing.assert_allclose(arriving.error[mid], 0.5 * e0, atol=0.02 * np.max(np.abs(e0)))
    assert np.max(np.abs(arriving.error[t >= 1.0])) < 1e-3  # arrived by T
    assert np.max(np.abs(arriving.internals["reference_offset"][t >= 1.0])) == 0.0


def test_with_arrival_needs_the_robot_for_continuous_joints():
    robot = ptpin.load_robot("kinova")
    ref = default_reference(robot)
    wrapped = ptpin.with_arrival(_UserPD(robot), 1.0)
    with pytest.raises(ptpin.ConfigurationError, match="pass robot= for continuous joints"):
        ptpin.Simulator(robot, dt=1e-3, backend="python").run(wrapped, ref, 0.01)
    with pytest.raises(ptpin.ConfigurationError, match="needs the controller's robot model"):
        ptpin.with_governor(_UserPD(robot))


def test_the_governor_holds_the_error_to_the_reference_it_hands_on():
    _, (run,) = _user_runs(lambda r: (ptpin.with_governor(_UserPD(r), robot=r, eta_T=0.02),))
    w = run.error - run.internals["reference_offset"]  # x - x_r
    assert np.max(np.abs(w[0])) == pytest.approx(0.01)  # barrier_hold x eta_T
    zeta = run.internals["eta_relaxation"]
    assert np.all(zeta[0] > 0.08) and np.max(zeta[-1]) < 0.1 * np.max(zeta[0])  # and returns


def test_computed_torque_with_eso_and_the_arrival_ties_ptc():
    from ptpin.plant import SinusoidalDisturbance as Sine

    robot = ptpin.load_robot("panda")
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    q0 = initial_configuration(robot, q_ref0, default_initial_error(robot))
    sim = ptpin.Simulator(robot, dt=1e-3, backend="python")
    rms = []
    for law in ("barrier", "pd"):
        res = sim.run(make_controller("ptc", robot, law=law), ref, 2.0, q0=q0,
                      disturbance=Sine(np.full(7, 1.0), 3.0, 0.3))  # fmt: skip
        rms.append(np.sqrt(np.mean(res.error[res.t >= 1.0] ** 2)))
    # measured 1.0107 here (0.02-0.45 % over 3 seeds x Panda/UR5 with other disturbances): the
    # barrier law adds ~1 % at most to what computed torque + ESO on the blend gives
    assert rms[1] / rms[0] == pytest.approx(1.0, abs=0.02)


# ---- the command line and the comparison -------------------------------------


def _track(tmp_path, name, *extra):
    import json

    from ptpin.cli import main

    out = tmp_path / name
    argv = ["track", "--robot", "planar_2dof", "--duration", "1.2", "--quiet", "--out", str(out)]
    code = main([*argv, *extra])
    return code, (json.loads((out / "metrics.json").read_text()) if code in (0, 3) else None)


def test_track_gives_a_baseline_the_arrival(tmp_path):
    _, plain = _track(tmp_path, "off", "--controller", "pd-gravity")
    code, arriving = _track(tmp_path, "on", "--controller", "pd-gravity", "--arrival", "on")
    assert code in (0, 3)
    peak = "max_abs_feedback_torque"
    assert max(arriving[peak]) < 0.5 * max(plain[peak])  # the start step is the blend's now


def test_track_refuses_the_paper_law_with_the_governor(tmp_path, capsys):
    code, _ = _track(tmp_path, "x", "--controller", "ptc-paper", "--governor", "on")
    assert code == 2
    assert "paper variant composes only with the arrival" in capsys.readouterr().err


def test_compare_gives_every_controller_the_same_reference():
    from ptpin.comparison import CompareParams, compare

    robot = ptpin.load_robot("planar_2dof")
    peaks = []
    for arrival in (None, True):
        params = CompareParams(
            controllers=("computed-torque-eso",), scenarios=("nominal",), seeds=1,
            match="none", duration=1.2, workers=1, arrival=arrival,
        )  # fmt: skip
        (row,) = compare(robot, params).rows
        peaks.append(row["max_abs_tau_median"])
    assert peaks[1] < peaks[0]


# ---- observers tuned from a bandwidth -------------------------------------------


def _observer_matrix(obs, t):
    """The linear observer's error dynamics z' = A z read off its update (x1 = 0, u = 0)."""
    A = np.zeros((3, 3))
    for k in range(3):
        z = np.zeros(3)
        z[k] = 1.0
        obs.reset([z[0]], [z[1]], [z[2]])
        obs.update(t, np.array([-z[0]]), np.zeros(1), 1e-6)
        A[:, k] = (np.array([obs.z1[0], obs.z2[0], obs.z3[0]]) - z) / 1e-6
    return A


def test_the_observers_tuned_from_a_bandwidth_put_their_poles_at_k_o_omega():
    from ptpin.observer import (
        LinearESO,
        PrescribedTimeESO,
        eso_from_bandwidth,
        pteso_from_bandwidth,
    )

    w_o = 4.0 * 50.0
    eso = LinearESO(eso_from_bandwidth(50.0, 4.0), 1)
    np.testing.assert_allclose(np.poly(_observer_matrix(eso, 0.0)), np.poly([-w_o] * 3), rtol=1e-5)
    params = pteso_from_bandwidth(50.0, 4.0)
    pteso = PrescribedTimeESO(params, 1, t_F=1.0, w_max=100.0)
    char = np.poly(_observer_matrix(pteso, 2.0))  # after t_F: the linear phase at w_after
    assert char[3] == pytest.approx(w_o**3, rel=1e-5)  # the product of its poles, as the ESO's
    W = params.w_after
    np.testing.assert_allclose(char, [1.0, 6.0 * W, 8.0 * W**2, 2.0 * W**3], rtol=1e-5)


def _joint_observer_matrix(obs, t, j=0):
    """A built controller's observer (one state per joint): joint j's error dynamics
    z' = A z read off one update at t (x1 = 0, u = 0), as :func:`_observer_matrix`."""
    n = obs.z1.shape[-1]
    A = np.zeros((3, 3))
    for k in range(3):
        z = np.zeros((3, n))
        z[k, j] = 1.0
        obs.reset(z[0], z[1], z[2])
        obs.update(t, -z[0], np.zeros(n), 1e-6)
        A[:, k] = (np.array([obs.z1[j], obs.z2[j], obs.z3[j]]) - z[:, j]) / 1e-6
    return A


def _started(ctrl, robot):
    q0 = start_configuration(robot)
    ctrl.reset(0.0, q0, np.zeros(robot.nv), default_reference(robot, q_start=q0)(0.0))
    return ctrl


def test_ptc_paper_tuned_to_a_bandwidth_has_its_pteso_poles_at_k_o_omega_after_T():
    """Issue 22, point 3: the tuned ptc-paper's PTESO after t_F has the product of its poles
    (k_o omega)^3, the linear ESO's, read off the running observer; ptc-paper-section4 keeps
    W = W_max / 4 there; before t_F, and in the feedback law, the two are the same."""
    from ptpin.matching import tune

    robot = ptpin.load_robot("planar_2dof")
    omega, k_o = 30.0, 3.0
    fair, v = tune("ptc-paper", robot, omega, k_o=k_o)
    sec4, v4 = tune("ptc-paper-section4", robot, omega, k_o=k_o)
    for c in (fair, sec4):
        _started(c, robot)
    after = fair.t_F + 0.5
    assert after == sec4.t_F + 0.5
    for j in range(robot.nv):
        char = np.poly(_joint_observer_matrix(fair.observer, after, j))
        assert char[3] == pytest.approx((k_o * omega) ** 3, rel=1e-5)
        assert np.all(np.roots(char).real < 0)
    W4 = sec4.w_max / 4.0
    char4 = np.poly(_joint_observer_matrix(sec4.observer, after))
    np.testing.assert_allclose(char4, [1.0, 6.0 * W4, 8.0 * W4**2, 2.0 * W4**3], rtol=1e-5)
    assert char4[3] < 0.5 * char[3]  # the Section-4 observer is the slower one here
    assert v["k_o"] == pytest.approx(k_o)  # what compare reports, read back
    assert v4["k_o"] == pytest.approx(W4 * 2.0 ** (1 / 3) / omega)
    np.testing.assert_allclose(  # before t_F: the same W(t)
        _joint_observer_matrix(fair.observer, 0.4), _joint_observer_matrix(sec4.observer, 0.4)
    )
    assert (v["kp"], v["kd"]) == (v4["kp"], v4["kd"])  # the same law after T


def test_the_two_paper_names_differ_in_the_observer_only_where_a_bandwidth_is_given():
    from ptpin.observer import PTESOParams, pteso_from_bandwidth

    robot = ptpin.load_robot("planar_2dof")
    fair = make_controller("ptc-paper", robot, bandwidth=25.0, observer_ratio=2.0)
    sec4 = make_controller("ptc-paper-section4", robot, bandwidth=25.0, observer_ratio=2.0)
    assert fair.observer_params == pteso_from_bandwidth(25.0, 2.0)
    assert sec4.observer_params == PTESOParams(after_t_F="linear")  # w_after: W_max / 4
    assert fair.observer_params != sec4.observer_params
    assert fair.params.with_(observer=sec4.observer_params) == sec4.params  # nothing else
    # no bandwidth: the paper's own gains, a loop too fast for a PTESO at k_o omega_n at
    # 1 ms; both keep the Section-4 observer (ptpin.controllers.ptc)
    own = make_controller("ptc-paper", robot)
    assert own.observer_params == make_controller("ptc-paper-section4", robot).observer_params
    given = PTESOParams(after_t_F="linear", w_after=40.0)  # a user's observer is kept
    assert (
        make_controller("ptc-paper", robot, bandwidth=25.0, observer=given).observer_params == given
    )
    assert spec("ptc-paper-section4").parts == spec("ptc-paper").parts


def test_the_paper_names_refuse_bad_input_by_name():
    from ptpin.matching import tune
    from ptpin.observer import pteso_from_bandwidth

    robot = ptpin.load_robot("planar_2dof")
    with pytest.raises(
        ptpin.ConfigurationError, match="controller 'ptc-paper-section4' is the paper's laws"
    ):
        make_controller("ptc-paper-section4", robot, variant="blend")
    with pytest.raises(
        ptpin.ConfigurationError, match=r"cannot resolve the PTESO after t_F \(w_after=476\.22"
    ):
        tune("ptc-paper", robot, 150.0)  # poles at 4 x 150 rad/s: 3.34 x 600 past 2 / dt
    with pytest.raises(ptpin.ConfigurationError, match=r"omega must be finite and > 0 \[rad/s\]"):
        pteso_from_bandwidth(-1.0)
    with pytest.raises(ptpin.ConfigurationError, match=r"k_o must be finite and > 0, got 0\.0"):
        pteso_from_bandwidth(50.0, 0.0)
    with pytest.raises(ptpin.UnknownNameError, match="unknown controller 'ptc-paper-s4'"):
        make_controller("ptc-paper-s4", robot)
    # a bad bandwidth is refused by its own name, not as the observer's omega
    with pytest.raises(ptpin.ConfigurationError, match=r"bandwidth must be finite and > 0"):
        make_controller("ptc-paper", robot, bandwidth=-5.0)
    with pytest.raises(ptpin.ConfigurationError, match=r"got \[30\.0, nan\] \(entry 1\)"):
        make_controller("ptc-paper", robot, bandwidth=(30.0, None))


def test_a_composition_without_observer_has_no_disturbance_estimate():
    from ptpin._fast.controller_layouts import pack_controller
    from ptpin.observer import NoObserverParams

    robot = ptpin.load_robot("planar_2dof")
    ctrl = make_controller("ptc", robot, law="pd", observer=NoObserverParams())
    assert ctrl.params.parts == {
        "shaping": "arrival", "observer": "none", "law": "pd", "governor": "on"
    }  # fmt: skip
    res = ptpin.Simulator(robot, dt=1e-3, backend="python").run(
        ctrl, default_reference(robot), 0.3, q0=initial_configuration(robot, robot.q0, 0.05)
    )
    assert not np.any(res.internals["z3"]) and np.all(np.isfinite(res.q))
    assert pack_controller(ctrl).name == "ptc"  # compiled too (tests/test_fast_controllers.py)


def _baseline_and_parts(name, robot):
    """A baseline's own class and the prescribed-time composition of the same parts, with the
    baseline's choices (dry friction at the measured v, smoothing 0.1)."""
    from ptpin.controllers import (
        ADRCFeedforwardController,
        ComputedTorqueController,
        ComputedTorqueESOController,
        ComputedTorqueESOParams,
        ComputedTorqueParams,
    )
    from ptpin.observer import NoObserverParams, eso_from_bandwidth

    common = dict(arrival=False, governor=False, bandwidth=20.0, damping=1.0,
                  friction_smoothing=0.1, friction_at_reference=False)  # fmt: skip
    if name == "computed-torque":
        baseline = ComputedTorqueController(robot, ComputedTorqueParams(bandwidth=20.0))
        parts = dict(observer=NoObserverParams(), saturation="clip")
    elif name == "adrc-ff":
        baseline = ADRCFeedforwardController(robot, ComputedTorqueESOParams(bandwidth=20.0))
        parts = dict(observer=eso_from_bandwidth(20.0, 4.0), saturation="scale-closest",
                     law="pd-observer")  # fmt: skip
    else:
        baseline = ComputedTorqueESOController(robot, ComputedTorqueESOParams(bandwidth=20.0))
        parts = dict(observer=eso_from_bandwidth(20.0, 4.0), saturation="scale-closest")
    return baseline, make_controller("ptc", robot, **{"law": "pd", **common, **parts})


@pytest.mark.parametrize("name", ["computed-torque", "computed-torque-eso", "adrc-ff"])
@pytest.mark.parametrize("robot_name", ["panda", "xarm7", "planar_2dof"])
def test_the_model_based_baselines_are_compositions_of_the_parts(name, robot_name):
    """computed-torque = (none, no observer, PD, off), computed-torque-eso = (none, ESO at
    k_o omega, PD, off): the same torques as their own classes to 1e-9 (xarm7, planar_2dof
    with Coulomb friction). The ESO laws fit their torques as EffortLimiter.fit("scale")
    does, which is saturation "scale-closest": adrc-ff on xarm7 meets states where no scale
    fits (the bias alone outside the limits), from step 184 on, and there takes the closest
    torque, whose acceleration is no multiple s u of the law's."""
    from ptpin.plant import SinusoidalDisturbance as Sine

    robot = ptpin.load_robot(robot_name)
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    q0 = initial_configuration(robot, q_ref0, 0.05)
    sim = ptpin.Simulator(robot, dt=1e-3, backend="python")
    dist = Sine(np.full(robot.nv, 1.0), 3.0, 0.3)
    baseline, composed = _baseline_and_parts(name, robot)
    assert composed.params.parts == spec(name).parts
    a = sim.run(baseline, ref, 0.6, q0=q0, disturbance=dist)
    b = sim.run(composed, ref, 0.6, q0=q0, disturbance=dist)
    np.testing.assert_allclose(b.tau_cmd, a.tau_cmd, rtol=1e-9, atol=1e-9)
    if "z3" in a.internals:
        np.testing.assert_allclose(b.internals["z3"], a.internals["z3"], rtol=1e-9, atol=1e-9)
    if (name, robot_name) == ("adrc-ff", "xarm7"):
        u, ua = b.internals["u"], b.internals["u_applied"]
        s = np.sum(u * ua, axis=1) / np.sum(u * u, axis=1)
        off = np.linalg.norm(ua - s[:, None] * u, axis=1) > 1e-6 * np.linalg.norm(u, axis=1)
        assert off.sum() > 80 and np.argmax(off) == 184


def test_scale_closest_takes_the_closest_torque_where_the_bias_alone_is_outside_the_limits():
    """Gravity compensation, joint 0 limited to half its gravity torque: no s >= 0 fits.
    "scale-closest" gives the bounded least squares argmin ||M^-1 (tau - G) - u|| (checked
    by scipy's trust-region solver, not the BVLS the limiter uses) and its acceleration;
    "scale" (ptc-paper's default) keeps the torque clipped joint by joint."""
    import pinocchio as pin
    from scipy.optimize import lsq_linear

    from ptpin.model_error import with_effort_limits

    base = ptpin.load_robot("planar_2dof")
    q_ref0 = start_configuration(base)
    s0 = default_reference(base, q_start=q_ref0)(0.0)
    q0, v0 = initial_configuration(base, q_ref0, 0.05), np.zeros(2)
    m = base.model
    d = m.createData()
    G = pin.rnea(m, d, q0, v0, v0)
    robot = with_effort_limits(base, [0.5 * abs(G[0]), 2.0 * abs(G[1])])
    lim = robot.effort_limit
    assert abs(G[0]) > lim[0]  # the bias alone is outside
    M = pin.crba(m, d, q0)
    Minv = np.linalg.inv(np.triu(M) + np.triu(M, 1).T)
    out = {}
    for sat in ("scale-closest", "scale"):
        p = ptpin.PrescribedTimeParams(variant="blend", law="pd", arrival=False, governor=False,
                                       compensation="gravity", saturation=sat, bandwidth=10.0)  # fmt: skip
        c = ptpin.PrescribedTimeController(robot, p)
        c.reset(0.0, q0, v0, ref=s0)
        out[sat] = (c.step(0.0, q0, v0, s0), c.report())
    tau, rep = out["scale-closest"]
    u = rep["u"]
    want = lsq_linear(Minv, u + Minv @ G, bounds=(-lim, lim), method="trf", tol=1e-14).x
    np.testing.assert_allclose(tau, want, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(rep["u_applied"], Minv @ (tau - G), rtol=1e-12)
    clipped = np.clip(G + np.linalg.solve(Minv, u), -lim, lim)
    np.testing.assert_allclose(out["scale"][0], clipped, rtol=1e-12)
    assert np.max(np.abs(tau - clipped)) > 0.5  # N·m: the two fallbacks differ here
    miss = lambda t: np.linalg.norm(Minv @ (t - G) - u)  # noqa: E731
    assert miss(tau) < 0.5 * miss(clipped)


def test_saturation_names_and_scale_closest_batches_are_refused_by_name():
    with pytest.raises(
        ptpin.UnknownNameError,
        match=r"unknown saturation 'scale_closest'; valid: closest, scale, clip, scale-closest",
    ):
        ptpin.PrescribedTimeParams(saturation="scale_closest")
    robot = ptpin.load_robot("planar_2dof")
    p = ptpin.PrescribedTimeParams(saturation="scale-closest")
    with pytest.raises(ptpin.ConfigurationError, match='"scale-closest" works on one state'):
        ptpin.PrescribedTimeController(robot, p, batch=2)


def test_without_the_hold_the_governor_relaxes_only_on_what_the_limits_cut():
    """barrier_hold = inf: the same start as the hold test above leaves x - x_r where the
    error is (0.1 rad, past 0.5 eta_T), and zeta stays 0 (nothing was cut)."""
    from ptpin.governor import GovernorParams

    params = GovernorParams(barrier_hold=math.inf)
    _, (run,) = _user_runs(
        lambda r: (ptpin.with_governor(_UserPD(r), robot=r, eta_T=0.02, params=params),)
    )
    w = run.error - run.internals["reference_offset"]
    assert np.max(np.abs(w[0])) == pytest.approx(0.1)
    assert np.max(np.abs(run.internals["eta_relaxation"])) == 0.0


def test_ptc_without_the_hold_runs_compiled_as_in_python_and_its_barrier_meets_the_error():
    """ptc on the 2-DOF arm with a bound the disturbance breaks (eta_T = 0.2 mrad): with
    the hold (0.5) the relaxation takes up the excess; without it (inf) it stays 0 (to rounding) and
    the barrier law alone faces the error; compiled = Python to 1e-9 both ways."""
    robot = ptpin.load_robot("planar_2dof")
    ref = default_reference(robot, q_start=start_configuration(robot))
    dist = SinusoidalDisturbance(amplitude=[3.0, 1.5], frequency=[0.5, 0.5], offset=[1.0, 0.5])
    relax = {}
    for hold in (0.5, math.inf):
        runs = []
        for backend in ("compiled", "python"):
            c = make_controller("ptc", robot, dt=1e-3, eta_T=2e-4, barrier_hold=hold)
            sim = ptpin.Simulator(robot, dt=1e-3, backend=backend)
            runs.append(sim.run(c, ref, 1.5, disturbance=dist))
        np.testing.assert_allclose(runs[0].tau_cmd, runs[1].tau_cmd, rtol=0, atol=1e-9)
        relax[hold] = np.max(np.abs(runs[0].internals["eta_relaxation"]))
    assert relax[0.5] > 1e-3 and relax[math.inf] < 1e-15  # rounding of u_applied - u


def test_ptc_return_ratio_sets_the_relaxations_return_compiled_as_in_python():
    """Effort limits a little above gravity and a 0.3 rad start error to make up in T = 0.15 s:
    the limits cut and zeta relaxes. Its return pace omega_r = return_ratio x bandwidth is
    the parameter's (1.0 against the default 0.2) in both loops: compiled = Python to 1e-9,
    and the relaxation differs from the default's by tenths of a radian."""
    from ptpin._fast.controller_layouts import pack_controller
    from ptpin.model_error import gravity_effort_limits, with_effort_limits

    base = ptpin.load_robot("planar_2dof")
    qs = start_configuration(base)
    ref = default_reference(base, q_start=qs)
    robot = with_effort_limits(base, gravity_effort_limits(base, ref, 0.5, 0.2))
    q0 = initial_configuration(robot, qs, 0.3)
    relax = {}
    for ratio in (0.2, 1.0):
        runs = []
        for backend in ("compiled", "python"):
            c = make_controller("ptc", robot, dt=1e-3, T=0.15, return_ratio=ratio)
            assert c.params.return_ratio == ratio
            runs.append(ptpin.Simulator(robot, dt=1e-3, backend=backend).run(c, ref, 0.6, q0=q0))
        np.testing.assert_allclose(runs[0].tau_cmd, runs[1].tau_cmd, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            runs[0].internals["eta_relaxation"], runs[1].internals["eta_relaxation"], atol=1e-9
        )
        assert runs[0].saturated.any()
        relax[ratio] = runs[0].internals["eta_relaxation"]
        packed = pack_controller(c)
        assert packed.layout.unpack(packed.params, robot.nv)["return_ratio"] == ratio
    assert min(np.max(relax[0.2]), np.max(relax[1.0])) > 0.1
    assert np.max(np.abs(relax[1.0] - relax[0.2])) > 0.1


def test_return_ratio_outside_its_range_is_refused_by_name():
    with pytest.raises(ptpin.ConfigurationError, match=r"return_ratio must be finite and > 0"):
        ptpin.PrescribedTimeParams(return_ratio=0.0)


@pytest.mark.parametrize("bad", [0.0, 1.0, -math.inf, math.nan, "half"])
def test_barrier_hold_outside_its_range_is_refused_by_name(bad):
    from ptpin.governor import GovernorParams

    with pytest.raises(ptpin.ConfigurationError, match=r"barrier_hold must be in \(0, 1\).*or inf"):
        GovernorParams(barrier_hold=bad)
    with pytest.raises(ptpin.ConfigurationError, match=r"barrier_hold must be in \(0, 1\).*or inf"):
        ptpin.PrescribedTimeParams(barrier_hold=bad)
