"""Estimators: the filters' compiled kernels and the filters over them.

The paper's EKF (Sec. 2.4): :class:`PaperEKF` with :class:`EkfConfig`, the immutable
:class:`EkfState`, named indices :class:`State`, and the batch shortcuts :func:`run_ekf` and
:func:`run_ekf_pieces`. Which module holds which kernel: docs/estimator.md.
"""

from sideslip.estimators.paper_ekf import (
    EkfConfig,
    EkfState,
    PaperEKF,
    Reason,
    StepInfo,
    run_ekf,
    run_ekf_pieces,
)
from sideslip.estimators.state import Input, Output, State

__all__ = [
    "EkfConfig",
    "EkfState",
    "Input",
    "Output",
    "PaperEKF",
    "Reason",
    "State",
    "StepInfo",
    "run_ekf",
    "run_ekf_pieces",
]
