"""The estimators ``method`` selects, and the default: names only, so the CLI imports it cheaply."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType


@dataclass(frozen=True, slots=True)
class Method:
    """One selectable estimator.

    Parameters
    ----------
    module, pieces : str
        Where its piecewise run is: ``pieces(recording, vehicle, noise=None, *, rows)`` yields
        the estimates ``rows`` samples at a time, the filter carried over (one piece of the
        whole log is the whole run).
    rows : int
        Samples per piece when streaming (the sigma-point filters carry 15 x 15 covariances
        per sample, the EKF 8 x 8).
    description : str
        One line, for ``--help``.
    steps : str
        Its sample-by-sample run in ``module``: ``steps(recording, vehicle, noise, *, rate)``
        returns a function that takes a window of samples (a recording of the newest sample
        after the one before it, held values) and returns the estimates of the newest, the
        filter carried over (:mod:`sideslip.online`); ``recording``: a window, the channels
        every window will have.
    smoothed : str or None
        Its smoothed piecewise run, ``"module.function"`` with ``pieces``' signature
        (``smooth=True`` in :func:`sideslip.estimate`, docs/smoother.md); None: not smoothed
        yet.
    """

    module: str
    pieces: str
    rows: int
    description: str
    steps: str
    smoothed: str | None = None


#: Every estimator ``method`` selects, by name.
REGISTRY: Mapping[str, Method] = MappingProxyType({
    "ekf": Method("sideslip.estimators.paper_ekf", "run_ekf_pieces", 8_192,
                  "the paper's EKF: Dugoff tires + relaxation, loads from Eq 1", "ekf_steps",
                  "sideslip.estimators.ekf_smoother.run_ekf_smoothed_pieces"),
    "ukf": Method("sideslip.estimators.robust_filter", "run_ukf_pieces", 2_048,
                  "unscented KF on the paper's model, Q and R (docs/robust.md)", "ukf_steps",
                  "sideslip.estimators.ukf_smoother.run_ukf_smoothed_pieces"),
    "robust": Method("sideslip.estimators.robust_filter", "run_robust_pieces", 2_048,
                     "UKF + load-dependent stiffness + adaptive mu/stiffness + GNSS fusion "
                     "+ NIS monitor (docs/robust.md)", "robust_steps",
                     "sideslip.estimators.ukf_smoother.run_robust_smoothed_pieces"),
})
#: Names accepted by ``method``.
METHODS: tuple[str, ...] = tuple(REGISTRY)
#: The method used when none is given: the most accurate on ``bench/robustness.py`` (0.036 deg
#: mean beta RMSE against the paper EKF's 0.182 deg; docs/robust.md). ``"ekf"``, the paper's
#: filter, is ~4x faster end to end (docs/performance.md).
DEFAULT_METHOD = "robust"
#: The ``offsets=`` / ``--offsets`` modes: learn the sensor offsets online or not
#: (:mod:`sideslip.learned_offsets`), and the default, chosen on the development set
#: (docs/offsets.md, "Default").
OFFSET_MODES: tuple[str, ...] = ("online", "off")
DEFAULT_OFFSETS = "online"
#: The lowest log rate [Hz] the methods are validated at: on the simulated maneuvers every
#: method beats the steady-state baselines on every maneuver at 10 Hz; at 5 Hz beta errors
#: grow 2-8x over 100 Hz on the sine and slalom maneuvers (docs/accuracy.md, "Log rate").
#: ``sideslip.estimate`` warns below it.
MIN_VALIDATED_RATE = 10.0



def check_smoother(method: str) -> None:
    """Raise a one-line :class:`~sideslip.errors.SideslipError` unless ``method`` (a key of
    :data:`REGISTRY`) has a smoother (``smooth=True``)."""
    from sideslip.errors import SideslipError

    if REGISTRY[method].smoothed is None:
        smoothed = ", ".join(k for k, v in REGISTRY.items() if v.smoothed)
        raise SideslipError(f"method '{method}' has no smoother yet (smooth=True, --smooth: "
                            f"use method {smoothed})")


__all__ = ["DEFAULT_METHOD", "METHODS", "MIN_VALIDATED_RATE", "REGISTRY", "Method",
           "check_smoother"]
