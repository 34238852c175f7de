"""The estimators ``method`` selects, and the default: names only, so the CLI imports it cheaply."""

from __future__ import annotations

#: Estimators selectable by ``method``: name -> (module, function, one-line description).
#: Each function is ``run(recording, vehicle, noise=None) -> Estimates``.
ESTIMATORS: dict[str, tuple[str, str, str]] = {
    "ekf": ("sideslip.estimators.paper_ekf", "run_ekf",
            "the paper's EKF: Dugoff tires + relaxation, loads from Eq 1"),
    "ukf": ("sideslip.estimators.robust_filter", "run_ukf",
            "unscented KF on the paper's model, Q and R (docs/robust.md)"),
    "robust": ("sideslip.estimators.robust_filter", "run_robust",
               "UKF + load-dependent stiffness + adaptive mu/stiffness + GNSS fusion "
               "+ NIS monitor (docs/robust.md)"),
}
#: Names accepted by ``method``.
METHODS: tuple[str, ...] = tuple(ESTIMATORS)
#: The method used when none is given: the most accurate on ``bench/robustness.py`` (0.038 deg
#: mean beta RMSE against the paper EKF's 0.181 deg; docs/robust.md). ``"ekf"``, the paper's
#: filter, is ~5x faster end to end (docs/performance.md).
DEFAULT_METHOD = "robust"
#: The lowest log rate [Hz] the methods are validated at: on the simulated maneuvers every
#: method beats the steady-state baselines on every maneuver at 10 Hz; at 5 Hz beta errors
#: grow 2-8x over 100 Hz on the sine and slalom maneuvers (docs/accuracy.md, "Log rate").
#: ``sideslip.estimate`` warns below it.
MIN_VALIDATED_RATE = 10.0

__all__ = ["DEFAULT_METHOD", "ESTIMATORS", "METHODS", "MIN_VALIDATED_RATE"]
