"""The page of a fit (``sideslip identify LOG --report FIT.html``, :func:`identify_report`):
each parameter given and identified with its interval, or why the log does not determine it;
the cost per sample before and after; and the paper's EKF's beta over the log with the given
file and with the identified one (against the truth's where the log has one).
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sideslip.identification import PARAMETERS, Identified
from sideslip.metrics import max_abs, rmse
from sideslip.report import PAGE_CSS, html_table, png_data, write_page

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from sideslip.estimates import Estimates
    from sideslip.params.vehicle import VehicleParams
    from sideslip.recording import Recording

#: How each parameter is shown: its label and unit, and the factor from SI to that unit.
_SHOWN = {"cornering_stiffness_front": ("C_α front", "N/rad", 1.0),
          "cornering_stiffness_rear": ("C_α rear", "N/rad", 1.0),
          "relaxation_length": ("relaxation length σ", "m", 1.0),
          "steer_offset": ("steer offset", "deg", math.degrees(1.0))}


def _given(vehicle: VehicleParams, name: str) -> float:
    return 0.0 if name == "steer_offset" else float(getattr(vehicle.tires, name))


def fit_rows(given: VehicleParams, found: Identified) -> list[list[str]]:
    """A row per parameter: label, unit, given, identified +- 2 sigma, change, and whether it
    was determined (else why not)."""
    rows = []
    for name in PARAMETERS:
        label, unit, scale = _SHOWN[name]
        before, value, std = _given(given, name), found.values[name], found.std[name]
        # an undetermined parameter's spread says nothing: its value is where the search ended
        spread = f" ± {2 * std * scale:.3g}" if found.determined[name] else ""
        change = (f"{100 * (value / before - 1):+.1f} %" if before else
                  f"{(value - before) * scale:+.3f} {unit}")
        status = "determined" if found.determined[name] else \
            f"not determined: {found.reasons[name]}"
        rows.append([label, unit, f"{before * scale:.4g}", f"{value * scale:.4g}{spread}",
                     change, status])
    return rows


def _fig_beta(recording: Recording, runs: dict[str, Estimates]) -> Figure:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 3.6), layout="constrained")
    t = recording.t
    if "true_beta" in recording:
        ax.plot(t, np.degrees(recording["true_beta"]), color="k", lw=1.0, label="truth")
    for (label, est), color in zip(runs.items(), ("tab:blue", "tab:orange"), strict=False):
        beta = np.where(est.valid, np.degrees(est["beta"]), np.nan)
        ax.plot(t, beta, color=color, lw=0.8, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("β [deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    return fig


def _scores(recording: Recording, runs: dict[str, Estimates]) -> str:
    """beta RMSE and max error of each run on the samples valid in both."""
    truth = recording["true_beta"]
    common = np.logical_and.reduce([e.valid for e in runs.values()])
    rows = []
    for label, est in runs.items():
        err = np.degrees(est["beta"][common] - truth[common])
        inside = np.abs(err) <= 2.0 * np.degrees(est["beta_std"][common])
        rows.append([label, f"{rmse(err):.3f}", f"{max_abs(err):.3f}",
                     f"{100 * np.mean(inside):.1f}"])
    return html_table(rows, ["file", "β RMSE [deg]", "max |error| [deg]", "inside ±2σ [%]"],
                      {1, 2, 3}) + f"<p>On the {int(common.sum())} samples valid in both.</p>"


def identify_report(recording: Recording, given: VehicleParams, found: Identified,
                    path: str | Path) -> Path:
    """Write the page of a fit (module docstring) to ``path``, atomically; return the path.

    Parameters
    ----------
    recording : Recording
        The log the fit was made on (its ``true_beta``, when it has one, is shown and scored:
        on the log the fit saw, so a development figure, not a held-out one).
    given : VehicleParams
        The start file.
    found : Identified
        What :func:`sideslip.identify` returned for them.
    """
    from sideslip.api import estimate

    identified = recording.with_channels({"steer": recording["steer"] - found.steer_offset})
    runs = {"given file": estimate(recording, vehicle=given, method="ekf"),
            "identified file": estimate(identified, vehicle=found.vehicle, method="ekf")}
    name = f"sideslip identify: {Path(recording.source).name}"
    parts = [f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
             f"<meta name=viewport content='width=device-width,initial-scale=1'>"
             f"<title>{html.escape(name)}</title><style>{PAGE_CSS}</style></head><body>",
             f"<h1>{html.escape(name)}</h1>",
             f"<p>Prediction-error fit of the paper's EKF from the <b>"
             f"{html.escape(given.name)}</b> file on {found.samples} samples: cost per sample "
             f"{found.cost_given:.4f} → {found.cost:.4f} (docs/identify.md).</p>",
             "<h2>Parameters (±2σ)</h2>",
             html_table(fit_rows(given, found), ["parameter", "unit", "given", "identified",
                                                 "change", ""], {2, 3, 4})]
    if "true_beta" in recording:
        parts += ["<h2>β against the log's truth (the samples the fit saw)</h2>",
                  _scores(recording, runs)]
    caption = "β of the paper's EKF with the given and the identified file"
    parts += [f"<h2>{html.escape(caption)}</h2><figure><img alt=\"{html.escape(caption)}\" "
              f"src=\"data:image/png;base64,{png_data(_fig_beta(recording, runs))}\">"
              "</figure>", "</body></html>"]
    return write_page("\n".join(parts), path)
