"""Pieces of the robust filter's reported beta_std budget (``robust_filter``, "Reported beta_std").

Two pieces need more than one line:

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

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit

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
