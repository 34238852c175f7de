"""The paper's EKF in plain numpy, one sample at a time: the oracle the compiled kernels are
tested against (``test_ekf_kernels.py``), as stumpy keeps its naive references in tests.

Written for reading, with numpy's matrix operations: the transition builds each factor's
Jacobian and multiplies them (A = J3 J2 J1 per sub-step), the update is naive_kalman's Joseph
form on the gathered rows of the used outputs with an LU solve, and the per-sample policy is a
cascade of ``if``s. The kernels (:mod:`sideslip.estimators.ekf_sample`) compute the same numbers
in another order (factor-wise covariance propagation, L D L^T, masking instead of gathering),
so the two agree to round-off.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

import naive_kalman as kalman
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators import EkfConfig, EkfState, PaperEKF, Reason, StepInfo
from sideslip.estimators.ekf_params import (
    GAP_FORCE_NOISE,
    MAX_OUTLIER_TIME,
    SETTLE_TIME,
    SPEED_HYSTERESIS,
)
from sideslip.estimators.ekf_sample import EkfOutputs
from sideslip.estimators.filter_io import ekf_estimates, ekf_metadata, vx_source
from sideslip.estimators.filter_policy import sample_reason
from sideslip.estimators.paper_model import PaperModel, force_matrix
from sideslip.estimators.state import CROSS_PAIRS, FY, FZ, N_OUTPUTS, N_STATES, Input, Output, State
from sideslip.estimators.tuning import process_noise
from sideslip.params.noise import NoiseSpec
from sideslip.physics.dugoff import dugoff_lateral
from sideslip.physics.four_wheel import body_forces
from sideslip.physics.kinematics import slip_angles
from sideslip.physics.relaxation import relaxation_derivative
from sideslip.recording import Recording

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_R, _VX, _VY, _FX = int(State.YAW_RATE), int(State.VX), int(State.VY), int(State.FX_FRONT)
_EYE = np.eye(N_STATES)
_FY_IDX = np.arange(int(State.FY_FL), int(State.FY_RR) + 1)
_ALL = np.ones(N_OUTPUTS, dtype=bool)


# --- the model (paper_model's discretisation, docs/estimator.md) ------------------------------

def slip(x: Array, steer: float, model: PaperModel) -> tuple[Array, Array]:
    """Slip angles (Eq 3, guarded) and their derivatives d alpha / d(r, Vx, Vy), shape (4, 3)."""
    r, vx, vy = x[_R], x[_VX], x[_VY]
    vx_w = vx - model.wheel_y * r
    vy_w = vy + model.wheel_x * r
    moving = vx_w > model.speed_guard
    g = np.where(moving, vx_w, model.speed_guard)
    q = vy_w / g
    dq_scale = -1.0 / (1.0 + q * q)
    alpha = model.steered * steer - np.arctan(q)
    dq_dvx = np.where(moving, -vy_w / (g * g), 0.0)
    d = np.empty((4, 3))
    d[:, 0] = dq_scale * (model.wheel_x / g - dq_dvx * model.wheel_y)
    d[:, 1] = dq_scale * dq_dvx
    d[:, 2] = dq_scale / g
    return alpha, d


def body_kick(x: Array, tau: float, g: Array, model: PaperModel) -> tuple[Array, Array]:
    """Body states over ``tau`` with the tire forces frozen, and the Jacobian of that map.

    Under frozen forces r grows linearly, so the velocities use the mean yaw rate of the
    interval: r' = r + tau Mz/Iz, r_m = (r + r')/2, Vx' = Vx + tau (Vy r_m + Fx_body/m),
    Vy' = Vy + tau (-Vx r_m + Fy_body/m).
    """
    m, iz = model.mass, model.yaw_inertia
    forces = x[3:]  # [Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front]
    gx, gy, gm = g[0] / m, g[1] / m, g[2] / iz
    r, vx, vy = x[_R], x[_VX], x[_VY]
    r_m = r + 0.5 * tau * (gm @ forces)
    x_new = x.copy()
    x_new[_R] = r + tau * (gm @ forces)
    x_new[_VX] = vx + tau * (vy * r_m + gx @ forces)
    x_new[_VY] = vy + tau * (-vx * r_m + gy @ forces)
    j = _EYE.copy()
    j[_R, 3:] = tau * gm
    j[_VX, _R] = tau * vy
    j[_VX, _VY] = tau * r_m
    j[_VX, 3:] = tau * (0.5 * tau * vy * gm + gx)
    j[_VY, _R] = -tau * vx
    j[_VY, _VX] = -tau * r_m
    j[_VY, 3:] = tau * (gy - 0.5 * tau * vx * gm)
    return x_new, j


def force_relax(x: Array, steer: float, fz: Array, h: float,
                 model: PaperModel) -> tuple[Array, Array]:
    """Tire forces over ``h`` with the body frozen: the exact solution of Eq 10, and Jacobian.

    Fy+ = Fy_ss + (Fy - Fy_ss) e, e = exp(-|Vx| h / sigma), Fy_ss the Dugoff force at the
    slip angles (Eq 3) of the frozen body state.
    """
    alpha, dalpha = slip(x, steer, model)
    fss, dfss_dalpha, _ = dugoff_lateral(alpha, fz, model.cornering_stiffness, model.friction)
    k = h / model.relaxation_length
    e = math.exp(-abs(x[_VX]) * k)
    gap = x[FY] - fss
    x_new = x.copy()
    x_new[FY] = fss + gap * e
    j = _EYE.copy()
    # d Fy+ / d(r, Vx, Vy): through the target, and through the decay factor (Vx only).
    j[FY, :3] = ((1.0 - e) * dfss_dalpha)[:, None] * dalpha
    j[FY, _VX] += gap * (-math.copysign(k, x[_VX]) * e)
    j[_FY_IDX, _FY_IDX] = e
    return x_new, j


def substep(x: Array, steer: float, fz: Array, h: float, g: Array,
             model: PaperModel) -> tuple[Array, Array]:
    """One sub-step (Strang splitting: body h/2, forces h exactly, body h/2) and its Jacobian."""
    x1, j1 = body_kick(x, 0.5 * h, g, model)
    x2, j2 = force_relax(x1, steer, fz, h, model)
    x3, j3 = body_kick(x2, 0.5 * h, g, model)
    return x3, j3 @ (j2 @ j1)


def transition(x: Array, u: Array, dt: float, model: PaperModel,
               substeps: int = 1) -> tuple[Array, Array]:
    """x_k = f(x_{k-1}, u_k) over ``dt`` in ``substeps`` sub-steps and A = df/dx, the product
    of every factor's Jacobian (:func:`.ekf_transition.transition`)."""
    steer = float(u[Input.STEER])
    fz = u[FZ]
    g = force_matrix(steer, model)
    h = dt / substeps
    x_new, a = substep(x, steer, fz, h, g, model)
    for _ in range(substeps - 1):
        x_new, a_sub = substep(x_new, steer, fz, h, g, model)
        a = a_sub @ a
    return x_new, a


def measurement(x: Array, u: Array, model: PaperModel) -> tuple[Array, Array]:
    """Measurement model y = h(x, u) = [r, Vx, ax, ay] (paper Eq 18) and its Jacobian H (4, 8).

    ax, ay are the body-axis resultant force over the mass (Eq 2) from the force states; linear
    in them for a given steer angle, so H is exact.
    """
    g = force_matrix(float(u[Input.STEER]), model)
    forces = np.empty(5)
    forces[:4] = x[FY]
    forces[4] = x[_FX]
    y = np.empty(N_OUTPUTS)
    y[Output.YAW_RATE] = x[_R]
    y[Output.VX] = x[_VX]
    y[Output.AX] = g[0] @ forces / model.mass
    y[Output.AY] = g[1] @ forces / model.mass
    hm = np.zeros((N_OUTPUTS, N_STATES))
    hm[Output.YAW_RATE, _R] = 1.0
    hm[Output.VX, _VX] = 1.0
    hm[Output.AX, FY] = g[0, :4] / model.mass
    hm[Output.AX, _FX] = g[0, 4] / model.mass
    hm[Output.AY, FY] = g[1, :4] / model.mass
    hm[Output.AY, _FX] = g[1, 4] / model.mass
    return y, hm


# --- the filter -------------------------------------------------------------------------------

class NaiveEKF:
    """The paper's EKF with numpy, sample by sample: :class:`PaperEKF`'s settings, inputs and
    outputs (it configures one), its own step, start and batch loop."""

    def __init__(self, vehicle: Any, noise: NoiseSpec | None = None,
                 config: EkfConfig | None = None, *, vx_source: str = "wheels") -> None:
        self._ekf = PaperEKF(vehicle, noise, config, vx_source=vx_source)
        self._vehicle, self._noise, self._config = (self._ekf.vehicle, self._ekf.noise,
                                                    self._ekf.config)
        self._model = PaperModel.from_vehicle(self._vehicle)
        self._r = self._ekf.measurement_cov
        self._p0 = self._ekf.initial_cov
        self._q_const, self._q_load = self._ekf.process_noise_intensity
        self._q_load_gap = (GAP_FORCE_NOISE * self._vehicle.tires.friction) ** 2

    def substeps(self, dt: float) -> int:
        return self._ekf.substeps(dt)

    def initial_state(self, u: Array, z: Array) -> EkfState:
        """State from one sample: running if its Vx >= ``min_speed``, parked otherwise.

        Running: r from the gyro, Vx measured, Vy = r (b - m a Vx^2 / (L C_r)) (the linear
        single-track model's steady state at the measured yaw rate, 0 when driving straight),
        each Fy from the Dugoff tire at that state and load, Fx_front = m ax; covariance P_0.
        """
        if not z[Output.VX] >= self._config.min_speed:
            return self._parked(u, z)
        veh, model = self._vehicle, self._model
        body = veh.body
        r, vx = float(z[Output.YAW_RATE]), float(z[Output.VX])
        c_rear_axle = 2.0 * veh.tires.cornering_stiffness_rear
        vy = r * (body.cg_to_rear_axle
                  - body.mass * body.cg_to_front_axle * vx**2 / (veh.wheelbase * c_rear_axle))
        x = np.zeros(N_STATES)
        x[State.YAW_RATE] = r
        x[State.VX] = vx
        x[State.VY] = vy
        alpha = slip_angles(vx, vy, r, float(u[Input.STEER]), body.cg_to_front_axle,
                            body.cg_to_rear_axle, body.track_width)
        x[FY] = dugoff_lateral(alpha, u[FZ], model.cornering_stiffness, model.friction)[0]
        x[State.FX_FRONT] = body.mass * float(z[Output.AX])
        return EkfState(x=x, P=self._p0.copy(), active=True, age=0.0)

    def _parked(self, u: Array, z: Array) -> EkfState:
        veh = self._vehicle
        x = np.zeros(N_STATES)
        x[State.YAW_RATE] = z[Output.YAW_RATE]
        x[State.VX] = z[Output.VX]
        x[State.VY] = (z[Output.VX] * veh.body.cg_to_rear_axle
                       * math.tan(float(u[Input.STEER])) / veh.wheelbase)
        x[State.FX_FRONT] = veh.body.mass * z[Output.AX]
        return EkfState(x=x, P=self._p0.copy(), active=False, age=0.0)

    def _no_update(self, reason: Reason, valid: bool = False) -> StepInfo:
        return StepInfo(innovation=np.zeros(N_OUTPUTS), innovation_cov=self._r.copy(), nis=0.0,
                        valid=valid, reason=reason, substeps=0)

    def _filled(self, state: EkfState, z: Array, avail: BoolArray) -> Array:
        """z with masked entries replaced by the prior's r, Vx, Fx_front/m (ay: 0).

        Only parking and restarts read these values; the update never does.
        """
        if avail.all():
            return z
        prior = np.array([state.x[State.YAW_RATE], state.x[State.VX],
                          state.x[State.FX_FRONT] / self._model.mass, 0.0])
        return np.where(avail, z, prior)

    def start(self, u: Array, z: Array, available: BoolArray) -> tuple[EkfState, Reason, bool]:
        """State, reason and validity of the first sample of a run.

        Running from the sample if its Vx is available and >= ``min_speed`` (settling),
        parked otherwise (reason LOW_SPEED, or GAP when nothing is available).
        """
        if available[Output.VX]:
            state = self.initial_state(u, z)
        else:
            state = self._parked(u, z)
        if not available.any():
            reason = Reason.GAP
        else:
            reason = Reason.SETTLING if state.active else Reason.LOW_SPEED
        valid = state.active and SETTLE_TIME <= 0.0 and bool(available.any())
        return state, reason, valid

    def step(self, state: EkfState, u: Array, z: Array, dt: float,
             available: Any = None) -> tuple[EkfState, StepInfo]:
        """:meth:`PaperEKF.step` in numpy: the same arguments and results."""
        cfg = self._config
        avail = _ALL if available is None else np.asarray(available, dtype=bool)
        if avail.shape != (N_OUTPUTS,):
            raise SideslipError(f"available must have shape ({N_OUTPUTS},), got {avail.shape}")
        any_avail = bool(avail.any())
        z = self._filled(state, np.asarray(z, dtype=float), avail)
        vx_meas = z[Output.VX]
        if state.active:
            if not vx_meas >= cfg.min_speed:
                return self._parked(u, z), self._no_update(
                    Reason.LOW_SPEED if any_avail else Reason.GAP)
        else:
            if avail[Output.VX] and vx_meas >= cfg.min_speed + SPEED_HYSTERESIS:
                return self.initial_state(u, z), self._no_update(Reason.SETTLING)
            return self._parked(u, z), self._no_update(
                Reason.LOW_SPEED if any_avail else Reason.GAP)
        n = self.substeps(dt)
        model = self._model
        x_pred, a = transition(state.x, u, dt, model, n)
        q = process_noise(self._q_const, self._q_load if any_avail else self._q_load_gap,
                          u[FZ], dt)
        p_pred = kalman.predict_covariance(state.P, a, q)
        y_pred, h = measurement(x_pred, u, model)
        nu = np.where(avail, z - y_pred, 0.0)
        s_full = kalman.innovation_covariance(p_pred, h, self._r)
        reacquiring = state.reacquire > 0.0 and any_avail
        if cfg.gate_sigma > 0.0 and not reacquiring:
            rejected = avail & (np.abs(nu) > cfg.gate_sigma * np.sqrt(np.diag(s_full)))
        else:
            rejected = np.zeros(N_OUTPUTS, dtype=bool)
        used = avail & ~rejected
        innovation = np.where(used, nu, 0.0)
        s_out = np.where(np.outer(used, used), s_full, self._r)
        outlier_time = tuple(t + dt if rej else (0.0 if use else t)
                             for t, rej, use in zip(state.outlier_time, rejected, used,
                                                    strict=True))
        if max(outlier_time) > MAX_OUTLIER_TIME:
            return self.initial_state(u, z), self._no_update(Reason.RESET)
        if used.any():
            try:
                if used.all():
                    x, p, _, nis = kalman.update(x_pred, p_pred, innovation, h, self._r)
                else:
                    x, p, _, nis = kalman.update(x_pred, p_pred, innovation[used], h[used],
                                                 self._r[np.ix_(used, used)])
            except np.linalg.LinAlgError:
                return self.initial_state(u, z), self._no_update(Reason.RESET)
            blind = 0.0
        else:
            x, p, nis = x_pred, p_pred, 0.0
            blind = state.blind + dt
            if blind > cfg.max_blind_time:
                lost = self._parked(u, z)
                return lost, self._no_update(Reason.GAP if not any_avail else Reason.OUTLIER)
        if (not math.isfinite(nis) or not np.all(np.isfinite(x)) or not np.all(np.isfinite(p))
                or not x[State.VX] > 0.0):
            return self.initial_state(u, z), self._no_update(Reason.RESET)
        age = state.age + dt
        if not any_avail:
            reacquire = min(state.reacquire + dt, SETTLE_TIME)
        else:
            reacquire = state.reacquire - dt if state.reacquire - dt > 1e-9 else 0.0
        settled = age >= SETTLE_TIME and not reacquiring
        reason = sample_reason(any_avail, settled, bool(rejected.any()), bool(avail.all()))
        valid = settled and any_avail
        info = StepInfo(innovation=innovation, innovation_cov=s_out, nis=nis, valid=valid,
                        reason=reason, substeps=n, used=used, rejected=rejected)
        return EkfState(x=x, P=p, active=True, age=age, blind=blind, reacquire=reacquire,
                        outlier_time=outlier_time), info  # type: ignore[arg-type]

    def run(self, recording: Recording) -> Estimates:
        """Filter a whole recording through :meth:`step` (the inputs of
        :meth:`PaperEKF.filter_inputs`, the outputs of :func:`.filter_io.ekf_estimates`)."""
        source = vx_source(recording)
        if source != self._ekf.vx_source:
            return NaiveEKF(self._vehicle, self._noise, self._config,
                            vx_source=source).run(recording)
        t, u_all, u_point, z_all, avail = self._ekf.filter_inputs(recording)
        full = t.size <= self._config.full_covariance_max_samples
        out = EkfOutputs.empty(t.size, full)
        self.run_arrays(t, u_all, z_all, avail, out)
        return ekf_estimates(t, u_point, out, self._vehicle, self._noise,
                             ekf_metadata(self._vehicle, self._noise, self._config, source,
                                          "numpy"))

    def run_arrays(self, t: Array, u_all: Array, z_all: Array, avail: BoolArray,
                   out: EkfOutputs, state: EkfState | None = None,
                   t_prev: float | None = None) -> EkfState:
        """The reference loop: :meth:`step` per sample, results into ``out``; returns the state
        after the last sample. With ``state`` (the filter at time ``t_prev``, after an earlier
        piece) the first sample is an ordinary step from it."""
        n = t.size
        full = out.covariance.shape[0] == n
        step = self.step
        if state is None or t_prev is None:
            state, reason0, valid0 = self.start(u_all[0], z_all[0], avail[0])
            _store(out, 0, state, None, full, self._r)
            out.reason[0] = reason0
            out.valid[0] = valid0
        else:
            state, info = step(state, u_all[0], z_all[0], float(t[0] - t_prev), avail[0])
            _store(out, 0, state, info, full, self._r)
        dts = np.diff(t)
        for k in range(1, n):
            state, info = step(state, u_all[k], z_all[k], float(dts[k - 1]), avail[k])
            _store(out, k, state, info, full, self._r)
        return state


def _store(out: EkfOutputs, k: int, state: EkfState, info: StepInfo | None, full: bool,
           r: Array) -> None:
    p = state.P
    out.x[k] = state.x
    out.std[k] = np.sqrt(np.maximum(np.diag(p), 0.0))
    for c, (i, j) in enumerate(CROSS_PAIRS):
        out.cross[k, c] = p[i, j]
    out.active[k] = state.active
    if full:
        out.covariance[k] = p
        out.innovation_cov[k] = r if info is None else info.innovation_cov
    if info is not None:
        out.innovation[k] = info.innovation
        out.nis[k] = info.nis
        out.valid[k] = info.valid
        out.reason[k] = info.reason
        out.used[k] = info.used
        out.rejected[k] = info.rejected


def continuous_derivative(x: Array, u: Array, model: PaperModel) -> Array:
    """dx/dt of the continuous model, written with the :mod:`sideslip.physics` functions.

    The reference the discrete transition is tested against (it converges to the exact flow of
    this as the sub-step shrinks).
    """
    vehicle = model.vehicle
    body = vehicle.body
    r, vx, vy = x[_R], x[_VX], x[_VY]
    steer = float(u[Input.STEER])
    alpha = slip_angles(vx, vy, r, steer, body.cg_to_front_axle, body.cg_to_rear_axle,
                        body.track_width, model.speed_guard)
    fss, _, _ = dugoff_lateral(alpha, u[FZ], model.cornering_stiffness, model.friction)
    fx = np.array([x[_FX] / 2, x[_FX] / 2, 0.0, 0.0])
    fxb, fyb, mz = body_forces(fx, x[FY], steer, vehicle)
    dx = np.zeros(N_STATES)
    dx[_R] = mz / body.yaw_inertia
    dx[_VX] = vy * r + fxb / body.mass
    dx[_VY] = -vx * r + fyb / body.mass
    dx[FY] = relaxation_derivative(x[FY], fss, vx, model.relaxation_length)
    return dx
