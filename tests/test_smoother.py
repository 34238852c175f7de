"""The RTS smoother (sideslip.estimators.rts, .ekf_smoother) against independent references.

* The backward kernel equals a textbook Rauch-Tung-Striebel smoother written here in numpy
  (Sarkka 2013, Theorem 8.2, with np.linalg.solve) on a linear-Gaussian constant-velocity
  model, to round-off, also across a segment break.
* On the EKF: the prediction the backward pass recomputes equals the filter's own predict;
  the smoothed covariance is nowhere above the filtered one; on the filter's own model (truth
  drawn from its process and measurement noise) the smoother is more accurate than the filter
  and its +-2 sigma bands hold.
* Segments: a stop in the middle is not smoothed across and parked samples are the filter's;
  a short gap (prediction only) is smoothed. Chunked equals whole-log within the documented
  tolerance (docs/smoother.md, "Chunks"). These for the UKF's smoother too (the rest of it:
  tests/test_ukf_smoother.py).
* The API and CLI switch (smooth=True, --smooth) and their errors.

CI runs the linear and segment cases with ``NUMBA_DISABLE_JIT=1`` too (.ci/run).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import warnings

import numpy as np
import pytest

import sideslip
from bench_scripts import load_bench
from naive_kalman import kf_predict, kf_update, rts_smooth
from recordings import kinematic_recording
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.ekf_sample import EkfInputs, EkfOutputs
from sideslip.estimators.ekf_smoother import (
    SMOOTHER_LAG,
    ekf_transition,
    ekf_transitions,
    filter_pass,
    segment_starts,
    smooth_outputs,
)
from sideslip.estimators.ekf_transition import TransitionWork, predict, transition
from sideslip.estimators.filter_policy import Reason
from sideslip.estimators.paper_ekf import PaperEKF
from sideslip.estimators.rts import RtsWork, StoredTransitions, rts_stored
from sideslip.params import NoiseSpec
from sideslip.recording import Recording

# --- the backward kernel on a linear-Gaussian model --------------------------------------------

def _linear_run(n: int, seed: int):
    """A constant-velocity target, position measured: the Kalman filter's filtered and
    predicted moments (tests/naive_kalman.py) with a time-varying step."""
    rng = np.random.default_rng(seed)
    dts = rng.uniform(0.05, 0.15, n)
    h, r = np.array([[1.0, 0.0]]), np.array([[0.25]])
    x_true = np.array([0.0, 1.0])
    x, p = np.array([0.0, 0.0]), np.diag([4.0, 4.0])
    xf, pf = np.empty((n, 2)), np.empty((n, 2, 2))
    xp, pp, a_all = np.zeros((n, 2)), np.zeros((n, 2, 2)), np.zeros((n, 2, 2))
    for k in range(n):
        if k > 0:
            dt = dts[k]
            a = np.array([[1.0, dt], [0.0, 1.0]])
            q = 0.3 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            x_true = a @ x_true + rng.multivariate_normal(np.zeros(2), q)
            x, p = kf_predict(x, p, a, q)
            xp[k], pp[k], a_all[k] = x, p, a
        z = h @ x_true + rng.normal(0.0, 0.5, 1)
        x, p, _, _ = kf_update(x, p, z, h, r)
        xf[k], pf[k] = x, p
    return xf, pf, xp, pp, a_all


def _stored(xp, pp, a, pf) -> StoredTransitions:
    """The stored predictions of a linear run: row k + 1 holds C = A_k+1 P_k|k."""
    ct = np.zeros_like(pp)
    ct[1:] = a[1:] @ pf[:-1]
    return StoredTransitions(xp, pp, ct)


def test_backward_kernel_equals_textbook_rts_on_a_linear_model():
    n = 200
    xf, pf, xp, pp, a = _linear_run(n, seed=4)
    start = np.zeros(n, dtype=bool)
    start[0] = True
    start[120] = True  # a break: [0, 120) and [120, n) smoothed apart
    xs, ps = np.empty_like(xf), np.empty_like(pf)
    failed = rts_stored(n, start, xf, pf, _stored(xp, pp, a, pf), RtsWork.empty(2), xs, ps)
    assert failed == 0
    for sl in (slice(0, 120), slice(120, n)):
        ref_x, ref_p = rts_smooth(xf[sl], pf[sl], xp[sl], pp[sl], a[sl])
        np.testing.assert_allclose(xs[sl], ref_x, rtol=0, atol=1e-12 * np.abs(ref_x).max())
        np.testing.assert_allclose(ps[sl], ref_p, rtol=0, atol=1e-12 * np.abs(ref_p).max())
    np.testing.assert_array_equal(ps, np.transpose(ps, (0, 2, 1)))  # exactly symmetric
    np.testing.assert_array_equal(xs[119], xf[119])  # a segment's end is its filtered value
    assert not np.allclose(xs[:119], xf[:119])


def test_backward_kernel_leaves_a_non_positive_prediction_as_filtered():
    n = 30
    xf, pf, xp, pp, a = _linear_run(n, seed=5)
    pp[10] = -np.eye(2)  # not positive definite: no gain from sample 9
    start = np.zeros(n, dtype=bool)
    xs, ps = np.empty_like(xf), np.empty_like(pf)
    failed = rts_stored(n, start, xf, pf, _stored(xp, pp, a, pf), RtsWork.empty(2), xs, ps)
    assert failed == 1
    np.testing.assert_array_equal(xs[9], xf[9])
    ref_x, _ = rts_smooth(xf[:10], pf[:10], xp[:10], pp[:10], a[:10])
    np.testing.assert_allclose(xs[:10], ref_x, rtol=0, atol=1e-12 * np.abs(ref_x).max())


# --- the EKF -----------------------------------------------------------------------------------

def _forward(ekf: PaperEKF, t, u, z, avail) -> EkfOutputs:
    return filter_pass(ekf.params)(EkfInputs(t, u, z, avail))


def _simulated_forward(maneuver: str = "lane-change"):
    rec = sideslip.simulate(maneuver, "punto", seed=1)
    ekf = PaperEKF("punto")
    t, u, _, z, avail = ekf.filter_inputs(rec)
    return ekf, t, u, avail, _forward(ekf, t, u, z, avail)


def test_recomputed_prediction_equals_the_filters_predict():
    ekf, t, u, avail, out = _simulated_forward()
    prm = ekf.params
    model = ekf_transitions(t, u, avail, prm)
    wk = RtsWork.empty(8)
    start = segment_starts(out.active, out.reason)
    checked = 0
    for k in range(0, t.size - 1, 37):
        if start[k + 1]:
            continue
        assert ekf_transition(k, out.x, out.covariance, model, wk)
        x, p = out.x[k].copy(), out.covariance[k].copy()
        dt = t[k + 1] - t[k]
        predict(x, p, u[k + 1], dt, ekf.substeps(dt), prm.q_load, prm.model, prm.q_const,
                TransitionWork.empty())  # what the filter did at sample k + 1
        np.testing.assert_allclose(wk.xp, x, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(wk.pp, p, rtol=0, atol=1e-10 * np.abs(p).max())
        _, a = transition(out.x[k], u[k + 1], dt, ekf.model, ekf.substeps(dt))
        np.testing.assert_allclose(wk.ct, a @ out.covariance[k], rtol=0,
                                   atol=1e-12 * np.abs(wk.ct).max())
        checked += 1
    assert checked > 15


@pytest.mark.parametrize("maneuver", ["lane-change", "circle"])
def test_smoothed_covariance_never_above_the_filters(maneuver):
    ekf, t, u, avail, out = _simulated_forward(maneuver)
    xs, ps, failed = smooth_outputs(out, ekf.params, t, u, avail)
    assert failed == 0
    var_f = np.einsum("nii->ni", out.covariance)
    var_s = np.einsum("nii->ni", ps)
    assert np.all(var_s <= var_f * (1.0 + 1e-9))
    assert np.all(var_s > 0.0)
    assert np.mean(var_s[:, 1] < 0.9 * var_f[:, 1]) > 0.5  # Vx: the future helps


def test_on_the_filters_own_model_the_smoother_is_more_accurate_and_consistent():
    truth, out, xs, ps, failed = load_bench("smooth").own_model_run(seed=1)
    assert failed == 0
    sl = slice(300, -10)  # after the filter settled
    err_f, err_s = out.x[sl] - truth[sl], xs[sl] - truth[sl]
    rmse_f, rmse_s = np.sqrt((err_f**2).mean(0)), np.sqrt((err_s**2).mean(0))
    assert rmse_s[1] < 0.8 * rmse_f[1]  # Vx
    assert rmse_s[7] < 0.8 * rmse_f[7]  # Fx_front
    assert rmse_s.sum() < rmse_f.sum()
    std_s = np.sqrt(np.einsum("nii->ni", ps[sl]))
    coverage = np.mean(np.abs(err_s) <= 2.0 * std_s, axis=0)
    assert np.all(coverage > 0.85) and np.all(coverage < 0.995)
    nees = np.einsum("ni,nij,nj->n", err_s, np.linalg.inv(ps[sl]), err_s).mean()
    assert 6.0 < nees < 10.0  # chi-square, 8 dof: mean 8


# --- segments and chunks -----------------------------------------------------------------------

def _stop_and_go() -> Recording:
    """12 m/s with steering, braking to a stop at t = 6-7 s, away again (no-slip kinematics
    with the paper's sensor noise)."""
    t = np.arange(1400) / 100.0
    speed = np.clip(np.maximum((6.0 - t) * 4.0, (t - 7.0) * 4.0), 0.0, 12.0)
    return kinematic_recording(speed, 0.04 * np.sin(2 * np.pi * 0.4 * t), seed=3)


def _pieces(method: str, smooth: bool):
    spec = sideslip.methods.REGISTRY[method]
    where = spec.smoothed if smooth else f"{spec.module}.{spec.pieces}"
    assert where is not None
    module, name = where.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def _smoothed(rec: Recording, noise: NoiseSpec | None = None, method: str = "ekf",
              **kw) -> Estimates:
    """The method's smoother (``rows``, ``lag``) as ``sideslip.estimate(smooth=True)`` runs it."""
    return Estimates.concatenate(list(_pieces(method, True)(rec, "punto", noise, **kw)),
                                 extras=True)


def _causal(rec: Recording, method: str) -> Estimates:
    return Estimates.concatenate(list(_pieces(method, False)(rec, "punto", rows=len(rec))),
                                 extras=True)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_a_stop_is_not_smoothed_across_and_parked_samples_are_the_filters(method):
    rec = _stop_and_go()
    causal = _causal(rec, method)
    whole = _smoothed(rec, method=method, rows=len(rec))
    parked = causal["reason"] == Reason.LOW_SPEED
    assert parked.sum() > 100
    first = int(np.argmax(parked))
    for name in causal.columns:  # parked: the filter's, every column
        np.testing.assert_array_equal(whole[name][parked], causal[name][parked], err_msg=name)
    for name in ("valid", "reason", "nis"):
        np.testing.assert_array_equal(whole[name], causal[name], err_msg=name)
    # before the stop: what the log cut at the stop gives (nothing after it reached back)
    before = _smoothed(rec.slice(None, rec.t[first]), method=method, rows=len(rec))
    for name in ("beta", "beta_std", "vy", "fy_fl", "fx_front"):
        np.testing.assert_array_equal(whole[name][:first], before[name], err_msg=name)
    assert not np.allclose(whole["beta"][:first - 1], causal["beta"][:first - 1], rtol=0,
                           atol=1e-9)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_a_short_gap_is_smoothed(method):
    rec = sideslip.simulate("lane-change", "punto", seed=2)
    gap = np.zeros(len(rec))
    at = len(rec) // 2
    gap[at:at + 30] = 1.0  # 0.3 s: predicted without an update, the filter keeps running
    rec = rec.with_channels({"gap": gap})
    causal = _causal(rec, method)
    whole = _smoothed(rec, method=method, rows=len(rec))
    inside = slice(at, at + 30)
    assert np.all(causal["reason"][inside] == Reason.GAP)
    assert np.all(whole["beta_std"][inside] < causal["beta_std"][inside])
    # the filter's band grows through the gap, the smoother's closes towards its end
    last = at + 29
    assert whole["beta_std"][last] < 0.9 * causal["beta_std"][last]
    truth = rec["true_beta"][inside]
    assert np.abs(whole["beta"][inside] - truth).mean() < \
        np.abs(causal["beta"][inside] - truth).mean()


@pytest.mark.parametrize("method", ["ekf", "ukf"])
@pytest.mark.parametrize("maneuver", ["circle", "slalom"])
def test_chunked_equals_whole_log_within_the_documented_tolerance(maneuver, method):
    rec = sideslip.simulate(maneuver, "punto", seed=0)
    whole = _smoothed(rec, method=method, rows=len(rec))
    chunked = _smoothed(rec, method=method, rows=256)
    assert chunked.metadata["smoother_lag"] == SMOOTHER_LAG
    np.testing.assert_allclose(chunked["beta"], whole["beta"], rtol=0, atol=math.radians(1e-9))
    np.testing.assert_allclose(chunked["beta_std"], whole["beta_std"], rtol=1e-9)
    np.testing.assert_allclose(chunked["fy_fl"], whole["fy_fl"], rtol=0, atol=1e-6)
    no_lag = _smoothed(rec, method=method, rows=256, lag=0)  # the lag makes them agree
    assert np.abs(no_lag["beta"] - whole["beta"]).max() > math.radians(1e-3)


# --- API and CLI -------------------------------------------------------------------------------

def test_estimate_smooth_is_the_smoother_with_its_metadata():
    rec = sideslip.simulate("lane-change", "punto", seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = sideslip.estimate(rec, method="ekf", smooth=True)
        causal = sideslip.estimate(rec, method="ekf")
    assert est.metadata["smoother"] == "rts"
    assert est.metadata["smoother_lag"] == SMOOTHER_LAG
    assert "smoother" not in causal.metadata
    assert len(est) == len(rec)
    direct = _smoothed(rec, NoiseSpec(**est.metadata["noise"]),
                       rows=sideslip.methods.REGISTRY["ekf"].rows)
    np.testing.assert_array_equal(est["beta"], direct["beta"])
    np.testing.assert_array_equal(est["mu_y_fl"], direct["mu_y_fl"])
    assert not np.array_equal(est["beta"], causal["beta"])


def test_smooth_for_a_method_without_a_smoother_is_a_one_line_error(monkeypatch):
    from sideslip import methods

    registry = dict(methods.REGISTRY)
    registry["ukf"] = dataclasses.replace(registry["ukf"], smoothed=None)
    monkeypatch.setattr(methods, "REGISTRY", registry)
    with pytest.raises(SideslipError, match="method 'ukf' has no smoother") as err:
        methods.check_smoother("ukf")
    assert "\n" not in str(err.value)


def test_cli_smooth_writes_the_smoothed_estimates(tmp_path):
    from cli_runner import cli_runner
    from sideslip.cli import app

    runner = cli_runner()
    rec = sideslip.simulate("step", "punto", seed=0)
    log = tmp_path / "run.csv"
    rec.to_pandas().to_csv(log, index=False)
    out = tmp_path / "est.csv"
    result = runner.invoke(app, ["estimate", str(log), "--method", "ekf", "--smooth",
                                 "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    from sideslip.io.writers import read_estimates

    written = read_estimates(out)
    assert written.metadata["smoother"] == "rts"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = sideslip.estimate(sideslip.read(log), method="ekf", smooth=True)
    np.testing.assert_allclose(written["beta"], expected["beta"], rtol=0, atol=1e-12)
