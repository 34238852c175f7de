"""The numpy reference of the robust (sigma-point) filter: one :meth:`NaiveRobust.step` per
sample, written with numpy arrays and the package's vectorised model (:mod:`.robust_model`,
:mod:`.ukf`, :mod:`.kalman`), for the tests to check the compiled kernels against
(tests/test_ukf_kernels.py) and for bench/throughput.py's reference figure.

It is built from a :class:`RobustFilter`'s public settings and computes its own R, P_0, Q and
the pose noise from the public functions of :mod:`.tuning`/:mod:`.ekf_params` and :mod:`.gnss`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

import naive_kalman as kalman
from naive_robust_model import scales, steady_forces, transition_batch, yaw_inertia_scales
from naive_ukf import sigma_points, unscented_moments
from sideslip.errors import SideslipError
from sideslip.estimators.adaptive import (
    FRICTION_PRIOR_STD,
    FRICTION_RATE,
    STIFFNESS_PRIOR_STD,
    STIFFNESS_RATE,
    YAW_INERTIA_PRIOR_STD,
    YAW_INERTIA_RATE,
    AdaptationConfig,
    Excitation,
    excitation,
)
from sideslip.estimators.ekf_params import (
    MAX_OUTLIER_TIME,
    MAX_SUBSTEP,
    SETTLE_TIME,
    SPEED_HYSTERESIS,
    SUBSTEP_STABILITY,
    noise_matrices,
)
from sideslip.estimators.filter_policy import sample_reason
from sideslip.estimators.gnss import PoseTrack, pose_innovation, pose_noise
from sideslip.estimators.kinematic import wrap_angle
from sideslip.estimators.model_bank import LN_2PI
from sideslip.estimators.paper_model import force_matrix
from sideslip.estimators.robust_config import (
    INFLATION_MAX,
    INIT_HEADING_STD,
    INIT_POSITION_STD,
    NIS_QUANTILE,
    STALE_FIX_AGE,
    RobustReason,
)
from sideslip.estimators.robust_filter import RobustFilter
from sideslip.estimators.robust_model import Layout, substep_count, vehicle_measurement_matrix
from sideslip.estimators.robust_params import chi2_quantile
from sideslip.estimators.robust_state import PoseGate, PoseSample, RobustState, RobustStepInfo
from sideslip.estimators.state import FY, FZ, N_OUTPUTS, N_STATES, Input, Output, State
from sideslip.estimators.tuning import process_noise
from sideslip.estimators.ukf_carry import UkfOutputs
from sideslip.physics.loads import vertical_loads

Array = NDArray[np.float64]

#: Every vehicle output measured.
_ALL_OUTPUTS = np.ones(N_OUTPUTS, dtype=bool)
_ALL_OUTPUTS.setflags(write=False)

#: Nothing excited (parked, settling, or no parameter block).
_STILL = Excitation(stiffness=False, friction=False, lateral_accel=0.0, utilisation=0.0)


class NaiveRobust:
    """The numpy reference of ``flt`` (a :class:`RobustFilter`, its settings and its NIS
    window at ``flt``'s rate)."""

    def __init__(self, flt: RobustFilter) -> None:
        self._vehicle = flt.vehicle
        self._config = cfg = flt.config
        self._model = flt.model
        self._layout = flt.layout
        self._adaptation = flt.adaptation
        self._weights = flt.weights
        self._window = flt.parameters().monitor.window
        self._r, self._p0, self._q_const, self._q_load = noise_matrices(
            flt.vehicle, flt.noise, cfg.base, flt.vx_source)
        self._noise = flt.noise
        self._pose_std = pose_noise(flt.noise, heading_floor=cfg.heading_floor,
                                    position_floor=cfg.position_floor)
        self._substeps: dict[float, int] = {}
        self._bounds: dict[int, float] = {}

    def process_cov(self, x: Array, u: Array, dt: float,
                    settled: bool = True) -> tuple[Array, Excitation]:
        """Q_k (n, n) at the prior state ``x`` and the excitation outcome.

        Nothing is excited while the filter is not ``settled`` (the sample ends within
        ``SETTLE_TIME`` of a (re)start): its state is then still the first measurements',
        whose yaw-rate noise times the speed can pass the lateral-acceleration gate."""
        lay, cfg = self._layout, self._config
        q = np.zeros(lay.n)
        q[:N_STATES] = np.diag(process_noise(self._q_const, self._q_load, u[FZ], dt))
        if lay.has_pose:
            q[lay.heading] = cfg.heading_noise**2 * dt
            q[lay.pos_x] = q[lay.pos_y] = cfg.position_noise**2 * dt
        exc = _STILL
        if lay.adaptive:
            mu = scales(self._model, x)[0]
            yaw_accel = 0.0
            if math.isfinite(self._adaptation.max_yaw_accel) or lay.log_yaw_inertia >= 0:
                g = force_matrix(float(u[Input.STEER]), self._model)  # type: ignore[arg-type]
                yaw_accel = float(g[2] @ x[int(State.FY_FL):int(State.FX_FRONT) + 1]
                                  / (self._model.yaw_inertia
                                     * yaw_inertia_scales(self._model, x[None, :])[0]))
            exc = excitation(x, u[FZ], mu, self._adaptation, yaw_accel)
            if not settled:
                exc = _STILL
            elif lay.log_yaw_inertia < 0 and exc.yaw_inertia:
                exc = dataclasses.replace(exc, yaw_inertia=False)
            q += parameter_noise(lay, exc, self._adaptation, dt)
        return np.diag(q) + self.input_cov(x, u, dt), exc

    def input_cov(self, x: Array, u: Array, dt: float) -> Array:
        """The inputs' noise in Q (n, n): sum over the steer angle, a_x and a_y of g g^T, g the
        central difference of the transition at ``x`` with that input at +- its noise std (the
        accelerations through the loads of Eq 1, recomputed by :func:`vertical_loads`); zero
        without ``config.input_noise``."""
        n = self._layout.n
        if not self._config.input_noise:
            return np.zeros((n, n))
        n_sub = self.substeps(dt)
        noise = self._noise
        steps = [np.array([noise.steer_std, 0.0, 0.0, 0.0, 0.0])]
        for ax, ay in ((noise.accel_std, 0.0), (0.0, noise.accel_std)):
            fz = vertical_loads(ax, ay, self._vehicle) - vertical_loads(0.0, 0.0, self._vehicle)
            steps.append(np.concatenate([[0.0], fz]))
        cov = np.zeros((n, n))
        for du in steps:
            if not du.any():
                continue
            col = 0.5 * (transition_batch(x, u + du, dt, self._model, n_sub)
                         - transition_batch(x, u - du, dt, self._model, n_sub))
            cov += np.outer(col, col)
        return cov

    def _base_p0(self) -> Array:
        p = np.zeros((self._layout.n, self._layout.n))
        p[:N_STATES, :N_STATES] = self._p0
        return p

    def initial_state(self, u: Array, z: Array, pose: PoseSample | None = None,
                      previous: RobustState | None = None) -> RobustState:
        """:meth:`.RobustFilter.initial_state` in numpy."""
        lay, cfg = self._layout, self._config
        x = np.zeros(lay.n)
        running = bool(z[Output.VX] >= cfg.base.min_speed)
        if running:
            body = self._vehicle.body
            r, vx = float(z[Output.YAW_RATE]), float(z[Output.VX])
            c_rear_axle = 2.0 * self._vehicle.tires.cornering_stiffness_rear
            x[State.YAW_RATE] = r
            x[State.VX] = vx
            x[State.VY] = r * (body.cg_to_rear_axle - body.mass * body.cg_to_front_axle * vx**2
                               / (self._vehicle.wheelbase * c_rear_axle))
            x[State.FX_FRONT] = body.mass * float(z[Output.AX])
        else:
            x = self._parked_x(x, u, z)
        p = self._base_p0()
        if lay.has_pose:
            if pose is not None:
                self._anchor_pose(x, p, z, pose, heading=True, position=True)
            else:
                idx = [lay.heading, lay.pos_x, lay.pos_y]
                if previous is not None:
                    x[idx] = previous.x[idx]
                extra = np.array([INIT_HEADING_STD, INIT_POSITION_STD, INIT_POSITION_STD])
                p[idx, idx] = self._pose_std**2 + extra**2
        if lay.adaptive:
            ps = lay.params
            if previous is not None:
                x[ps] = previous.x[ps]
                p[ps, ps] = previous.P[ps, ps]
            else:
                p[ps, ps] = np.diag(parameter_prior(lay, self._adaptation)[ps])
        if running:
            x[FY] = steady_forces(x, u, self._model)
        return RobustState(x=x, P=p, active=running, age=0.0,
                           window_nis=np.zeros(self._window), window_dof=np.zeros(self._window),
                           window_pos=0)

    def _anchor_pose(self, x: Array, p: Array, z: Array, pose: PoseSample, *, heading: bool,
                     position: bool) -> None:
        """Set the heading and/or the position states to the fix, in place, with the initial
        pose variance and no correlation with the other states: the pose block starts afresh
        on this fix (at a (re)start, and where the pose's reference jumped). A held fix is up
        to ``STALE_FIX_AGE`` old: the car has turned and moved on since, by r and Vx of ``z``
        times that age."""
        lay = self._layout
        age = STALE_FIX_AGE
        std = self._pose_std
        parts = []
        if heading:
            extra = INIT_HEADING_STD**2
            if not pose.heading:
                extra += (float(z[Output.YAW_RATE]) * age) ** 2
            parts.append((lay.heading, 0, std[0] ** 2 + extra))
        if position:
            extra = INIT_POSITION_STD**2
            if not pose.position:
                extra += (float(z[Output.VX]) * age) ** 2
            parts += [(lay.pos_x, 1, std[1] ** 2 + extra), (lay.pos_y, 2, std[2] ** 2 + extra)]
        for i, c, var in parts:
            x[i] = pose.z[c]
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = var

    def gate_pose(self, x_pred: Array, p_pred: Array, z: Array, pose: PoseSample,
                  memory: PoseGate, dt: float, gating: bool) -> tuple[bool, bool, PoseGate, bool]:
        """:func:`.robust_policy.pose_gate` in numpy: (use_heading, use_position, the gate's
        memory after this sample, rejected)."""
        lay, base = self._layout, self._config.base
        var = self._pose_std**2
        limit = base.gate_sigma**2
        times = list(memory.time)
        last = list(memory.innovation)
        parts = ((0, pose.heading, ((lay.heading, 0),)),
                 (1, pose.position, ((lay.pos_x, 1), (lay.pos_y, 2))))
        for c, fresh, coords in parts:
            if not fresh:
                times[c] = times[c] + dt if times[c] > 0.0 else 0.0
                continue
            beyond = step = False
            for i, k in coords:
                nu = float(pose.z[k] - x_pred[i])
                if k == 0:
                    nu = float(wrap_angle(np.asarray(nu)))
                bound = limit * (p_pred[i, i] + var[k])
                beyond = beyond or nu * nu > bound
                step = step or (nu - last[k]) ** 2 > bound  # False while last is NaN
                last[k] = nu
            if not (gating and limit > 0.0):
                times[c] = 0.0
            elif times[c] > 0.0:
                times[c] = times[c] + dt if beyond else 0.0
            else:
                times[c] = dt if beyond and step else 0.0
        rejected = [fresh and times[c] > 0.0 for c, fresh, _ in parts]
        jumped = [r and times[c] > MAX_OUTLIER_TIME for c, r in enumerate(rejected)]
        if jumped[0] or jumped[1]:
            self._anchor_pose(x_pred, p_pred, z, pose, heading=jumped[0], position=True)
            times[1] = 0.0
            last[1] = last[2] = 0.0
            if jumped[0]:
                times[0] = last[0] = 0.0
        use_h = pose.heading and not rejected[0]
        use_p = pose.position and not rejected[1] and not times[0] > 0.0 \
            and not (jumped[0] or jumped[1])
        suspended = pose.position and times[0] > 0.0
        return (use_h, use_p, PoseGate(time=(times[0], times[1]),
                                       innovation=(last[0], last[1], last[2])),
                rejected[0] or rejected[1] or suspended)

    def _no_update(self, reason: RobustReason, valid: bool = False) -> RobustStepInfo:
        return RobustStepInfo(innovation=np.zeros(N_OUTPUTS), innovation_cov=self._r.copy(),
                              pose_innovation=np.zeros(3), nis=0.0, dof=0, valid=valid,
                              reason=reason)

    def substeps(self, dt: float) -> int:
        """Sub-steps of the process model for a sample interval ``dt`` [s]."""
        n = self._substeps.get(dt)
        if n is None:
            n = substep_count(dt, self._model, MAX_SUBSTEP, SUBSTEP_STABILITY)
            if len(self._substeps) < 64:
                self._substeps[dt] = n
        return n

    def predict(self, state: RobustState, u: Array, dt: float,
                adapt: bool = True) -> tuple[Array, Array, Excitation]:
        """UKF time update: x^-, P^- and the excitation outcome (nothing excited unless
        ``adapt``: during a gap and its re-acquisition the held inputs are not the car's)."""
        n_sub = self.substeps(dt)
        pts = sigma_points(state.x, state.P, self._weights)
        moved = transition_batch(pts, u, dt, self._model, n_sub)
        x_pred, p_pred = unscented_moments(moved, self._weights)
        settled = state.age + dt >= SETTLE_TIME
        q, exc = self.process_cov(state.x, u, dt, settled and adapt)
        return x_pred, kalman.symmetrise(p_pred + q), exc

    def step(self, state: RobustState, u: Array, z: Array, dt: float,
             pose: PoseSample | None = None,
             available: Any = None) -> tuple[RobustState, RobustStepInfo]:
        """:meth:`.RobustFilter.step` in numpy: one sample, ``state`` not modified."""
        avail = _ALL_OUTPUTS if available is None else np.asarray(available, dtype=bool)
        if avail.shape != (N_OUTPUTS,):
            raise SideslipError(f"available must have shape ({N_OUTPUTS},), got {avail.shape}")
        cfg = self._config
        base = cfg.base
        lay = self._layout
        threshold = base.min_speed if state.active else base.min_speed + SPEED_HYSTERESIS
        if not z[Output.VX] >= threshold:
            parked = self.initial_state(u, z, pose, previous=state)
            parked = dataclasses.replace(parked, active=False)
            if parked.x[State.VX] >= base.min_speed:  # hovering between the two thresholds
                parked = dataclasses.replace(parked, x=self._parked_x(parked.x, u, z))
            return parked, self._no_update(RobustReason.LOW_SPEED)
        if not state.active:
            return (self.initial_state(u, z, pose, previous=state),
                    self._no_update(RobustReason.SETTLING))
        any_avail = bool(avail.any())
        try:
            x_pred, p_pred, exc = self.predict(state, u, dt,
                                               adapt=any_avail and not state.reacquire > 0.0)
        except (np.linalg.LinAlgError, FloatingPointError):
            return self.initial_state(u, z, pose, previous=state), \
                self._no_update(RobustReason.RESET)
        if any_avail and state.blind > base.max_blind_time:
            # the open-loop prediction of a long gap is not trusted: start again
            return self.initial_state(u, z, pose, previous=state), \
                self._no_update(RobustReason.SETTLING)
        h_full = vehicle_measurement_matrix(float(u[Input.STEER]), self._model)
        nu_raw = z - h_full @ x_pred
        # the innovation gate of the EKF (paper_ekf, "Innovation gate"), per output
        reacquiring = state.reacquire > 0.0 and any_avail
        if base.gate_sigma > 0.0 and not reacquiring:
            s_diag = np.einsum("ij,jk,ik->i", h_full, p_pred, h_full) + np.diag(self._r)
            beyond = avail & (np.abs(nu_raw) > base.gate_sigma * np.sqrt(s_diag))
        else:
            beyond = np.zeros(N_OUTPUTS, dtype=bool)
        outlier_time = tuple(t + dt if out else (0.0 if a else t)
                             for t, out, a in zip(state.outlier_time, beyond, avail,
                                                  strict=True))
        # beyond the gate for longer than a sensor glitch lasts, the model (which this filter
        # expects to be wrong), not the sensor, is off: the output is used again (the NIS
        # monitor inflates P), until one of its samples passes the gate
        rejected = beyond & (np.array(outlier_time) <= MAX_OUTLIER_TIME)
        used = avail & ~rejected
        nu_full = np.where(used, nu_raw, 0.0)
        h_veh, nu_veh = h_full[used], nu_full[used]
        r_veh = self._r[np.ix_(used, used)]
        m_veh = int(used.sum())
        use_h = use_p = pose_rejected = False
        pose_gate = state.pose_gate
        if pose is not None and lay.has_pose:
            use_h, use_p, pose_gate, pose_rejected = self.gate_pose(
                x_pred, p_pred, z, pose, pose_gate, dt, not reacquiring)
        rejected_any = bool(rejected.any()) or pose_rejected
        nu_pose = np.zeros(3)
        if pose is not None and (use_h or use_p):
            h_pose = pose_measurement(lay, use_h, use_p)
            nu_p = pose_innovation(float(pose.z[0]), float(pose.z[1]), float(pose.z[2]),
                                   x_pred, lay, use_h, use_p)
            std = self._pose_std[[0] * use_h + [1, 2] * use_p]
            h_all = np.vstack([h_veh, h_pose])
            nu_all = np.concatenate([nu_veh, nu_p])
            r_all = np.zeros((h_all.shape[0], h_all.shape[0]))
            r_all[:m_veh, :m_veh] = r_veh
            r_all[m_veh:, m_veh:] = np.diag(std**2)
            k = 0
            if use_h:
                nu_pose[0] = nu_p[0]
                k = 1
            if use_p:
                nu_pose[1:] = nu_p[k:k + 2]
        else:
            h_all, nu_all, r_all = h_veh, nu_veh, r_veh
        frozen: list[int] = []
        if lay.adaptive:
            if not exc.stiffness:
                frozen += [lay.log_stiffness_front, lay.log_stiffness_rear]
            if not exc.friction:
                frozen.append(lay.log_mu)
            if lay.log_yaw_inertia >= 0 and not exc.yaw_inertia:
                frozen.append(lay.log_yaw_inertia)
        try:
            if nu_all.size:
                x, p, s, nis = _update(x_pred, p_pred, nu_all, h_all, r_all, frozen)
            else:  # nothing measured: the prediction
                x, p, s, nis = x_pred.copy(), p_pred, np.zeros((0, 0)), 0.0
        except np.linalg.LinAlgError:
            return self.initial_state(u, z, pose, previous=state), \
                self._no_update(RobustReason.RESET)
        if (not math.isfinite(nis) or not np.all(np.isfinite(x)) or not np.all(np.isfinite(p))
                or not x[State.VX] > 0.0):
            return self.initial_state(u, z, pose, previous=state), \
                self._no_update(RobustReason.RESET)
        if lay.adaptive:
            # project the parameters onto the range the model can use (the model clips them
            # anyway; an unclipped state could run away on data no tire explains)
            lo, hi = self._model.parameter_bounds()
            x[lay.params] = np.clip(x[lay.params], lo, hi)
        dof = int(nu_all.size)
        age = state.age + dt
        blind = 0.0 if m_veh else state.blind + dt
        if any_avail:
            reacquire = state.reacquire - dt if state.reacquire - dt > 1e-9 else 0.0
        else:
            reacquire = min(state.reacquire + dt, SETTLE_TIME)
        settled = age >= SETTLE_TIME and not reacquiring
        valid = settled and any_avail
        reason = RobustReason(int(sample_reason(any_avail, settled, rejected_any,
                                                bool(avail.all()))))
        wn, wd, pos = state.window_nis, state.window_dof, state.window_pos
        if cfg.nis_monitor and dof > 0:
            wn, wd = wn.copy(), wd.copy()
            wn[pos] = nis
            wd[pos] = dof
            pos = (pos + 1) % wn.size
            filled = int(np.count_nonzero(wd))
            if filled >= max(1, wn.size // 2):
                total_dof = float(wd.sum())
                total_nis = float(wn.sum())
                bound = self._chi2_bound(int(total_dof))
                if total_nis > bound:
                    factor = min(total_nis / total_dof, INFLATION_MAX)
                    p = self._inflate(p, factor)
                    wn = np.zeros_like(wn)
                    wd = np.zeros_like(wd)
                    pos = 0
                    if valid:
                        reason = RobustReason.NIS_ALARM
        _, logdet = np.linalg.slogdet(s) if dof else (1.0, 0.0)
        loglik = -0.5 * (nis + float(logdet) + dof * LN_2PI)
        # the vehicle block of S, R where an output is not used (as the EKF reports it)
        s_veh = np.diag(np.diag(self._r))
        s_veh[np.ix_(used, used)] = s[:m_veh, :m_veh]
        info = RobustStepInfo(innovation=nu_full, innovation_cov=s_veh,
                              pose_innovation=nu_pose, nis=nis, dof=dof, valid=valid,
                              reason=reason, excited_stiffness=exc.stiffness,
                              excited_friction=exc.friction,
                              excited_yaw_inertia=exc.yaw_inertia,
                              loglik=loglik)
        return RobustState(x=x, P=p, active=True, age=age, window_nis=wn, window_dof=wd,
                           window_pos=pos, blind=blind, reacquire=reacquire,
                           outlier_time=outlier_time,  # type: ignore[arg-type]
                           pose_gate=pose_gate), info

    def _parked_x(self, x: Array, u: Array, z: Array) -> Array:
        veh = self._vehicle
        out = x.copy()
        out[:N_STATES] = 0.0
        out[State.YAW_RATE] = z[Output.YAW_RATE]
        out[State.VX] = z[Output.VX]
        out[State.VY] = (z[Output.VX] * veh.body.cg_to_rear_axle
                         * math.tan(float(u[Input.STEER])) / veh.wheelbase)
        out[State.FX_FRONT] = veh.body.mass * z[Output.AX]
        return out

    def _chi2_bound(self, dof: int) -> float:
        b = self._bounds.get(dof)
        if b is None:
            b = chi2_quantile(float(dof), NIS_QUANTILE)
            self._bounds[dof] = b
        return b

    def _inflate(self, p: Array, factor: float) -> Array:
        """Inflate the covariance of the body, force and parameter states by ``factor``."""
        lay = self._layout
        idx = np.r_[0:N_STATES, lay.params]
        scale = np.ones(lay.n)
        scale[idx] = math.sqrt(factor)
        return kalman.symmetrise(p * np.outer(scale, scale))

    def run(self, t: Array, u_all: Array, z_all: Array, track: PoseTrack | None,
            out: UkfOutputs, state: RobustState | None = None, t_prev: float | None = None,
            avail: NDArray[np.bool_] | None = None) -> RobustState:
        """The reference loop: :meth:`step` per sample, results into ``out``
        (:class:`UkfOutputs`); returns the state after the last sample. With ``state`` (the
        filter at time ``t_prev``, after an earlier piece) the first sample is an ordinary step
        from it. ``avail`` (n, 4): the outputs measured at each sample (all by default)."""
        xs, ps, innov, s_all, pose_innov = out.x, out.p, out.innov, out.s, out.pose_innov
        nis, dof, valid, reason, active = out.nis, out.dof, out.valid, out.reason, out.active
        exc, loglik = out.exc, out.loglik
        n = t.size

        def pose_at(k: int) -> PoseSample | None:
            if track is None:
                return None
            return PoseSample(z=np.array([track.heading[k], track.pos_x[k], track.pos_y[k]]),
                              heading=bool(track.heading_fresh[k]),
                              position=bool(track.position_fresh[k]))

        step = self.step
        if state is None or t_prev is None:
            state = self.initial_state(u_all[0], z_all[0], pose_at(0))
            xs[0], ps[0], s_all[0], active[0] = state.x, state.P, self._r, state.active
            reason[0] = RobustReason.SETTLING if state.active else RobustReason.LOW_SPEED
            valid[0] = state.active and SETTLE_TIME <= 0.0
            k0 = 1
        else:
            k0 = 0
        for k in range(k0, n):
            dt = float(t[k] - t[k - 1]) if k else float(t[0] - t_prev)  # type: ignore[operator]
            state, info = step(state, u_all[k], z_all[k], dt, pose_at(k),
                               None if avail is None else avail[k])
            xs[k] = state.x
            ps[k] = state.P
            innov[k] = info.innovation
            s_all[k] = info.innovation_cov
            pose_innov[k] = info.pose_innovation
            nis[k] = info.nis
            dof[k] = info.dof
            valid[k] = info.valid
            reason[k] = info.reason
            active[k] = state.active
            exc[k] = (info.excited_stiffness, info.excited_friction, info.excited_yaw_inertia)
            loglik[k] = info.loglik
        return state



def _update(x_pred: Array, p_pred: Array, nu: Array, h: Array, r: Array,
            frozen: list[int]) -> tuple[Array, Array, Array, float]:
    """Linear update with the gain rows of the ``frozen`` states set to zero (Schmidt).

    A frozen parameter neither moves nor loses variance; its correlation with the other states
    still shapes their gain. The Joseph form keeps P exact for this sub-optimal gain.
    """
    if not frozen:
        return kalman.update(x_pred, p_pred, nu, h, r)
    s = kalman.innovation_covariance(p_pred, h, r)
    rhs = np.empty((s.shape[0], p_pred.shape[0] + 1))
    rhs[:, :-1] = h @ p_pred
    rhs[:, -1] = nu
    sol = np.linalg.solve(s, rhs)
    k = np.asarray(sol[:, :-1].T, dtype=np.float64)
    k[frozen, :] = 0.0
    x = x_pred + k @ nu
    p = kalman.joseph_covariance(p_pred, k, h, r)
    return x, p, s, float(nu @ sol[:, -1])


def parameter_noise(layout: Layout, exc: Excitation, config: AdaptationConfig,
                    dt: float) -> Array:
    """Diagonal discrete process noise (n,) of the parameter block (0 elsewhere)."""
    q = np.zeros(layout.n)
    if not layout.adaptive:
        return q
    if exc.friction:
        q[layout.log_mu] = FRICTION_RATE**2 * dt
    if exc.stiffness:
        q[layout.log_stiffness_front] = STIFFNESS_RATE**2 * dt
        q[layout.log_stiffness_rear] = STIFFNESS_RATE**2 * dt
    if exc.yaw_inertia and layout.log_yaw_inertia >= 0:
        q[layout.log_yaw_inertia] = YAW_INERTIA_RATE**2 * dt
    return q


def parameter_prior(layout: Layout, config: AdaptationConfig) -> Array:
    """Diagonal initial variances (n,) of the parameter block (0 elsewhere)."""
    p = np.zeros(layout.n)
    if layout.adaptive:
        p[layout.log_mu] = FRICTION_PRIOR_STD**2
        p[layout.log_stiffness_front] = STIFFNESS_PRIOR_STD**2
        p[layout.log_stiffness_rear] = STIFFNESS_PRIOR_STD**2
    if layout.log_yaw_inertia >= 0:
        p[layout.log_yaw_inertia] = YAW_INERTIA_PRIOR_STD**2
    return p


def pose_measurement(layout: Layout, use_heading: bool, use_position: bool) -> Array:
    """Rows of H (k, n) selecting psi and/or X, Y from the state (k = 0..3)."""
    rows = []
    if use_heading:
        rows.append(layout.heading)
    if use_position:
        rows += [layout.pos_x, layout.pos_y]
    h = np.zeros((len(rows), layout.n))
    h[np.arange(len(rows)), rows] = 1.0
    return h
