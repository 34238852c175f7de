"""The robust filter's reported beta_std: the budget (:func:`beta_variance`) and its pieces.

beta_std^2 = beta_noise_scale^2 (sigma_rest^2 - D) + sigma_mu^2 + D + (consider beta)^2 +
w (rate <d beta/dt>)^2 + (correction <c>)^2, with the terms of a
:class:`.robust_config.BetaTerms` and the low-passes ``BETA_RATE_SMOOTHING`` and
``BETA_CORRECTION_SMOOTHING`` (:mod:`.robust_config`):

* sigma_P^2 = d beta P d beta^T, split into the part the friction state (or, without the pose,
  the whole parameter block) explains, kept whole, and the rest, scaled down
  (:func:`explained_variance`);
* D = w (1 - w) (d beta . (x_a - x_f))^2, the bank's two hypotheses' disagreement, by the law of
  total variance (Bar-Shalom, Li and Kirubarajan 2001, sec. 11.6), reported whole;
* the timing term: d beta/dt = ay_model / Vx - r from the filter's own states through a causal
  low-pass (:func:`lowpass`), weighted by the adaptive hypothesis' probability w;
* the correction term: c, how fast the measurements pull beta away from the model's d beta/dt
  (:func:`correction_rate`), an innovation-based model-error indicator (Mehra 1972) in beta's
  units, low-passed.

They are consider terms (Schmidt 1966): they widen the reported band without driving the gain,
and are the filter's own quantities, so the band is available online. Design, defaults and
their measurement: docs/robust.md, "The beta_std budget, and the bank budgeted by hypothesis".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit
from sideslip.estimators.robust_config import (
    BETA_CORRECTION_SMOOTHING,
    BETA_RATE_SMOOTHING,
    BetaTerms,
    RobustConfig,
)
from sideslip.estimators.robust_model import Layout
from sideslip.estimators.state import Input, State
from sideslip.estimators.ukf_carry import FilterRun

Array = NDArray[np.float64]


@njit
def lowpass(x: Array, t: Array, tau: float, t_prev: float, y_prev: float) -> Array:
    """Causal first-order low-pass of ``x`` sampled at ``t`` (n,), time constant ``tau`` [s].

    y_k = y_(k-1) + (1 - exp(-dt_k / tau)) (x_k - y_(k-1)): the exact response to an input
    that holds x_k over the interval ending at t_k, so uneven sampling and gaps need no special
    case. A NaN input holds the output.

    Parameters
    ----------
    x, t : ndarray, shape (n,)
        Signal and its sample times [s].
    tau : float
        Time constant [s], > 0.
    t_prev, y_prev : float
        Time and output of the sample before ``t[0]`` (a piece continuing a run); NaN for
        none: the output then starts at ``x[0]``.
    """
    n = x.size
    y = np.empty(n)
    last, t_last = y_prev, t_prev
    for k in range(n):
        if not math.isfinite(last):
            last = x[k]
        elif math.isfinite(x[k]):
            a = 1.0 - math.exp(-max(t[k] - t_last, 0.0) / tau)
            last = last + a * (x[k] - last)
        t_last = t[k]
        y[k] = last
    return y


def correction_rate(beta: Array, rate: Array, t: Array, t_prev: float,
                    beta_prev: float) -> Array:
    """(beta_k - beta_(k-1)) / (t_k - t_(k-1)) - rate_k (n,) [rad/s] (module docstring).

    Parameters
    ----------
    beta, rate, t : ndarray, shape (n,)
        The estimate's beta [rad], its model's d beta/dt [rad/s] and the sample times [s].
    t_prev, beta_prev : float
        Time and beta of the sample before ``t[0]`` (a piece continuing a run); NaN for none:
        the first sample's correction is then 0 (as is that of a sample whose interval is not
        positive or whose beta is not finite).
    """
    t_all = np.concatenate(([t_prev], t))
    b_all = np.concatenate(([beta_prev], beta))
    dt = np.diff(t_all)
    db = np.diff(b_all)
    ok = np.isfinite(db) & np.isfinite(dt) & (dt > 0.0)
    out = np.zeros(beta.shape)
    out[ok] = db[ok] / dt[ok] - rate[ok]
    return out


def beta_gradient(vx: Array, vy: Array) -> Array:
    """d beta / d(Vx, Vy) = (-Vy, Vx) / V^2 (N, 2) of beta = atan(Vy / Vx), V^2 floored at
    1e-12 m^2/s^2 so that a standstill gives 0, not NaN."""
    v2 = np.maximum(vx**2 + vy**2, 1e-12)
    return np.stack([-vy / v2, vx / v2], axis=-1)


def bank_spread(w: Array, jac: Array, diff: Array) -> Array:
    """The bank's disagreement in beta, w (1 - w) (d beta . (x_a - x_f))^2 [rad^2] (N,): the
    part of the two-filter mixture's propagated beta variance that the spread of its means
    makes (``BetaTerms.by_hypothesis``; :func:`.model_bank.mixture_moments`).

    Parameters
    ----------
    w : ndarray, shape (N,)
        Probability of the adaptive hypothesis.
    jac : ndarray, shape (N, 2)
        d beta / d(Vx, Vy) of the mixed state (:func:`beta_gradient`).
    diff : ndarray, shape (N, 2)
        The adaptive filter's (Vx, Vy) less the fixed twin's [m/s].
    """
    return np.asarray(w * (1.0 - w) * np.einsum("ni,ni->n", jac, diff) ** 2, dtype=np.float64)


def explained_variance_block(jac: Array, cross: Array, cov: Array) -> Array:
    """Variance of a linearised output explained by a block of states (N,): with ``jac`` (N, m)
    its gradient over some states, ``cross`` (N, m, q) their cross-covariance with the block
    and ``cov`` (N, q, q) the block's covariance, c cov^+ c^T with c = jac . cross (the
    pseudo-inverse: a state with no variance explains nothing). :func:`explained_variance`
    for q = 1."""
    c = np.einsum("ni,nij->nj", jac, cross)
    inv = np.linalg.pinv(cov, hermitian=True)
    return np.asarray(np.einsum("ni,nij,nj->n", c, inv, c), dtype=np.float64)


def explained_variance(jac: Array, cross: Array, var: Array) -> Array:
    """Variance of a linearised output explained by one state's uncertainty (N,).

    For an output g with gradient ``jac`` over some states, their cross-covariance ``cross``
    with a state theta and theta's variance ``var``, this is (jac . cross)^2 / var: the
    variance of g that conditioning on theta would remove (the regression of g on theta). It
    is at most g's own variance (Cauchy-Schwarz), and 0 where ``var`` is 0.

    Parameters
    ----------
    jac, cross : ndarray, shape (N, m)
    var : ndarray, shape (N,)
    """
    c = np.einsum("ni,ni->n", jac, cross)
    safe = np.where(var > 0.0, var, 1.0)
    return np.asarray(np.where(var > 0.0, c * c / safe, 0.0), dtype=np.float64)


class BudgetCarry(NamedTuple):
    """What the budget of one piece of a run hands to the next: the last smoothed d beta/dt
    and correction rate [rad/s] and the last beta [rad] (NaN: none yet)."""

    rate: float
    correction: float
    beta: float


#: The budget's carry at the start of a run.
BUDGET_START = BudgetCarry(math.nan, math.nan, math.nan)


def beta_rate(xs: Array, steer: Array, mass: float, min_speed: float) -> Array:
    """d beta/dt of the states (N, n) [rad/s]: ay_model / Vx - r (``BetaTerms.rate``).

    ay_model is the body-axis lateral force of the force states over the ``mass`` (the model's
    ay, :func:`.robust_model.vehicle_measurement_matrix`); Vy' = ay - r Vx, so for a slowly
    changing Vx, beta' = Vy' / Vx = ay / Vx - r (Vx at least ``min_speed``).
    """
    forces = xs[:, State.FY_FL:State.FX_FRONT + 1]
    cd, sd = np.cos(steer), np.sin(steer)
    fy_body = ((forces[:, 0] + forces[:, 1]) * cd + forces[:, 2] + forces[:, 3]
               + forces[:, 4] * sd)
    vx = np.maximum(xs[:, State.VX], min_speed)
    return np.asarray(fy_body / mass / vx - xs[:, State.YAW_RATE], dtype=np.float64)


def beta_variance(run: FilterRun, beta: Array, t_prev: float | None, carry: BudgetCarry, *,
                  config: RobustConfig, layout: Layout, terms: BetaTerms,
                  mass: float) -> tuple[Array, BudgetCarry]:
    """The reported variance of beta (N,) of a piece of a run (``robust_filter``, "Reported
    beta_std") and what the next piece continues from: the last smoothed d beta/dt and
    correction rate and the last beta (``carry``, :data:`BUDGET_START` for the first piece;
    ``t_prev`` its time)."""
    cfg, lay, xs, ps = config, layout, run.xs, run.ps
    jac = beta_gradient(xs[:, State.VX], xs[:, State.VY])
    body = slice(State.VX, State.VY + 1)
    propagated = np.einsum("ni,nij,nj->n", jac, ps[:, body, body], jac)
    friction = np.zeros_like(propagated)
    if lay.adaptive and terms.parameters:
        par = lay.params
        friction = explained_variance_block(jac, ps[:, body, par], ps[:, par, par])
    elif lay.adaptive:
        friction = explained_variance(jac, ps[:, body, lay.log_mu],
                                      ps[:, lay.log_mu, lay.log_mu])
    # the bank's law of total variance (BetaTerms.by_hypothesis): the hypotheses'
    # disagreement at full scale, the timing term the adaptive hypothesis'
    spread: Array | float = 0.0
    timing_weight: Array | float = 1.0
    if terms.by_hypothesis and run.bank_weight is not None and run.bank_diff is not None:
        spread = bank_spread(run.bank_weight, jac, run.bank_diff)
        timing_weight = run.bank_weight
    # the part the friction state (or the parameter block) explains, and D, at full scale
    var = (cfg.beta_noise_scale**2 * np.maximum(propagated - friction - spread, 0.0)
           + friction + spread + (terms.consider * beta) ** 2)
    rate_prev, corr_prev, beta_prev = carry
    t0 = math.nan if t_prev is None else t_prev
    if terms.rate > 0.0 or terms.correction > 0.0:
        raw = beta_rate(xs, run.u[:, Input.STEER], mass, cfg.base.min_speed)
        if terms.rate > 0.0:
            rate = lowpass(raw, run.t, BETA_RATE_SMOOTHING, t0, rate_prev)
            var += timing_weight * (terms.rate * rate) ** 2
            rate_prev = float(rate[-1]) if rate.size else rate_prev
        if terms.correction > 0.0:
            corr = lowpass(correction_rate(beta, raw, run.t, t0, beta_prev), run.t,
                           BETA_CORRECTION_SMOOTHING, t0, corr_prev)
            var += (terms.correction * corr) ** 2
            corr_prev = float(corr[-1]) if corr.size else corr_prev
    if beta.size:
        beta_prev = float(beta[-1])
    return var, BudgetCarry(rate_prev, corr_prev, beta_prev)
