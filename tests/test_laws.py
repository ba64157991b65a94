"""Each law of the paper against its own equation, independently computed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ptpin
from ptpin.backstepping import barrier_v1, barrier_v2, clip_to_barrier, control_law, virtual_control
from ptpin.differentiator import LinearTrackingDifferentiator
from ptpin.observer import LinearESO, LinearESOParams, PrescribedTimeESO, PTESOParams, default_w_max
from ptpin.performance import (
    ExponentialPerformance,
    FiniteTimePerformance,
    FixedTimePerformance,
    PrescribedTimePerformance,
)
from ptpin.scaling import PrescribedTimeScaling

# ---- (3)-(4) ------------------------------------------------------------------


def test_rate_is_sigma_dot_over_sigma_and_capped():
    s = PrescribedTimeScaling(T=2.0, m=3.0)
    for t in (0.0, 0.5, 1.5, 1.99):
        assert s.rate(t) == pytest.approx(s.sigma_dot(t) / s.sigma(t), rel=1e-12)
        h = 1e-7
        assert (
            s.sigma_dot(t) == pytest.approx((s.sigma(t + h) - s.sigma(t - h)) / (2 * h), rel=1e-5)
            if t > 0
            else True
        )
    assert s.rate(2.0) == 0.0 and s.sigma(5.0) == 1.0 and s.sigma_dot(5.0) == 0.0
    assert s.rate(1.999, rho_max=100.0) == 100.0 and s.rate(0.0, rho_max=100.0) == 1.5
    assert s.time_of_rate(100.0) == pytest.approx(2.0 - 3.0 / 100.0)


# ---- (7) and the Figure 2 comparison --------------------------------------------


def test_ptppf_closed_form_solves_equation_7():
    p = PrescribedTimePerformance(
        eta0=[1.0, 3.0], eta_T=[0.4, 0.1], k=[1.0, 2.0], c=[2.0, 3.0], T=1.5, m=4.0
    )
    kk, cc, etaT = np.array([1.0, 2.0]), np.array([2.0, 3.0]), np.array([0.4, 0.1])

    def rhs(t, eta):
        return -(kk + cc * 4.0 / (1.5 - t)) * (eta - etaT)

    ts = np.linspace(0, 1.4, 15)
    sol = solve_ivp(rhs, (0, 1.4), [1.0, 3.0], t_eval=ts, rtol=1e-11, atol=1e-13)
    for i, t in enumerate(ts):
        eta, eta_dot = p.evaluate(float(t))
        assert eta == pytest.approx(sol.y[:, i], rel=1e-7, abs=1e-12)
        assert eta_dot == pytest.approx(rhs(t, eta), rel=1e-9, abs=1e-12)
    # Theorem 1: eta_T at T, whatever eta0; continuous there
    assert p.value(1.5) == pytest.approx(etaT)
    assert p.value(1.5 - 1e-6) == pytest.approx(etaT, abs=1e-12)
    assert np.all(p.derivative(2.0) == 0)


def test_comparison_ppfs_settle_as_their_theory_says():
    ft = FiniteTimePerformance(eta0=1.0, eta_inf=0.4, kappa=1.0, beta=0.5)
    Tf = 2 * math.sqrt(0.6)  # (eta0 - eta_inf)^(1/2) / (kappa / 2)
    assert float(ft.settling_time) == pytest.approx(Tf)
    assert float(ft.value(Tf - 0.2)) > 0.4 and float(ft.value(Tf)) == pytest.approx(0.4)
    h = 1e-6
    for t in (0.1, 0.7, 1.2):
        fd = (float(ft.value(t + h)) - float(ft.value(t - h))) / (2 * h)
        assert float(ft.derivative(t)) == pytest.approx(fd, rel=1e-6)
        assert float(ft.derivative(t)) == pytest.approx(
            -1.0 * (float(ft.value(t)) - 0.4) ** 0.5, rel=1e-9
        )
    # fixed time: settles before pi / sqrt(a b) from any start
    for eta0 in (1.0, 10.0, 1e4):
        fx = FixedTimePerformance(eta0=eta0, eta_inf=0.4, a=1.0, b=2.0)
        assert float(fx.settling_time) < np.pi / np.sqrt(2.0)
        assert float(fx.value(float(fx.settling_time))) == pytest.approx(0.4, abs=1e-12)
        t = 0.3 * float(fx.settling_time)
        g = float(fx.value(t)) - 0.4
        assert float(fx.derivative(t)) == pytest.approx(-(g**0.5 + 2.0 * g**1.5), rel=1e-9)
    ex = ExponentialPerformance(eta0=1.0, eta_inf=0.4, l=2.0)
    assert float(ex.value(1.0)) == pytest.approx(0.6 * math.exp(-2.0) + 0.4)
    assert np.isinf(ex.settling_time)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"c": 1.5}, r"c_eta must be finite and >= 2, got 1.5"),
        ({"k": 0.0}, r"k_eta must be finite and > 0 \[1/s\]"),
        ({"eta0": 0.3}, "eta0 must exceed eta_T"),
    ],
)
def test_ptppf_validates(kwargs, match):
    with pytest.raises(ptpin.ConfigurationError, match=match):
        PrescribedTimePerformance(**kwargs)


# ---- (10) -------------------------------------------------------------------------


def test_w_reading_and_cap():
    obs = PrescribedTimeESO(PTESOParams(), 1, t_F=2.0, w_max=50.0)
    assert obs.W(0.0) == 1.0
    assert obs.W(1.0) == pytest.approx(2.0)  # 1 / cos^2(pi/4)
    assert obs.W(1.999) == 50.0 and obs.W(2.0) == 0.0
    p = PTESOParams()
    assert p.k1 == pytest.approx(3.34 * 5 ** (1 / 3)) and p.k2 == pytest.approx(5.3 * 5 ** (2 / 3))
    lam = max(abs(np.roots([1, 6, 8, 2])))
    assert default_w_max(p, 1e-3, 0.5) == pytest.approx(0.5 / (1e-3 * lam))


def _run_observer(obs, H, Hdot_sign_test=False, t_end=3.0, h=1e-4):
    """Double integrator x1'' = H(t) + u with u = 0, observed by obs; returns t, phi3."""
    x1, x2 = 0.3, -0.2
    obs.reset([0.0], [0.0], [0.0])
    ts, phi3 = [], []
    n = round(t_end / h)
    for k in range(n):
        t = k * h
        phi1 = np.array([x1]) - obs.z1
        ts.append(t)
        phi3.append(H(t) - obs.z3[0])
        obs.update(t, phi1, np.zeros(1), h)
        # exact integration of the plant over the step (H nearly constant)
        x1, x2 = x1 + h * x2 + 0.5 * h * h * H(t), x2 + h * H(t)
    return np.array(ts), np.abs(np.array(phi3))


def test_ptes0_estimates_the_disturbance_by_t_F_and_holds_it_when_K_bounds_H_dot():
    H = lambda t: 2.0 + 0.5 * math.sin(t)  # |H'| = 0.5 <= K  # noqa: E731
    obs = PrescribedTimeESO(
        PTESOParams(), 1, t_F=1.0, w_max=default_w_max(PTESOParams(), 1e-4, 0.5)
    )
    t, err = _run_observer(obs, H)
    assert err[0] == pytest.approx(2.0)
    assert err[(t > 0.95) & (t < 1.0)].max() < 0.05  # converged by t_F
    assert err[t > 1.0].max() < 0.05  # held by the sign-based phase


def test_ptes0_sign_phase_loses_the_estimate_when_H_dot_exceeds_K():
    H = lambda t: 30.0 * math.sin(4.0 * t)  # |H'| up to 120 >> K = 4  # noqa: E731
    obs = PrescribedTimeESO(
        PTESOParams(), 1, t_F=1.0, w_max=default_w_max(PTESOParams(), 1e-4, 0.5)
    )
    t, err = _run_observer(obs, H)
    assert err[(t > 0.995) & (t < 1.0)].max() < 1.0  # close by t_F, gains near their cap
    assert err[t > 1.5].max() > 10.0  # z3 moves at most k3 K = 20 per second


def test_linear_eso_has_its_bandwidth():
    obs = LinearESO(LinearESOParams(bandwidth=40.0), 1)
    t, err = _run_observer(obs, lambda t: 5.0, t_end=1.0)
    # all poles at -w0: the error decays like (polynomial) exp(-40 t)
    assert err[t > 0.6].max() < 1e-4 * 5.0


# ---- (19) -------------------------------------------------------------------------


def test_ltd_rate_has_the_filters_frequency_response():
    r1, w, h = 50.0, 10.0, 1e-5
    ltd = LinearTrackingDifferentiator(r1, 1)
    ts = np.arange(0, 2.0, h)
    rates = np.empty_like(ts)
    for k, t in enumerate(ts):
        rates[k] = ltd.rate[0]
        ltd.update(np.array([math.sin(w * t)]), h)
    steady = ts > 1.0
    amplitude = 0.5 * np.ptp(rates[steady])
    assert amplitude == pytest.approx(w * r1**2 / (w**2 + r1**2), rel=2e-3)


# ---- (16), (22) and the proof of Theorem 2 ------------------------------------------


def test_control_law_gives_the_lyapunov_derivative_of_theorem_2():
    rng = np.random.default_rng(0)
    n = 50
    eta = rng.uniform(0.1, 1.0, n)
    eta_dot = rng.uniform(-2, 0, n)
    xi1 = rng.uniform(-0.99, 0.99, n)
    L2 = rng.uniform(1, 10, n)
    xi2 = rng.uniform(-0.99, 0.99, n) * L2
    rho, ka, ca, ku, cu = 3.0, 1.0, 2.0, 1.5, 2.5
    xd_dot, x3, z3, a_dot, a_hat_dot = (rng.normal(size=n) for _ in range(5))
    alpha1 = virtual_control(xi1, rho, eta_dot, xd_dot, ka, ca)
    assert alpha1 == pytest.approx(-(ka + ca * rho) * xi1 + xd_dot + eta_dot * xi1)
    u = control_law(xi1, xi2, eta, rho, z3, a_hat_dot, ku, cu, L2)
    # dynamics: e1' = x2 - xd' = xi2 + alpha1 - xd',  xi2' = x3 + u - alpha1'
    e1_dot = xi2 + alpha1 - xd_dot
    v1_dot = xi1 / (eta * (1 - xi1**2)) * (e1_dot - eta_dot * xi1)
    v2_dot = xi2 / (L2**2 - xi2**2) * (x3 + u - a_dot)
    proof = (
        -(ka + ca * rho) * xi1**2 / (eta * (1 - xi1**2))
        - (ku + cu * rho) * xi2**2 / (L2**2 - xi2**2)
        + xi2 * (x3 - z3) / (L2**2 - xi2**2)
        + xi2 * (a_hat_dot - a_dot) / (L2**2 - xi2**2)
        - xi2**2
    )
    assert v1_dot + v2_dot == pytest.approx(proof, rel=1e-9, abs=1e-12)


def test_barriers_and_clipping():
    assert barrier_v1(np.array([0.0, 0.5, 1.0]))[:2] == pytest.approx(
        [0.0, 0.5 * math.log(1 / 0.75)]
    )
    assert np.isinf(barrier_v1(np.array([1.0]))[0])
    assert barrier_v2(np.array([5.0]), 10.0)[0] == pytest.approx(0.5 * math.log(100 / 75))
    x, hit = clip_to_barrier(np.array([0.5, 1.2, -3.0]), 1.0, 1e-3)
    assert x.tolist() == [0.5, 0.999, -0.999] and hit.tolist() == [False, True, True]


def test_observer_parameters_validate():
    with pytest.raises(ptpin.ConfigurationError, match=r"k3 must be finite and > 4"):
        PTESOParams(K=4.0, k3=3.0)
    with pytest.raises(ptpin.ConfigurationError, match="G1 G2 must exceed G3"):
        PTESOParams(G1=1.0, G2=1.0, G3=2.0)
