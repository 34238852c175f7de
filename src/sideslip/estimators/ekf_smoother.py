"""The paper's EKF smoothed: a fixed-interval Rauch-Tung-Striebel smoother (:mod:`.rts`) over
:class:`.paper_ekf.PaperEKF`, in chunks of bounded memory.

The forward pass is the causal filter, unchanged; it keeps per sample only the filtered x_k|k
and P_k|k. The backward pass recomputes each interval's prediction from them
(:func:`ekf_transition`): x_k+1|k and the exact Jacobian A_k of all sub-steps from
:func:`.ekf_transition.transition_jacobian`, P_k+1|k = A_k P_k|k A_k^T + Q dt with the Q of
the filter's own predict (:func:`.ekf_transition.add_process_noise`), at the same input,
interval, sub-steps and gap rate of Q. So the smoother stores no A or P_k+1|k.

Segments: a sample where the filter started, restarted (after parking or a reset) or parked
has no transition from the sample before (:func:`segment_starts`); each stretch between such
samples is smoothed on its own, and parked samples stay as the filter gives them. Samples
predicted without an update (a gap, every output rejected) are inside a segment and smoothed.

Chunks (:func:`.smoother_chunks.chunked`): the log is smoothed ``rows`` samples at a time; chunk
[a, b) is smoothed as part of [a, b + lag), whose last sample starts from the filtered state,
and the filter runs ``lag`` samples ahead of what it has handed out. Memory grows with
``rows + lag``, not with the log; the difference from one backward pass over the whole log
(``rows`` >= the log's length): docs/smoother.md, "Chunks". Reasons, validity, NIS and
innovations are the filter's.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel
from sideslip.estimates import Estimates
from sideslip.estimators.driver import Pass, backend
from sideslip.estimators.ekf_params import EkfConfig, EkfParams
from sideslip.estimators.ekf_sample import (
    EkfInputs,
    EkfMode,
    EkfOutputs,
    EkfWork,
    FilterState,
    ekf_loop,
)
from sideslip.estimators.ekf_transition import (
    TransitionWork,
    add_process_noise,
    substeps,
    transition_jacobian,
)
from sideslip.estimators.filter_io import ekf_estimates, ekf_metadata, vx_source
from sideslip.estimators.filter_policy import RESET
from sideslip.estimators.paper_ekf import PaperEKF
from sideslip.estimators.rts import RtsWork, backward_pass, jacobian_cross
from sideslip.estimators.smoother_chunks import SMOOTHER_LAG, chunked, sample_rows
from sideslip.estimators.state import CROSS_PAIRS, N_STATES
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

class EkfTransitions(NamedTuple):
    """What :func:`ekf_transition` reads, one row per sample: t (n,) [s], u over each interval
    (n, 5), the availability (n, 4); the filter's :class:`.ekf_params.EkfParams`; work arrays
    ``tr`` and ``a`` (8, 8)."""

    t: Array
    u: Array
    avail: BoolArray
    prm: EkfParams
    tr: TransitionWork
    a: Array


def ekf_transitions(t: Array, u: Array, avail: BoolArray, prm: EkfParams) -> EkfTransitions:
    """:class:`EkfTransitions` of a stretch of filter inputs (C-contiguous copies)."""
    return EkfTransitions(np.ascontiguousarray(t, dtype=np.float64),
                          np.ascontiguousarray(u, dtype=np.float64),
                          np.ascontiguousarray(avail, dtype=np.bool_), prm,
                          TransitionWork.empty(), np.zeros((N_STATES, N_STATES)))


@inline_kernel
def ekf_transition(k: int, xf: Array, pf: Array, model: EkfTransitions, wk: RtsWork) -> bool:
    """The EKF's prediction from sample k to k + 1, recomputed from x_k|k, P_k|k: x_k+1|k,
    P_k+1|k = A P_k|k A^T + Q dt and C = A P_k|k into ``wk`` (a transition kernel of
    :func:`.rts.backward_pass`), as the filter's predict made it (module docstring)."""
    prm = model.prm
    dt = model.t[k + 1] - model.t[k]
    u = model.u[k + 1]
    x = wk.xp
    for i in range(8):
        x[i] = xf[k, i]
    transition_jacobian(x, u, dt, substeps(dt, prm.max_substep), prm.model, model.a, model.tr)
    jacobian_cross(model.a, pf[k], wk.ct)
    for i in range(8):  # P_k+1|k = C A^T, upper triangle mirrored
        for j in range(i, 8):
            acc = 0.0
            for m in range(8):
                acc += wk.ct[i, m] * model.a[j, m]
            wk.pp[i, j] = acc
            wk.pp[j, i] = acc
    any_av = False
    for i in range(4):
        any_av = any_av or model.avail[k + 1, i]
    add_process_noise(wk.pp, u, dt, prm.q_load if any_av else prm.q_load_gap, prm.q_const)
    return True


#: The EKF's backward pass: ``ekf_rts(n, start, xf, pf, transitions, wk, xs, ps) -> failed``
#: (:func:`.rts.backward_pass`).
ekf_rts = backward_pass(ekf_transition)


def segment_starts(active: BoolArray, reason: NDArray[np.integer]) -> BoolArray:
    """Samples with no transition from the sample before: the first, every parked one, the
    one after a parked one (a restart) and every RESET (the filter re-initialised)."""
    start = ~np.asarray(active, dtype=bool)
    start[1:] |= ~active[:-1]
    start |= np.asarray(reason) == RESET
    if start.size:
        start[0] = True
    return start


def smooth_outputs(out: EkfOutputs, prm: EkfParams, t: Array, u: Array,
                   avail: BoolArray) -> tuple[Array, Array, int]:
    """x_k|N (n, 8) and P_k|N (n, 8, 8) of a stretch of the filter's outputs (``out`` with the
    covariance stored) and its inputs t, u over each interval, availability; and the count of
    steps left as filtered because P_k+1|k was not positive definite."""
    n = out.x.shape[0]
    xs, ps = np.empty_like(out.x), np.empty_like(out.covariance)
    if n == 0:
        return xs, ps, 0
    failed = ekf_rts(n, segment_starts(out.active, out.reason), out.x, out.covariance,
                     ekf_transitions(t, u, avail, prm), RtsWork.empty(N_STATES), xs, ps)
    return xs, ps, int(failed)


def filter_pass(prm: EkfParams) -> Pass:
    """The causal filter's run (:class:`.driver.Pass`) with the covariance of every sample
    stored: what the backward pass reads."""
    return Pass(ekf_loop, EkfMode.before_start(), FilterState.zeros(), prm, EkfWork.empty(),
                lambda m: EkfOutputs.empty(m, True))


def smoothed(out: EkfOutputs, xs: Array, ps: Array, covariance: bool) -> EkfOutputs:
    """``out`` with the smoothed means, standard deviations and cross covariances (and the
    covariance extras when ``covariance``, else none)."""
    i, j = (tuple(c[k] for c in CROSS_PAIRS) for k in (0, 1))
    keep = slice(None) if covariance else slice(0, 0)
    return out._replace(x=xs, std=np.sqrt(np.maximum(np.einsum("nii->ni", ps), 0.0)),
                        cross=ps[:, i, j], covariance=ps[keep],
                        innovation_cov=out.innovation_cov[keep])


def ekf_smoothed_pieces(ekf: PaperEKF, recording: Recording, *, rows: int = 8_192,
                        lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The smoothed estimates of ``recording`` by ``ekf``, ``rows`` samples at a time (module
    docstring); ``rows`` >= the log's length: one backward pass over the whole log.

    Parameters
    ----------
    ekf : PaperEKF
        The filter (its Vx source is the recording's, :func:`.filter_io.vx_source`).
    recording : Recording
        As for :meth:`.paper_ekf.PaperEKF.run`.
    rows : int
        Samples per chunk and piece, >= 1.
    lag : int
        Samples each chunk's backward pass starts past its end, >= 0.
    """
    source = vx_source(recording)
    if source != ekf.vx_source:
        ekf = PaperEKF(ekf.vehicle, ekf.noise, ekf.config, vx_source=source)
    recording.require(("steer", "yaw_rate", "ax", "ay"))
    t, u_all, u_point, z_all, avail = ekf.filter_inputs(recording)
    n, prm = t.size, ekf.params
    covariance = n <= rows and n <= ekf.config.full_covariance_max_samples
    forward = filter_pass(prm)
    metadata = {**ekf_metadata(ekf.vehicle, ekf.noise, ekf.config, ekf.vx_source, backend()),
                "smoother": "rts", "smoother_rows": rows, "smoother_lag": lag}

    def run(sl: slice) -> EkfOutputs:
        return forward(EkfInputs._make(np.ascontiguousarray(v[sl]) for v in
                                       (t, u_all, z_all, avail)))

    def emit(held: EkfOutputs, span: slice, m: int) -> Estimates:
        xs, ps, _ = smooth_outputs(held, prm, t[span], u_all[span], avail[span])
        chunk = slice(span.start, span.start + m)
        return ekf_estimates(t[chunk], u_point[chunk],
                             smoothed(sample_rows(held, slice(0, m)), xs[:m], ps[:m], covariance),
                             ekf.vehicle, ekf.noise, metadata)

    return chunked(n, rows, lag, run, emit)


def run_ekf_smoothed_pieces(recording: Recording, vehicle: VehicleParams | str,
                            noise: NoiseSpec | None = None, config: EkfConfig | None = None, *,
                            rows: int = 8_192, lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The paper's EKF, smoothed, ``rows`` samples at a time (:func:`ekf_smoothed_pieces`):
    the ``smoothed`` run of :data:`sideslip.methods.REGISTRY`'s ``ekf``."""
    return ekf_smoothed_pieces(PaperEKF(vehicle, noise or NoiseSpec(), config), recording,
                               rows=rows, lag=lag)
