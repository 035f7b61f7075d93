"""report.html: pictures drawn right, and the page loads its images in a real headless browser."""
import base64
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from keypose.runner import report
from keypose.engine import EngineError
from keypose.engine.skeleton import J

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


def _chromium():
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    # Not a skip: CI installs it (`make browser`), and a report never opened in a browser is untested.
    assert exe, "chromium is not installed: run `make browser` (apt-get install -y chromium)"
    return exe


def _browser(tmp_path, page, *args):
    cmd = [_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args, page.as_uri()]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _body_attrs(dom: str) -> dict:
    body = re.search(r"<body([^>]*)>", dom)
    assert body, dom[:500]
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))


def _periodic_run(n=240, period=60):
    """A motion repeating every ``period`` frames: D small when frames are a period apart."""
    phase = 2 * np.pi * np.arange(n) / period
    D = (1 - np.cos(phase[:, None] - phase[None])).astype(np.float32)
    frames = np.array([0, 15, 30, 45])
    assign = (np.arange(n) % period) // 15
    well = np.ones(n, bool)
    well[::7] = False
    conf = np.clip(0.5 + 0.5 * np.cos(phase)[:, None] * np.ones((1, J)), 0, 1)
    err = 30 + 10 * np.sin(phase)
    return D, frames, assign, well, conf, err


def test_report_loads_every_image_in_headless_chromium(tmp_path):
    from keypose.engine import pictures
    from keypose.engine.keyframes import select_keyframes
    D, frames, assign, well, conf, err = _periodic_run()
    ks = select_keyframes(D, alpha=0.95, T=10)
    matrix_png = tmp_path / "matrix.png"
    pictures.matrix_image(D, ks.frames, matrix_png)                   # as the analysis writes it
    rng = np.random.default_rng(0)
    verify = rng.integers(0, 255, (180, 640, 3), dtype=np.uint8)
    page = report.build_report(tmp_path / "report.html", title="test run", headline={"frames": 240},
                               matrices={"upper D": matrix_png, "lower D": pictures.matrix_image(D)},
                               occurrence={"upper": pictures.occurrence_graph(ks, D)},
                               per_frame_error={"refined": err, "interpolation": err + 20},
                               annotated_frames=frames, confidence=conf, verify_sheet=verify,
                               notes=["a warning"])
    html = page.read_text()
    # Self-contained: every picture is a data URI, nothing is fetched.
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == 7 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "a warning" in html

    dom = _browser(tmp_path, page, "--virtual-time-budget=10000", "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    attrs = _body_attrs(dom.stdout)
    assert attrs.get("images") == "loaded", attrs
    assert attrs.get("images-total") == "7" and attrs.get("images-ok") == "7", attrs

    shot = tmp_path / "shot.png"
    res = _browser(tmp_path, page, f"--screenshot={shot}", "--window-size=1100,2400")
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    image = cv2.imread(str(shot))
    assert image.shape[:2] == (2400, 1100)
    # The confidence strip (viridis) and the random verification sheet are colourful: a
    # page whose images failed shows white and grey only.
    saturation = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 1]
    assert (saturation > 100).mean() > 0.03


def test_browser_check_catches_a_broken_image(tmp_path):
    page = tmp_path / "broken.html"
    good = np.zeros((10, 10, 3), np.uint8)
    page.write_text(report.render_html(title="t", headline={}, sections=[
        ("s", "", [(good, "fine"), ("data:image/png;base64,AAAAnotapng", "corrupt")])]))
    dom = _browser(tmp_path, page, "--virtual-time-budget=10000", "--dump-dom")
    attrs = _body_attrs(dom.stdout)
    assert attrs.get("images") == "broken" and attrs.get("images-ok") == "1", attrs


def test_line_plot_draws_each_series_at_its_value():
    n = 100
    img = report.line_plot([("low", np.full(n, 10.0)), ("high", np.full(n, 90.0))], title="t",
                           ylim=(0, 100), size=(400, 200))
    top, ph = 30, 200 - 30 - 34
    for value, colour in ((10.0, report.PALETTE[0]), (90.0, report.PALETTE[1])):
        row = int(round(top + (1 - value / 100) * ph))
        band = img[row - 1:row + 2, 100:300].reshape(-1, 3).astype(int)
        assert (np.abs(band - np.array(colour)).sum(axis=1) < 60).mean() > 0.3, value


def test_line_plot_leaves_a_gap_at_nan():
    y = np.full(100, 50.0)
    y[40:60] = np.nan
    img = report.line_plot([("y", y)], title="", ylim=(0, 100), size=(400, 200))
    row = int(round(30 + 0.5 * (200 - 64)))
    colour = np.array(report.PALETTE[0])
    hit = (np.abs(img[row - 1:row + 2].astype(int) - colour).sum(axis=2) < 60).any(axis=0)
    x = lambda f: int(64 + f / 99 * (400 - 64 - 14))
    assert hit[x(20)] and hit[x(80)] and not hit[x(45):x(55)].any()


def test_confidence_strip_is_bright_where_confident():
    conf = np.zeros((100, J))
    conf[50:, 3] = 1.0
    img = report.confidence_image(conf, size=(400, 260))
    left, top = 90, 24
    row_h = (260 - top - 8) / J
    y = int(top + 3.5 * row_h)
    x_sure, x_none = left + int(0.75 * 300), left + int(0.25 * 300)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(int)
    assert grey[y, x_sure] > grey[y, x_none] + 100


def test_png_files_are_embedded_as_they_are(tmp_path):
    png = tmp_path / "a.png"
    cv2.imwrite(str(png), np.full((5, 7, 3), 9, np.uint8))
    page = report.build_report(tmp_path / "r.html", title="t", headline={}, verify_sheet=png)
    assert base64.b64encode(png.read_bytes()).decode() in page.read_text()
    (tmp_path / "b.png").write_text("not a png")
    with pytest.raises(EngineError, match="b.png is not a PNG"):
        report.build_report(tmp_path / "r.html", title="t", headline={}, verify_sheet=tmp_path / "b.png")


def test_bad_pictures_raise_engine_error():
    with pytest.raises(EngineError, match="confidence"):
        report.confidence_image(np.zeros((10, 3)))
    with pytest.raises(EngineError, match="cannot encode"):
        report.png_bytes(np.zeros((4, 4), np.float32))
