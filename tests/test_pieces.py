"""``estimate_pieces``: ``estimate``'s columns piece by piece in bounded memory, and the
per-sample NEES/NIS terms of the pieces, which give ``evaluate``'s consistency without the
whole-log covariances."""

from __future__ import annotations

import numpy as np
import pytest

import sideslip
from sideslip import api
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.metrics import consistency_terms
from sideslip.recording import Recording

ROWS = 173  # pieces that do not divide the log


@pytest.fixture(scope="module")
def sim() -> Recording:
    return sideslip.simulate("paper-sine", vehicle="punto", seed=3, duration=5.0)


@pytest.mark.parametrize("method", ["ekf", "robust"])
def test_pieces_are_the_whole_runs_columns(sim: Recording, method: str) -> None:
    whole = sideslip.estimate(sim, vehicle="punto", method=method)
    pieces = list(api.estimate_pieces(sim, "punto", method, rows=ROWS))
    assert [len(p) for p in pieces[:-1]] == [ROWS] * (len(pieces) - 1)
    joined = Estimates.concatenate(pieces)
    assert list(joined.columns) == list(whole.columns)
    for name in whole.columns:
        np.testing.assert_array_equal(joined[name], whole[name], err_msg=name)
    assert pieces[0].metadata["method"] == method and "vehicle_params" in pieces[0].metadata


def test_pieces_check_their_inputs_at_once(sim: Recording) -> None:
    with pytest.raises(SideslipError, match="unknown method"):
        api.estimate_pieces(sim, "punto", "kalman")
    with pytest.raises(SideslipError, match="rows must be a positive integer"):
        api.estimate_pieces(sim, "punto", "ekf", rows=0)


def test_consistency_from_the_pieces_is_the_whole_runs(sim: Recording) -> None:
    """NEES and NIS from each piece's terms (its covariances then dropped) equal the whole
    run's, computed by evaluate from the full extras."""
    whole = sideslip.estimate(sim, vehicle="punto", method="robust")
    expected = sideslip.evaluate(whole, sim)
    terms: dict[str, list[np.ndarray]] = {}
    for piece in api.estimate_pieces(sim, "punto", "robust", rows=ROWS):
        for k, v in consistency_terms(piece, sim).items():
            terms.setdefault(k, []).append(v)
    slim = Estimates(columns=whole.columns, metadata=whole.metadata,
                     extras={k: np.concatenate(v) for k, v in terms.items()})
    got = sideslip.evaluate(slim, sim)
    for key in ("nees_mean", "nees_bound_lo", "nees_bound_hi", "nis_mean", "nis_bound_lo",
                "nis_bound_hi"):
        assert got[key] == pytest.approx(expected[key], rel=1e-12), key
