"""The four-wheel model of the robust estimators: the paper's, with optional extensions
(design and measurements: docs/robust.md, section 2).

Base (the paper's model, :mod:`.paper_model`): state x = [r, Vx, Vy, Fy_fl, Fy_fr, Fy_rl, Fy_rr,
Fx_front], Eq 2 body dynamics, Dugoff tires (sigma_x = 0), Eq 10 relaxation, loads from Eq 1 as
inputs, Strang-split sub-stepping (body h/2, forces h exactly, body h/2). The kernels that
integrate it are in :mod:`.robust_transition`; this module holds its constants.

Extensions (each optional, :class:`ModelOptions`):

* **Lateral tire curve** (``lateral_curve``): ``"magic"``, the Magic Formula's shape
  Fy = D sin(C atan(B t - E (B t - atan(B t)))), t = tan(alpha), D = mu Fz, B C D = C_i,
  C = 1.3 (side force, Bakker, Nyborg and Pacejka 1987; Pacejka 2012, ch. 4), E = 0; or
  ``"dugoff"``, the paper's (:meth:`ModelOptions.paper`).
* **Load-dependent cornering stiffness** C_alpha(Fz) = C_alpha0 (Fz / Fz0)^p, Fz0 the static
  load of the tire's axle, p = 0.7 (the local exponent of Pacejka's sin-atan load curve is
  0.38-0.72 for published passenger-car sets; Pacejka 2012, sec. 4.3.2); ``"pacejka"`` selects
  the sin-atan form, ``"constant"`` the paper's. ``stiffness_split = "axle"`` gives both tires
  of an axle the axle mean. The relaxation length follows the stiffness,
  sigma_i = sigma C_i / C_alpha0,i (constant carcass lateral stiffness, Pacejka 2012, sec. 7.2).
* **Pose** (GNSS fusion): heading psi and the CG position X, Y (east/north), psi' = r,
  X' = Vx cos psi - Vy sin psi, Y' = Vx sin psi + Vy cos psi, integrated in the body half-steps.
* **Adaptive parameters**: ln mu, ln k_f, ln k_r (and with ``adaptive_yaw_inertia`` ln s_Iz) as
  random-walk states, clipped inside the model so a wild sigma point cannot produce absurd
  tires (:mod:`.adaptive`).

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

_R, _VX = int(State.YAW_RATE), int(State.VX)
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
        return np.asarray(x**STIFFNESS_EXPONENT, dtype=np.float64)
    c = PACEJKA_LOAD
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
        return float(STIFFNESS_EXPONENT)
    x = 1.0 / PACEJKA_LOAD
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
            worst *= SCALE_MAX if opt.adaptive else 1.0
        iz_low = YAW_INERTIA_MIN if opt.adaptive and opt.adaptive_yaw_inertia else 1.0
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

    def parameter_bounds(self) -> tuple[Array, Array]:
        """Bounds of the parameter block [ln mu, ln k_f, ln k_r(, ln s_Iz)]: the logarithms of
        the model's clip ranges."""
        lo = [MU_MIN, SCALE_MIN, SCALE_MIN, YAW_INERTIA_MIN]
        hi = [MU_MAX, SCALE_MAX, SCALE_MAX, YAW_INERTIA_MAX]
        n = self.layout.n_params
        return np.log(lo[:n]), np.log(hi[:n])


def substep_count(dt: float, model: RobustModel, max_substep: float,
                  stability: float = 0.5) -> int:
    """Sub-steps n with h = dt / n <= min(max_substep, stability / omega_max)."""
    h_max = min(max_substep, stability / model.omega_max)
    return max(1, math.ceil(dt / h_max - 1e-9))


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
