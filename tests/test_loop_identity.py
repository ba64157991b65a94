"""The Python loop gives the very same numbers as the stored runs.

``tests/data/loop_runs.npz`` holds short runs made before the loop's per-step
cost was cut (issue 9): a user's computed-torque controller on the Panda
(damping, a disturbance), a Panda thrown into its stops, a saturating PD
under RK4 with a coarser control step and a sparse log, and a one-joint rotor
with Coulomb friction. Every logged array must be bit-identical
(``np.array_equal``) on the machine, numpy and Pinocchio that stored them;
elsewhere (other rounding) to 1e-9.

Regenerate only on purpose: ``python tests/test_loop_identity.py --store``.

The loop's bound pieces give exactly what the general ones give, state by
state: ``Plant.bound_acceleration`` is ``Plant.acceleration``, an
integrator's ``stepper`` is its ``step``.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import one_joint_urdf
from ptpin.integrators import Integrator, get_integrator
from ptpin.joint_stops import JointStops
from ptpin.plant import Plant, SinusoidalDisturbance

DATA = Path(__file__).parent / "data" / "loop_runs.npz"
FIELDS = (
    "t",
    "q",
    "v",
    "ddq",
    "q_ref",
    "v_ref",
    "a_ref",
    "tau_cmd",
    "tau",
    "saturated",
    "disturbance",
    "joint_pos",
    "error",
    "stop_contact",
)


class _ComputedTorque:
    """A user's computed torque with crba + nle (as benchmarks/step_cost.py)."""

    def __init__(self, robot, kp=400.0, kd=40.0):
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.kp, self.kd = kp, kd

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        M = pin.crba(self.model, self.data, q)
        b = pin.nle(self.model, self.data, q, v)
        return M @ (ref.a + self.kp * (ref.q - q) + self.kd * (ref.v - v)) + b


class _PD:
    """A stiff PD that saturates (returns a list: user code need not return arrays)."""

    def __init__(self, kp, kd):
        self.kp, self.kd = kp, kd

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return list(self.kp * (ref.q - q) + self.kd * (ref.v - v))


def _runs(tmp: Path) -> dict[str, ptpin.SimulationResult]:
    panda = ptpin.load_robot("panda")
    q0 = ptpin.start_configuration(panda)
    ref = ptpin.default_reference(panda, q_start=q0)
    dist = SinusoidalDisturbance(np.linspace(0.5, 2.0, 7), 3.0, 0.1)
    thrown = panda.q0.copy()
    thrown[0], thrown[5] = 2.8, 3.6  # near the upper stops of joints 1 and 6
    v_thrown = np.zeros(7)
    v_thrown[0], v_thrown[5] = 3.0, 2.0
    rotor = ptpin.load_robot(one_joint_urdf(tmp / "rotor.urdf", friction=0.3, damping=0.05))
    sim = ptpin.Simulator(panda, dt=1e-3)
    return {
        "ct": sim.run(_ComputedTorque(panda), ref, 0.2, q0=q0, disturbance=dist),
        "stops": sim.run(None, None, 0.15, q0=thrown, v0=v_thrown),
        "rk4": ptpin.Simulator(panda, dt=1e-3, integrator="rk4").run(
            _PD(3000.0, 50.0), ref, 0.2, q0=q0, control_dt=2e-3, log_every=2
        ),
        "rotor": ptpin.Simulator(rotor, dt=1e-3).run(
            _PD(20.0, 1.0), ptpin.Sinusoid(amplitude=[0.4], frequency=[2.0]), 0.3
        ),
    }


def _stamp() -> str:
    return f"{platform.machine()} numpy {np.__version__} pinocchio {pin.__version__}"


def _store(tmp: Path) -> None:
    arrays = {"stamp": np.array(_stamp())}
    for name, res in _runs(tmp).items():
        arrays.update({f"{name}__{f}": getattr(res, f) for f in FIELDS})
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **arrays)


@pytest.fixture(scope="module")
def stored():
    with np.load(DATA) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return _runs(tmp_path_factory.mktemp("loop"))


@pytest.mark.parametrize("name", ["ct", "stops", "rk4", "rotor"])
def test_the_loop_reproduces_the_stored_run(name, runs, stored):
    res = runs[name]
    exact = str(stored["stamp"]) == _stamp()
    for f in FIELDS:
        got, want = getattr(res, f), stored[f"{name}__{f}"]
        assert got.shape == want.shape, f
        if exact:
            assert np.array_equal(got, want, equal_nan=True), f"{name}: {f} differs"
        else:  # pragma: no cover - another platform's rounding
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, err_msg=f)


def test_the_stored_runs_exercise_what_the_loop_does(stored):
    # not vacuous: stops touched, saturation, a disturbance, a sparse log, Coulomb friction
    assert stored["stops__stop_contact"].any()
    assert stored["rk4__saturated"].any() and not stored["ct__saturated"].all()
    assert np.abs(stored["ct__disturbance"]).max() > 0.5
    assert np.allclose(np.diff(stored["rk4__t"]), 4e-3)
    assert stored["rotor__q"].shape == (300, 1)


def _plants(tmp: Path):
    """Plants covering the branches of the bound acceleration: damping, stops,
    a disturbance, no friction at all, Coulomb friction, a batch."""
    panda = ptpin.load_robot("panda")
    bare = ptpin.load_robot(one_joint_urdf(tmp / "bare.urdf"))
    dry = ptpin.load_robot(one_joint_urdf(tmp / "dry.urdf", friction=0.3, damping=0.05))
    stops = JointStops.for_robot(panda, 1e-3)
    dist = SinusoidalDisturbance(np.linspace(0.5, 2.0, 7), 3.0, 0.1)
    return {
        "panda": (Plant(panda, stops=stops), panda),
        "panda-disturbed": (Plant(panda, stops=stops, disturbance=dist), panda),
        "panda-no-stops": (Plant(panda), panda),
        "frictionless": (Plant(bare, stops=JointStops.for_robot(bare, 1e-3)), bare),
        "coulomb": (Plant(dry), dry),
    }


def _states(robot, rng, n=40):
    """Random states, a third of them at or beyond a position limit."""
    lo, hi = robot.position_limits
    for i in range(n):
        theta = rng.uniform(lo, hi) if i % 3 else hi + rng.uniform(-1e-3, 2e-3, robot.nv)
        yield (
            robot.configuration(theta),
            rng.normal(0.0, 3.0, robot.nv),
            rng.normal(0, 20, robot.nv),
        )


@pytest.mark.parametrize("h", [1e-3, 0.0])
def test_the_bound_acceleration_is_the_acceleration(tmp_path, h):
    rng = np.random.default_rng(5)
    contacts = 0
    for name, (plant, robot) in _plants(tmp_path).items():
        bound = plant.bound_acceleration(h)
        for q, v, tau in _states(robot, rng):
            t = float(rng.uniform(0, 2))
            want = plant.acceleration(t, q, v, tau, h)
            want_contact, want_d = plant.last_contact.copy(), plant.last_disturbance
            got = bound(t, q, v, tau)
            assert np.array_equal(got, want), name
            assert np.array_equal(plant.last_contact, want_contact), name
            assert np.array_equal(plant.last_disturbance, want_d), name
            contacts += int(want_contact.any())
    assert contacts > 20  # the stop branch was taken


def test_a_batch_plant_binds_its_general_acceleration(tmp_path):
    robot = ptpin.load_robot(one_joint_urdf(tmp_path / "r.urdf", damping=0.05))
    plant = Plant(robot, batch=3, stops=JointStops.for_robot(robot, 1e-3))
    q, v, tau = (
        np.array([[0.0], [2.999], [-3.1]]),
        np.array([[1.0], [5.0], [-2.0]]),
        np.ones((3, 1)),
    )
    got = plant.bound_acceleration(1e-3)(0.0, q, v, tau)
    assert np.array_equal(got, plant.acceleration(0.0, q, v, tau, 1e-3))
    assert plant.last_contact[:, 0].tolist() == [False, True, True]


@pytest.mark.parametrize("integrator", ["euler", "rk4", "custom"])
def test_the_stepper_is_the_step(tmp_path, integrator):
    class Midpoint(Integrator):  # a user's integrator: the default stepper calls its step
        name = "midpoint-test"

        def step(self, plant, t, q, v, tau, dt):
            a = plant.acceleration(t, q, v, tau)
            vm = v + 0.5 * dt * a
            am = plant.acceleration(t + 0.5 * dt, plant.integrate(q, 0.5 * dt * v), vm, tau)
            return plant.integrate(q, dt * vm), v + dt * am, a

    method = Midpoint() if integrator == "custom" else get_integrator(integrator)
    rng = np.random.default_rng(7)
    for name, (plant, robot) in _plants(tmp_path).items():
        stepper = method.stepper(plant, 1e-3)
        for q, v, tau in _states(robot, rng, 15):
            want = method.step(plant, 0.3, q, v, tau, 1e-3)
            contact = plant.last_contact.copy()
            got = stepper(0.3, q, v, tau)
            for g, w in zip(got, want):
                assert np.array_equal(g, w), name
            assert np.array_equal(plant.last_contact, contact), name


if __name__ == "__main__" and "--store" in sys.argv:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        _store(Path(d))
    print(f"stored {DATA} ({_stamp()})")
