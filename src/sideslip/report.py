"""One self-contained HTML page of a run: input summary, figures, metrics.

The figures are PNG (96 dpi) embedded as base64 ``data:`` URIs, so the page is one file (under
a megabyte) that any browser opens offline. Contents: the method and vehicle, the input summary
(source, duration, rate, per-channel source/rate/gaps, notes and plausibility warnings), beta
with its +-2 sigma band (kinematic beta and truth when present), the g-g diagram, the trajectory
(measured position, or dead-reckoned from the estimated velocities when the log has none,
labelled so), the sensor signals, lateral tire forces and friction use per tire and per axle,
vertical loads, and the metrics table when the recording has truth (:func:`sideslip.evaluate`).

The figures are drawn from :class:`sideslip.plots.FigureData` (a few thousand points per line,
axes that follow the valid data). :func:`estimate_report` makes the page of a log of any length
in bounded memory: the filter streams (:func:`sideslip.api.estimate_pieces`), each piece is
folded into the figure data and dropped, and only the columns the metrics need are kept for
the whole log, and only when the recording has truth to score against.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sideslip import plots
from sideslip.estimates import ESTIMATE_COLUMNS, Estimates
from sideslip.io.atomic import write_atomic
from sideslip.methods import DEFAULT_METHOD, DEFAULT_OFFSETS
from sideslip.plots import FigureData
from sideslip.recording import Recording

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from sideslip.metrics import Metrics
    from sideslip.params.noise import NoiseSpec
    from sideslip.params.vehicle import VehicleParams

_DPI = 96

#: The style sheet of every page.
PAGE_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:60rem;
margin:2rem auto;padding:0 1rem;color:#222}
h1{font-size:1.5rem}h2{font-size:1.15rem;margin-top:2rem;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:.9rem}
td,th{padding:.2rem .6rem;border-bottom:1px solid #eee;text-align:left}
td.n{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1rem 0}img{max-width:100%;height:auto}.warn{color:#a40}
"""


def png_data(fig: Figure) -> str:
    """``fig`` as a base64 PNG (for an ``<img src="data:image/png;base64,...">``), closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


#: The figures of the page: caption, whether it shows estimates, how it is drawn.
_FIGURES: list[tuple[str, bool, Callable[[FigureData], Figure]]] = [
    ("Sideslip angle β (±2σ)", True, plots.fig_sideslip),
    ("g-g diagram", False, plots.fig_gg),
    ("Trajectory", False, plots.fig_trajectory),
    ("Sensor signals", False, plots.fig_sensors),
    ("Lateral tire forces (per tire and per axle)", True, plots.fig_lateral_forces),
    ("Vertical tire loads", True, plots.fig_vertical_forces),
    ("Lateral friction use F_y/F_z (per tire and per axle)", True, plots.fig_friction_use),
]


def html_table(rows: list[list[str]], head: list[str], numeric: set[int] | None = None) -> str:
    """An HTML table of text cells (escaped); the columns in ``numeric`` right-aligned."""
    numeric = numeric or set()
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join(
        "<tr>" + "".join(f"<td{' class=n' if i in numeric else ''}>{html.escape(c)}</td>"
                         for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _summary(rec: Recording, data: FigureData) -> str:
    meta: Mapping[str, Any] = rec.metadata
    gap = rec["gap"] if "gap" in rec else np.zeros(len(rec))
    share = 100.0 * data.valid / max(data.samples, 1)
    rows = [
        ["source", rec.source],
        ["format", str(meta.get("source_format") or "canonical table")],
        ["duration", f"{rec.duration:.2f} s"],
        ["samples", f"{len(rec)} at {rec.rate:.4g} Hz"],
        ["gaps", f"{int(np.sum(gap > 0.5))} samples ({100 * float(np.mean(gap > 0.5)):.1f} %)"],
        ["valid estimates", f"{data.valid} of {data.samples} ({share:.1f} %)"],
        ["vehicle", str(data.metadata.get("vehicle", ""))],
        ["method", data.method],
    ]
    out = [html_table(rows, ["", ""])]
    info = meta.get("input")
    if info:
        ch_rows = [[name, str(i.get("source", "")), str(i.get("samples", "")),
                    f"{i.get('rate_hz', 0.0):.4g}", f"{i.get('gap_threshold_s', 0.0):.3g}",
                    str(i.get("gap_samples", 0))] for name, i in info.items()]
        out.append("<h3>Channels</h3>" + html_table(
            ch_rows, ["channel", "source", "samples", "rate [Hz]", "gap threshold [s]",
                      "samples in a gap"], {2, 3, 4, 5}))
    for key, label in (("warnings", "Warnings"), ("notes", "Notes")):
        items = meta.get(key) or []
        if items:
            cls = " class=warn" if key == "warnings" else ""
            out.append(f"<h3>{label}</h3><ul{cls}>" + "".join(
                f"<li>{html.escape(str(w))}</li>" for w in items) + "</ul>")
    return "\n".join(out)


def _metrics_html(metrics: Metrics) -> str:
    rows = [[k, f"{v:.4g}"] for k, v in metrics.values.items()]
    out = html_table(rows, ["metric", "value"], {1})
    if metrics.baselines:
        base = [[str(metrics.info.get("method", "estimate")),
                 f"{metrics['beta_rmse_deg']:.3f}", f"{metrics['beta_max_deg']:.3f}"]]
        base += [[n, f"{b['beta_rmse_deg']:.3f}", f"{b['beta_max_deg']:.3f}"]
                 for n, b in metrics.baselines.items()]
        out += "<h3>β: estimator vs baselines (same samples)</h3>" + html_table(
            base, ["β from", "RMSE [deg]", "max |error| [deg]"], {1, 2})
    return out


def render_report(recording: Recording, estimates: Estimates, *,
                  metrics: Metrics | None = None, title: str | None = None) -> str:
    """The HTML page as a string.

    Parameters
    ----------
    recording : Recording
        The input (as read: its metadata feeds the summary).
    estimates : Estimates
        Of that recording.
    metrics : Metrics, optional
        Scores; computed with :func:`sideslip.evaluate` when omitted and the recording has
        ``true_beta``.
    title : str, optional
        Page title; default the source's file name.
    """
    if metrics is None and "true_beta" in recording:
        from sideslip.api import evaluate

        metrics = evaluate(estimates, recording)
    return _page(recording, FigureData.of(recording, estimates), metrics, title)


def _smoothed_html(causal: FigureData, smoothed: FigureData, metrics: Metrics | None,
                   smoothed_metrics: Metrics | None) -> str:
    """The smoother's section: beta causal and smoothed with their bands, and their scores
    against the truth when the recording has one."""
    caption = "β of the causal filter and of its smoother (±2σ)"
    out = [f"<h2>{html.escape(caption)}, {html.escape(causal.method)}</h2>"]
    if metrics is not None and smoothed_metrics is not None:
        rows = [[name, f"{m['beta_rmse_deg']:.3f}", f"{m['beta_max_deg']:.3f}",
                 f"{100 * m['beta_coverage_2sigma']:.1f}"]
                for name, m in (("causal", metrics), ("smoothed", smoothed_metrics))]
        out.append(html_table(rows, ["β from", "RMSE [deg]", "max |error| [deg]",
                                     "inside ±2σ [%]"], {1, 2, 3}))
    out.append(f"<figure><img alt=\"{html.escape(caption, quote=True)}\" src=\"data:image/png;"
               f"base64,{png_data(plots.fig_sideslip_smoothed(causal, smoothed))}\"></figure>")
    return "\n".join(out)


def _page(recording: Recording, data: FigureData, metrics: Metrics | None,
          title: str | None, smoothed: str = "") -> str:
    name = title or f"sideslip report: {Path(recording.source).name}"
    parts = [f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
             f"<meta name=viewport content='width=device-width,initial-scale=1'>"
             f"<title>{html.escape(name)}</title><style>{PAGE_CSS}</style></head><body>",
             f"<h1>{html.escape(name)}</h1>",
             f"<p>Estimated with the <b>{html.escape(data.method)}</b> method on the "
             f"<b>{html.escape(str(data.metadata.get('vehicle', '')))}</b> vehicle.</p>",
             "<h2>Input</h2>", _summary(recording, data)]
    if metrics is not None:
        parts += ["<h2>Metrics against the truth</h2>", _metrics_html(metrics)]
    for caption, estimated, draw in _FIGURES:
        alt = html.escape(caption, quote=True)
        head = f"{caption}, {data.method}" if estimated else caption
        parts.append(f"<h2>{html.escape(head)}</h2><figure><img alt=\"{alt}\" "
                     f"src=\"data:image/png;base64,{png_data(draw(data))}\"></figure>")
        if draw is plots.fig_sideslip and smoothed:
            parts.append(smoothed)
    parts.append("</body></html>")
    return "\n".join(parts)


def write_page(page: str, path: str | Path) -> Path:
    """Write an HTML page atomically; return its path."""
    path = Path(path)

    def write(tmp: Path) -> None:
        tmp.write_text(page, encoding="utf-8")

    write_atomic(path, write)
    return path


def write_report(recording: Recording, estimates: Estimates, path: str | Path, *,
                 metrics: Metrics | None = None, title: str | None = None) -> Path:
    """Write :func:`render_report` to ``path`` atomically; return the path.

    For a long log, :func:`estimate_report` makes the same page without holding the
    whole-log estimates.
    """
    return write_page(render_report(recording, estimates, metrics=metrics, title=title), path)


#: A recording with truth of at most this many samples is estimated in one piece by
#: :func:`estimate_report` (the EKF's ``full_covariance_max_samples``: ~1.5 kB a sample).
WHOLE_TRUTH_ROWS = 100_000

def estimate_report(recording: Recording, path: str | Path,
                    vehicle: str | Path | VehicleParams = "punto", method: str = DEFAULT_METHOD,
                    noise: NoiseSpec | None = None, *, rows: int | None = None,
                    title: str | None = None,
                    progress: Callable[[int], None] | None = None,
                    smooth: bool = False, offsets: str = DEFAULT_OFFSETS) -> WrittenReport:
    """Estimate piece by piece and write the report, in memory bounded by the log's own.

    The page is :func:`write_report`'s for ``estimate(recording, vehicle, method, noise)``,
    but the estimates are never held for the whole log: each piece of the filter
    (:func:`sideslip.api.estimate_pieces`) is folded into the figure data (a few thousand
    points per line) and dropped. With truth in the recording (``true_beta``), the columns
    the metrics read (:data:`~sideslip.estimates.ESTIMATE_COLUMNS`) and the per-sample
    NEES/NIS terms (:func:`~sideslip.metrics.consistency_terms`) are kept, ~0.2 kB a sample.

    Parameters
    ----------
    recording : Recording
        The input, as read.
    path : str or Path
        The HTML file (written atomically).
    vehicle : str, Path or VehicleParams
        As for :func:`sideslip.estimate`.
    method : str
        As for :func:`sideslip.estimate`.
    noise : NoiseSpec, optional
        As for :func:`sideslip.estimate`.
    rows : int, optional
        Samples per piece: default the method's (:data:`sideslip.methods.REGISTRY`), and one
        piece for a recording with truth of at most :data:`WHOLE_TRUTH_ROWS` samples (the
        EKF keeps its covariances, for the NEES, only in a piece of that size).
    title : str, optional
        Page title; default the source's file name.
    progress : callable, optional
        Called with the number of samples just finished after each piece (a progress bar's
        ``advance``); they add up to ``len(recording)``.
    smooth : bool
        Also run the method's smoother (``smooth=True`` of :func:`sideslip.estimate`, a second
        pass over the log) and show its beta and band beside the causal filter's, with both
        scores where the recording has the truth. The rest of the page is the causal filter's.
    offsets : {"online", "off"}
        As for :func:`sideslip.estimate` (both passes).

    Returns
    -------
    WrittenReport
        The page, the samples and valid samples estimated, the estimates' metadata (incl.
        ``warnings``).

    Raises
    ------
    SideslipError
        As for :func:`sideslip.estimate`.
    """
    from sideslip.api import estimate_pieces
    from sideslip.methods import REGISTRY, check_smoother

    if smooth and method in REGISTRY:  # before the first pass, not after it
        check_smoother(method)
    truth = "true_beta" in recording
    if rows is None and truth and len(recording) <= WHOLE_TRUTH_ROWS:
        # a simulated run, short: in one piece, so the filters keep their covariances and the
        # page scores the full state's consistency, as evaluate() does
        rows = max(len(recording), 1)
    data, metrics = _fold(recording, estimate_pieces(recording, vehicle, method, noise,
                                                     rows=rows, offsets=offsets), progress)
    section = ""
    if smooth:
        smoothed, smoothed_metrics = _fold(recording, estimate_pieces(
            recording, vehicle, method, noise, rows=rows, smooth=True, offsets=offsets), None)
        section = _smoothed_html(data, smoothed, metrics, smoothed_metrics)
    page = write_page(_page(recording, data, metrics, title, section), path)
    return WrittenReport(page, data.samples, data.valid, data.metadata)


def _fold(recording: Recording, pieces: Iterator[Estimates],
          progress: Callable[[int], None] | None) -> tuple[FigureData, Metrics | None]:
    """The figure data of the estimates ``pieces`` and, with truth, their metrics; each piece
    dropped once folded in."""
    data = FigureData(recording)
    kept = _MetricColumns(recording) if "true_beta" in recording else None
    start = 0
    for piece in pieces:
        n = len(piece)
        data.add(piece, start)
        if kept is not None:
            kept.add(piece, start)
        del piece  # nothing of a piece outlives it but what was folded in
        start += n
        if progress is not None:
            progress(n)
    return data, kept.evaluate(data.metadata) if kept is not None else None


@dataclass(frozen=True)
class WrittenReport:
    """What :func:`estimate_report` wrote.

    Parameters
    ----------
    path : Path
        The page.
    rows : int
        Samples estimated.
    valid : int
        Samples marked valid.
    metadata : mapping
        The estimates' metadata (method, vehicle, ``warnings``).
    """

    path: Path
    rows: int
    valid: int
    metadata: Mapping[str, Any]


class _MetricColumns:
    """The whole-log columns :func:`sideslip.evaluate` reads, filled piece by piece, and the
    per-sample NEES/NIS terms of each piece (its state and covariance extras are dropped)."""

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        n = len(recording)
        self.columns = {name: np.empty(n) for name in ESTIMATE_COLUMNS}
        self.terms: dict[str, np.ndarray] = {}

    def add(self, piece: Estimates, start: int) -> None:
        from sideslip.metrics import consistency_terms

        rows = slice(start, start + len(piece))
        for name, column in self.columns.items():
            column[rows] = piece[name]
        for name, values in consistency_terms(piece, self.recording).items():
            self.terms.setdefault(name, np.full(len(self.recording), np.nan))[rows] = values

    def evaluate(self, metadata: Mapping[str, Any]) -> Metrics:
        from sideslip.api import evaluate

        est = Estimates(columns=self.columns, metadata=metadata, extras=self.terms)
        return evaluate(est, self.recording)
