"""The robust filter's reported beta_std: the budget (:func:`beta_variance`) and its pieces.

The budget
----------
beta_std^2 = beta_noise_scale^2 (sigma_rest^2 - D) + sigma_mu^2 + D +
(consider beta)^2 + w (rate <d beta/dt>)^2 + (correction <c>)^2 (the terms of
``beta_terms``, a :class:`.robust_config.BetaTerms`; :func:`beta_variance`), with sigma_P^2 = d beta
P d beta^T the propagated variance split into the part the friction state explains, sigma_mu^2
(:func:`explained_variance`), and the rest, sigma_rest^2; d beta/dt = ay_model / Vx - r from the
filter's own states (never the truth) through a causal low-pass of ``BETA_RATE_SMOOTHING``
(:func:`lowpass`); c the correction rate, how fast the measurements pull the reported beta away from
the model's d beta/dt (:func:`correction_rate`), low-passed by ``BETA_CORRECTION_SMOOTHING``.
Defaults with the pose 0.1, no beta term, 0.06 s, 0.1 s, 0.8 s, 0.3 s. The propagated P,
driven by a Q budgeted for mismatched files, is several times the error where the model fits; the
friction state's variance is its prior less what the data taught it, and is kept; the model's own
error is a short timing error and, where the file is wrong, an error that the measurements keep
correcting: a filter correcting at a rate c with a correction time constant T is about T c behind,
and c averages out where the model fits (its corrections are the innovations' white noise), down to
the noise its 0.3 s low-pass leaves, which on the grid is most of the term everywhere
(docs/robust.md).

The bank is budgeted as the mixture it is (``BetaTerms.by_hypothesis``, the robust default with
the pose; the law of total variance over its two hypotheses, Bar-Shalom, Li and Kirubarajan
2001, sec. 11.6): its sigma_P^2 holds the two filters' disagreement D = w (1 - w)
(d beta . (x_a - x_f))^2 (w the adaptive hypothesis' probability, x_a - x_f the two filters'
(Vx, Vy) difference), a spread between two estimates that is reported at full scale rather
than scaled down with the Q-driven rest; and the timing term is the adaptive hypothesis' (its
relaxation lengths follow a stiffness it is still learning), weighted by w, while the fixed
twin, right where the file is, has none. Where the file is wrong, the twin is what the bank
may trust in a first transient, before the adaptive filter has seen enough (a lane change
with 15 % more mass than the file: the twin 0.25 deg off): D widens the band there. Where the
file is right w is lower (mean 0.14-0.3 on the nominal steps and lane changes, 0.46-0.82 on
the nominal slaloms, against 0.9-0.98 with the stiffness off; seeds 0-4), and so is the
timing term.

Without the pose the measurements hardly correct beta, so the correction term cannot see the
error there: ``RobustConfig.pose_free`` (robust default ``NO_POSE_BETA``: 0.025, 0.25 s, no
correction term, one budget for the mixture, and the part of sigma_P that the whole parameter
block explains at full scale in place of the friction part: without the pose the stiffness
level stays uncertain, and so is beta). The terms are "consider" terms (Schmidt 1966): they
widen the reported band without driving the gain. They are applied to the bank's mixed state
(``model_bank``). On the robustness grid's 5 seeds all 121 cells are inside [85, 99] %
coverage, and 120 and 119 of 121 on seeds 5-9 and 10-14; over the 15 seeds pooled, 121
(docs/robust.md, "The bank budgeted by hypothesis").

Three pieces need more than one line:

* :func:`lowpass`: the causal first-order low-pass of the filter's d beta/dt that the timing
  term uses. d beta/dt = ay_model / Vx - r is computed from the force states, which carry the
  accelerometer's noise through the gain; squared, that noise is a positive bias that widened
  the band on every steady turn (the sports car's steady circle at 6 m/s: median timing term
  0.09 deg against a 0.02 deg error). A 0.1 s time constant removes it and keeps the transients
  (the 0.15 s steer ramp of ISO 7401).
* :func:`correction_rate`: how fast the measurements pull the estimate's beta away from what
  its own model predicts, (beta_k - beta_(k-1)) / dt_k - d beta/dt. Where the model fits, the
  corrections are the innovations' white noise and average out in a low-pass; where it does
  not, they are systematic, and a filter that keeps correcting at a rate c with a correction
  time constant T is about T c behind: the correction term of the budget, (T <c>)^2. It is a
  model-error indicator of the innovation-based kind (Mehra 1972; Mohamed and Schwarz 1999
  for INS/GNSS), in beta's own units, so the accelerometer noise of R does not swamp it.
  Measured on the robustness grid, the white part that a 0.3 s low-pass leaves is most of the
  term on every cell (docs/robust.md): it sizes the corrections more than their bias.
* :func:`explained_variance`: the part of the propagated beta variance that the uncertainty of
  one state explains, kept at full scale for the friction state while the rest of the
  propagated variance is scaled down (``beta_noise_scale``): that scale stands for a process
  noise budgeted for mismatched files, which overstates the body states' error where the
  model fits, while the friction state's variance is its prior (a wet road halves mu) less
  what the data have taught it.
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
