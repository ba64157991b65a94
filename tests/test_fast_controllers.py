"""Every compiled controller equals its Python twin step by step.

Each Python controller and its compiled twin (``ptpin_controller_run``) are fed
the same sequence of random, reproducible states around a reference (not a
closed loop: each step's state is drawn afresh, so the observers and filters see
arbitrary inputs), and must give the same torque and internals to ~1e-9
relative. The sequences include states beyond the barriers and beyond the
effort limits, continuous joints, and joints with different parameters.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin._fast import controller_layouts as cl
from ptpin.controllers import PDGravityController, PDGravityParams
from ptpin.errors import ConfigurationError
from ptpin.observer import LinearESOParams, NoObserverParams, PTESOParams, pteso_from_bandwidth
from ptpin.registry import spec

pytestmark = pytest.mark.skipif(
    not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"
)


@pytest.fixture(scope="module", autouse=True)
def kernel():
    fast.build(verbose=True)


def _states(robot, ref, times, rng, *, spread=0.02, vspread=0.05, wild=()):
    """Configurations and velocities near the reference at ``times``; at the indices
    ``wild`` far from it (barrier clips, effort limits)."""
    samples = [ref(t) for t in times]
    qd = np.array([s.q for s in samples])
    vd = np.array([s.v for s in samples])
    ad = np.array([s.a for s in samples])
    theta = qd + spread * rng.standard_normal(qd.shape)
    v = vd + vspread * rng.standard_normal(vd.shape)
    for k in wild:
        theta[k] = qd[k] + rng.uniform(-1.5, 1.5, robot.nv)
        v[k] = vd[k] + rng.uniform(-8.0, 8.0, robot.nv)
    theta[0], v[0] = qd[0] + 0.5 * spread, vd[0]  # a feasible start
    q = np.array([robot.configuration(th) for th in theta])
    return q, v, qd, vd, ad, samples


def _python(controller, times, q, v, samples, names):
    controller.reset(times[0], q[0], v[0], ref=samples[0])
    taus, ints = [], {k: [] for k in names}
    for k, t in enumerate(times):
        taus.append(np.array(controller.step(t, q[k], v[k], samples[k]), dtype=float))
        rep = controller.report() if names else {}
        for name in names:
            ints[name].append(np.broadcast_to(np.asarray(rep[name], dtype=float), taus[-1].shape))
    return np.array(taus), {k: np.array(x) for k, x in ints.items()}


def _close(a, b, what, rtol=1e-9):
    scale = max(float(np.max(np.abs(b))), 1.0)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale, err_msg=what)


def _compare(make, robot, ref, *, n_steps=600, t0=0.0, seed=0, dt=1e-3, wild=(), rtol=1e-9):
    rng = np.random.default_rng(seed)
    times = t0 + dt * np.arange(n_steps)
    q, v, qd, vd, ad, samples = _states(robot, ref, times, rng, wild=wild)
    tau_c, ints_c = cl.run_steps(make(), times, q, v, qd, vd, ad)
    tau_p, ints_p = _python(make(), times, q, v, samples, tuple(ints_c))
    _close(tau_c, tau_p, "tau", rtol)
    for name in ints_c:
        _close(ints_c[name], ints_p[name], name, rtol)
    return tau_p, ints_p


def _ref(robot, amp=0.3, freq=0.5):
    q0 = ptpin.start_configuration(robot)
    theta0 = robot.joint_positions(q0)
    return ptpin.Sinusoid(amplitude=np.full(robot.nv, amp), frequency=freq, offset=theta0)


# ---------------------------------------------------------------- pd-gravity
@pytest.mark.parametrize("name", ["panda", "double_pendulum_continuous"])
def test_pd_gravity_equals_python(name):
    robot = ptpin.load_robot(name)
    ref = _ref(robot)
    tau, _ = _compare(lambda: PDGravityController(robot), robot, ref, wild=range(50, 400, 7))
    if np.isfinite(robot.effort_limit).all():
        assert np.any(np.abs(tau) >= robot.effort_limit * (1 - 1e-12)), "no state hit the limits"


def test_pd_gravity_with_explicit_per_joint_gains_equals_python():
    robot = ptpin.load_robot("panda")
    kp = np.linspace(50.0, 400.0, robot.nv)
    params = PDGravityParams(kp=kp, kd=0.1 * kp, bandwidth=7.0)
    _compare(lambda: PDGravityController(robot, params), robot, _ref(robot), n_steps=100)


# ---------------------------------------------------------------- ptc (paper variant)
def _ptc(robot, **overrides):
    params = ptpin.tracking_params(robot, **{"variant": "paper", "T": 0.4, **overrides})
    return lambda: ptpin.PrescribedTimeController(robot, params)


@pytest.mark.parametrize(
    ("compensation", "saturation"), [("full", "scale"), ("none", "scale"), ("gravity", "clip")]
)
def test_ptc_equals_python_on_panda(compensation, saturation):
    robot = ptpin.load_robot("panda")
    make = _ptc(robot, compensation=compensation, saturation=saturation)
    _, ints = _compare(make, robot, _ref(robot), wild=range(60, 600, 11))
    assert ints["xi1_clipped"].any() and ints["xi2_clipped"].any()
    assert np.any(ints["u_applied"] != ints["u"]), "no step was effort-limited"
    assert ints["P"][0, 0] == 1.0 and ints["P"][-1, 0] == 0.0  # t_F passed


def test_ptc_equals_python_with_dry_friction_and_per_joint_gains():
    robot = ptpin.load_robot("xarm7")
    n = robot.nv
    k_u = np.linspace(1.0, 3.0, n)
    make = _ptc(robot, k_u=k_u, c_u=np.linspace(2.0, 3.0, n), r1=np.linspace(30.0, 60.0, n))
    assert make().friction.has_coulomb
    _compare(make, robot, _ref(robot), t0=0.25, wild=range(30, 600, 13))


def test_ptc_equals_python_on_a_continuous_joint_robot():
    robot = ptpin.load_robot("double_pendulum_continuous")
    ref = ptpin.Sinusoid(amplitude=np.full(robot.nv, 2.0), frequency=0.8, offset=3.0)
    _compare(_ptc(robot), robot, ref, wild=range(40, 600, 9))


@pytest.mark.parametrize(
    "observer",
    [PTESOParams(G1=6, G2=8, G3=2, K=4, k3=5), LinearESOParams(bandwidth=80.0)],
    ids=["pteso-sign", "linear-eso"],
)
def test_ptc_papers_case_equals_python(observer):
    rod = ptpin.load_robot("single_link")
    params = ptpin.PrescribedTimeParams.paper(T=0.15, observer=observer)
    ref = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)
    make = lambda: ptpin.PrescribedTimeController(rod, params)  # noqa: E731
    _compare(make, rod, ref, n_steps=300, wild=range(100, 300, 17))


def test_ptc_auto_eta0_raises_the_bound_as_python():
    robot = ptpin.load_robot("panda")
    make = _ptc(robot, eta0=0.06, eta_T=0.05, T=1.0)
    ref = _ref(robot)
    rng = np.random.default_rng(3)
    times = 1e-3 * np.arange(50)
    q, v, qd, vd, ad, samples = _states(robot, ref, times, rng)
    q[0] = robot.configuration(qd[0] + 0.1)  # |e1(0)| = 0.1 > eta0
    tau_c, ints_c = cl.run_steps(make(), times, q, v, qd, vd, ad)
    tau_p, ints_p = _python(make(), times, q, v, samples, ("eta",))
    assert ints_c["eta"][0, 0] > 0.1  # raised to eta0_margin |e1(0)|
    _close(tau_c, tau_p, "tau")
    _close(ints_c["eta"], ints_p["eta"], "eta")


def test_ptc_paper_with_the_arrival_equals_python():
    """The paper's laws on x - x_r, x_r = x_d + delta (the arrival from the first state),
    through the barrier clips and the effort limits, past T; the bound reported on the
    error to x_d, eta + |delta|."""
    robot = ptpin.load_robot("panda")
    make = _ptc(robot, arrival=True)
    assert make().params.parts["shaping"] == "arrival"
    _, ints = _compare(make, robot, _ref(robot), wild=range(60, 600, 11))
    assert ints["xi1_clipped"].any() and ints["xi2_clipped"].any()
    assert np.max(np.abs(ints["xi1"][0])) < 1e-12 < np.min(np.abs(ints["e1"][0]))


# ---------------------------------------------------------------- ptc (blend variant)
@pytest.mark.parametrize("saturation", ["clip", "scale"])
def test_ptc_blend_equals_python_with_the_saturation_relaxation(saturation):
    robot = ptpin.load_robot("panda")
    make = _ptc(robot, variant="blend", saturation=saturation)
    assert make().params.saturation == saturation
    _, ints = _compare(make, robot, _ref(robot), wild=range(60, 600, 11))
    assert np.any(ints["eta_relaxation"] > 0), "no step was effort-limited"
    assert np.any(ints["u_applied"] != ints["u"])  # cut by the limits or the velocity governor
    assert np.any(ints["W"] > 1.0) and ints["W"][-1, 0] == 1.0  # the observer's start window


def test_ptc_blend_equals_python_on_a_continuous_joint_robot_with_dry_friction():
    robot = ptpin.load_robot("double_pendulum_continuous")
    ref = ptpin.Sinusoid(amplitude=np.full(robot.nv, 2.0), frequency=0.8, offset=3.0)
    _compare(
        _ptc(robot, variant="blend", bandwidth=(30.0, 45.0)), robot, ref, wild=range(40, 600, 9)
    )
    arm = ptpin.load_robot("xarm7")
    _compare(_ptc(arm, variant="blend"), arm, _ref(arm), t0=0.1, wild=range(30, 600, 13))


@pytest.mark.parametrize(
    ("arrival", "governor", "law"),
    [(False, True, "barrier"), (True, False, "barrier"), (True, True, "pd"), (False, False, "pd")],
)
def test_ptc_compositions_equal_python(arrival, governor, law):
    robot = ptpin.load_robot("panda")
    make = _ptc(robot, variant="blend", arrival=arrival, governor=governor, law=law)
    assert make().params.parts["law"] == law
    _, ints = _compare(make, robot, _ref(robot), wild=range(60, 600, 11))
    assert np.any(ints["eta_relaxation"] > 0) == governor  # the governor relaxes, or nothing does
    arm = ptpin.load_robot("double_pendulum_continuous")
    ref = ptpin.Sinusoid(amplitude=np.full(arm.nv, 2.0), frequency=0.8, offset=3.0)
    make = _ptc(arm, variant="blend", arrival=arrival, governor=governor, law=law)
    _compare(make, arm, ref, n_steps=300, wild=range(40, 300, 9))


@pytest.mark.parametrize(
    "parts",
    [
        {"observer": NoObserverParams(), "law": "pd"},
        {"law": "pd-observer", "observer": LinearESOParams(bandwidth=80.0)},
        {"law": "pd", "friction_at_reference": False, "saturation": "scale"},
        {"observer": NoObserverParams(), "friction_at_reference": False, "governor": False},
    ],
    ids=["no-observer", "pd-observer", "friction-measured", "barrier-no-observer"],
)
def test_ptc_composition_parts_equal_python(parts):
    arm = ptpin.load_robot("xarm7")  # dry friction: at x_r' or at the measured v
    make = _ptc(arm, variant="blend", **parts)
    _compare(make, arm, _ref(arm), t0=0.1, wild=range(30, 600, 13))


@pytest.mark.parametrize(
    "parts",
    [{"variant": "paper"}, {"variant": "blend", "law": "pd", "governor": False,
                            "friction_at_reference": False}],
    ids=["paper", "blend-pd"],
)  # fmt: skip
def test_ptc_scale_closest_equals_python_where_no_scale_fits(parts):
    """saturation "scale-closest" on xArm7 (full compensation, dry friction): where the bias
    alone is outside the limits (wild states), the closest torque, whose acceleration is no
    multiple s u of the law's (the governor off, so u is what was asked)."""
    arm = ptpin.load_robot("xarm7")
    make = _ptc(arm, saturation="scale-closest", **parts)
    assert make().params.compensation == "full"
    _, ints = _compare(make, arm, _ref(arm), t0=0.1, wild=range(30, 600, 13))
    u, ua = ints["u"], ints["u_applied"]
    s = np.sum(u * ua, axis=1) / np.sum(u * u, axis=1)
    off = np.linalg.norm(ua - s[:, None] * u, axis=1) > 1e-6 * np.linalg.norm(u, axis=1)
    assert off.sum() > 10, "no step where no scale fits"


@pytest.mark.parametrize(
    ("arrival", "governor", "law"), [(True, True, "barrier"), (False, False, "pd")]
)
def test_ptc_blend_runs_an_asked_for_pteso_compiled_as_python(arrival, governor, law):
    robot = ptpin.load_robot("panda")
    omega, k_o, T, dt = 50.0, 4.0, 0.4, 1e-3
    make = _ptc(robot, variant="blend", bandwidth=omega, arrival=arrival, governor=governor,
                law=law, observer=pteso_from_bandwidth(omega, k_o))  # fmt: skip
    ctrl = make()
    assert type(ctrl.observer_params) is PTESOParams and ctrl.params.parts["observer"] == "pteso"
    _, ints = _compare(make, robot, _ref(robot), wild=range(60, 600, 11))
    # the PTESO's own schedule: W = 1 / cos^2(pi t / 2T) capped where dt W |lambda_max| = 0.5,
    # then (linear phase) W^3 G3 = (k_o omega)^3 after T
    t = dt * np.arange(600)
    lam = np.max(np.abs(np.roots([1.0, 6.0, 8.0, 2.0])))
    rise = 1.0 / np.cos(0.5 * np.pi * np.minimum(t, 0.99 * T) / T) ** 2
    want = np.minimum(rise, 0.5 / (dt * lam))
    want[t >= T - 1e-12] = k_o * omega / 2.0 ** (1.0 / 3.0)
    np.testing.assert_allclose(ints["W"][:, 0], want, rtol=1e-12)
    assert want[0] == 1.0 and want[-1] > 0.5 / (dt * lam)  # after T faster than the cap
    np.testing.assert_array_equal(ints["P"][:, 0], (t < T - 1e-12).astype(float))


# ---------------------------------------------------------------- joint-space baselines
def _baseline(cls, robot, params=None):
    return lambda: cls(robot, params) if params is not None else cls(robot)


@pytest.mark.parametrize("robot_name", ["panda", "xarm7", "double_pendulum_continuous"])
@pytest.mark.parametrize(
    "kind", ["computed-torque", "pid", "adrc", "adrc-ff", "computed-torque-eso"]
)
def test_baseline_equals_python(kind, robot_name):
    from ptpin import controllers as c

    robot = ptpin.load_robot(robot_name)
    cls = {"computed-torque": c.ComputedTorqueController, "pid": c.PIDController,
           "adrc": c.ADRCController, "adrc-ff": c.ADRCFeedforwardController,
           "computed-torque-eso": c.ComputedTorqueESOController}[kind]  # fmt: skip
    make = _baseline(cls, robot)
    packed = cl.pack_controller(make())
    assert packed.name == "joint-space" and spec(kind).compiled == "joint-space"
    assert packed.internals == (cl.INTERNALS["joint-space"] if make().has_observer else ())
    tau, ints = _compare(make, robot, _ref(robot), n_steps=300, wild=range(20, 300, 7))
    if np.isfinite(robot.effort_limit).all():
        assert np.any(np.abs(tau) >= robot.effort_limit * (1 - 1e-9)), "no state hit the limits"
    if "u_applied" in ints and np.isfinite(robot.effort_limit).all():
        assert np.any(ints["u_applied"] != ints["u"]), "no step was effort-limited"


@pytest.mark.parametrize(
    "params",
    [
        ptpin.controllers.ComputedTorqueParams(friction=False, bandwidth=35.0),
        ptpin.controllers.ADRCParams(inertia="diagonal", bandwidth=10.0),
        ptpin.controllers.ComputedTorqueESOParams(friction=False, saturate=False),
    ],
    ids=["ct-no-friction", "adrc-diagonal", "ct-eso-unsaturated"],
)
def test_baseline_options_equal_python(params):
    from ptpin import controllers as c

    cls = {c.ComputedTorqueParams: c.ComputedTorqueController, c.ADRCParams: c.ADRCController,
           c.ComputedTorqueESOParams: c.ComputedTorqueESOController}[type(params)]  # fmt: skip
    robot = ptpin.load_robot("xarm7")
    _compare(_baseline(cls, robot, params), robot, _ref(robot), n_steps=200, wild=range(20, 200, 9))


@pytest.mark.parametrize(
    ("law", "observer", "actuation", "limit"),
    [
        ("pd", LinearESOParams(bandwidth=80.0, start_bandwidth=200.0), "inverse-dynamics", "clip"),
        ("pd-observer", LinearESOParams(bandwidth=80.0), "inverse-dynamics", "closest"),
        ("pd", NoObserverParams(), "inertia", "scale-closest"),
        ("pd-observer", LinearESOParams(bandwidth=60.0), "inertia-diagonal", "none"),
    ],
    ids=["eso-start-clip", "pd-observer-closest", "inertia-scale-closest", "diagonal-unlimited"],
)
def test_a_users_joint_space_composition_equals_python(law, observer, actuation, limit):
    """Compositions no baseline has, through the effort limits: compiled = Python to 1e-9."""
    from ptpin.controllers.joint_space import JointSpaceController
    from ptpin.feedback import PDLaw

    robot = ptpin.load_robot("xarm7")
    feedback = "observer" if law == "pd-observer" else "measured"

    def make():
        return JointSpaceController(
            robot, law=PDLaw(kp=np.linspace(300.0, 500.0, robot.nv), kd=40.0, feedback=feedback),
            observer=observer, actuation=actuation, limit=limit,
        )  # fmt: skip

    assert cl.pack_controller(make()).name == "joint-space"
    tau, ints = _compare(make, robot, _ref(robot), n_steps=250, wild=range(20, 250, 7))
    if limit != "none":
        assert np.any(np.abs(tau) >= robot.effort_limit * (1 - 1e-9)), "no state hit the limits"
    if "u_applied" in ints and limit != "none":
        assert np.any(ints["u_applied"] != ints["u"]), "no step was effort-limited"


# ---------------------------------------------------------------- batch
def test_batch_ptc_packs_one_block_per_item_each_equal_to_the_python_batch():
    robot = ptpin.load_robot("panda")
    B, n = 3, robot.nv
    base = ptpin.tracking_params(robot, T=0.4, variant="paper")
    plist = [base.with_(k_u=1.0 + b, r1=40.0 + 5 * b) for b in range(B)]
    make = lambda: ptpin.PrescribedTimeController(robot, plist, batch=B)  # noqa: E731
    packed = cl.pack_controller(make())
    assert packed.params.shape == (B, packed.layout.size(n))
    blocks = [packed.layout.unpack(row, n) for row in packed.params]
    assert [blk["k_u"][0] for blk in blocks] == [1.0, 2.0, 3.0]
    rng = np.random.default_rng(7)
    ref = _ref(robot)
    times = 1e-3 * np.arange(300)
    states = [_states(robot, ref, times, rng, wild=range(30, 300, 11)) for _ in range(B)]
    samples = states[0][5]
    ctrl = make()
    q = np.stack([s[0] for s in states], axis=1)  # (K, B, nq)
    v = np.stack([s[1] for s in states], axis=1)
    ctrl.reset(times[0], q[0], v[0], ref=samples[0])
    tau_p = np.array([ctrl.step(t, q[k], v[k], samples[k]) for k, t in enumerate(times)])
    for b in range(B):
        qd, vd, ad = states[b][2:5]
        tau_c, _ = cl.run_steps(make(), times, q[:, b], v[:, b], qd, vd, ad, item=b)
        _close(tau_c, tau_p[:, b], f"tau of item {b}")
    with pytest.raises(ConfigurationError, match=r"item must be one of 0\.\.2"):
        cl.run_steps(make(), times, q[:, 0], v[:, 0], qd, vd, ad)


# ---------------------------------------------------------------- packing
def test_pack_controller_reads_the_resolved_gains():
    robot = ptpin.load_robot("panda")
    c = _ptc(robot, k_u=np.linspace(1.0, 2.0, robot.nv))()
    packed = cl.pack_controller(c)
    assert packed.name == "ptc" and packed.internals == cl.INTERNALS["ptc"]
    block = packed.layout.unpack(packed.params, robot.nv)
    np.testing.assert_array_equal(block["k_u"], c.gains.k_u)
    np.testing.assert_array_equal(block["L2"], c.gains.L2)
    assert block["rho_max"] == c.gains.rho_max and block["w_max"] == c.gains.w_max
    assert block["compensation"] == 2.0  # "full"
    # every numeric field of the parameters is in the block, by its own name
    for f in dataclasses.fields(c.params):
        if isinstance(f.default, (bool, float, int)) and not f.metadata.get("per_joint"):
            assert block[f.name] == float(getattr(c.params, f.name)), f.name


@pytest.mark.parametrize(
    ("make", "named"),
    [
        (lambda r: ptpin.PrescribedTimeController(r, ptpin.tracking_params(r, saturation="closest", variant="paper")),
         "saturation='closest'"),
        (lambda r: ptpin.controllers.ZeroTorque(r.nv), "ZeroTorque"),
    ],
)  # fmt: skip
def test_pack_controller_refuses_what_is_not_compiled(make, named):
    robot = ptpin.load_robot("panda")
    with pytest.raises(ConfigurationError, match=named.replace("(", r"\(")) as info:
        cl.pack_controller(make(robot))
    assert isinstance(info.value, ValueError)


def test_pack_controller_gives_one_block_per_batch_item():
    robot = ptpin.load_robot("panda")
    base = ptpin.tracking_params(robot, T=0.4, variant="paper")
    c = ptpin.PrescribedTimeController(robot, [base.with_(k_u=1.0 + b) for b in range(3)], batch=3)
    packed = cl.pack_controller(c)
    assert packed.params.shape == (3, packed.layout.size(robot.nv))
    blocks = [packed.layout.unpack(row, robot.nv) for row in packed.params]
    assert [b["k_u"][0] for b in blocks] == [1.0, 2.0, 3.0]
    assert all(b["rho_max"] == float(np.ravel(c.gains.rho_max)[i]) for i, b in enumerate(blocks))
    single = cl.pack_controller(ptpin.PrescribedTimeController(robot, base.with_(k_u=2.0)))
    np.testing.assert_array_equal(packed.params[1], single.params)  # item 1 is that controller
