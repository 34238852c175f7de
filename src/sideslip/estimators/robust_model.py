"""The four-wheel model of the robust estimators: the paper's, with optional extensions.

Base (the paper's model, :mod:`.paper_model`): state x = [r, Vx, Vy, Fy_fl, Fy_fr, Fy_rl, Fy_rr,
Fx_front], Eq 2 body dynamics, Dugoff tires (sigma_x = 0), Eq 10 relaxation, loads from Eq 1 as
inputs, the same Strang-split sub-stepping (body h/2, forces h exactly, body h/2). It is written
here *vectorised over a batch of states* (the 2n+1 sigma points of a UKF) and needs no Jacobian.

Extensions (each optional, :class:`ModelOptions`):

* **Lateral tire curve** (``lateral_curve``, default ``"magic"``; ``"dugoff"`` is the paper's,
  kept by :meth:`ModelOptions.paper` and so by the plain UKF). The Magic Formula shape
  Fy = D sin(C atan(B t - E (B t - atan(B t)))), t = tan(alpha), with D = mu Fz (the peak),
  B C D = C_i (the slope at 0 is the file's load-dependent, scaled stiffness, as for Dugoff),
  shape factor C = ``magic_shape`` = 1.3 (the value typical of side force, Bakker, Nyborg and
  Pacejka 1987, SAE 870421; Pacejka 2012, ch. 4) and curvature E = ``magic_curvature`` = 0.
  Only the shape is taken from the Magic Formula, no coefficient set: B follows from the file's
  C_alpha and mu, and the truth simulator's coefficients are not used. Dugoff is linear up to
  50 % utilisation and then saturates; the Magic Formula bends gradually, which is where the
  per-tire load law put the inner and outer tires wrongly (docs/robust.md). Measured (GNSS on,
  nominal paper-sine, punto, seed 0): without adaptation 0.023 deg (Dugoff 0.115), with it
  0.045 (Dugoff 0.053). On 24 hard cells of the grid (paper-sine, sine-dwell; nominal, Iz -20 %,
  stiffness x0.7, mu 1.0; 2 seeds) Dugoff / E = 0 / E = -1 / E = 0.5 lost 14 / 8 / 8 / 6 cells
  to a baseline (mean 0.050 / 0.044 / 0.046 / 0.043 deg) with 0 / 2 / 0 / 3 outside the
  coverage band (the better fit makes beta_std's floor too wide on the sports car); on 32 more
  (circle, lane-change, slalom; nominal, mu 0.5, stiffness x0.7 / x1.4) Dugoff / E = 0 / E = -1
  lost 5 / 3 / 4 (0.061 / 0.058 / 0.058 deg), 4 / 4 / 5 outside the band. E = 0 is the default.

* **Load-dependent cornering stiffness** C_alpha(Fz) = C_alpha0 (Fz / Fz0)^p, Fz0 the static
  load of the tire's axle (:meth:`VehicleParams.static_loads`), so C_alpha(Fz0) = C_alpha0 of the
  vehicle file. With 0 < p < 1 it is degressive: it grows with the load, ever more slowly, and the
  axle loses cornering stiffness under lateral load transfer, as real tires do. Default
  p = 0.7: the Magic Formula's load curve K = p_Ky1 Fz0 sin(2 atan(Fz / (p_Ky2 Fz0)))
  (Pacejka 2012, *Tire and Vehicle Dynamics*, 3rd ed., sec. 4.3.2, Eq 4.E25) has the local
  exponent d ln K / d ln Fz = 0.38 / 0.60 / 0.72 at Fz0 for p_Ky2 = 1.5 / 2 / 2.5, the range of
  published passenger-car sets; 0.7 is the upper middle of that range and of the 0.7-0.8 often
  quoted for passenger tires. (The project's truth simulator uses the sin-atan form with
  p_Ky2 = 2; the estimator deliberately does not copy it.) ``stiffness_load = "pacejka"``
  selects the sin-atan form instead, normalised to 1 at Fz0, with ``pacejka_load = p_Ky2``.
  The relaxation length follows the stiffness (``relaxation_follows_stiffness``):
  sigma_i = sigma C_i / C_alpha0,i, a constant lateral carcass stiffness (Pacejka 2012 sec. 7.2).
  ``stiffness_split`` = ``"tire"`` (default) applies g to each tire's own Eq 1 load; ``"axle"``
  gives both tires of an axle the axle mean (g(Fz_l) + g(Fz_r)) / 2 (the axle softens under
  load transfer, the left/right split stays even). Measured without adaptation with Dugoff's
  curve (GNSS on, the nominal paper-sine): per tire 0.115 deg, per axle 0.034, constant C 0.037
  (the Eq 1 loads put the inner and outer tires at the wrong places of Dugoff's curve, which
  saturates from 50 % utilisation on); with the Magic Formula curve per tire gives 0.023.
  With the adaptation and its quasi-steady gate (:mod:`.adaptive`) the two are
  within seed noise on most of the robustness grid; per tire is better with a softer truth
  (slalom, suv, stiffness x0.7: 0.086-0.092 vs 0.108-0.111 deg), kept mu physical on the x1.4
  step (1.13, where per axle ran it to the clip 1.6) and is the default (docs/robust.md).
* **Pose** (for GNSS fusion): heading psi and the CG position X, Y in the local east/north frame,
  psi' = r, X' = Vx cos psi - Vy sin psi, Y' = Vx sin psi + Vy cos psi, integrated inside the
  body half-steps with the interval's mean yaw rate and velocities.
* **Adaptive parameters**: ln mu, ln k_f, ln k_r as random-walk states; the tires use
  mu = exp(ln mu) and C_i = k_axle C_alpha0,i g(Fz_i). Logarithms keep them positive for any
  sigma point. They are clipped to [``scale_min``, ``scale_max``] (and ``mu_min``..``mu_max``)
  inside the model so a wild sigma point cannot produce absurd tires. With
  ``adaptive_yaw_inertia`` also ln s_Iz: the yaw equation uses Iz = s_Iz Iz_file, clipped to
  [``yaw_inertia_min``, ``yaw_inertia_max``] (:mod:`.adaptive`, "Yaw inertia").

The state layout of a model is a :class:`Layout`: the paper's eight indices first (the same as
:class:`sideslip.estimators.State`), then the pose block, then the parameter block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.paper_model import force_matrix
from sideslip.estimators.state import N_STATES, State
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import LOW_SPEED_GUARD
from sideslip.physics.wheels import FRONT, SIDE

Array = NDArray[np.float64]

_R, _VX, _VY, _FX = int(State.YAW_RATE), int(State.VX), int(State.VY), int(State.FX_FRONT)
_FY = slice(int(State.FY_FL), int(State.FY_RR) + 1)
_FORCES = slice(int(State.FY_FL), int(State.FX_FRONT) + 1)

StiffnessLoad = Literal["constant", "power", "pacejka"]
StiffnessSplit = Literal["tire", "axle"]
LateralCurve = Literal["dugoff", "magic"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Layout:
    """Named indices of a robust-model state vector (-1 where a block is absent).

    The first eight entries are always the paper's :class:`State` (r, Vx, Vy, Fy x4, Fx_front).

    Parameters
    ----------
    n : int
        State dimension.
    heading, pos_x, pos_y : int
        psi [rad], X, Y [m] (pose block).
    log_mu, log_stiffness_front, log_stiffness_rear : int
        ln mu, ln k_f, ln k_r [-] (parameter block).
    log_yaw_inertia : int
        ln s_Iz [-], the yaw-inertia scale (last of the parameter block, when adapted).
    """

    n: int
    heading: int = -1
    pos_x: int = -1
    pos_y: int = -1
    log_mu: int = -1
    log_stiffness_front: int = -1
    log_stiffness_rear: int = -1
    log_yaw_inertia: int = -1

    @classmethod
    def build(cls, *, pose: bool, adaptive: bool, yaw_inertia: bool = False) -> Layout:
        """Layout with the pose and/or parameter blocks after the paper's eight states.

        ``yaw_inertia`` adds ln s_Iz to the parameter block (only with ``adaptive``).
        """
        n = N_STATES
        idx: dict[str, int] = {}
        if pose:
            idx.update(heading=n, pos_x=n + 1, pos_y=n + 2)
            n += 3
        if adaptive:
            idx.update(log_mu=n, log_stiffness_front=n + 1, log_stiffness_rear=n + 2)
            n += 3
            if yaw_inertia:
                idx.update(log_yaw_inertia=n)
                n += 1
        return cls(n=n, **idx)

    @property
    def has_pose(self) -> bool:
        """True when psi, X, Y are states."""
        return self.heading >= 0

    @property
    def adaptive(self) -> bool:
        """True when ln mu, ln k_f, ln k_r are states."""
        return self.log_mu >= 0

    @property
    def n_params(self) -> int:
        """Size of the parameter block: 0, 3 (mu, k_f, k_r) or 4 (and s_Iz)."""
        if not self.adaptive:
            return 0
        return 4 if self.log_yaw_inertia >= 0 else 3

    @property
    def params(self) -> slice:
        """Slice of the parameter block (empty when absent)."""
        return slice(self.log_mu, self.log_mu + self.n_params) if self.adaptive else slice(0, 0)

    def names(self) -> list[str]:
        """State names in order (for metadata)."""
        out = [s.name.lower() for s in State]
        if self.has_pose:
            out += ["heading", "pos_x", "pos_y"]
        if self.adaptive:
            out += ["log_mu", "log_stiffness_front", "log_stiffness_rear"]
        if self.log_yaw_inertia >= 0:
            out.append("log_yaw_inertia")
        return out


#: p of the power law C_alpha(Fz) = C_alpha0 (Fz / Fz0)^p [-]: Pacejka's load curve (2012,
#: Eq 4.E25) has the local exponent 0.38 / 0.60 / 0.72 at Fz0 for the published passenger-car
#: p_Ky2 = 1.5 / 2 / 2.5; 0.7 is the upper middle of that and of the 0.7-0.8 often quoted (p = 0.3
#: measured 0.065 against 0.063 deg on the grid's hard cells). PACEJKA_LOAD is p_Ky2 of the
#: sin-atan law (``stiffness_load="pacejka"``), the middle of those sets.
STIFFNESS_EXPONENT, PACEJKA_LOAD = 0.7, 2.0

#: Shape C and curvature E of the Magic Formula curve [-]: C = 1.3, typical of side force
#: (Bakker, Nyborg and Pacejka 1987; Pacejka 2012, ch. 4); E = -1 and 0.5 measured within seed
#: noise of E = 0 on 24 hard cells of the grid (0.046, 0.043 against 0.044 deg).
MAGIC_SHAPE, MAGIC_CURVATURE = 1.3, 0.0

#: Clips of k_f, k_r, mu and s_Iz inside the model [-], so that a wild sigma point cannot make
#: absurd tires: a car's stiffness is commonly 0.7-1.4 times its file and its Iz within a factor
#: 2; mu 0.3 is packed snow (lower let mu explain a saturating axle by itself, :mod:`.adaptive`;
#: ice, ~0.1, is outside the range), 1.6 above a road tire's peak on dry asphalt.
SCALE_MIN, SCALE_MAX = 0.3, 3.0
MU_MIN, MU_MAX = 0.3, 1.6
YAW_INERTIA_MIN, YAW_INERTIA_MAX = 0.5, 2.0


@dataclass(frozen=True, slots=True, kw_only=True)
class ModelOptions:
    """Which extensions of the paper's model are on (module docstring); their coefficients and
    the parameters' clips are module constants (:data:`STIFFNESS_EXPONENT`, :data:`MU_MIN`).

    Parameters
    ----------
    stiffness_load : {"constant", "power", "pacejka"}
        Load dependence of C_alpha: the paper's constant, (Fz/Fz0)^p
        (:data:`STIFFNESS_EXPONENT`), or the normalised sin-atan (:data:`PACEJKA_LOAD`).
    stiffness_split : {"tire", "axle"}
        ``"tire"`` (default): each tire's C_alpha follows its own Eq 1 load; ``"axle"``: both
        tires of an axle get the axle mean of g(Fz_l) and g(Fz_r), so lateral load transfer
        softens the axle (degressive law) without changing the left/right split of the force.
    lateral_curve : {"dugoff", "magic"}
        The steady lateral force: Dugoff's (the paper's) or the Magic Formula's shape.
    relaxation_follows_stiffness : bool
        sigma_i proportional to C_i (constant carcass lateral stiffness).
    pose, adaptive : bool
        Carry the pose block / the parameter block (:class:`Layout`).
    adaptive_yaw_inertia : bool
        Add the yaw-inertia scale s_Iz (Iz = s_Iz Iz_file) to the parameter block (only with
        ``adaptive``; module docstring, "Adaptive parameters"). ``RobustFilter`` sets it from
        its ``AdaptationConfig.yaw_inertia`` (``RobustConfig`` refuses it set by hand, as it
        would be overwritten).
    """

    stiffness_load: StiffnessLoad = "power"
    stiffness_split: StiffnessSplit = "tire"
    lateral_curve: LateralCurve = "magic"
    relaxation_follows_stiffness: bool = True
    pose: bool = True
    adaptive: bool = True
    adaptive_yaw_inertia: bool = False

    # the constants under the names the numpy model reads: class attributes, not fields
    # (unannotated), so not settings
    stiffness_exponent, pacejka_load = STIFFNESS_EXPONENT, PACEJKA_LOAD
    magic_shape, magic_curvature = MAGIC_SHAPE, MAGIC_CURVATURE
    scale_min, scale_max, mu_min, mu_max = SCALE_MIN, SCALE_MAX, MU_MIN, MU_MAX
    yaw_inertia_min, yaw_inertia_max = YAW_INERTIA_MIN, YAW_INERTIA_MAX

    def __post_init__(self) -> None:
        if self.stiffness_load not in ("constant", "power", "pacejka"):
            raise ValueError("ModelOptions.stiffness_load must be 'constant', 'power' or "
                             f"'pacejka', got {self.stiffness_load!r}")
        if self.stiffness_split not in ("tire", "axle"):
            raise ValueError("ModelOptions.stiffness_split must be 'tire' or 'axle', "
                             f"got {self.stiffness_split!r}")
        if self.lateral_curve not in ("dugoff", "magic"):
            raise ValueError("ModelOptions.lateral_curve must be 'dugoff' or 'magic', "
                             f"got {self.lateral_curve!r}")

    @classmethod
    def paper(cls) -> ModelOptions:
        """The paper's model exactly: constant C_alpha and sigma, no pose, no parameters."""
        return cls(stiffness_load="constant", lateral_curve="dugoff",
                   relaxation_follows_stiffness=False, pose=False, adaptive=False)


def stiffness_factor(fz: Array, fz0: Array, options: ModelOptions) -> Array:
    """g(Fz) = C_alpha(Fz) / C_alpha(Fz0) [-]; 1 at Fz0, 0 for a lifted tire (Fz <= 0).

    Parameters
    ----------
    fz : array_like
        Vertical load [N].
    fz0 : array_like
        Nominal (static) load of the tire [N].
    options : ModelOptions
        ``stiffness_load`` and its coefficient.
    """
    x = np.maximum(np.asarray(fz, dtype=float), 0.0) / np.asarray(fz0, dtype=float)
    if options.stiffness_load == "constant":
        return np.ones_like(x)
    if options.stiffness_load == "power":
        return np.asarray(x**options.stiffness_exponent, dtype=np.float64)
    c = options.pacejka_load
    return np.asarray(np.sin(2.0 * np.arctan(x / c)) / math.sin(2.0 * math.atan(1.0 / c)),
                      dtype=np.float64)


def split_exponent(options: ModelOptions) -> float:
    """d ln C_alpha / d ln Fz at the static load [-]: the exponent of the model's left/right
    split of an axle's force (:func:`.friction_use.split_error_factor`). 0 for a constant
    stiffness and for ``stiffness_split = "axle"`` (an even split); p for the power law;
    (1 - x^2) / (1 + x^2) with x = 1 / p_Ky2 for the sin-atan form."""
    if options.stiffness_load == "constant" or options.stiffness_split == "axle":
        return 0.0
    if options.stiffness_load == "power":
        return float(options.stiffness_exponent)
    x = 1.0 / options.pacejka_load
    return (1.0 - x * x) / (1.0 + x * x)


@dataclass(frozen=True, slots=True, kw_only=True)
class RobustModel:
    """Constants of the model for one vehicle and set of options.

    Parameters
    ----------
    vehicle : VehicleParams
    options : ModelOptions
    layout : Layout
    mass, yaw_inertia, cg_to_front_axle : float
        m [kg], Iz [kg m^2], a [m].
    wheel_x, wheel_y, steered : ndarray, shape (4,)
        Wheel positions [m] and the steered mask.
    cornering_stiffness : ndarray, shape (4,)
        C_alpha0 per tire at its nominal load [N/rad].
    nominal_load : ndarray, shape (4,)
        Fz0 per tire (static) [N].
    friction : float
        mu of the file [-].
    relaxation_length : float
        sigma at the nominal load [m].
    speed_guard : float
        Low-speed guard of the slip-angle denominators [m/s].
    omega_max : float
        Bound of the body/force oscillation frequency [rad/s] (for the sub-step count).
    """

    vehicle: VehicleParams
    options: ModelOptions
    layout: Layout
    mass: float
    yaw_inertia: float
    cg_to_front_axle: float
    wheel_x: Array
    wheel_y: Array
    steered: Array
    cornering_stiffness: Array
    nominal_load: Array
    friction: float
    relaxation_length: float
    speed_guard: float
    omega_max: float

    @classmethod
    def build(cls, vehicle: VehicleParams, options: ModelOptions | None = None,
              speed_guard: float = LOW_SPEED_GUARD) -> RobustModel:
        """Precompute the constants of ``vehicle`` under ``options``."""
        opt = ModelOptions() if options is None else options
        body, tires = vehicle.body, vehicle.tires
        a, b, e = body.cg_to_front_axle, body.cg_to_rear_axle, body.track_width
        wheel_x = np.array([a, a, -b, -b])
        c = np.array([tires.cornering_stiffness_front] * 2 + [tires.cornering_stiffness_rear] * 2)
        fz_f, fz_r = vehicle.static_loads()
        sigma = tires.relaxation_length
        # Oscillator bound of paper_model, with the stiffest tire the model can produce: twice
        # the nominal load, the largest scale (unless sigma follows C, when C / sigma is fixed).
        worst = 1.0
        if not opt.relaxation_follows_stiffness:
            worst = float(stiffness_factor(np.array([2.0]), np.array([1.0]), opt)[0])
            worst *= opt.scale_max if opt.adaptive else 1.0
        iz_low = opt.yaw_inertia_min if opt.adaptive and opt.adaptive_yaw_inertia else 1.0
        omega2 = worst * (c.sum() / (body.mass * sigma)
                          + float(np.sum(wheel_x**2 * c)) / (iz_low * body.yaw_inertia * sigma))
        return cls(vehicle=vehicle, options=opt,
                   layout=Layout.build(pose=opt.pose, adaptive=opt.adaptive,
                                       yaw_inertia=opt.adaptive_yaw_inertia),
                   mass=body.mass, yaw_inertia=body.yaw_inertia, cg_to_front_axle=a,
                   wheel_x=wheel_x, wheel_y=SIDE * e / 2, steered=FRONT.astype(float),
                   cornering_stiffness=c, nominal_load=np.array([fz_f, fz_f, fz_r, fz_r]),
                   friction=tires.friction, relaxation_length=sigma, speed_guard=speed_guard,
                   omega_max=math.sqrt(omega2))

    # --- parameters -------------------------------------------------------------------------
    def tire_parameters(self, x: Array, fz: Array) -> tuple[Array, Array, Array]:
        """Per-tire C_i [N/rad], mu [-] and relaxation length [m] for states ``x`` (N, n).

        Returns arrays of shape (N, 4), (N, 1), (N, 4).
        """
        opt, lay = self.options, self.layout
        g = stiffness_factor(fz, self.nominal_load, opt)  # (4,)
        if opt.stiffness_split == "axle":
            g = np.repeat(0.5 * (g[0::2] + g[1::2]), 2)
        n_pts = x.shape[0]
        if lay.adaptive:
            kf = np.clip(np.exp(x[:, lay.log_stiffness_front]), opt.scale_min, opt.scale_max)
            kr = np.clip(np.exp(x[:, lay.log_stiffness_rear]), opt.scale_min, opt.scale_max)
            scale = np.stack([kf, kf, kr, kr], axis=1)
            mu = np.clip(np.exp(x[:, lay.log_mu]), opt.mu_min, opt.mu_max)[:, None]
        else:
            scale = np.ones((n_pts, 4))
            mu = np.full((n_pts, 1), self.friction)
        rel = scale * g
        c = self.cornering_stiffness * rel
        if opt.relaxation_follows_stiffness:
            sigma = self.relaxation_length * np.maximum(rel, 0.05)
        else:
            sigma = np.full((n_pts, 4), self.relaxation_length)
        return c, mu, sigma

    def scales(self, x: Array) -> tuple[float, float, float]:
        """(mu, k_f, k_r) of one state vector (the file's mu and 1, 1 when not adaptive)."""
        lay = self.layout
        if not lay.adaptive:
            return self.friction, 1.0, 1.0
        lo, hi = self.parameter_bounds()
        v = np.exp(np.clip(x[lay.params], lo, hi))
        return float(v[0]), float(v[1]), float(v[2])

    def yaw_inertia_scales(self, x: Array) -> Array:
        """s_Iz (N,) of states ``x`` (N, n), clipped; ones when it is not a state."""
        lay, opt = self.layout, self.options
        if lay.log_yaw_inertia < 0:
            return np.ones(x.shape[0])
        return np.clip(np.exp(x[:, lay.log_yaw_inertia]), opt.yaw_inertia_min,
                       opt.yaw_inertia_max)

    def parameter_bounds(self) -> tuple[Array, Array]:
        """Bounds of the parameter block [ln mu, ln k_f, ln k_r(, ln s_Iz)]: the logarithms of
        the model's clip ranges."""
        opt = self.options
        lo = [opt.mu_min, opt.scale_min, opt.scale_min, opt.yaw_inertia_min]
        hi = [opt.mu_max, opt.scale_max, opt.scale_max, opt.yaw_inertia_max]
        n = self.layout.n_params
        return np.log(lo[:n]), np.log(hi[:n])


def substep_count(dt: float, model: RobustModel, max_substep: float,
                  stability: float = 0.5) -> int:
    """Sub-steps n with h = dt / n <= min(max_substep, stability / omega_max)."""
    h_max = min(max_substep, stability / model.omega_max)
    return max(1, math.ceil(dt / h_max - 1e-9))


def slip_angles_batch(x: Array, steer: float, model: RobustModel) -> Array:
    """Slip angles (Eq 3 with the low-speed guard of :mod:`.paper_model`), shape (N, 4)."""
    r, vx, vy = x[:, _R:_R + 1], x[:, _VX:_VX + 1], x[:, _VY:_VY + 1]
    vx_w = vx - model.wheel_y * r
    vy_w = vy + model.wheel_x * r
    g = np.where(vx_w > model.speed_guard, vx_w, model.speed_guard)
    return np.asarray(model.steered * steer - np.arctan(vy_w / g), dtype=np.float64)


def dugoff_lateral_force(alpha: Array, fz: Array, c: Array, mu: Array) -> Array:
    """Pure-lateral Dugoff force (Eqs 7-9, sign corrected, sigma_x = 0), broadcast [N].

    The same function as :func:`sideslip.physics.dugoff_lateral` without its derivatives.
    """
    t = np.tan(alpha)
    mu_fz = mu * np.maximum(fz, 0.0)
    abs_t = np.abs(t)
    saturated = 2.0 * c * abs_t > mu_fz
    safe = np.where(saturated & (mu_fz > 0.0), c * abs_t, 1.0)
    fy_sat = np.sign(t) * (mu_fz - mu_fz**2 / (4.0 * safe))
    return np.asarray(np.where(saturated, np.where(mu_fz > 0.0, fy_sat, 0.0), c * t),
                      dtype=np.float64)


def magic_lateral_force(alpha: Array, fz: Array, c: Array, mu: Array, shape: float = 1.3,
                        curvature: float = 0.0) -> Array:
    """Pure-lateral Magic Formula force with B C D = C_alpha and D = mu Fz, broadcast [N].

    Fy = D sin(C atan(B t - E (B t - atan(B t)))), t = tan(alpha), C = ``shape``,
    E = ``curvature``, D = mu max(Fz, 0), B = C_alpha / (C D) (0 force for a lifted tire).
    Odd in alpha, slope C_alpha at 0, peak D (for 1 < C < 2, E < 1).
    """
    t = np.tan(alpha)
    d = mu * np.maximum(fz, 0.0)
    lifted = d <= 0.0
    bx = c * t / (shape * np.where(lifted, 1.0, d))
    arg = bx - curvature * (bx - np.arctan(bx))
    return np.asarray(np.where(lifted, 0.0, d * np.sin(shape * np.arctan(arg))),
                      dtype=np.float64)


def lateral_force(alpha: Array, fz: Array, c: Array, mu: Array, options: ModelOptions) -> Array:
    """The steady lateral force of ``options.lateral_curve`` (Dugoff or Magic Formula) [N]."""
    if options.lateral_curve == "magic":
        return magic_lateral_force(alpha, fz, c, mu, options.magic_shape,
                                   options.magic_curvature)
    return dugoff_lateral_force(alpha, fz, c, mu)


def _body_kick(x: Array, tau: float, g: Array, model: RobustModel) -> Array:
    """Body (and pose) states over ``tau`` with the tire forces frozen (batch)."""
    forces = x[:, _FORCES]
    mz = forces @ g[2] / (model.yaw_inertia * model.yaw_inertia_scales(x))
    fxb = forces @ g[0] / model.mass
    fyb = forces @ g[1] / model.mass
    r, vx, vy = x[:, _R], x[:, _VX], x[:, _VY]
    r_m = r + 0.5 * tau * mz
    out = x.copy()
    out[:, _R] = r + tau * mz
    vx_new = vx + tau * (vy * r_m + fxb)
    vy_new = vy + tau * (-vx * r_m + fyb)
    out[:, _VX] = vx_new
    out[:, _VY] = vy_new
    lay = model.layout
    if lay.has_pose:
        psi_m = x[:, lay.heading] + 0.5 * tau * r_m
        vx_m = 0.5 * (vx + vx_new)
        vy_m = 0.5 * (vy + vy_new)
        c, s = np.cos(psi_m), np.sin(psi_m)
        out[:, lay.heading] = x[:, lay.heading] + tau * r_m
        out[:, lay.pos_x] = x[:, lay.pos_x] + tau * (vx_m * c - vy_m * s)
        out[:, lay.pos_y] = x[:, lay.pos_y] + tau * (vx_m * s + vy_m * c)
    return out


def _force_relax(x: Array, steer: float, fz: Array, h: float, model: RobustModel) -> Array:
    """Tire forces over ``h`` with the body frozen: exact solution of Eq 10 (batch)."""
    c, mu, sigma = model.tire_parameters(x, fz)
    alpha = slip_angles_batch(x, steer, model)
    fss = lateral_force(alpha, fz, c, mu, model.options)
    e = np.exp(-np.abs(x[:, _VX:_VX + 1]) * h / sigma)
    out = x.copy()
    out[:, _FY] = fss + (x[:, _FY] - fss) * e
    return out


def transition_batch(x: Array, u: Array, dt: float, model: RobustModel,
                     substeps: int = 1) -> Array:
    """The discrete process model over ``dt`` for a batch of states ``x`` (N, n).

    Parameters
    ----------
    x : ndarray, shape (N, n) or (n,)
        States at the start of the interval (a 1-d state is treated as a batch of one).
    u : ndarray, shape (5,)
        [delta, Fz x4] held over the interval (paper Eq 17).
    dt : float
        Interval [s].
    model : RobustModel
    substeps : int
        Equal sub-steps (:func:`substep_count`); each is body h/2, forces h, body h/2.

    Returns
    -------
    ndarray, same shape as ``x``
        The parameter block is unchanged (random walk: its noise is in Q).
    """
    single = x.ndim == 1
    xb = np.atleast_2d(np.asarray(x, dtype=float))
    steer = float(u[0])
    fz = np.asarray(u[1:5], dtype=float)
    g = force_matrix(steer, model)  # type: ignore[arg-type]
    h = dt / substeps
    for _ in range(substeps):
        xb = _body_kick(xb, 0.5 * h, g, model)
        xb = _force_relax(xb, steer, fz, h, model)
        xb = _body_kick(xb, 0.5 * h, g, model)
    return xb[0] if single else xb


def steady_forces(x: Array, u: Array, model: RobustModel) -> Array:
    """Steady-state forces Fy_ss (4,) of the model's lateral curve at one state (initialisation)."""
    xb = np.atleast_2d(x)
    c, mu, _ = model.tire_parameters(xb, u[1:5])
    alpha = slip_angles_batch(xb, float(u[0]), model)
    return np.asarray(lateral_force(alpha, u[1:5], c, mu, model.options)[0], dtype=np.float64)


def vehicle_measurement_matrix(steer: float, model: RobustModel) -> Array:
    """H (4, n) of y = [r, Vx, ax, ay] (paper Eq 18): linear in the state for a given steer.

    ax, ay are the body-axis resultant force over the mass (Eq 2), linear in the force states.
    """
    g = force_matrix(steer, model)  # type: ignore[arg-type]
    hm = np.zeros((4, model.layout.n))
    hm[0, _R] = 1.0
    hm[1, _VX] = 1.0
    hm[2, _FORCES] = g[0] / model.mass
    hm[3, _FORCES] = g[1] / model.mass
    return hm
