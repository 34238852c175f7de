"""The robust method's bank: two whole filters run side by side on the same data and mixed by
their predictive likelihoods (:mod:`.model_bank`), as filterpy's ``IMMEstimator`` composes the
filters it is given.

:class:`RobustBank` holds the adaptive filter and its fixed-parameter twin (anything with a
``passes(inputs, rows)`` method and a ``layout``, :class:`.robust_filter.RobustFilter`), advances
their passes together a piece at a time (:func:`in_step`; on two threads when the process may use
two CPUs: the compiled loop releases the GIL) and yields each piece's mixture (:func:`mix`),
the adaptive hypothesis' probability carried from piece to piece.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.filter_io import FilterRun
from sideslip.estimators.model_bank import mixture_moments, mode_probabilities
from sideslip.estimators.robust_config import RobustReason
from sideslip.estimators.robust_model import Layout
from sideslip.estimators.state import State

Array = NDArray[np.float64]


class PassFilter(Protocol):
    """What the bank needs of a filter: its layout, its passes over a log's inputs and a pass
    fed piece by piece."""

    @property
    def layout(self) -> Layout: ...

    def passes(self, inputs: Any, rows: int) -> Iterator[FilterRun]: ...

    def start_pass(self, rate: float) -> Callable[[Any], FilterRun]: ...


def cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def in_step(passes: list[Iterator[FilterRun]],
            pool: ThreadPoolExecutor | None) -> Iterator[tuple[FilterRun, ...]]:
    """The filters' passes advanced together, one piece of each at a time; with ``pool``,
    each piece of the passes on its own thread (each pass only ever on one at a time), and
    the next piece already filtering while the caller mixes and writes this one (the
    caller's work is ~20 % of the whole: docs/performance.md). Each piece has its own arrays,
    so filtering ahead changes none of the caller's."""
    if pool is None:
        yield from zip(*passes, strict=True)
        return
    futures = [pool.submit(next, p, None) for p in passes]
    while True:
        runs = [f.result() for f in futures]
        if all(r is None for r in runs):
            return
        if any(r is None for r in runs):
            raise RuntimeError("the bank's passes have different lengths")
        futures = [pool.submit(next, p, None) for p in passes]
        yield tuple(runs)  # type: ignore[arg-type]


def mix(adaptive: FilterRun, fixed: FilterRun, layout: Layout, friction: float, prior: float,
        switch_rate: float, t_prev: float | None = None) -> FilterRun:
    """The mixture of a piece of the adaptive filter's run (``layout``) and its fixed twin's
    (:mod:`.model_bank`): mixed state and covariance (the twin's ln mu the file's
    ``friction``), the adaptive filter's innovations. ``prior``: the adaptive hypothesis'
    probability after the sample at ``t_prev`` (the previous piece's last; None for the
    first piece)."""
    w = bank_weights(adaptive.t, adaptive.dof, fixed.dof, adaptive.loglik, fixed.loglik,
                     prior, switch_rate, t_prev)
    return mixture(adaptive, fixed, w, layout, friction)


def bank_weights(t: Array, dof_a: Array, dof_f: Array, loglik_a: Array, loglik_f: Array,
                 prior: float, switch_rate: float, t_prev: float | None) -> Array:
    """The adaptive hypothesis' probability after each sample of a piece (:func:`mix`) from
    both filters' update dof and log-likelihoods: informative where both updated on the
    same outputs (:func:`.model_bank.mode_probabilities`)."""
    informative = (dof_a > 0) & (dof_a == dof_f)
    dt = np.diff(t, prepend=t[:1] if t_prev is None else np.array([t_prev]))
    return mode_probabilities(loglik_a, loglik_f, informative, dt, switch_rate, prior)


def mixture(adaptive: FilterRun, fixed: FilterRun, w: Array, layout: Layout,
            friction: float) -> FilterRun:
    """The mixture of :func:`mix` with the adaptive hypothesis' probability ``w`` (N,)."""
    n, nx = adaptive.xs.shape
    x_f = np.zeros((n, nx))
    x_f[:, :fixed.xs.shape[1]] = fixed.xs
    x_f[:, layout.log_mu] = math.log(friction)
    p_f = np.zeros((n, nx, nx))
    p_f[:, :fixed.xs.shape[1], :fixed.xs.shape[1]] = fixed.ps
    xs, ps = mixture_moments(w, adaptive.xs, adaptive.ps, x_f, p_f, angle=layout.heading)
    both = adaptive.valid & fixed.valid
    reason = np.where(adaptive.reason == RobustReason.OK, fixed.reason, adaptive.reason)
    body = slice(State.VX, State.VY + 1)
    return dataclasses.replace(adaptive, xs=xs, ps=ps, valid=both, reason=reason,
                               active=adaptive.active & fixed.active, bank_weight=w,
                               bank_diff=adaptive.xs[:, body] - fixed.xs[:, body])


class RobustBank:
    """The bank of an adaptive filter and its fixed twin.

    Parameters
    ----------
    adaptive, fixed : PassFilter
        The filter with the parameter block and its twin with the parameters fixed at the
        file's values (:meth:`.robust_filter.RobustFilter.fixed_twin`): the same vehicle, Vx
        source and pose block, so the same inputs.
    friction : float
        mu of the file [-] (the twin's ln mu in the mixture).
    prior : float
        The adaptive hypothesis' probability before the first sample.
    switch_rate : float
        The hypotheses' switching rate [1/s] (:func:`.model_bank.mode_probabilities`).
    """

    def __init__(self, adaptive: PassFilter, fixed: PassFilter, *, friction: float,
                 prior: float, switch_rate: float) -> None:
        self.adaptive = adaptive
        self.fixed = fixed
        self.friction = friction
        self.prior = prior
        self.switch_rate = switch_rate

    def passes(self, inputs: Any, rows: int, *, threads: bool = True) -> Iterator[FilterRun]:
        """The mixture of the two filters' passes over ``inputs``, ``rows`` samples at a time.

        With ``threads`` the two filters run on two threads when the process may use more than
        one CPU, unless the environment sets ``SIDESLIP_BANK_THREADS=0`` (many logs at once;
        the numbers are the same either way).
        """
        threads = (threads and cpus() > 1
                   and os.environ.get("SIDESLIP_BANK_THREADS", "1") != "0")
        mixed = self.mixer()
        with ThreadPoolExecutor(2) if threads else contextlib.nullcontext() as pool:
            passes = [self.adaptive.passes(inputs, rows), self.fixed.passes(inputs, rows)]
            for adaptive, fixed in in_step(passes, pool):
                yield mixed(adaptive, fixed)

    def mixer(self) -> Callable[[FilterRun, FilterRun], FilterRun]:
        """The mixture (:func:`mix`) of consecutive pieces of the two filters' runs, the
        adaptive hypothesis' probability carried from piece to piece."""
        prior, t_prev = self.prior, None

        def mixed(adaptive: FilterRun, fixed: FilterRun) -> FilterRun:
            nonlocal prior, t_prev
            run = mix(adaptive, fixed, self.adaptive.layout, self.friction, prior,
                      self.switch_rate, t_prev)
            prior = float(run.bank_weight[-1])  # type: ignore[index]
            t_prev = float(run.t[-1])
            return run

        return mixed
