"""The robust filter's compiled kernels against the numpy reference (``naive_robust.py``).

Criterion (as for the EKF, tests/test_ekf_kernels.py): every per-sample output of the loop (the
augmented state and covariance, the innovations and their S, the pose innovations, NIS and the
log-likelihood) agrees to 1e-9 of that quantity's largest magnitude over the run; the discrete
outputs (valid, reason, active, dof, the excitation flags) agree exactly. With the bank both of
its filters are checked. The runs are short (4-14 s of data): both do the same maths in a
different order, so they differ at round-off, which a stable filter does not amplify, but a
branch (an excitation threshold, the NIS alarm) taken on a value within round-off of its
threshold would make them differ by more; over these runs none does.

Cases: the robust estimator with the pose (100 Hz fixes, 10 Hz fixes, a heading that wraps
through +-pi), without it, the plain UKF, 20 Hz (five sub-steps per sample), launches and stops
(parking with hysteresis, settling, restarts), non-finite measurements and inputs (resets,
injected into the filter's arrays: a Recording refuses them), a truth with half the file's yaw
inertia (the NIS monitor fires), sensor faults (gate, dropouts, gaps), and the model options:
per-axle stiffness, Dugoff's curve with the sin-atan load law and a constant relaxation length,
no adaptation with a curved Magic Formula, the lateral model error, no quasi-steady gate, and
sigma-point weights with a negative centre weight. CI runs part of this file with
``NUMBA_DISABLE_JIT=1``, so the kernels are tested as Python as well.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import sideslip
from naive_robust import NaiveRobust
from naive_ukf import safe_cholesky
from recordings import kinematic_recording_with_pose
from sideslip.errors import SideslipError
from sideslip.estimators.adaptive import AdaptationConfig
from sideslip.estimators.driver import backend
from sideslip.estimators.filter_policy import Reason
from sideslip.estimators.gnss import PoseTrack, pose_track
from sideslip.estimators.kinematic import wrap_angle
from sideslip.estimators.robust_filter import (
    RobustConfig,
    RobustFilter,
    RobustReason,
    run_robust,
    run_ukf,
)
from sideslip.estimators.robust_model import ModelOptions
from sideslip.estimators.robust_policy import wrap
from sideslip.estimators.sigma_points import cholesky, lu_solve, window_sum
from sideslip.estimators.sigma_points import safe_cholesky as compiled_safe_cholesky
from sideslip.estimators.small_linalg import finite_n
from sideslip.estimators.ukf_carry import UkfOutputs, ukf_inputs
from sideslip.estimators.ukf_sample import NIS_ALARM, filter_arrays
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.physics.kinematics import speed_from_rear_wheels
from sideslip.recording import Recording
from sideslip.sim.faults import inject

VEHICLE = load_vehicle("punto")


@functools.cache
def _sim(maneuver: str, seed: int = 3, rate: float = 100.0, gnss_rate: float = 0.0,
         yaw_inertia: float = 1.0) -> Recording:
    truth = VEHICLE
    if yaw_inertia != 1.0:
        body = dataclasses.replace(VEHICLE.body, yaw_inertia=VEHICLE.body.yaw_inertia
                                   * yaw_inertia)
        truth = dataclasses.replace(VEHICLE, body=body)
    noise = NoiseSpec(gnss_rate=gnss_rate) if gnss_rate else None
    return sideslip.simulate(maneuver, vehicle=truth, seed=seed, rate=rate, noise=noise)


def _launches() -> Recording:
    """Standstill, a launch, a crawl between the two thresholds, a stop and a second launch."""
    rate = 100.0
    t = np.arange(int(16 * rate)) / rate
    speed = np.interp(t, [0, 1, 4, 7, 8, 9.5, 10.5, 11.5, 14, 16],
                      [0, 0, 12, 12, 3.2, 3.2, 1.0, 0.0, 10, 10])
    return kinematic_recording_with_pose(speed, 0.1 * np.sin(2 * np.pi * 0.3 * t), rate)


def _faulty() -> Recording:
    """A lane change with the sensor faults of sideslip.sim.faults: two one-sample spikes, an
    ay dropout, a 0.1 s steer gap (re-acquired) and a 0.4 s one (restarted)."""
    rec = _sim("lane-change")
    rec = inject(rec, "yaw_rate", "spike", 1.5, 0.0, math.radians(30.0))
    rec = inject(rec, "ay", "spike", 2.0, 0.0, 8.0)
    rec = inject(rec, "ay", "dropout", 2.5, 0.5, 0.0)
    rec = inject(rec, "steer", "dropout", 3.5, 0.1, 0.0)
    return inject(rec, "steer", "dropout", 4.5, 0.4, 0.0)


def _non_finite_inputs(f: RobustFilter, rec: Recording):
    """t, u, z and the pose track of ``rec`` with NaN gyro samples, an inf load, a NaN steer
    angle and a NaN speed (a Recording refuses non-finite channels, so they are injected into
    the filter's own arrays, as a caller of ``step`` could pass them)."""
    f.set_rate(100.0)
    vx = speed_from_rear_wheels(rec["omega_rl"], rec["omega_rr"], VEHICLE.tires.wheel_radius)
    u = f.inputs(rec["steer"], rec["ax"], rec["ay"])
    z = f.measurements(rec["yaw_rate"], vx, rec["ax"], rec["ay"])
    n = len(rec)
    z[[n // 5, n // 5 + 1], 0] = np.nan
    u[n // 3, 2] = np.inf
    u[n // 2, 0] = np.nan
    z[2 * n // 3, 1] = np.nan
    return np.array(rec.t), u, z, pose_track(rec)


def _heading_wrap() -> Recording:
    """The pose rotated so that the logged heading crosses +-pi during the run."""
    rec = _sim("paper-sine")
    rot = math.pi - float(np.mean(rec["heading"]))
    c, s = math.cos(rot), math.sin(rot)
    x, y = rec["pos_x"], rec["pos_y"]
    chans = {k: rec[k] for k in rec.channels if not k.startswith("quat_")}
    chans.update(heading=wrap_angle(rec["heading"] + rot), pos_x=c * x - s * y,
                 pos_y=s * x + c * y)
    return Recording(t=rec.t, channels=chans, metadata=dict(rec.metadata))


def _robust(**changes) -> RobustConfig:
    return RobustConfig(**changes)


CASES = {
    "robust-pose": (lambda: _sim("paper-sine"), _robust()),
    "robust-no-pose": (lambda: _sim("paper-sine"), _robust(use_gnss=False)),
    # the pose with the parameter block of three (no yaw inertia), the quasi-steady gate on
    "pose-quasi-steady": (lambda: _sim("paper-sine"), _robust(
        adaptation=AdaptationConfig(yaw_inertia=False, max_yaw_accel=0.5))),
    "ukf": (lambda: _sim("paper-sine"), RobustConfig.ukf()),
    "robust-20Hz": (lambda: _sim("slalom", rate=20.0), _robust()),
    "gnss-10Hz": (lambda: _sim("step", gnss_rate=10.0), _robust()),
    "heading-wrap": (_heading_wrap, _robust()),
    "launches": (_launches, _robust()),
    "launches-ukf": (_launches, RobustConfig.ukf()),
    "non-finite": (lambda: _sim("lane-change"), _robust()),
    # the restarts take held 10 Hz fixes (the stale-fix variance)
    "non-finite-10Hz": (lambda: _sim("lane-change", gnss_rate=10.0), _robust()),
    "half-yaw-inertia": (lambda: _sim("paper-sine", seed=1, yaw_inertia=0.5), _robust()),
    "per-axle": (lambda: _sim("sine-dwell"), _robust(model=ModelOptions(stiffness_split="axle"))),
    # the pose with the parameter block of three and no gate on the stiffness scales
    "dugoff-pacejka": (lambda: _sim("sine-dwell"), _robust(
        model=ModelOptions(lateral_curve="dugoff", stiffness_load="pacejka",
                           relaxation_follows_stiffness=False),
        adaptation=AdaptationConfig(yaw_inertia=False))),
    "fixed-magic": (lambda: _sim("lane-change"), _robust(model=ModelOptions(adaptive=False))),
    "faults": (_faulty, _robust()),
}

#: The reasons each case must produce (it exercises what it claims).
EXPECTED = {
    "launches": {RobustReason.LOW_SPEED, RobustReason.SETTLING, RobustReason.OK},
    "launches-ukf": {RobustReason.LOW_SPEED, RobustReason.SETTLING, RobustReason.OK},
    "non-finite": {RobustReason.RESET, RobustReason.LOW_SPEED, RobustReason.OK},
    "non-finite-10Hz": {RobustReason.RESET, RobustReason.LOW_SPEED, RobustReason.OK},
    "half-yaw-inertia": {RobustReason.NIS_ALARM, RobustReason.OK},
    "faults": {RobustReason.OUTLIER, RobustReason.DROPOUT, RobustReason.GAP,
               RobustReason.SETTLING, RobustReason.OK},
}


def _all(n: int) -> np.ndarray:
    """Every output available on ``n`` samples."""
    return np.ones((n, 4), dtype=bool)


def _assert_close(x: np.ndarray, y: np.ndarray, name: str) -> None:
    """|x - y| <= 1e-9 max |x|; non-finite entries (the non-finite case's samples) must be
    the same in both."""
    np.testing.assert_array_equal(np.isfinite(x), np.isfinite(y), err_msg=name)
    ok = np.isfinite(x)
    np.testing.assert_array_equal(x[~ok], y[~ok], err_msg=name)
    if not ok.any():
        return
    scale = max(float(np.abs(x[ok]).max()), 1e-300)
    err = float(np.abs(x[ok] - y[ok]).max()) / scale
    assert err <= 1e-9, f"{name}: {err:.2e} of its largest magnitude"


ARRAYS = ("x", "p", "innov", "s", "pose_innov", "nis", "loglik")
EXACT = ("valid", "reason", "active", "dof", "exc")


def _filters(f: RobustFilter) -> list[RobustFilter]:
    """The filters of a run: ``f``, and its fixed twin with the bank."""
    bank = f.config.model_bank and f.layout.adaptive
    return [f, f.fixed_twin()] if bank else [f]


@functools.cache
def _case(case: str):
    """(recording, the filter that runs it, its loop's inputs (t, u, z, track, avail))."""
    make, cfg = CASES[case]
    rec = make()
    f = RobustFilter(VEHICLE, NoiseSpec(), cfg).for_recording(rec)
    inputs = f.loop_inputs(rec)
    t, u, z, track, avail = inputs.t, inputs.u, inputs.z, inputs.track, inputs.avail
    if case.startswith("non-finite"):
        t, u, z, track = _non_finite_inputs(f, rec)
        avail = _all(t.size)
    return rec, f, (t, u, z, track, avail)


@functools.cache
def _fast(case: str) -> list[UkfOutputs]:
    """The compiled loop's outputs of each filter of a case."""
    _, f, (t, u, z, track, avail) = _case(case)
    outs = []
    for flt in _filters(f):
        flt.set_rate(1.0 / float(np.median(np.diff(t))))
        out, _ = filter_arrays(flt.parameters(), ukf_inputs(
            t, u, z, track if flt.layout.has_pose else None, avail))
        outs.append(out)
    return outs


@functools.cache
def _runs(case: str):
    """(recording, filter, [(reference, compiled) outputs of each of its filters])."""
    rec, f, (t, u, z, track, avail) = _case(case)
    pairs = []
    for flt, fast in zip(_filters(f), _fast(case), strict=True):
        flt.set_rate(1.0 / float(np.median(np.diff(t))))
        ref = UkfOutputs.empty(t.size, flt.layout.n)
        with np.errstate(all="ignore"):  # numpy warns on the way to a reset
            NaiveRobust(flt).run(t, u, z, track if flt.layout.has_pose else None, ref,
                                 avail=avail)
        pairs.append((ref, fast))
    return rec, f, pairs


@pytest.mark.parametrize("case", list(CASES))
def test_kernels_equal_the_numpy_reference(case: str) -> None:
    rec, _, pairs = _runs(case)
    for ref, fast in pairs:
        for name in ARRAYS:
            _assert_close(getattr(ref, name), getattr(fast, name), name)
        for name in EXACT:
            np.testing.assert_array_equal(getattr(ref, name), getattr(fast, name), err_msg=name)
    ref = pairs[0][0]
    # the bank reports the twin's reason where the adaptive filter's is OK (robust_bank.mix)
    reasons = set(np.unique(np.concatenate([r.reason for r, _ in pairs])).astype(int))
    assert EXPECTED.get(case, {RobustReason.OK}) <= reasons, (case, reasons)
    if case.startswith("non-finite"):
        n = len(rec)
        for k in (n // 5, n // 3, n // 2):
            assert ref.reason[k] == RobustReason.RESET, k
        assert ref.reason[2 * n // 3] == RobustReason.LOW_SPEED


def test_cases_cover_the_layouts_and_the_asynchronous_fixes() -> None:
    assert _case("robust-pose")[1].layout.n == 15
    assert _case("pose-quasi-steady")[1].layout.n == 14
    assert _case("robust-no-pose")[1].layout.n == 11
    assert _case("ukf")[1].layout.n == 8
    pose = _fast("gnss-10Hz")[0].pose_innov
    assert 0.05 < np.mean(pose[:, 1] != 0.0) < 0.2   # position fixes on ~1 sample in 10
    heading = _case("heading-wrap")[0]["heading"]
    assert np.any(np.abs(np.diff(heading)) > math.pi)  # the logged heading wraps
    exc = _fast("robust-pose")[0].exc
    assert exc[:, 0].any() and not exc[:, 0].all()     # the gates open and close
    assert exc[:, 2].any() and not exc[:, 2].all()
    assert not _fast("pose-quasi-steady")[0].exc[:, 2].any()


def test_run_ukf_and_run_robust_pass_the_backend() -> None:
    rec = _sim("paper-sine")
    ran = backend()
    assert run_robust(rec, VEHICLE).metadata["backend"] == ran  # "auto": the compiled loop
    assert run_ukf(rec, VEHICLE, backend="numba").metadata["backend"] == ran
    assert run_ukf(rec, VEHICLE, backend="numba").metadata["method"] == "ukf"
    for bad in ("fortran", "numpy"):
        with pytest.raises(SideslipError, match="backend"):
            run_robust(rec, VEHICLE, backend=bad)


def test_reason_codes_match_the_enum() -> None:
    assert all(int(RobustReason[r.name]) == int(r) for r in Reason)
    assert NIS_ALARM == int(RobustReason.NIS_ALARM) not in {int(r) for r in Reason}


def _concatenated(pieces) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    pieces = list(pieces)
    cols = {name: np.concatenate([p[name] for p in pieces]) for name in pieces[0].columns}
    extras = {name: np.concatenate([p.extras[name] for p in pieces])
              for name in pieces[0].extras}
    return cols, extras


@pytest.mark.parametrize("case", ["launches", "gnss-10Hz", "half-yaw-inertia", "faults"])
def test_pieces_are_exactly_one_run(case: str) -> None:
    """Piece boundaries every 97 samples (inside parking, settling, resets and NIS windows;
    with the faults inside the ay dropout and the restarting steer gap): the concatenated
    pieces are the run over the whole log, bit for bit (the carry: :mod:`.driver`)."""
    rec, f, _ = _case(case)
    whole = f.run(rec)
    pieces = list(f.run_pieces(rec, rows=97))
    assert [len(p) for p in pieces[:-1]] == [97] * (len(pieces) - 1)
    assert sum(len(p) for p in pieces) == len(rec)
    cols, extras = _concatenated(pieces)
    assert set(cols) == set(whole.columns) and set(extras) == set(whole.extras)
    for name, col in cols.items():
        np.testing.assert_array_equal(col, whole[name], err_msg=name)
    for name, arr in extras.items():
        np.testing.assert_array_equal(arr, whole.extras[name], err_msg=name)


def _counting_pool(submitted: list[int]) -> type[ThreadPoolExecutor]:
    """A ThreadPoolExecutor that appends to ``submitted`` on every submit."""

    class Spy(ThreadPoolExecutor):
        def submit(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            submitted.append(1)
            return super().submit(*args, **kwargs)

    return Spy


def test_the_banks_two_threads_give_the_sequential_numbers(monkeypatch) -> None:
    """With more than one CPU the bank's two compiled filters run on two threads (the loop
    releases the GIL); on one CPU in turn. Both give the same numbers, bit for bit."""
    from sideslip.estimators import robust_bank

    submitted: list[int] = []
    Spy = _counting_pool(submitted)

    rec, f, _ = _case("gnss-10Hz")
    monkeypatch.setattr(robust_bank, "ThreadPoolExecutor", Spy)
    monkeypatch.setattr(robust_bank, "cpus", lambda: 2)
    threaded = f.run(rec, backend="numba")
    # run() is one piece: a next() of each filter's pass, and the next one (their ends)
    # submitted before the piece is handed on (robust_bank.in_step filters ahead)
    assert len(submitted) == 4
    monkeypatch.setattr(robust_bank, "cpus", lambda: 1)
    sequential = f.run(rec, backend="numba")
    assert len(submitted) == 4
    monkeypatch.setattr(robust_bank, "cpus", lambda: 2)
    monkeypatch.setenv("SIDESLIP_BANK_THREADS", "0")
    f.run(rec, backend="numba")
    assert len(submitted) == 4
    monkeypatch.delenv("SIDESLIP_BANK_THREADS")
    for name in threaded.columns:
        np.testing.assert_array_equal(threaded[name], sequential[name], err_msg=name)
    pieces = list(f.run_pieces(rec, rows=131, backend="numba"))
    assert len(submitted) == 4 + 2 * (len(pieces) + 1)  # each piece, then both passes' ends
    np.testing.assert_array_equal(np.concatenate([p["beta_std"] for p in pieces]),
                                  sequential["beta_std"])


def test_pieces_carry_through_resets() -> None:
    """The non-finite case in two pieces (split inside the reset sequence): the carry makes
    them bit for bit the whole run, in the kernels and in the reference."""
    rec, f, pairs = _runs("non-finite")
    ref, fast = pairs[0]
    t, u, z, track = _non_finite_inputs(f, rec)
    cut = len(rec) // 5 + 1
    halves = [slice(0, cut), slice(cut, len(rec))]
    tracks = [PoseTrack(heading=track.heading[sl], pos_x=track.pos_x[sl],
                        pos_y=track.pos_y[sl], position_fresh=track.position_fresh[sl],
                        heading_fresh=track.heading_fresh[sl]) for sl in halves]
    naive = NaiveRobust(f)
    parts_np = [UkfOutputs.empty(sl.stop - sl.start, f.layout.n) for sl in halves]
    parts_nb = []
    carry = None
    with np.errstate(all="ignore"):
        state = naive.run(t[halves[0]], u[halves[0]], z[halves[0]], tracks[0], parts_np[0],
                          avail=_all(cut))
        naive.run(t[halves[1]], u[halves[1]], z[halves[1]], tracks[1], parts_np[1], state,
                  float(t[cut - 1]), avail=_all(len(rec) - cut))
        for sl, tr in zip(halves, tracks, strict=True):
            inputs = ukf_inputs(t[sl], u[sl], z[sl], tr, _all(sl.stop - sl.start))
            out, carry = filter_arrays(f.parameters(), inputs, carry)
            parts_nb.append(out)
    for whole, parts in ((fast, parts_nb), (ref, parts_np)):
        for name in ARRAYS + EXACT:
            np.testing.assert_array_equal(
                np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name),
                err_msg=name)


def test_pieces_reject_bad_sizes_and_availability() -> None:
    rec, f, _ = _case("robust-pose")
    for rows in (0, -5, 2.5, True):
        with pytest.raises(SideslipError, match="rows"):
            next(f.run_pieces(rec, rows=rows))  # type: ignore[arg-type]
    n = len(rec)
    with pytest.raises(SideslipError, match="available"):
        ukf_inputs(rec.t, np.zeros((n, 5)), np.zeros((n, 4)), None, _all(n - 1))


def test_covariance_is_exactly_symmetric() -> None:
    """The compiled loop mirrors the upper triangle: P is symmetric bit for bit."""
    p = _fast("half-yaw-inertia")[0].p
    assert p.shape[1:] == (15, 15)
    np.testing.assert_array_equal(p, np.swapaxes(p, 1, 2))


# --- the hand-written linear algebra and helpers ----------------------------------------------

def test_cholesky_and_its_fallbacks_match_safe_cholesky() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=(14, 14))
    spd = a @ a.T + 0.1 * np.eye(14)
    lo = np.zeros((14, 14))
    assert compiled_safe_cholesky(spd, 14, lo)
    np.testing.assert_allclose(lo, np.linalg.cholesky(spd), rtol=1e-12, atol=1e-12)
    # rank-deficient (a jitter succeeds) and slightly indefinite (the eigenvalue clip): as
    # the reference
    v = rng.normal(size=(14, 3))
    w, vec = np.linalg.eigh(spd)
    w[0] = -1e-3 * w[-1]
    for bad in (v @ v.T, (vec * w) @ vec.T):
        bad = 0.5 * (bad + bad.T)
        assert not cholesky(bad, 14, 0.0, np.zeros((14, 14)))
        assert compiled_safe_cholesky(bad, 14, lo)
        np.testing.assert_allclose(lo, safe_cholesky(bad), rtol=1e-9, atol=1e-9)
    # negative definite: every eigenvalue clipped to 1e-6 of the floor level 1e-300, as the
    # reference (the factor is ~1e-153 I; its off-diagonal is round-off, compared as such)
    assert compiled_safe_cholesky(-spd, 14, lo)
    ref = safe_cholesky(-spd)
    np.testing.assert_allclose(lo, ref, rtol=0.0, atol=1e-9 * float(np.abs(ref).max()))
    assert not cholesky(np.full((3, 3), np.nan), 3, 0.0, np.zeros((3, 3)))


def test_lu_solve_matches_numpy_and_detects_singular() -> None:
    rng = np.random.default_rng(6)
    a = rng.normal(size=(7, 7))
    b = rng.normal(size=(7, 15))
    work, sol = a.copy(), b.copy()
    assert lu_solve(work, 7, sol, 15)
    np.testing.assert_allclose(sol, np.linalg.solve(a, b), rtol=1e-10, atol=1e-10)
    singular = a.copy()
    singular[3] = singular[1]
    singular[:, 0] = 0.0
    assert not lu_solve(singular, 7, b.copy(), 15)


def test_wrap_and_window_sum_match_numpy() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 7.5, -7.5, 1e-17, -1e-17, 2e3])
    for a in angles:
        assert wrap(a) == float(wrap_angle(np.asarray(a))), a
    assert math.isnan(wrap(math.nan))
    rng = np.random.default_rng(7)
    for w in (5, 8, 13, 100, 128):
        vals = rng.exponential(size=w)
        assert window_sum(vals, w) == pytest.approx(vals.sum(), rel=1e-14)


def test_finite_check_sees_nan_and_inf() -> None:
    x, p = np.ones(14), np.eye(14)
    assert finite_n(0.5, x, p, 14)
    assert not finite_n(np.inf, x, p, 14)
    for i, j in ((0, 0), (2, 11), (13, 13)):
        for bad in (np.nan, np.inf, -np.inf):
            q = p.copy()
            q[i, j] = q[j, i] = bad
            assert not finite_n(0.5, x, q, 14)


def test_the_bank_filters_the_next_piece_while_this_one_is_used() -> None:
    """in_step hands a piece on only once the next piece of every pass is submitted, so the
    mixture and writing of one piece overlap the filtering of the next (docs/performance.md);
    the pieces come in order, whole, and a pass that ends early is an error."""
    from sideslip.estimators.robust_bank import in_step

    submitted: list[int] = []
    Spy = _counting_pool(submitted)

    with Spy(2) as pool:
        steps = in_step([iter("abc"), iter("xyz")], pool)  # type: ignore[list-item]
        assert next(steps) == ("a", "x") and len(submitted) == 4
        assert list(steps) == [("b", "y"), ("c", "z")] and len(submitted) == 8
        with pytest.raises(RuntimeError, match="different lengths"):
            list(in_step([iter("ab"), iter("x")], pool))  # type: ignore[list-item]
