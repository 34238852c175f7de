"""Accuracy and consistency of estimates against the ``true_*`` channels of a recording.

All metrics are computed over the samples the estimator marks ``valid`` (and where the truth is
defined); the fraction of valid samples is reported beside them. Baselines are scored by the same
code on the same samples.

Consistency (Bar-Shalom, Li and Kirubarajan 2001, sec. 5.4): for an n-dimensional error e with
claimed covariance P, NEES = e' P^-1 e is chi-square with n degrees of freedom when the filter is
consistent. The mean NEES over N samples is compared with the two-sided 95 % interval
[chi2.ppf(0.025, n N) / N, chi2.ppf(0.975, n N) / N], which treats the samples as independent;
consecutive filter errors are correlated, so the interval is a lower bound on the honest spread.
The same holds for the NIS of the innovations with n = 4.

Estimates and recording are matched by time, not by row count (:func:`match_times`): estimates
on the recording's own time base match sample for sample; estimates at another rate, on a
shifted grid or over a part of the recording are scored at their own times, with the truth (and
the recording's channels the baselines use) interpolated linearly onto them between the two
recording samples either side. Interpolation rather than the nearest sample: a 50 Hz estimate
half a 100 Hz sample off its truth would otherwise carry a 5 ms timing error, about 0.03 deg of
beta at 0.1 rad/s, the size of the errors being scored. A recording interval longer than 1.5
median intervals is a hole: estimates inside it are not scored (no truth is invented there).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.baselines import beta_linear_from_steer, beta_linear_from_yaw_rate
from sideslip.estimators.kinematic import has_pose, kinematic_sideslip
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import speed_from_rear_wheels
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

#: Truth channels of the 8-state vector [r, Vx, Vy, Fy x4, Fx_front], for NEES.
_TRUTH_STATE = ("true_yaw_rate", "true_vx", "true_vy", *(f"true_fy_{w}" for w in WHEELS))


@dataclass(frozen=True)
class Metrics:
    """Scores of one estimate against the truth.

    Parameters
    ----------
    values : mapping of str to float
        Named scores; angles in degrees (``*_deg``), forces in N, fractions in [0, 1].
    baselines : mapping of str to mapping of str to float
        For each baseline (``zero``, ``linear_steer``, ``linear_yaw_rate``, ``kinematic``), its
        ``beta_rmse_deg`` and ``beta_max_deg`` on the same samples.
    info : mapping
        Method, vehicle, sample counts.
    """

    values: Mapping[str, float]
    baselines: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    info: Mapping[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> float:
        return self.values[key]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return {"info": dict(self.info), "metrics": dict(self.values),
                "baselines": {k: dict(v) for k, v in self.baselines.items()}}

    def table(self) -> str:
        """A plain-text table, one metric a line (degrees for angles)."""
        lines = [f"{'metric':<32}{'value':>12}"]
        lines += [f"{k:<32}{v:>12.4g}" for k, v in self.values.items()]
        if self.baselines:
            lines.append("")
            lines.append(f"{'beta estimator / baseline':<32}{'RMSE deg':>12}{'max deg':>12}")
            lines.append(f"{self.info.get('method', 'estimate'):<32}"
                         f"{self.values['beta_rmse_deg']:>12.4f}"
                         f"{self.values['beta_max_deg']:>12.4f}")
            for name, b in self.baselines.items():
                lines.append(f"{name:<32}{b['beta_rmse_deg']:>12.4f}{b['beta_max_deg']:>12.4f}")
        return "\n".join(lines)


def rmse(error: NDArray[np.float64]) -> float:
    """Root mean square of ``error`` (nan for an empty array)."""
    return float(np.sqrt(np.mean(np.square(error)))) if error.size else float("nan")


def max_abs(error: NDArray[np.float64]) -> float:
    """max |error| (nan for an empty array)."""
    return float(np.max(np.abs(error))) if error.size else float("nan")


def chi2_mean_bounds(dof: int, n_samples: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` interval of the mean of ``n_samples`` chi-square(dof) variables."""
    from scipy.stats import chi2

    lo = (1.0 - level) / 2.0
    total = dof * n_samples
    return (float(chi2.ppf(lo, total) / n_samples), float(chi2.ppf(1.0 - lo, total) / n_samples))


def chi2_total_bounds(total_dof: float, n_samples: int,
                      level: float = 0.95) -> tuple[float, float]:
    """Interval of the mean of ``n_samples`` independent chi-square terms of ``total_dof`` dof."""
    from scipy.stats import chi2

    lo = (1.0 - level) / 2.0
    return (float(chi2.ppf(lo, total_dof) / n_samples),
            float(chi2.ppf(1.0 - lo, total_dof) / n_samples))


def measured_speed(recording: Recording, vehicle: VehicleParams) -> NDArray[np.float64]:
    """Vx as the estimator measures it: rear wheels by Eq 5, else the ``vx`` channel."""
    if recording.has("omega_rl", "omega_rr"):
        return speed_from_rear_wheels(recording["omega_rl"], recording["omega_rr"],
                                      vehicle.tires.wheel_radius)
    if "vx" in recording:
        return np.asarray(recording["vx"])
    raise SideslipError(f"{recording.source}: missing channel 'omega_rl'/'omega_rr' or 'vx' "
                        "(the longitudinal speed)")


def baseline_betas(
    recording: Recording, vehicle: VehicleParams
) -> tuple[dict[str, NDArray[np.float64]], dict[str, NDArray[np.bool_]]]:
    """beta of each baseline on the recording's time base [rad] (``kinematic`` when posed).

    Returns
    -------
    betas : dict of str to ndarray
        Each baseline's beta [rad].
    defined : dict of str to ndarray of bool
        Where each baseline is defined: everywhere, except the kinematic beta (standstill and
        the ends of the record).
    """
    speed = measured_speed(recording, vehicle)
    n = len(recording)
    betas = {
        "zero": np.zeros(n),
        "linear_steer": beta_linear_from_steer(recording["steer"], speed, vehicle),
        "linear_yaw_rate": beta_linear_from_yaw_rate(recording["yaw_rate"], speed, vehicle),
    }
    defined = {name: np.ones(n, dtype=bool) for name in betas}
    if has_pose(recording):
        betas["kinematic"], defined["kinematic"] = kinematic_sideslip(recording)
    return betas, defined


@dataclass(frozen=True)
class TimeMatch:
    """Where estimate rows fall on a recording's time base (:func:`match_times`).

    Parameters
    ----------
    rows : ndarray of int, shape (m,)
        The estimate rows that fall on the recording (the others are not scored).
    left : ndarray of int, shape (m,)
        For each, the recording sample at or before it.
    weight : ndarray, shape (m,)
        Linear weight of the sample after ``left``; 0 on a recording sample.
    shift : float
        [s] added to the estimates' ``t`` to put them on the recording's clock.
    """

    rows: NDArray[np.intp]
    left: NDArray[np.intp]
    weight: NDArray[np.float64]
    shift: float = 0.0

    def values(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Recording channel ``x`` at the matched rows' times (exact on a sample)."""
        x = np.asarray(x)
        right = np.minimum(self.left + 1, x.shape[0] - 1)
        w = self.weight.reshape((-1,) + (1,) * (x.ndim - 1))
        on_sample = w == 0.0
        return np.where(on_sample, x[self.left], x[self.left] * (1.0 - w) + x[right] * w)

    def flags(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """A boolean recording channel at the matched rows: true where both samples used are."""
        right = np.minimum(self.left + 1, mask.shape[0] - 1)
        return np.asarray(mask[self.left] & ((self.weight == 0.0) | mask[right]))


def time_shift(estimates: Estimates, recording: Recording) -> float:
    """[s] to add to the estimates' ``t`` to put them on the recording's clock.

    Both may record a ``time_offset`` (the Unix time of their t = 0, e.g. a ROS log read
    through a channel map): the shift is the difference. Estimates without one (or 0) are on
    the recording's own clock (estimates made in memory from it, or a CSV written without an
    offset).
    """
    est_offset = float(estimates.metadata.get("time_offset") or 0.0)
    if est_offset == 0.0:
        return 0.0
    return est_offset - float(recording.metadata.get("time_offset") or 0.0)


def match_times(estimates: Estimates, recording: Recording, *,
                name: str = "estimates") -> TimeMatch:
    """Match estimate rows to the recording by time (the module docstring says how).

    A row on a recording sample (within 1e-3 of the median interval, float noise of a
    written file) takes that sample; a row between two samples at most 1.5 median intervals
    apart is interpolated between them; any other row (outside the recording, in a hole) is
    not matched.

    Raises
    ------
    SideslipError
        No row falls on the recording (no time overlap: another run, or another clock); the
        message names ``name`` and the recording's source.
    """
    shift = time_shift(estimates, recording)
    te = np.asarray(estimates.t, dtype=float) + shift
    tr = np.asarray(recording.t, dtype=float)
    n = tr.size
    dt = float(np.median(np.diff(tr))) if n > 1 else 0.0
    tol = 1e-3 * dt if n > 1 else 1e-9
    i = np.searchsorted(tr, te, side="right") - 1  # tr[i] <= te < tr[i + 1]
    lo = np.clip(i, 0, n - 1)
    hi = np.clip(i + 1, 0, n - 1)
    on_left = (i >= 0) & (np.abs(te - tr[lo]) <= tol)
    on_right = (i + 1 < n) & (np.abs(tr[hi] - te) <= tol)
    span = tr[hi] - tr[lo]
    inside = (i >= 0) & (i + 1 < n) & (span <= 1.5 * dt)
    matched = on_left | on_right | inside
    if not matched.any():
        moved = f", moved by the time offsets {shift:+.3f} s" if shift else ""
        t_est = estimates.t
        raise SideslipError(
            f"{name} and {recording.source} do not overlap in time: the estimates span "
            f"{t_est[0]:.3f}..{t_est[-1]:.3f} s{moved}, the recording {tr[0]:.3f}..{tr[-1]:.3f} "
            "s: not the same run, or not the same clock")
    exact = on_left | on_right
    left = np.where(on_right & ~on_left, hi, lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = np.where(exact, 0.0, (te - tr[lo]) / np.where(span > 0, span, 1.0))
    rows = np.flatnonzero(matched)
    return TimeMatch(rows=rows, left=left[rows], weight=weight[rows], shift=shift)


def evaluate(estimates: Estimates, recording: Recording, vehicle: VehicleParams, *,
             name: str = "estimates") -> Metrics:
    """Score ``estimates`` against the truth channels of ``recording``.

    Parameters
    ----------
    estimates : Estimates
        Of the recording (or of a part of it, or at another rate): the rows are matched by
        time (:func:`match_times`), the ``time_offset`` of both taken into account.
    recording : Recording
        Must hold ``true_beta``; force, load and velocity metrics are added when the matching
        ``true_*`` channels exist.
    vehicle : VehicleParams
        For m (Fx_front vs m a_x) and the linear baselines.
    name : str
        What the estimates are called in messages (their file).

    Returns
    -------
    Metrics
        ``info`` holds ``method`` (``"unknown method"`` when the metadata does not say),
        ``vehicle``, ``samples`` (the estimate rows matched), ``valid``, ``estimate_rows``,
        ``unmatched_rows`` and ``time_shift_s``.

    Raises
    ------
    SideslipError
        No truth, no time overlap, no valid matched sample.
    """
    if "true_beta" not in recording:
        raise SideslipError(f"{recording.source}: no truth to evaluate against "
                            "(missing channel 'true_beta')")
    match = match_times(estimates, recording, name=name)
    mask = estimates.valid[match.rows]
    n_valid = int(mask.sum())
    if n_valid == 0:
        raise SideslipError(f"{name}: no valid sample to evaluate")
    rows = match.rows[mask]

    def est(column: str) -> NDArray[np.float64]:
        return np.asarray(estimates[column][rows])

    def true(channel: str) -> NDArray[np.float64]:
        return match.values(recording[channel])[mask]

    deg = np.degrees
    truth_beta = true("true_beta")
    err_beta = est("beta") - truth_beta
    std = est("beta_std")
    v: dict[str, float] = {
        "beta_rmse_deg": float(deg(rmse(err_beta))),
        "beta_max_deg": float(deg(max_abs(err_beta))),
        "beta_bias_deg": float(deg(np.mean(err_beta))),
        "beta_peak_true_deg": float(deg(max_abs(truth_beta))),
        "beta_coverage_2sigma": float(np.mean(np.abs(err_beta) <= 2.0 * std)),
        "beta_nees_mean": float(np.mean((err_beta / np.maximum(std, 1e-12)) ** 2)),
        "valid_fraction": n_valid / len(match.rows),
    }
    if "true_vy" in recording:
        v["vy_rmse"] = rmse(est("vy") - true("true_vy"))
    if "true_vx" in recording:
        v["vx_rmse"] = rmse(est("vx") - true("true_vx"))
    if "true_yaw_rate" in recording:
        v["yaw_rate_rmse_deg_s"] = float(deg(rmse(est("yaw_rate") - true("true_yaw_rate"))))
    _force_metrics(v, est, true, recording, vehicle)
    _consistency(v, estimates, rows, true, recording)
    baselines = {}
    betas, defined = baseline_betas(recording, vehicle)
    for base, beta in betas.items():
        keep = match.flags(defined[base])[mask]
        e = match.values(beta)[mask][keep] - truth_beta[keep]
        baselines[base] = {"beta_rmse_deg": float(deg(rmse(e))),
                           "beta_max_deg": float(deg(max_abs(e))),
                           "samples": int(keep.sum())}
    info = {"method": estimates.metadata.get("method", "unknown method"),
            "vehicle": vehicle.name, "samples": len(match.rows), "valid": n_valid,
            "estimate_rows": len(estimates), "unmatched_rows": len(estimates) - len(match.rows),
            "time_shift_s": match.shift}
    return Metrics(values=v, baselines=baselines, info=info)


Column = Callable[[str], NDArray[np.float64]]


def _force_metrics(v: dict[str, float], est: Column, true: Column, rec: Recording,
                   vehicle: VehicleParams) -> None:
    """Tire-force scores; ``est``/``true`` give an estimate column / a recording channel on the
    scored samples."""
    if rec.has(*(f"true_fy_{w}" for w in WHEELS)):
        for axle, pair in (("front", ("fl", "fr")), ("rear", ("rl", "rr"))):
            truth = true(f"true_fy_{pair[0]}") + true(f"true_fy_{pair[1]}")
            e = est(f"fy_{pair[0]}") + est(f"fy_{pair[1]}") - truth
            v[f"fy_{axle}_rmse_n"] = rmse(e)
            v[f"fy_{axle}_rmse_pct_peak"] = 100.0 * rmse(e) / max(max_abs(truth), 1e-9)
        for w in WHEELS:
            truth = true(f"true_fy_{w}")
            e = est(f"fy_{w}") - truth
            v[f"fy_{w}_rmse_n"] = rmse(e)
            v[f"fy_{w}_rmse_pct_peak"] = 100.0 * rmse(e) / max(max_abs(truth), 1e-9)
    if rec.has(*(f"true_fz_{w}" for w in WHEELS)):
        v["fz_rmse_n"] = rmse(np.concatenate([est(f"fz_{w}") - true(f"true_fz_{w}")
                                              for w in WHEELS]))
    if "true_ax" in rec:
        v["fx_front_vs_m_ax_rmse_n"] = rmse(est("fx_front") - vehicle.body.mass * true("true_ax"))
    if rec.has("true_fx_fl", "true_fx_fr"):
        v["fx_front_rmse_n"] = rmse(est("fx_front") - (true("true_fx_fl") + true("true_fx_fr")))


#: Names under which :func:`consistency_terms` may be given in ``Estimates.extras`` (one value
#: per row), for estimates whose state and covariance extras were not kept (streamed).
CONSISTENCY_TERMS = ("nees_terms", "nees_dof_terms", "nis_terms", "nis_dof_terms")


def consistency_terms(estimates: Estimates, recording: Recording) -> dict[str, NDArray[np.float64]]:
    """Per-row NEES of the 8-state vector and NIS of the innovations, with their degrees of
    freedom, under the names of :data:`CONSISTENCY_TERMS`: what :func:`evaluate` averages,
    for a piece of a streamed run whose covariances are then dropped.

    Parameters
    ----------
    estimates : Estimates
        With the extras ``state`` and ``covariance`` (for NEES; also needs the recording's
        ``true_*`` state channels), ``innovations`` and ``innovation_cov`` (for NIS).
    recording : Recording
        The truth; the rows are matched to it by time (:func:`match_times`).

    Returns
    -------
    dict of str to ndarray, shape (n,)
        What the extras allow (NEES, NIS, both or neither), NaN on the rows that are not valid
        or not on the recording (the metrics are taken over the valid matched rows).
    """
    match = match_times(estimates, recording)
    keep = estimates.valid[match.rows]
    rows = match.rows[keep]

    def true(channel: str) -> NDArray[np.float64]:
        return match.values(recording[channel])[keep]

    n = len(estimates)
    out = {}
    for name, values in _terms(estimates, rows, true, recording).items():
        out[name] = np.full(n, np.nan)
        out[name][rows] = values
    return out


def _terms(est: Estimates, rows: NDArray[np.intp], true: Column,
           rec: Recording) -> dict[str, NDArray[np.float64]]:
    """NEES, NIS and their degrees of freedom on the estimate ``rows`` (what the extras
    allow)."""
    ex = est.extras
    out: dict[str, NDArray[np.float64]] = {}
    if "state" in ex and "covariance" in ex and rec.has(*_TRUTH_STATE, "true_fx_fl",
                                                         "true_fx_fr"):
        truth = np.column_stack([true(c) for c in _TRUTH_STATE]
                                + [true("true_fx_fl") + true("true_fx_fr")])
        err = ex["state"][rows] - truth
        cov = ex["covariance"][rows]
        out["nees_terms"] = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
        out["nees_dof_terms"] = np.full(rows.size, float(err.shape[1]))
    if "innovations" in ex and "innovation_cov" in ex:
        nu = ex["innovations"][rows]
        s = ex["innovation_cov"][rows]
        out["nis_terms"] = np.einsum("ni,ni->n", nu, np.linalg.solve(s, nu[..., None])[..., 0])
        # Outputs a sample did not use (masked, gated) carry zero innovation: count only the
        # used ones as degrees of freedom.
        out["nis_dof_terms"] = (np.sum(ex["used"][rows], axis=1, dtype=float) if "used" in ex
                                else np.full(rows.size, float(nu.shape[1])))
    return out


def _consistency(v: dict[str, float], est: Estimates, rows: NDArray[np.intp], true: Column,
                 rec: Recording) -> None:
    given = {k: est.extras[k][rows] for k in CONSISTENCY_TERMS if k in est.extras}
    terms = given or _terms(est, rows, true, rec)
    if "nees_terms" in terms:
        nees = terms["nees_terms"]
        lo, hi = chi2_mean_bounds(int(terms["nees_dof_terms"][0]), nees.size)
        v["nees_mean"] = float(np.mean(nees))
        v["nees_bound_lo"], v["nees_bound_hi"] = lo, hi
    if "nis_terms" in terms:
        nis = terms["nis_terms"]
        lo, hi = chi2_total_bounds(float(np.sum(terms["nis_dof_terms"])), nis.size)
        v["nis_mean"] = float(np.mean(nis))
        v["nis_bound_lo"], v["nis_bound_hi"] = lo, hi


def consistency_notes(metrics: Metrics) -> list[tuple[str, str]]:
    """What each consistency figure of ``metrics`` says, from its numbers: (figure, meaning).

    The mean NEES of the full state (8 states, ``nees_mean``), of beta alone
    (``beta_nees_mean``, 1 dof, beside ``beta_coverage_2sigma``) and the mean NIS are each
    compared with their 95 % interval: inside, the covariance is consistent with the errors;
    above, it is too small (the filter is overconfident); below, too large (conservative).
    For the NEES, scaling the covariance by ``NEES / dof`` would bring the mean to the dof
    (NEES is linear in P^-1), i.e. sigmas ``sqrt(NEES / dof)`` times larger. The intervals
    treat samples as independent; filter errors are correlated, so the honest ones are wider.
    Figures the metrics lack (estimates read from a file carry no covariance) are left out.
    """
    v = metrics.values
    n = int(metrics.info.get("valid", 0) or 0)
    notes: list[tuple[str, str]] = []

    def verdict(value: float, lo: float, hi: float) -> str:
        return "above" if value > hi else ("below" if value < lo else "inside")

    if "nees_mean" in v and "nees_bound_lo" in v:
        nees, lo, hi = v["nees_mean"], v["nees_bound_lo"], v["nees_bound_hi"]
        dof = len(_TRUTH_STATE) + 1
        where = verdict(nees, lo, hi)
        far = "far " if nees > 10 * hi else ""
        text = {"inside": "consistent: the errors are as large as the covariance claims",
                "above": f"covariance {far}too small (overconfident)",
                "below": "covariance too large (conservative)"}[where]
        fit = "" if where == "inside" else f"; sigmas x{math.sqrt(nees / dof):.2g} would fit"
        notes.append((f"NEES {nees:.3g} vs {lo:.3g}-{hi:.3g}", f"full state ({dof}): {text}{fit}"))
    if "beta_nees_mean" in v and n > 0:
        nees = v["beta_nees_mean"]
        lo, hi = chi2_mean_bounds(1, n)
        text = {"inside": "beta's own sigma is consistent",
                "above": "beta's own sigma is too small (overconfident)",
                "below": "beta's own sigma is too large (conservative)"}[verdict(nees, lo, hi)]
        cover = v.get("beta_coverage_2sigma")
        if cover is not None:
            text += f": {100 * cover:.1f} % of errors within 2 sigma (95.4 % expected)"
        notes.append((f"beta NEES {nees:.3g} vs {lo:.3g}-{hi:.3g}", text))
    if "nis_mean" in v and "nis_bound_lo" in v:
        nis, lo, hi = v["nis_mean"], v["nis_bound_lo"], v["nis_bound_hi"]
        text = {"inside": "the innovations are as large as the filter predicts",
                "above": "innovations larger than predicted: R or Q too small (overconfident)",
                "below": "innovations smaller than predicted: R or Q too large (conservative)",
                }[verdict(nis, lo, hi)]
        notes.append((f"NIS {nis:.3g} vs {lo:.3g}-{hi:.3g}", text))
    return notes
