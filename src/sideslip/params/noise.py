"""Sensor specification of the simulator: noise, biases, rates, IMU position, channel set (and
the source of the filter's R matrix)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sideslip.params._checks import check_positive


@dataclass(frozen=True, slots=True, kw_only=True)
class NoiseSpec:
    """Standard deviations, biases, rates, IMU position and channel set of the simulated sensors.

    The defaults of the three sensors the paper names are the paper's (Sec. 3.1): accelerometer
    N(0, 1 m/s^2), gyroscope N(0, 1 deg/s), steering encoder N(0, 0.1 deg). The others are not in
    the paper and are set to typical automotive-grade values, stated per field.

    Parameters
    ----------
    accel_std : float
        White noise on ax and ay [m/s^2] (paper: 1).
    gyro_std : float
        White noise on the yaw rate [rad/s] (paper: 1 deg/s).
    steer_std : float
        White noise on the road-wheel steer angle [rad] (paper: 0.1 deg).
    wheel_speed_std : float
        White noise on each wheel's angular speed [rad/s]; 0.05 rad/s is 1.6 cm/s at R_w = 0.32 m,
        typical of ABS encoders after the ECU's filtering.
    wheel_ticks_per_rev : int
        Encoder teeth per revolution for tick quantisation of the wheel speeds over one sample;
        0 disables quantisation (default). ABS tone rings have 48-100 teeth.
    position_std : float
        White noise on the local east/north position [m] (0.02 m: RTK-grade GNSS).
    heading_std : float
        White noise on the heading and on the yaw of the orientation quaternion [rad]
        (0.1 deg: dual-antenna GNSS or a good INS).
    gnss_rate : float
        Rate of new position/heading fixes [Hz]; 0 means one fix per recorded sample (the paper's
        simulator publishes the pose at the full rate). Between fixes the last fix is held and the
        ``gnss_fresh`` channel is 0.
    accel_bias_x, accel_bias_y : float
        Constant accelerometer biases [m/s^2] (default 0).
    gyro_bias : float
        Constant yaw-rate bias [rad/s] (default 0).
    steer_bias : float
        Constant steer-angle bias [rad] (default 0).
    gravity_in_accel : bool
        If True the body-fixed accelerometer also sees the gravity component of body roll and
        pitch (g sin(phi) on y, -g sin(theta) on x), as a real strapdown IMU does; False gives the
        ideal planar accelerometer (default, as in the paper's simulation).
    imu_position_x, imu_position_y, imu_position_z : float
        Position of the accelerometers relative to the CG in body axes (x forward, y left,
        z up) [m] (default 0: at the CG). Away from the CG they read the rigid-body acceleration
        of that point, a_CG + omega' x rho + omega x (omega x rho), omega = (roll rate, pitch
        rate, yaw rate).
    wheel_speed_relative_std : float
        White noise on each wheel speed proportional to its value [-] (e.g. 0.005 for 0.5 %),
        beside ``wheel_speed_std``: the reading's standard deviation is
        sqrt(wheel_speed_std^2 + (wheel_speed_relative_std omega)^2) (default 0).
    front_wheel_speeds : bool
        False leaves out the front wheel-speed channels (``omega_fl``, ``omega_fr``), as on a
        car that reports only the rear (non-driven) wheels (default True).
    speed_std : float
        White noise on a direct speed channel ``vx`` [m/s] (a vehicle-speed signal on the bus,
        an optical sensor, an INS), the filters' R for it when a log has no wheel speeds; 0.05
        m/s, the order of a bus speed signal's resolution. The simulator records wheel speeds,
        not ``vx``: it does not use this field.
    """

    accel_std: float = 1.0
    gyro_std: float = math.radians(1.0)
    steer_std: float = math.radians(0.1)
    wheel_speed_std: float = 0.05
    wheel_ticks_per_rev: int = 0
    position_std: float = 0.02
    heading_std: float = math.radians(0.1)
    gnss_rate: float = 0.0
    accel_bias_x: float = 0.0
    accel_bias_y: float = 0.0
    gyro_bias: float = 0.0
    steer_bias: float = 0.0
    gravity_in_accel: bool = False
    imu_position_x: float = 0.0
    imu_position_y: float = 0.0
    imu_position_z: float = 0.0
    wheel_speed_relative_std: float = 0.0
    front_wheel_speeds: bool = True
    speed_std: float = 0.05

    def __post_init__(self) -> None:
        for name in ("accel_std", "gyro_std", "steer_std", "wheel_speed_std", "position_std",
                     "heading_std", "gnss_rate", "wheel_speed_relative_std", "speed_std"):
            check_positive("noise", name, getattr(self, name), allow_zero=True)
        for name in ("accel_bias_x", "accel_bias_y", "gyro_bias", "steer_bias",
                     "imu_position_x", "imu_position_y", "imu_position_z"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value)):
                raise ValueError(f"noise.{name} must be a finite number, got {value!r}")
        ticks = self.wheel_ticks_per_rev
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 0:
            raise ValueError(f"noise.wheel_ticks_per_rev must be an integer >= 0, got {ticks!r}")
        for name in ("gravity_in_accel", "front_wheel_speeds"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"noise.{name} must be True or False, "
                                 f"got {getattr(self, name)!r}")

    @classmethod
    def noiseless(cls) -> NoiseSpec:
        """All noise, biases and quantisation off: the sensors read the truth."""
        return cls(accel_std=0.0, gyro_std=0.0, steer_std=0.0, wheel_speed_std=0.0,
                   position_std=0.0, heading_std=0.0)
