"""The car's parameters from its own log: cornering stiffness, relaxation length and steering
offset by the prediction-error method (``sideslip identify``, :func:`identify`).

The paper's EKF (the fastest filter; :meth:`sideslip.estimators.PaperEKF.innovations`) is run
over the log with trial parameters theta; for a model that is right, its innovations nu_k are
white with covariance S_k, so the negative log-likelihood of the log is

    J(theta) = 1/2 sum_k (nu_k^T S_k^-1 nu_k + ln det S_k)   (+ const),

over the outputs each sample used (Schweppe 1965; Ljung 1999, *System Identification*, 2nd ed.,
ch. 7 and sec. 9.3; Åström 1980 for the EKF form). theta minimises J (Nelder-Mead on
ln k_front, ln k_rear, ln k_sigma and the steer offset, scipy.optimize), starting from the given
file. The covariance of theta is the inverse of J's Hessian at the optimum (by central
differences): the Cramér-Rao bound of a right model, so an optimistic interval where the model
is wrong (its innovations are then coloured). A parameter is *determined* when its interval is
narrow (:data:`MAX_RELATIVE_STD`, :data:`MAX_OFFSET_STD`) and the fit did not run to the search's
bound; otherwise the log does not tell it and it keeps the given file's value, said so in
:attr:`Identified.reasons`. The front and rear stiffness and the steer offset are one group: in
steady cornering only the understeer gradient and the offset together shape the steer a turn
needs, so a log that does not turn both ways (:data:`MIN_TURN_SECONDS` at |a_y| >=
:data:`TURN_ACCEL` each way) determines none of them, and if one is not determined none is; the
relaxation length, which acts through the stiffness, goes with them.

The stiffness identified is the paper's model's: one constant C_alpha per tire of an axle,
Dugoff's curve, the loads of Eq 1; on a car whose tires soften with load it is the effective
value of the log's driving, not the tire's at its static load.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import kernel
from sideslip.errors import SideslipError
from sideslip.estimators.small_linalg import ldl_factors, ldl_solve4, ldl_used
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: The parameters :func:`identify` fits: the vehicle file's front and rear cornering stiffness
#: and relaxation length, and a constant offset of the steer channel [rad].
PARAMETERS = ("cornering_stiffness_front", "cornering_stiffness_rear", "relaxation_length",
              "steer_offset")
#: A scale parameter is determined when its standard deviation is at most this share of it.
MAX_RELATIVE_STD = 0.05
#: The steer offset is determined when its standard deviation is at most this [rad] (0.05 deg).
MAX_OFFSET_STD = math.radians(0.05)
#: The parameters that trade off against one another in steady cornering (the understeer
#: gradient's split into front and rear, and the steer offset): one not determined, none is.
COUPLED = (0, 1, 3)
#: The relaxation length acts through the stiffness (the lag sigma / Vx of a force C alpha):
#: without the stiffness it is not determined either.
RELAXATION = 2
#: The lateral excitation they need: at least MIN_TURN_SECONDS [s] at |a_y| >= TURN_ACCEL
#: [m/s^2] turning each way (turns both ways separate the offset from the understeer).
TURN_ACCEL = 2.0
MIN_TURN_SECONDS = 1.0
#: The search keeps each scale within a factor e^1.4 = 4 of the start (a file further off than
#: that is not a start), inside the plausible ranges of :class:`~sideslip.TireParams`.
_LOG_SCALE_LIMIT = 1.4
#: Central-difference steps of the Hessian: on the log scales [-] and the offset [rad].
_STEP = (0.02, 0.02, 0.05, math.radians(0.01))


@dataclass(frozen=True, slots=True)
class Identified:
    """What :func:`identify` found.

    Parameters
    ----------
    vehicle : VehicleParams
        The given file with the determined parameters replaced.
    values, std : dict of str to float
        Each parameter's estimate and standard deviation (SI: N/rad, m, rad), determined or not.
    determined : dict of str to bool
    reasons : dict of str to str
        Why a parameter was not determined (empty for those that were).
    cost_given, cost : float
        J of the given file and of the fit (per sample) [-].
    samples : int
        The samples whose innovations entered J.
    """

    vehicle: VehicleParams
    values: dict[str, float]
    std: dict[str, float]
    determined: dict[str, bool]
    reasons: dict[str, str] = field(default_factory=dict)
    cost_given: float = math.nan
    cost: float = math.nan
    samples: int = 0

    @property
    def steer_offset(self) -> float:
        """The steer channel's offset [rad] (0 when not determined): subtract it from ``steer``."""
        return self.values["steer_offset"] if self.determined["steer_offset"] else 0.0

    def to_toml(self) -> str:
        """The identified vehicle file (TOML), each fitted value with its interval."""
        veh = self.vehicle
        lines = [f"# Identified by `sideslip identify` (prediction-error method, the paper's "
                 f"EKF) from {self.samples} samples;",
                 f"# cost per sample {self.cost_given:.4f} -> {self.cost:.4f}.",
                 f"name = {_quote(veh.name)}", "", "[body]"]
        for f in dataclasses.fields(veh.body):
            lines.append(f"{f.name} = {float(getattr(veh.body, f.name))!r}")
        lines += ["", "[tires]"]
        for f in dataclasses.fields(veh.tires):
            value = float(getattr(veh.tires, f.name))
            lines.append(f"{f.name} = {value!r}" + self._comment(f.name))
        lines += ["", "[environment]", f"gravity = {float(veh.gravity)!r}"]
        if self.determined["steer_offset"]:
            lines += ["", f"# steer offset {math.degrees(self.steer_offset):+.3f} deg "
                      f"(+- {math.degrees(2 * self.std['steer_offset']):.3f}, 2 sigma): "
                      "subtract it from the steer channel (a sensors file's steer_bias)"]
        return "\n".join(lines) + "\n"

    def _comment(self, name: str) -> str:
        if name not in self.values:
            return ""
        if not self.determined[name]:
            return f"  # not identified: {self.reasons[name]}"
        return (f"  # identified, +- {2 * self.std[name]:.4g} (2 sigma, "
                f"{100 * self.std[name] / self.values[name]:.1f} % std)")


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def innovation_cost(nu: Array, s: Array, used: NDArray[np.bool_]) -> tuple[float, int]:
    """J (module docstring) of one EKF run's innovations ``nu`` (n, 4), their covariances ``s``
    (n, 4, 4) and the outputs each sample ``used`` (n, 4); and the samples in it.

    Outputs a sample did not use (masked or gated) are left out of its term: its term is
    nu_u^T S_uu^-1 nu_u + ln det S_uu over the used block. A sample with no used output, or a
    NaN/inf among its innovations or covariances, has none. J is inf when a used block is not
    positive definite. Compiled (:func:`_cost_terms`): one L D L^T of the 4 x 4 block a sample.
    """
    nu = np.ascontiguousarray(nu, dtype=np.float64)
    s = np.ascontiguousarray(s, dtype=np.float64)
    used = np.ascontiguousarray(used, dtype=np.bool_)
    total, rows = _cost_terms(nu, s, used, np.zeros((4, 4)), np.zeros(4))
    return 0.5 * total, rows


@kernel
def _cost_terms(nu: Array, s: Array, used: NDArray[np.bool_], work: Array, dinv: Array
                ) -> tuple[float, int]:
    """The sum of nu_u^T S_uu^-1 nu_u + ln det S_uu over the samples with a term
    (:func:`innovation_cost`), and their count; inf when a used block is not positive
    definite (:func:`.small_linalg.ldl_used`: the used block, the identity elsewhere)."""
    total = 0.0
    rows = 0
    for k in range(nu.shape[0]):
        any_used = False
        ok = True
        for i in range(4):
            any_used = any_used or used[k, i]
            ok = ok and math.isfinite(nu[k, i])
            for j in range(4):
                ok = ok and math.isfinite(s[k, i, j])
        if not (any_used and ok):
            continue
        rows += 1
        if not ldl_used(s[k], used[k], work, dinv):
            total = math.inf
            continue
        lo, di = ldl_factors(work, dinv)
        b0 = nu[k, 0] if used[k, 0] else 0.0
        b1 = nu[k, 1] if used[k, 1] else 0.0
        b2 = nu[k, 2] if used[k, 2] else 0.0
        b3 = nu[k, 3] if used[k, 3] else 0.0
        x0, x1, x2, x3 = ldl_solve4(lo, di, b0, b1, b2, b3)
        total += b0 * x0 + b1 * x1 + b2 * x2 + b3 * x3
        for i in range(4):
            total -= math.log(dinv[i])
    return total, rows


def _hessian(cost: Callable[[Array], float], x: Array, steps: Array) -> Array:
    """Central-difference Hessian of ``cost`` at ``x``."""
    n = x.size
    h = np.zeros((n, n))
    f0 = cost(x)
    for i in range(n):
        ei = np.zeros(n)
        ei[i] = steps[i]
        h[i, i] = (cost(x + ei) - 2.0 * f0 + cost(x - ei)) / steps[i] ** 2
        for j in range(i):
            ej = np.zeros(n)
            ej[j] = steps[j]
            h[i, j] = h[j, i] = (cost(x + ei + ej) - cost(x + ei - ej) - cost(x - ei + ej)
                                 + cost(x - ei - ej)) / (4.0 * steps[i] * steps[j])
    return h


def identify(recording: Recording, vehicle: VehicleParams, *, noise: NoiseSpec | None = None,
             max_iterations: int = 400) -> Identified:
    """Fit the cornering stiffness, relaxation length and steer offset to ``recording``.

    Parameters
    ----------
    recording : Recording
        With ``steer``, ``yaw_rate``, ``ax``, ``ay`` and a speed, on a uniform time base.
    vehicle : VehicleParams
        The start: the file the fit departs from and whose other values it keeps.
    noise : NoiseSpec, optional
        The sensors' noise (the EKF's R); default the log's own
        (:func:`sideslip.sensor_noise.noise_from_log`).
    max_iterations : int
        Of the Nelder-Mead search.

    Returns
    -------
    Identified
    """
    from sideslip.estimators import EkfConfig, PaperEKF
    from sideslip.sensor_noise import noise_from_log

    recording.require(("steer", "yaw_rate", "ax", "ay"))
    spec = noise_from_log(recording).spec if noise is None else noise
    config = EkfConfig()
    tires = vehicle.tires
    start = (tires.cornering_stiffness_front, tires.cornering_stiffness_rear,
             tires.relaxation_length)

    def fitted(theta: Array) -> tuple[VehicleParams, float]:
        k = np.exp(np.clip(theta[:3], -_LOG_SCALE_LIMIT, _LOG_SCALE_LIMIT))
        t = dataclasses.replace(tires, cornering_stiffness_front=start[0] * float(k[0]),
                                cornering_stiffness_rear=start[1] * float(k[1]),
                                relaxation_length=start[2] * float(k[2]))
        return dataclasses.replace(vehicle, tires=t), float(theta[3])

    steer = recording["steer"]
    evaluations = 0

    def cost(theta: Array) -> float:
        nonlocal evaluations
        evaluations += 1
        veh, offset = fitted(theta)
        rec = recording.with_channels({"steer": steer - offset})
        j, m = innovation_cost(*PaperEKF(veh, spec, config).innovations(rec))
        return j / max(m, 1)

    j0 = cost(np.zeros(4))
    if not math.isfinite(j0):
        raise SideslipError(f"{recording.source}: the filter's innovations are not usable with "
                            "the given vehicle file (identify needs a log the EKF can run on)")
    free = list(range(4))
    seen: dict[str, tuple[float, float]] = {}  # a parameter's value and std when it was dropped
    reasons: dict[str, str] = {}
    turns = _turn_seconds(recording)
    if min(turns) < MIN_TURN_SECONDS:
        why = (f"the log turns {turns[0]:.1f} s left and {turns[1]:.1f} s right at |a_y| >= "
               f"{TURN_ACCEL:g} m/s^2 (at least {MIN_TURN_SECONDS:g} s each way are needed: "
               "turning one way only, stiffness and steer offset trade off)")
        for i in (*COUPLED, RELAXATION):
            reasons[PARAMETERS[i]] = why
        free = []
    x, fun, std_free = np.zeros(4), j0, np.zeros(0)
    samples = innovation_cost(*PaperEKF(vehicle, spec, config).innovations(recording))[1]
    while free:
        x, fun = _search(cost, free, max_iterations)
        samples = innovation_cost(*PaperEKF(fitted(x)[0], spec, config).innovations(
            recording.with_channels({"steer": steer - fitted(x)[1]})))[1]
        hess = _hessian(partial(_embedded, cost, free), x[free],
                        np.asarray(_STEP)[free]) * samples
        dropped = _undetermined(x, free, hess, reasons)
        std_free = np.sqrt(np.maximum(np.diag(np.linalg.pinv(hess, hermitian=True)), 0.0))
        for i in dropped:
            seen[PARAMETERS[i]] = (_value(fitted(x), i), _std(fitted(x), i,
                                                                   std_free[free.index(i)]))
        if not dropped:
            break
        if any(i in COUPLED for i in dropped):  # the rest of the group is no longer separable
            for i in (*COUPLED, RELAXATION):
                if i in free and i not in dropped:
                    reasons[PARAMETERS[i]] = (f"{PARAMETERS[dropped[0]]} is not determined, "
                                              "and this one trades off against it")
                    seen[PARAMETERS[i]] = (_value(fitted(x), i), math.inf)
            dropped = sorted(set(dropped) | ({*COUPLED, RELAXATION} & set(free)))
        free = [i for i in free if i not in dropped]
    best = fitted(x)
    values = {name: _value(best, i) for i, name in enumerate(PARAMETERS)}
    std = {name: _std(best, i, std_free[free.index(i)]) if i in free else math.inf
           for i, name in enumerate(PARAMETERS)}
    for name, (value, spread) in seen.items():
        values[name], std[name] = value, spread
    determined = {name: i in free for i, name in enumerate(PARAMETERS)}
    keep = {n: (values[n] if determined[n] else getattr(vehicle.tires, n))
            for n in PARAMETERS[:3]}
    result = dataclasses.replace(vehicle, tires=dataclasses.replace(vehicle.tires, **keep))
    return Identified(vehicle=result, values=values, std=std, determined=determined,
                      reasons=reasons, cost_given=j0, cost=float(fun), samples=samples)


def _turn_seconds(recording: Recording) -> tuple[float, float]:
    """Seconds of the log at a_y >= :data:`TURN_ACCEL` (left) and <= -TURN_ACCEL (right), a_y
    averaged over 0.5 s first (the accelerometer's noise alone must not count as a turn)."""
    t = recording.t
    dt = np.diff(t, prepend=t[0])
    width = max(1, int(round(0.5 / float(np.median(np.diff(t)))))) if t.size > 1 else 1
    ay = np.convolve(recording["ay"], np.ones(width) / width, mode="same")
    return (float(np.sum(dt[ay >= TURN_ACCEL])), float(np.sum(dt[ay <= -TURN_ACCEL])))


def _embedded(cost: Callable[[Array], float], free: list[int], z: Array) -> float:
    """``cost`` of the theta with ``z`` at the ``free`` coordinates."""
    return cost(_embed(z, free))


def _embed(z: Array, free: list[int]) -> Array:
    """The full theta (4,) with ``z`` at the ``free`` coordinates and the start (0) elsewhere."""
    x = np.zeros(4)
    x[free] = z
    return x


def _search(cost: Callable[[Array], float], free: list[int],
            max_iterations: int) -> tuple[Array, float]:
    """Nelder-Mead over the ``free`` coordinates of theta from the start."""
    from scipy.optimize import minimize

    steps = np.array([0.2, 0.2, 0.3, math.radians(0.2)])[free]
    simplex = np.vstack([np.zeros(len(free)), np.diag(steps)])
    res = minimize(partial(_embedded, cost, free), np.zeros(len(free)), method="Nelder-Mead",
                   options={"maxiter": max_iterations, "xatol": 1e-4, "fatol": 1e-7,
                            "initial_simplex": simplex})
    return _embed(res.x, free), float(res.fun)


def _value(fit: tuple[VehicleParams, float], i: int) -> float:
    veh, offset = fit
    return offset if i == 3 else float(getattr(veh.tires, PARAMETERS[i]))


def _std(fit: tuple[VehicleParams, float], i: int, theta_std: float) -> float:
    """A parameter's std from theta's: relative for the log scales, as it is for the offset."""
    return theta_std if i == 3 else _value(fit, i) * theta_std


def _undetermined(x: Array, free: list[int], hess: Array, reasons: dict[str, str]) -> list[int]:
    """The free parameters the log does not determine (their reason into ``reasons``): at the
    search's bound, with no curvature, or with an interval wider than the limits."""
    out = []
    diag = np.diag(hess)
    pd = bool(np.all(np.linalg.eigvalsh(0.5 * (hess + hess.T)) > 0.0))
    var = np.diag(np.linalg.pinv(hess, hermitian=True))
    for k, i in enumerate(free):
        name = PARAMETERS[i]
        if i < 3 and abs(x[i]) >= _LOG_SCALE_LIMIT - 1e-3:
            reasons[name] = ("the fit ran to the search's bound (a factor 4 from the given "
                             "file): the log does not determine it")
        elif diag[k] <= 0.0:
            reasons[name] = "the cost does not curve in it: the log does not determine it"
        elif pd:
            rel = math.sqrt(max(var[k], 0.0))
            limit = MAX_RELATIVE_STD if i < 3 else MAX_OFFSET_STD
            if rel > limit:
                shown = (f"{100 * rel:.1f} % > {100 * limit:g} %" if i < 3 else
                         f"{math.degrees(rel):.3f} > {math.degrees(limit):g} deg")
                reasons[name] = (f"the log does not determine it (std {shown}: too little "
                                 "excitation, or traded off against another parameter)")
        if name in reasons:
            out.append(i)
    if not out and not pd:  # no single culprit: drop the least determined
        k = int(np.argmax(var))
        reasons[PARAMETERS[free[k]]] = ("traded off against the others: the log does not "
                                        "determine it")
        out.append(free[k])
    return out
