"""Figures of the paper (Figs 4-10) from a Recording and its Estimates.

The figures draw a :class:`FigureData`: the recording's and the estimates' series reduced to a
few thousand points per line (:mod:`sideslip.decimate`: the per-bin min/max envelope, so spikes
stay visible), built at once (:meth:`FigureData.of`) or piece by piece as a filter streams
(:meth:`FigureData.add`), so a figure of an hour-long log never holds the whole-log estimates.
Every estimate is labelled with the method that made it (``estimates.metadata["method"]``).
Axes follow the valid data: each y axis is scaled to the robust range (percentiles,
:func:`~sideslip.decimate.robust_limits`) of the samples the estimator marks valid and of the
truth, the samples it does not are shaded, and valid values beyond an axis are named on it.
The ±2σ bands are drawn where the estimate is valid (the settled filter), and only where the
estimates have the standard deviation (no band is made up).

The force figures show what the sensors determine beside what the model splits: the axle sums
of F_y and the axle friction use ΣF_y / ΣF_z (front = (F_y,fl + F_y,fr) / (F_z,fl + F_z,fr))
under the per-tire ones, with the friction limit ±μ of the vehicle file (and the robust method's
estimated friction, ``friction_est``, when the estimates have it).

Angles are drawn in degrees (named ``[deg]`` on the axes); everything else in SI units.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from sideslip.decimate import (
    DEFAULT_BINS,
    Envelope,
    occupied_cells,
    path_stride,
    robust_limits,
    strided,
)
from sideslip.estimates import Estimates
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

Array = NDArray[np.float64]

_COLORS = {"fl": "tab:blue", "fr": "tab:orange", "rl": "tab:green", "rr": "tab:red",
           "front": "tab:purple", "rear": "tab:brown"}
_LABELS = {"fl": "front left", "fr": "front right", "rl": "rear left", "rr": "rear right",
           "front": "front axle", "rear": "rear axle"}
_AXLES = {"front": ("fl", "fr"), "rear": ("rl", "rr")}
#: Rows of the recording folded into the figure data at a time (bounded temporaries).
_CHUNK = 65_536
#: [s] the zoom of Fig 7(b).
_ZOOM = 2.0
#: [N] axle loads below this give no axle friction use (the estimators' lifted-wheel guard).
_MIN_LOAD = 1.0
#: Cells per side of the g-g diagram's grid (~2 pixels each): at most GG_CELLS**2 dots.
GG_CELLS = 200


def _ratio(num: Array, den: Array) -> Array:
    return np.divide(num, den, out=np.full(np.shape(num), np.nan), where=den > _MIN_LOAD)


class FigureData:
    """What the figures draw, reduced to at most ``2 * bins`` points per line.

    Parameters
    ----------
    recording : Recording
        The input; its sensor and ``true_*`` channels are folded in at construction.
    bins : int
        Time bins of each figure's time axis (:class:`~sideslip.decimate.Envelope`).

    Notes
    -----
    Feed the estimates with :meth:`add`, one piece after the other in time order, each with
    the recording row it starts at. The data keeps O(bins) per series, the x-y path of the
    dead-reckoned trajectory at most :data:`~sideslip.decimate.PATH_POINTS` points, and the
    estimates' metadata (of the first piece), samples and valid samples.
    """

    def __init__(self, recording: Recording, bins: int = DEFAULT_BINS) -> None:
        rec = recording
        self.recording = rec
        t0, t1 = float(rec.t[0]), float(rec.t[-1])
        self.series = Envelope(t0, t1, len(rec), bins)
        self.zoom = Envelope(t0, t0 + _ZOOM, int(np.searchsorted(rec.t, t0 + _ZOOM, "right")),
                             bins)
        self.metadata: Mapping[str, Any] = {}
        self.samples = 0
        self.valid = 0
        self._step = path_stride(len(rec))
        self._dead: list[Array] = []
        self._carry: tuple[float, float, float, float | None] = (0.0, 0.0, 0.0, None)
        # psi, x, y and t of the last sample dead-reckoned
        for a in range(0, len(rec), _CHUNK):
            self._add_recording(slice(a, min(a + _CHUNK, len(rec))))

    @classmethod
    def of(cls, recording: Recording, estimates: Estimates,
           bins: int = DEFAULT_BINS) -> FigureData:
        """The data of a recording and its whole-log estimates."""
        data = cls(recording, bins)
        for a in range(0, len(estimates), _CHUNK):
            data.add(estimates.rows(a, a + _CHUNK), a)
        return data

    @property
    def method(self) -> str:
        """The method that made the estimates (``metadata["method"]``)."""
        return str(self.metadata.get("method", "estimate"))

    @property
    def friction(self) -> float | None:
        """The vehicle file's friction coefficient mu [-] (None when not recorded)."""
        params = self.metadata.get("vehicle_params")
        return float(params["tires"]["friction"]) if params else None

    @property
    def mass(self) -> float | None:
        """The vehicle file's mass [kg] (None when not recorded)."""
        params = self.metadata.get("vehicle_params")
        return float(params["body"]["mass"]) if params else None

    def _add_recording(self, sl: slice) -> None:
        rec = self.recording
        t = rec.t[sl]
        out: dict[str, Array] = {name: rec[name][sl] for name in ("ax", "ay") if name in rec}
        for name in ("steer", "yaw_rate", "true_beta", "true_yaw_rate"):
            if name in rec:
                out[name] = np.degrees(rec[name][sl])
        if rec.has(*(f"true_fy_{w}" for w in WHEELS), *(f"true_fz_{w}" for w in WHEELS)):
            fy = {w: rec[f"true_fy_{w}"][sl] for w in WHEELS}
            fz = {w: rec[f"true_fz_{w}"][sl] for w in WHEELS}
            for w in WHEELS:
                out[f"true_fy_{w}"], out[f"true_fz_{w}"] = fy[w], fz[w]
                out[f"true_mu_y_{w}"] = _ratio(fy[w], fz[w])
            for axle, (a, b) in _AXLES.items():
                out[f"true_fy_{axle}"] = fy[a] + fy[b]
                out[f"true_mu_y_{axle}"] = _ratio(fy[a] + fy[b], fz[a] + fz[b])
        for w in WHEELS:
            if f"true_alpha_{w}" in rec:
                out[f"true_alpha_{w}"] = np.degrees(rec[f"true_alpha_{w}"][sl])
        if rec.has("true_fx_fl", "true_fx_fr"):
            out["true_fx_front"] = rec["true_fx_fl"][sl] + rec["true_fx_fr"][sl]
        self.series.add(t, out)
        zoom: dict[str, Array] = {k: out[k] for k in ("ax", "true_fx_front") if k in out}
        if t.size and t[0] <= self.zoom.t_stop:
            self.zoom.add(t, zoom)

    def add(self, estimates: Estimates, start: int) -> None:
        """Fold in the estimates of recording rows ``start:start + len(estimates)``."""
        est = estimates
        if not self.metadata:
            self.metadata = dict(est.metadata)
        n = len(est)
        self.samples += n
        valid = est.valid
        self.valid += int(np.count_nonzero(valid))
        t = est.t
        out: dict[str, Array] = {"beta": np.degrees(est["beta"])}
        band = 2.0 * np.degrees(est["beta_std"])
        out["beta_lo"] = np.where(valid, out["beta"] - band, np.nan)
        out["beta_hi"] = np.where(valid, out["beta"] + band, np.nan)
        if "beta_kinematic" in est:
            ok = est["beta_kinematic_valid"] > 0.5 if "beta_kinematic_valid" in est else True
            out["beta_kinematic"] = np.where(ok, np.degrees(est["beta_kinematic"]), np.nan)
        for w in WHEELS:
            out[f"fz_{w}"] = est[f"fz_{w}"]
            out[f"alpha_{w}"] = np.degrees(est[f"alpha_{w}"])
        out["fx_front"] = est["fx_front"]
        if "friction_est" in est:
            out["friction_est"] = est["friction_est"]
        self._add_forces(est, valid, out)
        self.series.add(t, out, valid)
        self.series.add(t, {"invalid": (~valid).astype(float)})
        if t.size and t[0] <= self.zoom.t_stop:
            self.zoom.add(t, {"fx_front": out["fx_front"]}, valid)
        self._dead_reckon(est, start)

    def _add_forces(self, est: Estimates, valid: NDArray[np.bool_], out: dict[str, Array]) -> None:
        """F_y and mu_y per tire and per axle, with their ±2σ bands where the columns are."""
        fy = {w: est[f"fy_{w}"] for w in WHEELS}
        fz = {w: est[f"fz_{w}"] for w in WHEELS}
        for axle, (a, b) in _AXLES.items():
            fy[axle] = est[f"fy_{axle}"] if f"fy_{axle}" in est else fy[a] + fy[b]
        for key, value in fy.items():
            out[f"fy_{key}"] = value
            mu = f"mu_y_{key}"
            if mu in est:
                out[mu] = est[mu]
            else:  # an axle of an estimates file without the axle columns
                a, b = _AXLES[key]
                out[mu] = _ratio(fy[a] + fy[b], fz[a] + fz[b])
            for name in (f"fy_{key}", mu):
                if f"{name}_std" in est:
                    two = 2.0 * est[f"{name}_std"]
                    out[f"{name}_lo"] = np.where(valid, out[name] - two, np.nan)
                    out[f"{name}_hi"] = np.where(valid, out[name] + two, np.nan)

    def _dead_reckon(self, est: Estimates, start: int) -> None:
        """The CG path from the estimated Vx, Vy and yaw rate (for a log without position),
        integrated across pieces and kept every k-th sample."""
        psi0, x0, y0, t_prev = self._carry
        t = est.t
        dt = np.diff(t, prepend=t[0] if t_prev is None else t_prev)
        psi = psi0 + np.cumsum(est["yaw_rate"] * dt)
        x = x0 + np.cumsum((est["vx"] * np.cos(psi) - est["vy"] * np.sin(psi)) * dt)
        y = y0 + np.cumsum((est["vx"] * np.sin(psi) + est["vy"] * np.cos(psi)) * dt)
        if t.size:
            self._carry = (float(psi[-1]), float(x[-1]), float(y[-1]), float(t[-1]))
        index = start + np.arange(t.size)
        keep = (index % self._step == 0) | (index == len(self.recording) - 1)
        self._dead.append(np.column_stack([x[keep], y[keep]]))

    def dead_reckoned(self) -> tuple[Array, Array]:
        """The dead-reckoned CG path (x, y) [m], at most a few thousand points."""
        xy = np.concatenate(self._dead) if self._dead else np.empty((0, 2))
        return xy[:, 0], xy[:, 1]

    def path(self, x: str, y: str) -> tuple[Array, Array]:
        """The recording's x-y channels, every k-th sample."""
        return strided(self.recording[x], self._step), strided(self.recording[y], self._step)


# --- drawing ---------------------------------------------------------------------------------

def _figure(rows: int = 1, cols: int = 1, height: float = 3.2) -> tuple[Figure, np.ndarray]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(8.0, height * rows), squeeze=False,
                             constrained_layout=True)
    return fig, axes.ravel()


def _save(fig: Figure, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from sideslip.io.atomic import write_atomic

    fmt = Path(path).suffix.lstrip(".") or "png"
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format=fmt))
    finally:
        plt.close(fig)
    return path


def _line(ax: Axes, env: Envelope, name: str, scale: float = 1.0, **style: Any) -> bool:
    if name not in env:
        return False
    t, y = env.line(name)
    ax.plot(t, scale * y, **style)
    return True


def _band(ax: Axes, env: Envelope, name: str, **style: Any) -> bool:
    if f"{name}_lo" not in env:
        return False
    t, lo, hi = env.band(f"{name}_lo", f"{name}_hi")
    ax.fill_between(t, lo, hi, lw=0, **style)
    return True


def _shade_invalid(ax: Axes, data: FigureData, label: str | None = None) -> None:
    if "invalid" not in data.series:
        return
    t, bad = data.series.flag("invalid")
    if bad.any():
        ax.fill_between(t, 0, 1, where=bad, color="grey", alpha=0.2, lw=0,
                        transform=ax.get_xaxis_transform(), label=label)


def _limits(env: Envelope, names: Sequence[str]) -> tuple[float, float] | None:
    each = [robust_limits([env.valid_values(n)], extremes=env.extremes(n)) for n in names]
    found = [r for r in each if r is not None]
    return (min(r[0] for r in found), max(r[1] for r in found)) if found else None


def _beyond(env: Envelope, names: Sequence[str], lo: float, hi: float) -> str | None:
    """The extremes of the valid values of ``names`` outside [lo, hi], as "min / max"."""
    ext = np.array([env.extremes(n) for n in names]).reshape(-1, 2)
    low = np.nanmin(ext[:, 0]) if np.any(ext[:, 0] < lo) else None
    high = np.nanmax(ext[:, 1]) if np.any(ext[:, 1] > hi) else None
    if low is None and high is None:
        return None
    return " / ".join("" if v is None else f"{v:.3g}" for v in (low, high)).strip(" /")


def _follow(ax: Axes, env: Envelope, lines: Iterable[str], bands: Iterable[str] = (),
            also: Sequence[Sequence[float] | Array] = ()) -> None:
    """Scale the y axis to the valid values of ``lines`` and to the values ``also`` (each
    with :func:`~sideslip.decimate.robust_limits`), and to the ±2σ ``bands`` (their edges'
    names) as far as half the lines' span beyond them: a band far wider than the estimate
    says the estimate is unknown there, and the axis stays on the estimate. What it leaves
    out of the valid values is named on the axis."""
    lines = [n for n in lines if n in env]
    bands = [n for n in bands if n in env]
    found = [r for r in (_limits(env, lines), *(robust_limits([v]) for v in also)) if r]
    if not found:
        return
    lo, hi = min(r[0] for r in found), max(r[1] for r in found)
    band = _limits(env, bands)
    if band is not None:
        reach = 0.5 * (hi - lo)
        lo, hi = min(lo, max(band[0], lo - reach)), max(hi, min(band[1], hi + reach))
    ax.set_ylim(lo, hi)
    notes = []
    if out := _beyond(env, lines, lo, hi):
        notes.append(f"valid values off the axis: {out}")
    if out := _beyond(env, bands, lo, hi):
        notes.append(f"±2σ band off the axis: {out}")
    if notes:
        text = ax.text(0.01, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                       va="bottom", color="0.25",
                       bbox={"facecolor": "white", "alpha": 0.7, "lw": 0, "pad": 1})
        text.set_in_layout(False)


def fig_sensors(data: FigureData) -> Figure:
    """Fig 4: the maneuver (steer) and the sensor measurements."""
    fig, ax = _figure(3, 1, 2.4)
    env = data.series
    _line(ax[0], env, "steer", lw=0.8)
    ax[0].set(ylabel="road-wheel steer [deg]", title="(a) maneuver")
    _line(ax[1], env, "yaw_rate", lw=0.6, label="yaw rate [deg/s]")
    ax[1].set(ylabel="yaw rate [deg/s]", title="(b) sensor measurements")
    _line(ax[2], env, "ay", color="tab:orange", lw=0.5, label="a_y")
    _line(ax[2], env, "ax", color="tab:blue", lw=0.5, label="a_x")  # the smaller one on top
    ax[2].set(ylabel="acceleration [m/s²]", xlabel="time [s]")
    ax[2].legend(loc="upper right")
    return fig


def fig_trajectory(data: FigureData) -> Figure:
    """Fig 5: trajectory of the CG in the local frame (true and measured), or, for a log
    without position, dead-reckoned from the estimated Vx, Vy and yaw rate (labelled so)."""
    fig, ax = _figure(1, 1, 4.0)
    rec = data.recording
    if rec.has("true_pos_x", "true_pos_y"):
        ax[0].plot(*data.path("true_pos_x", "true_pos_y"), lw=1.5, label="truth")
    if rec.has("pos_x", "pos_y"):
        ax[0].plot(*data.path("pos_x", "pos_y"), lw=0.6, ls="--", label="measured")
    if rec.has("pos_x", "pos_y") or rec.has("true_pos_x", "true_pos_y"):
        ax[0].set(xlabel="X (east) [m]", ylabel="Y (north) [m]", title="trajectory of the CG")
    else:
        ax[0].plot(*data.dead_reckoned(), lw=1.0,
                   label=f"dead-reckoned from the {data.method} estimates (drifts)")
        ax[0].set(xlabel="x [m]", ylabel="y [m]", title="trajectory (no position in the log)")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].legend(fontsize=8)
    return fig


def _grid(fig: Figure, axes: Any, data: FigureData, keys: Sequence[str], draw: Any,
          ylabel: str) -> None:
    """One panel per key (a tire or an axle) drawn by ``draw(ax, key)``, time labels on the
    bottom row, one legend for the figure below it."""
    for ax, key in zip(axes, keys, strict=True):
        draw(ax, key)
        _shade_invalid(ax, data, "not valid")
        ax.set(title=_LABELS[key], ylabel=ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    labels: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    fig.legend(list(labels.values()), list(labels), loc="outside lower center",
               ncol=min(len(labels), 4), fontsize=8, frameon=False)


def _per_key(data: FigureData, column: str, truth: str, ylabel: str,
             keys: Sequence[str] = WHEELS, height: float = 2.6) -> Figure:
    """Per tire (and axle): the estimate, its ±2σ band where the estimates have it, and the
    truth where the recording has it."""
    fig, axes = _figure((len(keys) + 1) // 2, 2, height)
    env = data.series

    def draw(ax: Axes, key: str) -> None:
        color = _COLORS[key]
        _band(ax, env, f"{column}_{key}", color=color, alpha=0.25, label="estimate ±2σ")
        _line(ax, env, f"{column}_{key}", color=color, lw=1.0, label=f"estimate ({data.method})")
        _line(ax, env, f"{truth}_{key}", color="k", lw=0.8, ls="--", label="truth")
        _follow(ax, env, [f"{column}_{key}", f"{truth}_{key}"],
                [f"{column}_{key}_lo", f"{column}_{key}_hi"])

    _grid(fig, axes, data, keys, draw, ylabel)
    return fig


def fig_vertical_forces(data: FigureData) -> Figure:
    """Fig 6: vertical tire loads from the measured accelerations (Eq 1) vs truth."""
    return _per_key(data, "fz", "true_fz", "F_z [N]")


def fig_longitudinal_force(data: FigureData) -> Figure:
    """Fig 7: front longitudinal force estimate vs m a_x, (b) zoom on the first 2 s."""
    fig, ax = _figure(2, 1, 2.8)
    mass = data.mass
    for k, env in enumerate((data.series, data.zoom)):
        _line(ax[k], env, "fx_front", lw=1.2, label=f"F_x1 estimated ({data.method})")
        if mass is not None:
            _line(ax[k], env, "ax", mass, lw=0.5, alpha=0.6,
                  label="F_x model = m a_x (measured)")
        _line(ax[k], env, "true_fx_front", color="k", ls="--", lw=0.8,
              label="truth (front tires)")
        model = [mass * env.valid_values("ax")] if mass is not None and "ax" in env else []
        _follow(ax[k], env, ["fx_front", "true_fx_front"], also=model)
        ax[k].set(ylabel="F_x front [N]", xlabel="time [s]")
        ax[k].grid(alpha=0.3)
    _shade_invalid(ax[0], data)
    ax[1].set_xlim(data.zoom.t_start, data.zoom.t_stop)
    ax[0].set_title("(a) front tires longitudinal force")
    ax[1].set_title(f"(b) time interval 0-{_ZOOM:g} s")
    ax[0].legend(loc="upper right", fontsize=8)
    return fig


def fig_slip_angles(data: FigureData) -> Figure:
    """Fig 8(a): tire slip angles (Eq 3 at the estimate) vs truth."""
    return _per_key(data, "alpha", "true_alpha", "slip angle [deg]")


def fig_lateral_forces(data: FigureData) -> Figure:
    """Fig 8(b): lateral tire forces estimated (±2σ) vs truth, per tire and per axle.

    The sensors determine the axle forces (the yaw and lateral balance); the left/right split
    of an axle comes from the model's load-dependent tire, so the axle sums below the per-tire
    panels are the better-known quantity.
    """
    return _per_key(data, "fy", "true_fy", "F_y [N]", (*WHEELS, "front", "rear"), 2.5)


def fig_sideslip(data: FigureData) -> Figure:
    """Fig 9: beta estimated with its ±2σ band where valid, kinematic beta and truth; the axis
    follows the valid samples, the others are shaded."""
    fig, ax = _figure(1, 1, 4.0)
    env = data.series
    _band(ax[0], env, "beta", color="tab:blue", alpha=0.2, label="estimate ±2σ (valid)")
    _line(ax[0], env, "beta", color="tab:blue", lw=1.2, zorder=3,
          label=f"β estimated ({data.method})")
    _line(ax[0], env, "beta_kinematic", color="tab:orange", lw=0.8, label="β kinematic (Eq 20)")
    _line(ax[0], env, "true_beta", color="k", ls="--", lw=0.9, label="β truth")
    _shade_invalid(ax[0], data, "not valid")
    _follow(ax[0], env, ["beta", "beta_kinematic", "true_beta"], ["beta_lo", "beta_hi"])
    ax[0].set(xlabel="time [s]", ylabel="sideslip angle β [deg]", title="global sideslip angle")
    ax[0].grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8)
    return fig


def fig_sideslip_smoothed(causal: FigureData, smoothed: FigureData) -> Figure:
    """beta of the causal filter and of its smoother (``smooth=True``), each with its ±2σ
    band where valid, and the truth: what the samples after each one add."""
    fig, ax = _figure(1, 1, 4.0)
    for data, color, label in ((causal, "tab:blue", "causal"), (smoothed, "tab:green",
                                                                  "smoothed")):
        env = data.series
        _band(ax[0], env, "beta", color=color, alpha=0.18, label=f"{label} ±2σ (valid)")
        _line(ax[0], env, "beta", color=color, lw=1.1, zorder=3,
              label=f"β {label} ({data.method})")
    _line(ax[0], causal.series, "true_beta", color="k", ls="--", lw=0.9, label="β truth")
    _shade_invalid(ax[0], causal, "not valid")
    _follow(ax[0], causal.series, ["beta", "true_beta"], ["beta_lo", "beta_hi"])
    ax[0].set(xlabel="time [s]", ylabel="sideslip angle β [deg]",
              title="causal filter and smoother")
    ax[0].grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8)
    return fig


def fig_friction_use(data: FigureData) -> Figure:
    """Fig 10: lateral friction use mu_y = F_y / F_z (Eq 21) per tire and per axle, with the
    ±2σ band where the estimates have it, the truth, and the friction limit ±mu.

    Per tire, F_z comes from Eq 1 on the measured accelerations (noisy at the inner tire) and
    the left/right F_y split from the model; the axle's ΣF_y / ΣF_z is what the sensors
    determine. The limit is the vehicle file's mu, and the robust method's estimated friction
    when the estimates have ``friction_est``.
    """
    fig, axes = _figure(3, 2, 2.5)
    env = data.series
    mu = data.friction
    levels: list[Sequence[float] | Array] = [[-mu, mu]] if mu is not None else []
    if "friction_est" in env:
        top = env.valid_values("friction_est")
        levels.append(np.concatenate([-top, top]))

    def draw(ax: Axes, key: str) -> None:
        name = f"mu_y_{key}"
        color = _COLORS[key]
        _band(ax, env, name, color=color, alpha=0.25, label="estimate ±2σ")
        _line(ax, env, name, color=color, lw=1.0, label=f"estimate ({data.method})")
        _line(ax, env, f"true_{name}", color="k", lw=0.8, ls="--", label="truth")
        if mu is not None:
            for sign in (1.0, -1.0):
                ax.axhline(sign * mu, color="darkred", lw=0.9, ls=":",
                           label=f"friction limit ±μ = {mu:.2f} (vehicle file)"
                           if sign > 0 else None)
        if "friction_est" in env:
            for sign in (1.0, -1.0):
                _line(ax, env, "friction_est", sign, color="darkred", lw=0.6, alpha=0.6,
                      label=f"estimated friction ±μ̂ ({data.method})" if sign > 0 else None)
        _follow(ax, env, [name, f"true_{name}"], [f"{name}_lo", f"{name}_hi"], levels)

    _grid(fig, axes, data, (*WHEELS, "front", "rear"), draw, "F_y / F_z [-]")
    axes[4].set_ylabel("ΣF_y / ΣF_z [-]")
    axes[5].set_ylabel("ΣF_y / ΣF_z [-]")
    limits = np.array([ax.get_ylim() for ax in axes])
    for ax in axes:  # one scale: per tire and per axle compare at a glance
        ax.set_ylim(limits[:, 0].min(), limits[:, 1].max())
    fig.suptitle("lateral friction use per tire (above) and per axle (below)", fontsize=11)
    return fig


def paper_figures(rec: Recording, est: Estimates, out: str | Path) -> list[Path]:
    """Write Figs 4-10 as PNG files into ``out``; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = FigureData.of(rec, est)
    figures = {
        "fig04_sensors.png": fig_sensors,
        "fig05_trajectory.png": fig_trajectory,
        "fig06_vertical_forces.png": fig_vertical_forces,
        "fig07_longitudinal_force.png": fig_longitudinal_force,
        "fig08a_slip_angles.png": fig_slip_angles,
        "fig08b_lateral_forces.png": fig_lateral_forces,
        "fig09_sideslip.png": fig_sideslip,
        "fig10_friction_use.png": fig_friction_use,
    }
    return [_save(draw(data), out / name) for name, draw in figures.items()]


def fig_gg(data: FigureData) -> Figure:
    """g-g diagram: measured a_y against a_x [g], one dot per occupied cell, with the 1 g
    circle."""
    fig, ax = _figure(1, 1, 4.5)
    g = 9.80665
    rec = data.recording
    x, y = occupied_cells(rec["ay"] / g, rec["ax"] / g, cells=GG_CELLS)
    ax[0].plot(x, y, ".", ms=1.5, alpha=0.5, label="measured")
    phi = np.linspace(0, 2 * np.pi, 200)
    ax[0].plot(np.cos(phi), np.sin(phi), "k:", lw=0.8, label="1 g")
    ax[0].set(xlabel="a_y [g]", ylabel="a_x [g]", title="g-g diagram")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8)
    return fig
