"""The unscented Rauch-Tung-Striebel smoother over the sigma-point filter (``method="ukf"``), in
chunks of bounded memory.

The forward pass is the causal filter's compiled loop (:mod:`.ukf_sample`), unchanged but for
what it stores: per sample, besides the filtered x_k|k and P_k|k, the prediction into it
x_k|k-1, P_k|k-1 (Q included) and the cross covariance of its sigma points
C_k = sum_i Wc_i (Y_i - x_k|k-1)(X_i - x_k-1|k-1)^T (:func:`.sigma_points.cross_covariance`),
and whether it was predicted from the sample before at all (``linked``). The backward pass is
the generic one (:func:`.rts.backward_pass` over :func:`.rts.stored_transition`): with G_k =
C_k+1^T P_k+1|k^-1 it is the unscented RTS smoother of Sarkka (2008), Sarkka (2013, Alg. 9.3),
which for a linear model is the RTS smoother exactly (the unscented transform of a linear map is
exact). Stored, not recomputed as the EKF's: the filter's Q depends on its excitation gates and
the predict on its sub-steps and guards, and storing makes the smoother use exactly the
prediction the filter made; the cost is 2 n^2 + n floats per sample of a chunk (1.1 kB for the
paper's 8 states), for ``rows + lag`` samples at a time, never the log.

Segments: a sample the filter did not predict from the one before (a start, a restart after
parking, a reset, a long gap's restart) starts a segment; each segment is smoothed on its own
and parked samples stay the filter's. Chunks: :func:`.rts.chunked`, the EKF smoother's driver.
Reasons, validity, NIS and innovations are the filter's; beta_std is the smoothed P's (the
``ukf`` method reports the propagated P, no consider terms).

References
----------
S. Sarkka, "Unscented Rauch-Tung-Striebel smoother", IEEE Transactions on Automatic Control
53(3), 845-849, 2008.
S. Sarkka, *Bayesian Filtering and Smoothing*, Cambridge University Press, 2013, Alg. 9.3.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.driver import backend
from sideslip.estimators.robust_config import RobustConfig
from sideslip.estimators.robust_filter import RobustFilter
from sideslip.estimators.rts import (
    SMOOTHER_LAG,
    RtsWork,
    StoredTransitions,
    chunked,
    rts_stored,
    sample_rows,
)
from sideslip.estimators.ukf_carry import FilterRun, UkfOutputs
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: ``metadata["smoother"]`` of these estimates.
NAME = "unscented-rts"


def smooth_outputs(out: UkfOutputs) -> tuple[Array, Array, int]:
    """x_k|N (n, nx) and P_k|N (n, nx, nx) of a stretch of the filter's outputs (``out``
    with the transitions stored: :meth:`.RobustFilter.output_pass`), and the count of steps
    left as filtered because P_k+1|k was not positive definite."""
    n, nx = out.x.shape
    if out.xp.shape[0] != n:
        raise ValueError("the outputs hold no transitions (output_pass(transitions=True))")
    xs, ps = np.empty_like(out.x), np.empty_like(out.p)
    if n == 0:
        return xs, ps, 0
    start = ~out.linked
    start[0] = True
    failed = rts_stored(n, start, out.x, out.p, StoredTransitions(out.xp, out.pp, out.ct),
                        RtsWork.empty(nx), xs, ps)
    return xs, ps, int(failed)


def ukf_smoothed_pieces(flt: RobustFilter, recording: Recording, *, rows: int = 2_048,
                        lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The smoothed estimates of ``recording`` by the sigma-point filter ``flt``, ``rows``
    samples at a time (module docstring); ``rows`` >= the log's length: one backward pass
    over the whole log.

    Parameters
    ----------
    flt : RobustFilter
        A single filter (no bank: :meth:`.RobustFilter.bank` is None); its Vx source and pose
        block follow the recording (:meth:`.RobustFilter.for_recording`).
    recording : Recording
        As for :meth:`.RobustFilter.run`.
    rows : int
        Samples per chunk and piece, >= 1.
    lag : int
        Samples each chunk's backward pass starts past its end, >= 0.

    Raises
    ------
    SideslipError
        ``flt`` is a bank.
    """
    flt = flt.for_recording(recording)
    if flt.bank() is not None:
        raise SideslipError(f"the unscented RTS smoother runs one filter, not the bank of "
                            f"method '{flt.config.method}'")
    inputs = flt.loop_inputs(recording)
    forward = flt.output_pass(flt.log_rate(inputs), transitions=True)
    report = flt.reporter()
    extra = {"backend": backend(), "smoother": NAME, "smoother_rows": rows,
             "smoother_lag": lag}

    def emit(held: UkfOutputs, span: slice, m: int) -> Estimates:
        xs, ps, _ = smooth_outputs(held)
        chunk = slice(span.start, span.start + m)
        out = sample_rows(held, slice(0, m))._replace(x=xs[:m], p=ps[:m])
        est = report(FilterRun.of(inputs.t[chunk], inputs.u_point[chunk], out,
                                  flt.vx_source))
        return Estimates(columns=est.columns, metadata={**est.metadata, **extra},
                         extras=est.extras)

    return chunked(inputs.t.size, rows, lag, lambda sl: forward(inputs.rows(sl)), emit)


def run_ukf_smoothed_pieces(recording: Recording, vehicle: VehicleParams | str,
                            noise: NoiseSpec | None = None, config: RobustConfig | None = None,
                            *, rows: int = 2_048,
                            lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The plain UKF (``method="ukf"``, :func:`.robust_filter.run_ukf`), smoothed, ``rows``
    samples at a time (:func:`ukf_smoothed_pieces`): the ``smoothed`` run of
    :data:`sideslip.methods.REGISTRY`'s ``ukf``."""
    cfg = RobustConfig.ukf() if config is None else config
    return ukf_smoothed_pieces(RobustFilter(vehicle, noise or NoiseSpec(), cfg, with_pose=False),
                               recording, rows=rows, lag=lag)
