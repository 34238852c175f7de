"""The unscented Rauch-Tung-Striebel smoother over the sigma-point filters (``method="ukf"`` and
the ``robust`` bank), in chunks of bounded memory.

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
parking, a reset, a long gap's restart) starts a segment, and so does one whose update did not
contract the covariance (:func:`bayes_updates`: the NIS monitor's inflation is no Bayes step
to run back through); each segment is smoothed on its own and parked samples stay the
filter's. Chunks: :func:`.smoother_chunks.chunked`, the EKF smoother's driver. Reasons,
validity, NIS and innovations are the filter's; beta_std is computed from the smoothed P as
the filter's from its P (for ``ukf`` the propagated P alone; for ``robust`` with its budget's
consider terms, :mod:`.beta_budget`).

The bank (``robust``, :mod:`.robust_bank`, :func:`bank_smoothed_pieces`): each of its two
filters is smoothed on its own, as above: each is a whole filter of its own hypothesis (the file
adapted, the file as given), so its RTS smoother is the smoother given that hypothesis. They are
mixed as the causal bank mixes them (:func:`.robust_bank.mixture`, the law of total variance),
with the hypotheses' probabilities given the whole log: the fixed-interval smoother of the
bank's own two-state Markov switch over its filtered probabilities
(:func:`.model_bank.smoothed_mode_probabilities`, Kim 1994), whose longer memory has its own
lag (:data:`BANK_LAG`). The adaptive filter's update is not the Bayes one where the excitation
gate froze parameter rows (Schmidt): its parameter block is left as filtered and only the
vehicle and pose block, which the update does contract, is smoothed (:func:`smooth_outputs`).

References
----------
S. Sarkka, "Unscented Rauch-Tung-Striebel smoother", IEEE Transactions on Automatic Control
53(3), 845-849, 2008.
S. Sarkka, *Bayesian Filtering and Smoothing*, Cambridge University Press, 2013, Alg. 9.3.
C.-J. Kim, "Dynamic linear models with Markov-switching", Journal of Econometrics 60, 1-22,
1994.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.driver import backend
from sideslip.estimators.model_bank import smoothed_mode_probabilities
from sideslip.estimators.robust_bank import bank_weights, cpus, mixture
from sideslip.estimators.robust_config import RobustConfig
from sideslip.estimators.robust_filter import RobustFilter
from sideslip.estimators.robust_state import RobustInputs
from sideslip.estimators.rts import RtsWork, StoredTransitions, rts_stored
from sideslip.estimators.sigma_points import cholesky
from sideslip.estimators.smoother_chunks import SMOOTHER_LAG, check_lag, chunked, sample_rows
from sideslip.estimators.ukf_carry import FilterRun, UkfOutputs
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: ``metadata["smoother"]`` of these estimates.
NAME = "unscented-rts"
#: The bank's lag [samples]: the hypotheses' probabilities remember ~1 / SWITCH_RATE (33 s),
#: far longer than the states (:data:`.smoother_chunks.SMOOTHER_LAG`); 30 s at 100 Hz. The
#: difference from the whole-log smoother: docs/smoother.md, "The bank".
BANK_LAG = 3_000


#: Most negative eigenvalue of P_k|k-1 - P_k|k, normalised by the diagonal of P_k|k-1, that is
#: still a Bayes update (round-off is ~1e-12); below it the sample starts a segment.
NOT_BAYES = 1e-6


@njit
def bayes_updates(pp: Array, p: Array) -> NDArray[np.bool_]:
    """Whether each update contracted the covariance, P_k|k <= P_k|k-1 (``pp``, ``p`` (n, m, m)):
    D^-1/2 (P_k|k-1 - P_k|k) D^-1/2 + :data:`NOT_BAYES` I positive definite (Cholesky), D the
    diagonal of P_k|k-1. Not so where the NIS monitor inflated P."""
    n, m = pp.shape[0], pp.shape[1]
    out = np.empty(n, dtype=np.bool_)
    a, lo, d = np.empty((m, m)), np.empty((m, m)), np.empty(m)
    for k in range(n):
        for i in range(m):
            d[i] = math.sqrt(max(pp[k, i, i], 1e-300))
        for i in range(m):
            for j in range(m):
                a[i, j] = (pp[k, i, j] - p[k, i, j]) / (d[i] * d[j])
            a[i, i] += NOT_BAYES
        out[k] = cholesky(a, m, 0.0, lo)
    return out


@njit
def carried_cross(pf: Array, ps: Array, cross: Array) -> Array:
    """T C (n, m, r) for each sample, T = L_s L_f^-1 with L_f, L_s the lower Cholesky factors
    of ``pf`` and ``ps`` (n, m, m) and C = ``cross`` (n, m, r); a sample whose factor fails
    keeps C (:func:`smooth_outputs`)."""
    n, m, r = cross.shape
    out = cross.copy()
    lf, ls, y = np.empty((m, m)), np.empty((m, m)), np.empty((m, r))
    for k in range(n):
        if not (cholesky(pf[k], m, 0.0, lf) and cholesky(ps[k], m, 0.0, ls)):
            continue
        for c in range(r):  # Y = L_f^-1 C, forward substitution
            for i in range(m):
                acc = cross[k, i, c]
                for j in range(i):
                    acc -= lf[i, j] * y[j, c]
                y[i, c] = acc / lf[i, i]
        for i in range(m):  # L_s Y
            for c in range(r):
                acc = 0.0
                for j in range(i + 1):
                    acc += ls[i, j] * y[j, c]
                out[k, i, c] = acc
    return out


def smooth_outputs(out: UkfOutputs, states: int | None = None) -> tuple[Array, Array, int]:
    """x_k|N (n, nx) and P_k|N (n, nx, nx) of a stretch of the filter's outputs (``out``
    with the transitions stored: :meth:`.RobustFilter.output_pass`), and the count of steps
    left as filtered because P_k+1|k was not positive definite.

    ``states``: smooth the first ``states`` states only (the vehicle and pose block, None:
    all); the others (a parameter block) stay as filtered, and their covariance with the
    smoothed ones is the filtered one carried by T = L_N L_f^-1 (L the Cholesky factors of the
    smoothed and the filtered block), the cross covariance of the smoothed error modelled as
    T times the filtered: P_k|N stays positive semi-definite. A sample whose update did not
    contract the smoothed block (:func:`bayes_updates`) starts a segment: the backward pass
    never steps through it.
    """
    n, nx = out.x.shape
    if out.xp.shape[0] != n:
        raise ValueError("the outputs hold no transitions (output_pass(transitions=True))")
    m = nx if states is None else states
    xs, ps = out.x.copy(), out.p.copy()
    if n == 0:
        return xs, ps, 0
    blk = slice(0, m)
    own = np.ascontiguousarray
    pf = own(out.p[:, blk, blk])
    pp = own(out.pp[:, blk, blk])
    start = ~out.linked
    start[1:] |= ~bayes_updates(pp[1:], pf[1:])
    start[0] = True
    xb, pb = np.empty((n, m)), np.empty((n, m, m))
    failed = rts_stored(n, start, own(out.x[:, blk]), pf,
                        StoredTransitions(own(out.xp[:, blk]), pp, own(out.ct[:, blk, blk])),
                        RtsWork.empty(m), xb, pb)
    xs[:, blk], ps[:, blk, blk] = xb, pb
    if m < nx:
        cross = carried_cross(pf, pb, own(out.p[:, blk, m:]))
        ps[:, blk, m:] = cross
        ps[:, m:, blk] = np.transpose(cross, (0, 2, 1))
    return xs, ps, int(failed)


class BankRows(NamedTuple):
    """What the bank's forward pass holds per sample: each filter's outputs (the transitions
    stored) and the adaptive hypothesis' filtered probability (N,)."""

    adaptive: UkfOutputs
    fixed: UkfOutputs
    weight: Array


def ukf_smoothed_pieces(flt: RobustFilter, recording: Recording, *, rows: int = 2_048,
                        lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The smoothed estimates of ``recording`` by the sigma-point filter ``flt`` (or its bank:
    :meth:`.RobustFilter.bank`, :func:`bank_smoothed_pieces`), ``rows`` samples at a time
    (module docstring); ``rows`` >= the log's length: one backward pass over the whole log.

    Parameters
    ----------
    flt : RobustFilter
        The filter; its Vx source and pose block follow the recording
        (:meth:`.RobustFilter.for_recording`).
    recording : Recording
        As for :meth:`.RobustFilter.run`.
    rows : int
        Samples per chunk and piece, >= 1.
    lag : int
        Samples each chunk's backward pass starts past its end, >= 0 (the bank's
        probabilities: :data:`BANK_LAG`).
    """
    flt = flt.for_recording(recording)
    if flt.bank() is not None:
        return bank_smoothed_pieces(flt, recording, rows=rows, lag=lag)
    inputs = flt.loop_inputs(recording)
    forward = flt.output_pass(flt.log_rate(inputs), transitions=True)
    report = flt.reporter()
    extra = _metadata(rows, lag)

    def emit(held: UkfOutputs, span: slice, m: int) -> Estimates:
        chunk = slice(span.start, span.start + m)
        return _estimates(report(_smoothed_run(held, inputs, chunk, flt)), extra)

    return chunked(inputs.t.size, rows, lag, lambda sl: forward(inputs.rows(sl)), emit)


def bank_smoothed_pieces(flt: RobustFilter, recording: Recording, *, rows: int = 2_048,
                         lag: int = SMOOTHER_LAG,
                         bank_lag: int = BANK_LAG) -> Iterator[Estimates]:
    """The smoothed estimates of the bank of ``flt`` (:meth:`.RobustFilter.bank`), ``rows``
    samples at a time: each filter of the bank smoothed on its own (the unscented RTS smoother
    of its own model, its own segments), mixed (:func:`.robust_bank.mixture`) with the
    hypotheses' probabilities given the whole log (:func:`.model_bank.smoothed_mode_probabilities`
    over the filtered ones, the same switch). The two filters run on two threads as
    :meth:`.RobustBank.passes` does. Arguments as :func:`ukf_smoothed_pieces`; ``bank_lag``
    (>= 0): the samples past a chunk's end the probabilities' backward pass starts from
    (the filters run ``max(lag, bank_lag)`` ahead)."""
    flt = flt.for_recording(recording)
    bank = flt.bank()
    if bank is None:
        raise SideslipError("bank_smoothed_pieces: the filter has no bank (use "
                            "ukf_smoothed_pieces)")
    twin = flt.fixed_twin()
    inputs = flt.loop_inputs(recording)
    rate = flt.log_rate(inputs)
    passes = (flt.output_pass(rate, transitions=True), twin.output_pass(rate, transitions=True))
    report = flt.reporter()
    check_lag(bank_lag)
    extra = {**_metadata(rows, lag), "smoother_bank_lag": bank_lag,
             "smoother_bank": "each filter smoothed, mixed with the smoothed probabilities"}
    carry: tuple[float, float | None] = (bank.prior, None)  # the filtered probability, its t

    def gen() -> Iterator[Estimates]:
        workers = 2 if cpus() > 1 and os.environ.get("SIDESLIP_BANK_THREADS", "1") != "0" else 1
        with ThreadPoolExecutor(workers) as pool:
            def forward(sl: slice) -> BankRows:
                nonlocal carry
                part = inputs.rows(sl)
                oa, of = pool.map(lambda run: run(part), passes)
                w = bank_weights(part.t, oa.dof, of.dof, oa.loglik, of.loglik, carry[0],
                                 bank.switch_rate, carry[1])
                carry = (float(w[-1]), float(part.t[-1]))
                return BankRows(oa, of, w)

            def emit(held: BankRows, span: slice, m: int) -> Estimates:
                chunk = slice(span.start, span.start + m)
                states = slice(0, min(m + lag, held.weight.size))
                a, f = pool.map(lambda pair: _smoothed_run(sample_rows(pair[0], states), inputs,
                                                           chunk, pair[1]),
                                ((held.adaptive, flt), (held.fixed, twin)))
                s = smoothed_mode_probabilities(held.weight, np.diff(inputs.t[span]),
                                                bank.switch_rate)
                run = mixture(a, f, s[:m], flt.layout, bank.friction)
                return _estimates(report(run), extra)

            yield from chunked(inputs.t.size, rows, max(lag, bank_lag), forward, emit)

    return gen()


def _metadata(rows: int, lag: int) -> dict[str, Any]:
    return {"backend": backend(), "smoother": NAME, "smoother_rows": rows, "smoother_lag": lag}


def _estimates(est: Estimates, extra: dict[str, Any]) -> Estimates:
    return Estimates(columns=est.columns, metadata={**est.metadata, **extra}, extras=est.extras)


def _smoothed_run(held: UkfOutputs, inputs: RobustInputs, chunk: slice,
                  flt: RobustFilter) -> FilterRun:
    """The filter's run of ``chunk`` (the first samples of ``held``) with the smoothed x, P
    of the whole of ``held``: its vehicle and pose states (:func:`smooth_outputs`)."""
    lay = flt.layout
    xs, ps, _ = smooth_outputs(held, lay.log_mu if lay.adaptive else None)
    m = chunk.stop - chunk.start
    out = sample_rows(held, slice(0, m))._replace(x=xs[:m], p=ps[:m])
    return FilterRun.of(inputs.t[chunk], inputs.u_point[chunk], out, flt.vx_source)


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


def run_robust_smoothed_pieces(recording: Recording, vehicle: VehicleParams | str,
                               noise: NoiseSpec | None = None,
                               config: RobustConfig | None = None, *, rows: int = 2_048,
                               lag: int = SMOOTHER_LAG) -> Iterator[Estimates]:
    """The robust estimator (``method="robust"``, :func:`.robust_filter.run_robust`: its bank,
    GNSS when the log has a pose), smoothed, ``rows`` samples at a time
    (:func:`ukf_smoothed_pieces`): the ``smoothed`` run of
    :data:`sideslip.methods.REGISTRY`'s ``robust``."""
    cfg = RobustConfig() if config is None else config
    return ukf_smoothed_pieces(RobustFilter(vehicle, noise or NoiseSpec(), cfg), recording,
                               rows=rows, lag=lag)
