"""A bank of two filters: "the file is right" and "the file is wrong", weighted by the data.

The adaptive filter (:mod:`.adaptive`) is right on a car that does not match its parameter
file; where the file *is* right, its first excitations move k and mu by 5-10 % and beta follows,
while the same filter with the parameters fixed at the file's values is better there
(docs/robust.md, "Two-filter bank").

The two are run side by side on the same data (a multiple-model bank: Magill 1965;
Bar-Shalom, Li and Kirubarajan 2001, sec. 11.6; the "autonomous multiple-model" estimator of
Li and Jilkov 2005), and combined by their posterior probabilities:

* each filter's one-step predictive likelihood of the sample, from its own innovation nu and
  innovation covariance S (the vehicle outputs and the pose fix together):
  ln L = -(nu^T S^-1 nu + ln det(2 pi S)) / 2. The adapted filter's S carries its parameter
  uncertainty, so its extra freedom is paid for (the predictive likelihood is the Bayesian
  evidence, which penalises a model that fits only because it is flexible);
* a Markov switch between the two hypotheses at ``switch_rate`` [1/s] (probability
  switch_rate dt per sample), so that neither can lock out: a car whose tires change (warm-up,
  a wet road) moves the weight within ~1/switch_rate seconds;
* the combined state and covariance are the moments of the mixture,
  x = w x_a + (1 - w) x_f, P = w P_a + (1 - w) P_f + w (1 - w) d d^T with d = x_a - x_f,
  so the reported uncertainty includes the disagreement of the two hypotheses.

The fixed filter has no parameter states; in the mixture its parameters are the file's
(ln mu_file, ln 1, ln 1) with zero variance.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit

Array = NDArray[np.float64]

#: ln(2 pi), of the Gaussian predictive log-likelihood ln L = -(nu^T S^-1 nu + ln det S
#: + m ln 2 pi) / 2 of each of the bank's filters.
LN_2PI = math.log(2.0 * math.pi)


@njit
def mode_probabilities(loglik_a: Array, loglik_b: Array, informative: NDArray[np.bool_],
                       dt: Array, switch_rate: float, prior_a: float) -> Array:
    """Posterior probability of hypothesis a after each sample (n,).

    Parameters
    ----------
    loglik_a, loglik_b : ndarray, shape (n,)
        ln of each filter's predictive likelihood of the sample.
    informative : ndarray of bool, shape (n,)
        Samples on which both filters updated on the same measurements (others leave the
        probabilities to the switch alone).
    dt : ndarray, shape (n,)
        Time since the previous sample [s] (0 for the first sample of a run; a piece that
        continues a run gives the time since the previous piece's last sample).
    switch_rate : float
        Rate of the Markov switch between the hypotheses [1/s].
    prior_a : float
        Probability of a before the first sample (or after the previous piece), in (0, 1).
    """
    n = loglik_a.size
    out = np.empty(n)
    p = prior_a
    for k in range(n):
        pi = min(switch_rate * dt[k], 0.5)
        p = (1.0 - pi) * p + pi * (1.0 - p)
        if informative[k]:
            diff = loglik_a[k] - loglik_b[k]
            if math.isfinite(diff):
                # log-odds, clipped: 30 is a probability of 1e-13, past which the switch alone
                # must bring it back
                lo = math.log(p) - math.log1p(-p) + diff
                lo = min(max(lo, -30.0), 30.0)
                p = 1.0 / (1.0 + math.exp(-lo))
        out[k] = p
    return out


def mixture_moments(w: Array, x_a: Array, p_a: Array, x_b: Array, p_b: Array,
                    angle: int = -1) -> tuple[Array, Array]:
    """Mean and covariance of the two-component mixture with weights w, 1 - w.

    Parameters
    ----------
    w : ndarray, shape (N,)
        Weight of a.
    x_a, x_b : ndarray, shape (N, n)
        Means.
    p_a, p_b : ndarray, shape (N, n, n)
        Covariances.
    angle : int
        Index of a state that is an angle (its difference is wrapped to (-pi, pi]); -1 for
        none.
    """
    d = x_a - x_b
    if angle >= 0:
        d[:, angle] = np.angle(np.exp(1j * d[:, angle]))
    x = x_b + w[:, None] * d
    wb = (w * (1.0 - w))[:, None, None]
    # d d^T first: (w d_i) d_j and (w d_j) d_i differ at round-off, d_i d_j = d_j d_i exactly
    p = (w[:, None, None] * p_a + (1.0 - w)[:, None, None] * p_b
         + wb * (d[:, :, None] * d[:, None, :]))
    return x, p


@njit
def smoothed_mode_probabilities(filtered: Array, dt: Array, switch_rate: float) -> Array:
    """Probability of hypothesis a given every sample of a stretch (n,), from the filtered
    :func:`mode_probabilities` of the stretch and the same Markov switch: the fixed-interval
    smoother of a two-state chain (Kim 1994, eq. 2.18; the discrete RTS form),

        s_k = p_k sum_j T_aj s_k+1(j) / p_k+1|k(j),   p_k+1|k = T^T p_k,

    backward from s_n-1 = p_n-1, with T the switch matrix over each interval (switch
    probability min(switch_rate dt, 0.5), as :func:`mode_probabilities`). It needs no
    likelihood: the filtered and predicted probabilities carry them.

    Parameters
    ----------
    filtered : ndarray, shape (n,)
        P(a | samples up to k), in (0, 1).
    dt : ndarray, shape (n - 1,)
        Time from sample k to k + 1 [s].
    switch_rate : float
        As for :func:`mode_probabilities` [1/s].

    References
    ----------
    C.-J. Kim, "Dynamic linear models with Markov-switching", Journal of Econometrics 60,
    1-22, 1994.
    """
    n = filtered.size
    out = np.empty(n)
    if n == 0:
        return out
    out[n - 1] = filtered[n - 1]
    for k in range(n - 2, -1, -1):
        pi = min(switch_rate * dt[k], 0.5)
        p = filtered[k]
        pred = (1.0 - pi) * p + pi * (1.0 - p)
        ra = out[k + 1] / pred
        rf = (1.0 - out[k + 1]) / (1.0 - pred)
        sa = p * ((1.0 - pi) * ra + pi * rf)
        sf = (1.0 - p) * (pi * ra + (1.0 - pi) * rf)
        out[k] = sa / (sa + sf)
    return out
