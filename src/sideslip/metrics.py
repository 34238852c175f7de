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
"""

from __future__ import annotations

from collections.abc import Mapping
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


def evaluate(estimates: Estimates, recording: Recording, vehicle: VehicleParams) -> Metrics:
    """Score ``estimates`` against the truth channels of ``recording``.

    Parameters
    ----------
    estimates : Estimates
        One row per sample of ``recording``.
    recording : Recording
        Must hold ``true_beta``; force, load and velocity metrics are added when the matching
        ``true_*`` channels exist.
    vehicle : VehicleParams
        For m (Fx_front vs m a_x) and the linear baselines.

    Raises
    ------
    SideslipError
        No truth, or estimates and recording of different lengths.
    """
    if "true_beta" not in recording:
        raise SideslipError(f"{recording.source}: no truth to evaluate against "
                            "(missing channel 'true_beta')")
    if len(estimates) != len(recording):
        raise SideslipError(f"estimates have {len(estimates)} rows, {recording.source} has "
                            f"{len(recording)} samples: not the same run")
    mask = estimates.valid
    n_valid = int(mask.sum())
    if n_valid == 0:
        raise SideslipError("estimates: no valid sample to evaluate")
    deg = np.degrees
    truth_beta = recording["true_beta"][mask]
    err_beta = estimates["beta"][mask] - truth_beta
    std = estimates["beta_std"][mask]
    v: dict[str, float] = {
        "beta_rmse_deg": float(deg(rmse(err_beta))),
        "beta_max_deg": float(deg(max_abs(err_beta))),
        "beta_bias_deg": float(deg(np.mean(err_beta))),
        "beta_peak_true_deg": float(deg(max_abs(truth_beta))),
        "beta_coverage_2sigma": float(np.mean(np.abs(err_beta) <= 2.0 * std)),
        "beta_nees_mean": float(np.mean((err_beta / np.maximum(std, 1e-12)) ** 2)),
        "valid_fraction": n_valid / len(recording),
    }
    if "true_vy" in recording:
        v["vy_rmse"] = rmse(estimates["vy"][mask] - recording["true_vy"][mask])
    if "true_vx" in recording:
        v["vx_rmse"] = rmse(estimates["vx"][mask] - recording["true_vx"][mask])
    if "true_yaw_rate" in recording:
        v["yaw_rate_rmse_deg_s"] = float(deg(rmse(estimates["yaw_rate"][mask]
                                                  - recording["true_yaw_rate"][mask])))
    _force_metrics(v, estimates, recording, mask, vehicle)
    _consistency(v, estimates, recording, mask)
    baselines = {}
    betas, defined = baseline_betas(recording, vehicle)
    for name, beta in betas.items():
        keep = mask & defined[name]
        e = beta[keep] - recording["true_beta"][keep]
        baselines[name] = {"beta_rmse_deg": float(deg(rmse(e))),
                           "beta_max_deg": float(deg(max_abs(e))),
                           "samples": int(keep.sum())}
    info = {"method": estimates.metadata.get("method", "estimate"),
            "vehicle": vehicle.name, "samples": len(recording), "valid": n_valid}
    return Metrics(values=v, baselines=baselines, info=info)


def _force_metrics(v: dict[str, float], est: Estimates, rec: Recording,
                   mask: NDArray[np.bool_], vehicle: VehicleParams) -> None:
    if rec.has(*(f"true_fy_{w}" for w in WHEELS)):
        for axle, pair in (("front", ("fl", "fr")), ("rear", ("rl", "rr"))):
            truth = rec[f"true_fy_{pair[0]}"][mask] + rec[f"true_fy_{pair[1]}"][mask]
            e = est[f"fy_{pair[0]}"][mask] + est[f"fy_{pair[1]}"][mask] - truth
            v[f"fy_{axle}_rmse_n"] = rmse(e)
            v[f"fy_{axle}_rmse_pct_peak"] = 100.0 * rmse(e) / max(max_abs(truth), 1e-9)
        for w in WHEELS:
            truth = rec[f"true_fy_{w}"][mask]
            e = est[f"fy_{w}"][mask] - truth
            v[f"fy_{w}_rmse_n"] = rmse(e)
            v[f"fy_{w}_rmse_pct_peak"] = 100.0 * rmse(e) / max(max_abs(truth), 1e-9)
    if rec.has(*(f"true_fz_{w}" for w in WHEELS)):
        v["fz_rmse_n"] = rmse(np.concatenate([est[f"fz_{w}"][mask] - rec[f"true_fz_{w}"][mask]
                                              for w in WHEELS]))
    if "true_ax" in rec:
        v["fx_front_vs_m_ax_rmse_n"] = rmse(est["fx_front"][mask]
                                            - vehicle.body.mass * rec["true_ax"][mask])
    if rec.has("true_fx_fl", "true_fx_fr"):
        v["fx_front_rmse_n"] = rmse(est["fx_front"][mask]
                                    - (rec["true_fx_fl"] + rec["true_fx_fr"])[mask])


#: Names under which :func:`consistency_terms` may be given in ``Estimates.extras`` (one value
#: per sample), for estimates whose state and covariance extras were not kept (streamed).
CONSISTENCY_TERMS = ("nees_terms", "nees_dof_terms", "nis_terms", "nis_dof_terms")


def consistency_terms(estimates: Estimates, recording: Recording,
                      rows: slice | None = None) -> dict[str, NDArray[np.float64]]:
    """Per-sample NEES of the 8-state vector and NIS of the innovations, with their degrees of
    freedom, under the names of :data:`CONSISTENCY_TERMS`.

    Parameters
    ----------
    estimates : Estimates
        With the extras ``state`` and ``covariance`` (for NEES; also needs the recording's
        ``true_*`` state channels), ``innovations`` and ``innovation_cov`` (for NIS).
    recording : Recording
        The truth.
    rows : slice, optional
        The recording rows of ``estimates`` (a piece of a streamed run); default all.

    Returns
    -------
    dict of str to ndarray, shape (n,)
        What the extras allow (NEES, NIS, both or neither), NaN where the estimate is not
        valid (the metrics are taken over the valid samples). The NIS counts as degrees of
        freedom only the outputs a sample used (``used``; masked or gated outputs carry zero
        innovation).
    """
    sl = slice(None) if rows is None else rows
    ex = estimates.extras
    ok = estimates.valid  # the others may have singular covariances (start-up, standstill)
    n = len(estimates)
    out: dict[str, NDArray[np.float64]] = {}
    if "state" in ex and "covariance" in ex and recording.has(
            *_TRUTH_STATE, "true_fx_fl", "true_fx_fr"):
        truth = np.column_stack([recording[c][sl] for c in _TRUTH_STATE]
                                + [recording["true_fx_fl"][sl] + recording["true_fx_fr"][sl]])
        err = ex["state"][ok] - truth[ok]
        out["nees_terms"] = _filled(n, ok, np.einsum(
            "ni,ni->n", err, np.linalg.solve(ex["covariance"][ok], err[..., None])[..., 0]))
        out["nees_dof_terms"] = np.full(n, float(err.shape[1]))
    if "innovations" in ex and "innovation_cov" in ex:
        nu = ex["innovations"][ok]
        out["nis_terms"] = _filled(n, ok, np.einsum(
            "ni,ni->n", nu, np.linalg.solve(ex["innovation_cov"][ok], nu[..., None])[..., 0]))
        out["nis_dof_terms"] = (np.sum(ex["used"], axis=1, dtype=float) if "used" in ex
                                else np.full(n, float(nu.shape[1])))
    return out


def _filled(n: int, where: NDArray[np.bool_], values: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.full(n, np.nan)
    out[where] = values
    return out


def _consistency(v: dict[str, float], est: Estimates, rec: Recording,
                 mask: NDArray[np.bool_]) -> None:
    given = {k: est.extras[k] for k in CONSISTENCY_TERMS if k in est.extras}
    terms = given or consistency_terms(est, rec)
    if "nees_terms" in terms:
        nees = terms["nees_terms"][mask]
        lo, hi = chi2_mean_bounds(int(terms["nees_dof_terms"][0]), nees.size)
        v["nees_mean"] = float(np.mean(nees))
        v["nees_bound_lo"], v["nees_bound_hi"] = lo, hi
    if "nis_terms" in terms:
        nis = terms["nis_terms"][mask]
        lo, hi = chi2_total_bounds(float(np.sum(terms["nis_dof_terms"][mask])), nis.size)
        v["nis_mean"] = float(np.mean(nis))
        v["nis_bound_lo"], v["nis_bound_hi"] = lo, hi
