"""The Dugoff tire model (paper Eqs 6-9), with the sign of the lateral force corrected.

Sign of the lateral force
-------------------------
The paper prints F_y = -C_alpha tan(alpha) f(lambda) / (1 + sigma_x) (Eq 7) next to a slip angle
defined as alpha = delta - atan(v_y,w / v_x,w) (Eq 3). With that alpha, alpha > 0 means the wheel
points to the left of where its centre is going, and a tire then pushes the car to the left
(ISO 8855, y left): the force must have the sign of alpha. The minus sign belongs to the other
convention, alpha = atan(v_y,w / v_x,w) - delta (SAE, Dugoff 1970), and was carried over without
flipping. Here F_y = +C_alpha tan(alpha) f(lambda) / (1 + sigma_x), so that a left steer at
speed gives a leftward front force and a stable car (tests/test_dugoff.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def dugoff_f(lam: ArrayLike) -> NDArray[np.float64]:
    """Saturation function f(lambda) = (2 - lambda) lambda if lambda < 1 else 1 (paper Eq 8)."""
    # (2 - l) l evaluated on min(l, 1): equal to Eq 8 (the branches meet at l = 1) and free of
    # overflow warnings for the huge lambda of a nearly slip-free tire.
    capped: NDArray[np.float64] = np.minimum(np.asarray(lam, dtype=float), 1.0)
    return (2.0 - capped) * capped


def dugoff_lambda(
    alpha: ArrayLike,
    slip_ratio: ArrayLike,
    fz: ArrayLike,
    c_alpha: ArrayLike,
    c_sigma: ArrayLike,
    mu: ArrayLike,
) -> NDArray[np.float64]:
    """Dugoff's saturation variable (paper Eq 9).

    lambda = mu F_z (1 + sigma_x) / (2 sqrt((C_sigma sigma_x)^2 + (C_alpha tan alpha)^2)).
    With no slip at all lambda is +inf (the tire is far from saturation). Negative loads (wheel
    lift) are clipped to zero, so a lifted wheel carries no force.
    """
    tan_a = np.tan(np.asarray(alpha, dtype=float))
    s = np.asarray(slip_ratio, dtype=float)
    fz = np.maximum(np.asarray(fz, dtype=float), 0.0)
    demand = 2.0 * np.hypot(np.asarray(c_sigma) * s, np.asarray(c_alpha) * tan_a)
    supply = np.asarray(mu) * fz * (1.0 + s)
    # a sub-normal demand overflows to +inf: the same limit as no slip
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(demand > 0.0, supply / np.where(demand > 0.0, demand, 1.0), np.inf)


def dugoff_forces(
    alpha: ArrayLike,
    slip_ratio: ArrayLike,
    fz: ArrayLike,
    c_alpha: ArrayLike,
    c_sigma: ArrayLike,
    mu: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Steady-state longitudinal and lateral tire force of the Dugoff model (paper Eqs 6-9).

    Parameters
    ----------
    alpha : array_like
        Slip angle [rad], positive when the wheel points left of its velocity (Eq 3).
    slip_ratio : array_like
        Longitudinal slip sigma_x = (R_w omega - v_x,w) / v_x,w [-], > -1; positive driving.
    fz : array_like
        Vertical load [N].
    c_alpha, c_sigma : array_like
        Cornering stiffness [N/rad] and longitudinal stiffness [N] of the tire.
    mu : array_like
        Friction coefficient [-].

    Returns
    -------
    fx, fy : ndarray
        F_x = C_sigma sigma_x/(1+sigma_x) f(lambda) (Eq 6) and
        F_y = +C_alpha tan(alpha)/(1+sigma_x) f(lambda) (Eq 7, sign corrected, see module doc)
        [N]. For small slip they equal the linear tire (C_sigma sigma_x, C_alpha alpha); in pure
        lateral slip |F_y| never exceeds mu F_z.

    References
    ----------
    Dugoff, Fancher and Segel (1970), SAE 700377; paper Eqs (6)-(9).
    """
    s = np.asarray(slip_ratio, dtype=float)
    f = dugoff_f(dugoff_lambda(alpha, s, fz, c_alpha, c_sigma, mu))
    fx = np.asarray(c_sigma) * s / (1.0 + s) * f
    fy = np.asarray(c_alpha) * np.tan(np.asarray(alpha, dtype=float)) / (1.0 + s) * f
    return fx, fy


def dugoff_lateral(
    alpha: ArrayLike, fz: ArrayLike, c_alpha: ArrayLike, mu: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pure lateral Dugoff force (sigma_x = 0) and its partial derivatives, for the EKF.

    With t = tan(alpha) and lambda = mu F_z / (2 C_alpha |t|):
    F_y = C_alpha t for lambda >= 1, and sign(t) (mu F_z - (mu F_z)^2 / (4 C_alpha |t|)) below,
    which is Eq 7 with Eq 8 expanded. Both branches and their first derivatives meet at
    lambda = 1, so the force is C^1 in alpha.

    Returns
    -------
    fy : ndarray
        Lateral force [N].
    dfy_dalpha : ndarray
        dF_y/d alpha [N/rad] = (1 + t^2) * (C_alpha, or (mu F_z)^2 / (4 C_alpha t^2)).
    dfy_dfz : ndarray
        dF_y/dF_z [-] = 0, or sign(t) mu (1 - lambda). Both derivatives are 0 for a lifted
        wheel (F_z <= 0), whose force is identically 0.
    """
    t = np.tan(np.asarray(alpha, dtype=float))
    fz = np.maximum(np.asarray(fz, dtype=float), 0.0)
    c = np.asarray(c_alpha, dtype=float)
    mu_fz = np.asarray(mu, dtype=float) * fz
    abs_t = np.abs(t)
    # Saturated where 2 C |t| > mu Fz; comparing products avoids dividing by t = 0.
    saturated = 2.0 * c * abs_t > mu_fz
    lifted = mu_fz <= 0.0
    safe_t = np.where(saturated & ~lifted, abs_t, 1.0)
    lam = mu_fz / (2.0 * c * safe_t)
    sign = np.sign(t)
    fy = np.where(saturated, sign * (mu_fz - mu_fz**2 / (4.0 * c * safe_t)), c * t)
    dfy_dt = np.where(saturated, mu_fz**2 / (4.0 * c * safe_t**2), c)
    dfy_dfz = np.where(saturated, sign * np.asarray(mu) * (1.0 - lam), 0.0)
    # A lifted wheel (F_z <= 0, clipped to 0) carries no force whatever alpha or F_z: the
    # derivatives are 0 too (the linear branch would otherwise report C_alpha at alpha = 0, and
    # the saturated one mu sign(t) for F_z < 0).
    dfy_dt = np.where(lifted, 0.0, dfy_dt)
    dfy_dfz = np.where(lifted, 0.0, dfy_dfz)
    return fy, dfy_dt * (1.0 + t**2), dfy_dfz
