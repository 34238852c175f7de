"""The unscented RTS smoother (sideslip.estimators.ukf_smoother) against independent references.

* Its kernels (the package's sigma points, moments and cross covariance, then the generic
  backward pass) on a linear-Gaussian model equal a textbook RTS smoother written here in
  numpy (Sarkka 2013, Theorem 8.2, with np.linalg.solve) to round-off: the unscented transform
  of a linear map is exact.
* On the UKF: each stored prediction equals the numpy unscented transform of the filtered
  sample before it (tests/naive_ukf.py, tests/naive_robust_model.py, Q of
  tests/naive_robust.py); the smoothed covariance is nowhere above the filtered one; on the
  filter's own model it equals the EKF's RTS smoother (a near-linear case) and beats the
  filter where the EKF's does.
* On the own simulator: +-2 sigma coverage in [85, 99] % on sine-dwell, lane-change and circle
  (not on the others: docs/smoother.md, "The unscented RTS smoother").
* An update that raised the covariance starts a segment; the API and CLI switch (segments,
  gaps and chunks: tests/test_smoother.py, for both methods).
* The robust method's bank: each filter's smoothed covariance below its filtered one, the
  mixture's probabilities the smoothed ones (tests/test_model_bank.py checks them against a
  forward-backward), chunked against whole.

CI runs the linear case with ``NUMBA_DISABLE_JIT=1`` too (.ci/run).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import sideslip
from bench_scripts import load_bench
from naive_kalman import kf_predict, kf_update, rts_smooth
from naive_robust import NaiveRobust
from naive_robust_model import transition_batch
from naive_ukf import unscented_transform
from sideslip.estimates import Estimates
from sideslip.estimators.robust_config import RobustConfig
from sideslip.estimators.robust_filter import RobustFilter
from sideslip.estimators.rts import RtsWork, StoredTransitions, rts_stored
from sideslip.estimators.sigma_points import (
    SigmaWeights,
    cross_covariance,
    moments,
    sigma_set,
)
from sideslip.estimators.smoother_chunks import SMOOTHER_LAG
from sideslip.estimators.ukf_carry import UkfOutputs
from sideslip.estimators.ukf_smoother import (
    BANK_LAG,
    NAME,
    bank_smoothed_pieces,
    bayes_updates,
    smooth_outputs,
    ukf_smoothed_pieces,
)
from sideslip.recording import Recording


def test_unscented_rts_equals_textbook_rts_on_a_linear_model():
    """A constant-acceleration target (3 states), position measured; the filter's prediction
    by the package's sigma-point kernels, its update the Kalman filter's (tests/naive_kalman)."""
    rng = np.random.default_rng(7)
    n, nx = 150, 3
    w = SigmaWeights.merwe(nx, 1.0, 2.0, 0.0)  # the filters' set
    h, r = np.array([[1.0, 0.0, 0.0]]), np.array([[0.04]])
    x_true = np.array([0.0, 1.0, 0.2])
    x, p = np.zeros(nx), np.diag([4.0, 4.0, 1.0])
    xf, pf = np.empty((n, nx)), np.empty((n, nx, nx))
    xp, pp, ct = np.zeros((n, nx)), np.zeros((n, nx, nx)), np.zeros((n, nx, nx))
    kf_xp, kf_pp, a_all = np.zeros((n, nx)), np.zeros((n, nx, nx)), np.zeros((n, nx, nx))
    pts = np.empty((2 * nx + 1, nx))
    for k in range(n):
        if k > 0:
            dt = rng.uniform(0.05, 0.15)
            a = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            q = 0.2 * np.outer(a[:, 2], a[:, 2]) * dt
            x_true = a @ x_true + rng.multivariate_normal(np.zeros(nx), q)
            sigma_set(x, np.linalg.cholesky(p), nx, w.scale, pts)
            moved = pts @ a.T
            chol = np.linalg.cholesky(p)
            moments(moved, 2 * nx + 1, nx, w.mean[0], w.mean[1], w.cov[0], w.cov[1], xp[k],
                    pp[k])
            pp[k] += q
            cross_covariance(moved, chol, nx, w.scale, w.cov[1], ct[k])
            kf_xp[k], kf_pp[k] = kf_predict(x, p, a, q)
            a_all[k] = a
            x, p = xp[k].copy(), pp[k].copy()
        z = h @ x_true + rng.normal(0.0, 0.2, 1)
        x, p, _, _ = kf_update(x, p, z, h, r)
        xf[k], pf[k] = x, p
    np.testing.assert_allclose(xp[1:], kf_xp[1:], rtol=0, atol=1e-12 * np.abs(kf_xp).max())
    np.testing.assert_allclose(pp[1:], kf_pp[1:], rtol=0, atol=1e-12 * np.abs(kf_pp).max())
    np.testing.assert_allclose(ct[1:], a_all[1:] @ pf[:-1], rtol=0,
                               atol=1e-12 * np.abs(ct).max())  # C = A P exactly
    start = np.zeros(n, dtype=bool)
    start[0] = True
    xs, ps = np.empty_like(xf), np.empty_like(pf)
    failed = rts_stored(n, start, xf, pf, StoredTransitions(xp, pp, ct), RtsWork.empty(nx),
                        xs, ps)
    assert failed == 0
    ref_x, ref_p = rts_smooth(xf, pf, kf_xp, kf_pp, a_all)
    np.testing.assert_allclose(xs, ref_x, rtol=0, atol=1e-10 * np.abs(ref_x).max())
    np.testing.assert_allclose(ps, ref_p, rtol=0, atol=1e-10 * np.abs(ref_p).max())
    assert not np.allclose(xs, xf)


# --- the UKF -----------------------------------------------------------------------------------

def _ukf() -> RobustFilter:
    return RobustFilter("punto", config=RobustConfig.ukf(), with_pose=False)


def _forward(rec: Recording):
    flt = _ukf().for_recording(rec)
    inputs = flt.loop_inputs(rec)
    return flt, inputs, flt.output_pass(flt.log_rate(inputs), transitions=True)(inputs)


def test_stored_prediction_is_the_unscented_transform_of_the_filtered_sample():
    rec = sideslip.simulate("lane-change", "punto", seed=1)
    flt, inputs, out = _forward(rec)
    naive = NaiveRobust(flt)
    checked = 0
    for k in range(0, len(rec) - 1, 41):
        if not out.linked[k + 1]:
            continue
        u, dt = inputs.u[k + 1], inputs.t[k + 1] - inputs.t[k]
        nsub = naive.substeps(dt)
        mean, cov, cross = unscented_transform(
            lambda pts, u=u, dt=dt, nsub=nsub: transition_batch(pts, u, dt, flt.model, nsub),
            out.x[k], out.p[k], flt.weights)
        q, _ = naive.process_cov(out.x[k], u, dt)
        scale = np.abs(out.pp[k + 1]).max()
        np.testing.assert_allclose(out.xp[k + 1], mean, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(out.pp[k + 1], cov + q, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(out.ct[k + 1], cross.T, rtol=0,
                                   atol=1e-9 * np.abs(cross).max())
        checked += 1
    assert checked > 10


@pytest.mark.parametrize("maneuver", ["lane-change", "circle"])
def test_smoothed_covariance_never_above_the_filters(maneuver):
    _, _, out = _forward(sideslip.simulate(maneuver, "punto", seed=1))
    xs, ps, failed = smooth_outputs(out)
    assert failed == 0
    var_f, var_s = np.einsum("nii->ni", out.p), np.einsum("nii->ni", ps)
    assert np.all(var_s <= var_f * (1.0 + 1e-9))
    assert np.all(var_s > 0.0)
    assert np.mean(var_s[:, 1] < 0.9 * var_f[:, 1]) > 0.5  # Vx: the future helps
    # the whole matrix too: P_k|k - P_k|N is positive semi-definite
    lowest = np.linalg.eigvalsh(out.p - ps)[:, 0] / np.linalg.eigvalsh(out.p)[:, -1]
    assert lowest.min() > -1e-9


def test_on_the_filters_own_model_it_is_the_ekf_smoother_and_beats_the_filter():
    bench = load_bench("smooth")
    truth, out, xs, ps, failed = bench.own_model_ukf_run(seed=1)
    _, _, xs_ekf, ps_ekf, _ = bench.own_model_run(seed=1)
    assert failed == 0
    sl = slice(300, -10)  # after the filter settled
    # near-linear: the unscented and the extended RTS smoothers agree within a small
    # fraction of the smoothed standard deviation
    std_s = np.sqrt(np.einsum("nii->ni", ps[sl]))
    assert np.abs(xs[sl] - xs_ekf[sl]).max(axis=0) @ (1.0 / std_s.mean(axis=0)) < 0.1
    np.testing.assert_allclose(np.sqrt(np.einsum("nii->ni", ps_ekf[sl])), std_s, rtol=1e-2)
    err_f, err_s = out.x[sl] - truth[sl], xs[sl] - truth[sl]
    rmse_f, rmse_s = np.sqrt((err_f**2).mean(0)), np.sqrt((err_s**2).mean(0))
    assert rmse_s[1] < 0.8 * rmse_f[1]  # Vx
    assert rmse_s[7] < 0.8 * rmse_f[7]  # Fx_front
    coverage = np.mean(np.abs(err_s) <= 2.0 * std_s, axis=0)
    assert np.all(coverage > 0.85) and np.all(coverage < 0.995)
    nees = np.einsum("ni,nij,nj->n", err_s, np.linalg.inv(ps[sl]), err_s).mean()
    assert 6.0 < nees < 10.0  # chi-square, 8 dof: mean 8


def _smoothed(rec: Recording, **kw) -> Estimates:
    return Estimates.concatenate(list(ukf_smoothed_pieces(_ukf(), rec, **kw)), extras=True)


@pytest.mark.parametrize("maneuver", ["sine-dwell", "lane-change", "circle"])
def test_coverage_on_the_own_simulator(maneuver):
    """Mean over seeds 0-4. Not on paper-sine and slalom (above 99 %: the causal band is too
    wide already) nor on step (below 85 %, as the EKF's smoother): docs/smoother.md."""
    cover = []
    for seed in range(5):
        rec = sideslip.simulate(maneuver, "punto", seed=seed)
        cover.append(sideslip.evaluate(_smoothed(rec, rows=len(rec)), rec,
                                       "punto")["beta_coverage_2sigma"])
    assert 0.85 <= np.mean(cover) <= 0.99


# --- API and CLI -------------------------------------------------------------------------------

def _estimated(rec: Recording, method: str) -> tuple[Estimates, Estimates]:
    """``sideslip.estimate`` of ``rec`` smoothed and causal."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return (sideslip.estimate(rec, method=method, smooth=True),
                sideslip.estimate(rec, method=method))


def test_estimate_smooth_ukf_is_the_smoother_with_its_metadata():
    rec = sideslip.simulate("lane-change", "punto", seed=3)
    est, causal = _estimated(rec, "ukf")
    assert est.metadata["smoother"] == NAME
    assert est.metadata["method"] == "ukf"
    assert "smoother" not in causal.metadata
    assert len(est) == len(rec)
    flt = RobustFilter("punto", sideslip.params.NoiseSpec(**est.metadata["noise"]),
                       RobustConfig.ukf(), with_pose=False)
    direct = Estimates.concatenate(list(ukf_smoothed_pieces(
        flt, rec, rows=sideslip.methods.REGISTRY["ukf"].rows)))
    np.testing.assert_array_equal(est["beta"], direct["beta"])
    assert not np.array_equal(est["beta"], causal["beta"])
    np.testing.assert_array_equal(est["valid"], causal["valid"])


# --- the robust method's bank ------------------------------------------------------------------

def test_the_banks_filters_are_smoothed_below_their_filtered_covariance():
    """The adaptive filter with the pose block (15 states) and its fixed twin, on a lane change
    with GNSS. The adaptive filter's update is not the Bayes one where the excitation gate froze
    parameter rows (Schmidt): P_k|k is then not below P_k|k-1 in every direction, so that the
    RTS step over the whole state would raise the variances; its vehicle and pose block, which
    the smoother smooths, is below it."""
    rec = sideslip.simulate("lane-change", "punto", seed=2)
    flt = RobustFilter("punto").for_recording(rec)
    assert flt.layout.has_pose and flt.bank() is not None
    inputs = flt.loop_inputs(rec)
    for f, states in ((flt.fixed_twin(), None), (flt, flt.layout.log_mu)):
        out = f.output_pass(f.log_rate(inputs), transitions=True)(inputs)
        xs, ps, failed = smooth_outputs(out, states)
        assert failed == 0
        var_f, var_s = np.einsum("nii->ni", out.p), np.einsum("nii->ni", ps)
        assert np.all(var_s <= var_f * (1.0 + 1e-9))
        assert np.mean(var_s[:, 1] < 0.9 * var_f[:, 1]) > 0.5  # Vx: the future helps
        assert np.linalg.eigvalsh(ps)[:, 0].min() > 0.0
        if states is not None:
            np.testing.assert_array_equal(xs[:, states:], out.x[:, states:])
            np.testing.assert_array_equal(ps[:, states:, states:], out.p[:, states:, states:])
            # over the whole state most updates are not Bayes ones (the Schmidt rows), over
            # the smoothed block every one is here
            assert np.mean(bayes_updates(out.pp[1:], out.p[1:])) < 0.5
            blk = slice(0, states)
            assert np.all(bayes_updates(np.ascontiguousarray(out.pp[1:, blk, blk]),
                                        np.ascontiguousarray(out.p[1:, blk, blk])))


def test_an_update_that_raised_the_covariance_starts_a_segment():
    """The NIS monitor's inflation (or any update that does not contract P) is not a Bayes step:
    the backward pass does not cross it (the samples before it are what cutting the log there
    gives)."""
    rec = sideslip.simulate("lane-change", "punto", seed=2)
    flt = _ukf().for_recording(rec)
    inputs = flt.loop_inputs(rec)
    out = flt.output_pass(flt.log_rate(inputs), transitions=True)(inputs)
    cut = 400
    inflated = out._replace(p=out.p.copy())
    inflated.p[cut] *= 1.5  # as the monitor does
    xs, ps, _ = smooth_outputs(inflated)
    head = UkfOutputs._make(f[:cut] for f in inflated)
    xs_head, ps_head, _ = smooth_outputs(head)
    np.testing.assert_array_equal(xs[:cut], xs_head)
    np.testing.assert_array_equal(ps[:cut], ps_head)
    xs_plain, _, _ = smooth_outputs(out)
    assert not np.allclose(xs_plain[:cut], xs_head)


def test_robust_smoothed_mixes_the_smoothed_filters_with_the_smoothed_probabilities():
    rec = sideslip.simulate("slalom", "punto", seed=1)
    est, causal = _estimated(rec, "robust")
    assert est.metadata["smoother"] == NAME and "smoother_bank" in est.metadata
    for name in ("valid", "reason", "nis"):
        np.testing.assert_array_equal(est[name], causal[name], err_msg=name)
    w_f, w_s = causal["adaptive_probability"], est["adaptive_probability"]
    assert w_s[-1] == pytest.approx(w_f[-1], abs=1e-12)  # the last sample: nothing after it
    assert np.abs(w_s - w_f).max() > 0.05
    m_c, m_s = (sideslip.evaluate(e, rec, "punto") for e in (causal, est))
    assert m_s["beta_rmse_deg"] < 1.5 * m_c["beta_rmse_deg"]  # the grid: docs/smoother.md
    # the smoothed band's coverage, over three seeds (one seed's moves by a few %: 0.85-0.90
    # on seeds 1-3 with the inputs' noise in Q)
    cover = [sideslip.evaluate(_estimated(r, "robust")[0], r, "punto")["beta_coverage_2sigma"]
             for r in (rec, *(sideslip.simulate("slalom", "punto", seed=s) for s in (2, 3)))]
    assert 0.85 <= float(np.mean(cover)) <= 1.0 and min(cover) >= 0.8


def test_robust_chunked_equals_whole_log_within_the_documented_tolerance():
    rec = sideslip.simulate("circle", "punto", seed=0)
    flt = RobustFilter("punto")
    whole = Estimates.concatenate(list(ukf_smoothed_pieces(flt, rec, rows=len(rec))))
    chunked = Estimates.concatenate(list(ukf_smoothed_pieces(flt, rec, rows=256)))
    assert chunked.metadata["smoother_lag"] == SMOOTHER_LAG
    assert chunked.metadata["smoother_bank_lag"] == BANK_LAG
    np.testing.assert_allclose(chunked["beta"], whole["beta"], rtol=0, atol=math.radians(1e-6))
    np.testing.assert_allclose(chunked["beta_std"], whole["beta_std"], rtol=1e-4)
    np.testing.assert_allclose(chunked["adaptive_probability"], whole["adaptive_probability"],
                               rtol=0, atol=1e-4)
    # the states' lag is too short for the probabilities
    short = Estimates.concatenate(list(bank_smoothed_pieces(flt, rec, rows=256,
                                                            bank_lag=SMOOTHER_LAG)))
    assert np.abs(short["adaptive_probability"] - whole["adaptive_probability"]).max() > 1e-2


def test_cli_smooth_ukf(tmp_path):
    from cli_runner import cli_runner
    from sideslip.cli import app
    from sideslip.io.writers import read_estimates

    rec = sideslip.simulate("step", "punto", seed=0)
    log = tmp_path / "run.csv"
    rec.to_pandas().to_csv(log, index=False)
    out = tmp_path / "est.csv"
    result = cli_runner().invoke(app, ["estimate", str(log), "--method", "ukf", "--smooth",
                                       "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    written = read_estimates(out)
    assert written.metadata["smoother"] == NAME
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = sideslip.estimate(sideslip.read(log), method="ukf", smooth=True)
    np.testing.assert_allclose(written["beta"], expected["beta"], rtol=0, atol=1e-12)
