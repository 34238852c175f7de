"""Recordings the estimator tests share: a model-matched synthetic truth and no-slip kinematic
driving at low speed.

A helper module of the tests (not collected). :func:`synthetic_recording` integrates the
estimator's own continuous model (:func:`continuous_derivative`: Eq 2, Dugoff, Eq 10) with an
adaptive RK45 at rtol 1e-8, with a proportional speed controller for the front longitudinal force
and loads by Eq 1 from the true accelerations; sensors are sampled from it with seeded Gaussian
noise. It is independent of the EKF's discretisation (sub-steps, exponential force update,
Jacobians), which is what the tests exercise; the project's own simulator (``sideslip.sim``) is
the model-mismatched truth. Its own check: ``test_ekf_synthetic.py``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from naive_ekf import continuous_derivative
from sideslip.estimators.paper_model import PaperModel
from sideslip.estimators.state import FY, State
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.physics import body_forces, vertical_loads
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

PUNTO = load_vehicle("punto")


def sine_steer(t: np.ndarray, amplitude: float = math.radians(3.0),
               frequency: float = 0.5, start: float = 1.0) -> np.ndarray:
    """Sine steer after ``start`` seconds of straight driving [rad]."""
    return np.where(t > start, amplitude * np.sin(2 * np.pi * frequency * (t - start)), 0.0)


def synthetic_recording(*, vehicle: str = "punto", speed: float = 15.0, duration: float = 10.0,
                        rate: float = 100.0, steer=sine_steer, seed: int = 0,
                        noise: NoiseSpec | None = None) -> Recording:
    """Simulate the estimator's own continuous model and sample noisy sensors."""
    veh = load_vehicle(vehicle)
    model = PaperModel.from_vehicle(veh)
    noise = NoiseSpec() if noise is None else noise
    rng = np.random.default_rng(seed)
    m = veh.body.mass
    n = int(round(duration * rate)) + 1

    def rhs(x: np.ndarray, tt: float) -> np.ndarray:
        delta = float(steer(np.array(tt)))
        fx = np.array([x[State.FX_FRONT] / 2, x[State.FX_FRONT] / 2, 0.0, 0.0])
        fxb, fyb, _ = body_forces(fx, x[FY], delta, veh)
        fz = vertical_loads(fxb / m, fyb / m, veh)
        u = np.concatenate([[delta], fz])
        dx = continuous_derivative(x, u, model)
        # speed controller: Fx_front relaxes to m * 2 (v_set - Vx) with a 0.2 s lag
        dx[State.FX_FRONT] = (m * 2.0 * (speed - x[State.VX]) - x[State.FX_FRONT]) / 0.2
        return dx

    x0 = np.zeros(8)
    x0[State.VX] = speed
    t = np.arange(n) / rate
    sol = solve_ivp(lambda tt, x: rhs(x, tt), (0.0, t[-1]), x0, method="RK45", t_eval=t,
                    rtol=1e-8, atol=np.r_[1e-7, 1e-7, 1e-7, np.full(4, 1e-3), 1e-3],
                    max_step=0.02)
    truth = sol.y.T
    delta = steer(t)
    fx = np.zeros((n, 4))
    fx[:, 0] = fx[:, 1] = truth[:, State.FX_FRONT] / 2
    fxb, fyb, _ = body_forces(fx, truth[:, FY], delta, veh)
    ax, ay = fxb / m, fyb / m
    r, vx, vy = truth[:, State.YAW_RATE], truth[:, State.VX], truth[:, State.VY]
    half = veh.body.track_width / 2
    rw = veh.tires.wheel_radius
    omega = {"fl": (vx - half * r) / rw, "fr": (vx + half * r) / rw,
             "rl": (vx - half * r) / rw, "rr": (vx + half * r) / rw}

    def noisy(values: np.ndarray, std: float) -> np.ndarray:
        return values + rng.normal(0.0, std, values.shape) if std > 0 else values.copy()

    channels = {
        "steer": noisy(delta, noise.steer_std),
        "yaw_rate": noisy(r, noise.gyro_std),
        "ax": noisy(ax, noise.accel_std),
        "ay": noisy(ay, noise.accel_std),
        **{f"omega_{w}": noisy(omega[w], noise.wheel_speed_std) for w in WHEELS},
        "true_beta": np.arctan2(vy, vx), "true_vx": vx, "true_vy": vy, "true_yaw_rate": r,
        **{f"true_fy_{w}": truth[:, State.FY_FL + i] for i, w in enumerate(WHEELS)},
        **{f"true_fz_{w}": f for w, f in zip(WHEELS, vertical_loads(ax, ay, veh).T, strict=True)},
    }
    return Recording(t=t, channels=channels, metadata={"source": "test_ekf_synthetic"})


# --- low speed -------------------------------------------------------------------------------

def kinematic_recording(speed: np.ndarray, steer: np.ndarray, rate: float = 100.0,
                        seed: int = 0) -> Recording:
    """No-slip kinematic driving with the paper's sensor noise (for the low-speed cases)."""
    rng = np.random.default_rng(seed)
    noise = NoiseSpec()
    n = speed.size
    t = np.arange(n) / rate
    wheelbase = PUNTO.wheelbase
    r = speed * np.tan(steer) / wheelbase
    ax = np.gradient(speed, t)
    ay = speed * r
    half, rw = PUNTO.body.track_width / 2, PUNTO.tires.wheel_radius
    ch = {"steer": steer + rng.normal(0, noise.steer_std, n),
          "yaw_rate": r + rng.normal(0, noise.gyro_std, n),
          "ax": ax + rng.normal(0, noise.accel_std, n),
          "ay": ay + rng.normal(0, noise.accel_std, n)}
    for w, s in zip(WHEELS, (-1, 1, -1, 1), strict=True):
        ch[f"omega_{w}"] = (speed + s * half * r) / rw + rng.normal(0, noise.wheel_speed_std, n)
    ch["true_beta"] = np.arctan(PUNTO.body.cg_to_rear_axle * np.tan(steer) / wheelbase)
    return Recording(t=t, channels=ch)


def kinematic_recording_with_pose(speed: np.ndarray, steer: np.ndarray,
                                  rate: float = 100.0, seed: int = 0) -> Recording:
    """:func:`kinematic_recording`, plus pose channels with the paper's noise."""
    rec = kinematic_recording(speed, steer, rate, seed)
    rng = np.random.default_rng(seed + 1000)
    noise = NoiseSpec()
    n = speed.size
    r = speed * np.tan(steer) / PUNTO.wheelbase
    beta = rec["true_beta"]
    psi = np.cumsum(r) / rate
    px = np.cumsum(speed * np.cos(psi + beta)) / rate
    py = np.cumsum(speed * np.sin(psi + beta)) / rate
    return rec.with_channels({"pos_x": px + rng.normal(0, noise.position_std, n),
                              "pos_y": py + rng.normal(0, noise.position_std, n),
                              "heading": psi + rng.normal(0, noise.heading_std, n)})
