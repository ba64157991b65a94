"""Section 4: what the paper's figures show, in both modes, and `ptpin paper`."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import ptpin
from ptpin.controllers import PrescribedTimeParams
from ptpin.metrics import observer_errors
from ptpin.observer import PTESOParams
from ptpin.paper import PaperCase, paper_metrics, run_paper


@pytest.fixture(scope="module")
def runs():
    return {mode: run_paper(PaperCase(mode=mode)) for mode in ("paper", "compensated")}


@pytest.mark.parametrize("mode", ["paper", "compensated"])
def test_error_stays_inside_the_bound_and_tracks_by_T(runs, mode):
    res = runs[mode]
    e, eta = res.error[:, 0], res.internal("eta")[:, 0]
    assert np.all(np.abs(e) < eta)  # Figure 5: inside +-eta throughout
    assert e[0] == pytest.approx(0.5)
    near_T = (res.t > 0.9) & (res.t < 1.0)
    assert np.abs(e[near_T]).max() < 0.01  # Figure 3: converged before T
    assert np.abs(e[(res.t > 0.2) & (res.t < 1.0)]).max() < 0.05  # visibly by 0.2 s
    xi1, xi2 = res.internal("xi1")[:, 0], res.internal("xi2")[:, 0]
    assert np.abs(xi1[near_T]).max() < 0.02 and np.abs(xi2[near_T]).max() < 0.2  # Figure 7
    assert np.abs(xi1).max() <= 0.5 + 1e-12 and np.abs(xi2).max() < 10  # inside both barriers
    assert res.internal("xi1_clipped").sum() == 0


def test_observer_errors_shrink_until_t_F(runs):
    for mode, res in runs.items():
        _, _, phi3 = observer_errors(res)
        early = np.abs(phi3[(res.t < 0.5)]).max()
        late = np.abs(phi3[(res.t > 0.97) & (res.t < 1.0)]).max()
        assert late < 0.1 * early, mode  # Figure 6


def test_compensation_removes_what_the_sign_phase_cannot_follow(runs):
    """After t_F the paper's observer assumes |H'| <= K = 4. With tau = M u the
    total disturbance includes gravity and damping on a 2 sin(2t) swing, whose
    rate is far above K: the estimate is lost (tracking still holds through
    the barrier terms). With the model compensated it is not."""
    paper, comp = paper_metrics(runs["paper"]), paper_metrics(runs["compensated"])
    assert paper["max_abs_phi3_after_T"] > 50.0
    assert comp["max_abs_phi3_after_T"] < 1.0
    assert comp["max_abs_e1_after_T"] < paper["max_abs_e1_after_T"] / 20
    assert paper["max_abs_e1_after_T"] < 0.4  # still inside eta_T
    assert paper["bound_violations"] == comp["bound_violations"] == 0


def test_stable_at_the_default_caps_at_1ms_and_0p1ms():
    for dt in (1e-3, 1e-4):
        res = run_paper(PaperCase(dt=dt, duration=2.0))
        assert np.all(np.isfinite(res.tau))
        assert np.all(np.abs(res.error[:, 0]) < res.internal("eta")[:, 0])
        assert np.abs(res.error[(res.t > 0.9) & (res.t < 1.0), 0]).max() < 0.01
        assert res.meta["controller"]["rho_max"] == pytest.approx((0.5 * 0.4 / dt - 1) / 2)


def test_without_the_observer_cap_the_loop_is_lost():
    params = PrescribedTimeParams.paper(observer=PTESOParams(w_max=1e9))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
        res = run_paper(PaperCase(params=params, duration=2.0))
    assert np.abs(res.error[res.t > 1.0, 0]).max() > 1.0


def test_paper_cli_writes_figures_metrics_and_csv(tmp_path, capsys):
    from ptpin.cli import main

    assert main(["paper", "--out", str(tmp_path), "--duration", "2", "--csv"]) == 0
    for k in range(2, 9):
        png = tmp_path / f"figure{k}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "bound_violations",
        "max_abs_e1_after_T",
        "rms_e1_after_T",
        "max_abs_xi1",
        "max_abs_xi2",
        "max_abs_tau",
        "max_abs_phi3_after_T",
        "parameters",
    ):
        assert key in metrics
    assert metrics["parameters"]["L2"] == [10.0] and metrics["bound_violations"] == 0
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert "eta[theta]" in header and "z3[theta]" in header
    out = capsys.readouterr().out
    assert "samples with |e1| >= eta" in out and "max |e1| after T" in out
