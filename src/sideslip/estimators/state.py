"""Named indices of the paper's state, input and output vectors (Eqs 16-18): ``x[State.VY]``,
``u[Input.FZ_RL]``, ``y[Output.AY]``, never bare integers.
"""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    """State vector x = [r, Vx, Vy, Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front] (paper Eq 16).

    Units: r [rad/s], Vx and Vy [m/s] (body axes at the CG), forces [N]. ``FX_FRONT`` is the
    total longitudinal force of the two front tires, in wheel axes, split equally between them.
    """

    YAW_RATE = 0
    VX = 1
    VY = 2
    FY_FL = 3
    FY_FR = 4
    FY_RL = 5
    FY_RR = 6
    FX_FRONT = 7


class Input(IntEnum):
    """Input vector u = [delta, Fz_fl, Fz_fr, Fz_rl, Fz_rr] (paper Eq 17).

    delta is the road-wheel steer angle [rad]; the loads [N] come from the measured ax, ay by
    Eq 1 (:func:`sideslip.physics.vertical_loads`).
    """

    STEER = 0
    FZ_FL = 1
    FZ_FR = 2
    FZ_RL = 3
    FZ_RR = 4


class Output(IntEnum):
    """Output vector y = [r, Vx, ax, ay] (paper Eq 18).

    r from the gyro [rad/s], Vx from the rear wheel speeds (Eq 5) or a ``vx`` channel [m/s],
    ax and ay from the accelerometer [m/s^2].
    """

    YAW_RATE = 0
    VX = 1
    AX = 2
    AY = 3


N_STATES = len(State)
N_INPUTS = len(Input)
N_OUTPUTS = len(Output)

#: Slice of the four lateral tire forces in the state (fl, fr, rl, rr: the physics wheel order).
FY = slice(int(State.FY_FL), int(State.FY_RR) + 1)
#: Slice of the body states r, Vx, Vy.
BODY = slice(int(State.YAW_RATE), int(State.VY) + 1)
#: Slice of the four loads in the input.
FZ = slice(int(Input.FZ_FL), int(Input.FZ_RR) + 1)
#: The off-diagonal covariance entries every filter reports per sample (beyond the diagonal):
#: P[Vx, Vy] for beta_std, P[Fy_fl, Fy_fr] and P[Fy_rl, Fy_rr] for the axle forces.
CROSS_PAIRS: tuple[tuple[int, int], ...] = (
    (int(State.VX), int(State.VY)),
    (int(State.FY_FL), int(State.FY_FR)),
    (int(State.FY_RL), int(State.FY_RR)),
)
#: Left and right wheel state of each axle (front, rear): ``P[:, FY_LEFT, FY_RIGHT]`` is the
#: covariance of the two forces of each axle.
FY_LEFT: tuple[int, int] = (int(State.FY_FL), int(State.FY_RL))
FY_RIGHT: tuple[int, int] = (int(State.FY_FR), int(State.FY_RR))
