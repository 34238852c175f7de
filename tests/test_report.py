"""The HTML report: one self-contained page whose every figure is a valid embedded PNG."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

import sideslip
from sideslip.report import write_report
from synthetic import canonical_recording

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.srcs: list[str] = []
        self.alts: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "img":
            a = dict(attrs)
            self.srcs.append(a.get("src") or "")
            self.alts.append(a.get("alt") or "")


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = canonical_recording()
    rec = rec.with_channels({"gap": np.zeros(len(rec))})
    est = sideslip.estimate(rec, vehicle="punto")
    return write_report(rec, est, tmp_path_factory.mktemp("report") / "report.html")


def test_every_image_is_an_embedded_png(page: Path) -> None:
    text = page.read_text()
    parser = _Images()
    parser.feed(text)
    assert len(parser.srcs) == 7
    for src in parser.srcs:
        assert src.startswith("data:image/png;base64,")
        data = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert 300 < width < 2000 and 200 < height < 2000
    assert "g-g diagram" in parser.alts and "Sideslip angle β (±2σ)" in parser.alts
    # the method that made the estimates heads the page and every figure of estimates
    assert "Estimated with the <b>robust</b> method" in text
    assert "<h2>Sideslip angle β (±2σ), robust</h2>" in text
    assert "<h2>Lateral friction use F_y/F_z (per tire and per axle), robust</h2>" in text
    # self-contained: nothing to fetch (outside the base64 payloads, where any 4 letters occur)
    markup = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert "http" not in markup.replace("https://", "")
    assert page.stat().st_size < 2_000_000


def test_summary_and_metrics_with_truth(tmp_path: Path) -> None:
    rec = canonical_recording()
    est = sideslip.estimate(rec, vehicle="punto")
    truth = rec.with_channels({"true_beta": np.zeros(len(rec))})
    text = write_report(truth, est, tmp_path / "r.html").read_text()
    assert "Metrics against the truth" in text and "beta_rmse_deg" in text
    assert "8.00 s" in text and "100 Hz" in text


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no headless chromium installed")
def test_renders_in_headless_chromium(page: Path, tmp_path: Path) -> None:
    out = subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--no-first-run",
         f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=60, check=True)
    parser = _Images()
    parser.feed(out.stdout)
    assert len(parser.srcs) == 7 and all(s.startswith("data:image/png") for s in parser.srcs)
    shot = tmp_path / "shot.png"
    subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--no-first-run",
         f"--user-data-dir={tmp_path / 'profile2'}", f"--screenshot={shot}",
         "--window-size=1200,3000", page.as_uri()], capture_output=True, timeout=60, check=True)
    assert shot.read_bytes()[:8] == PNG_MAGIC


def test_the_smoothed_beta_is_shown_beside_the_causal_one(tmp_path: Path) -> None:
    from sideslip.report import estimate_report

    rec = sideslip.simulate("slalom", duration=12.0, seed=2)
    estimate_report(rec, tmp_path / "r.html", method="ekf", smooth=True)
    text = (tmp_path / "r.html").read_text()
    assert "causal filter and of its smoother" in text
    cells = re.findall(r"<td[^>]*>(.*?)</td>", text)
    shown = {cells[i]: float(cells[i + 1]) for i, c in enumerate(cells)
             if c in ("causal", "smoothed")}
    for name, smooth in (("causal", False), ("smoothed", True)):
        metrics = sideslip.evaluate(sideslip.estimate(rec, method="ekf", smooth=smooth), rec)
        assert shown[name] == pytest.approx(metrics["beta_rmse_deg"], abs=1e-3), name
    parser = _Images()
    parser.feed(text)
    assert any("smoother" in alt for alt in parser.alts)
    assert all(base64.b64decode(s.split(",", 1)[1])[:8] == PNG_MAGIC for s in parser.srcs)


def test_a_method_without_a_smoother_is_refused_before_anything_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    from sideslip import methods
    from sideslip.errors import SideslipError
    from sideslip.report import estimate_report

    registry = dict(methods.REGISTRY)
    registry["robust"] = dataclasses.replace(registry["robust"], smoothed=None)
    monkeypatch.setattr(methods, "REGISTRY", registry)
    rec = sideslip.simulate("slalom", duration=4.0, seed=2)
    with pytest.raises(SideslipError, match="'robust' has no smoother") as err:
        estimate_report(rec, tmp_path / "r.html", method="robust", smooth=True)
    assert "\n" not in str(err.value) and not (tmp_path / "r.html").exists()
