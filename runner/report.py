"""``report.html``: one self-contained page that shows a run to a person.

The page holds the distance matrices, the keyframe contact sheet and occurrence graph
(the paper's Fig. 3, 4 and 6, drawn by :mod:`engine.pictures`), the per-frame error against
the truth when there is one and the per-frame confidence of the 2D joints (drawn here), and
the verification contact sheet (reconstruction seen from the reference camera beside the
reference render, Fig. 11, rendered by :mod:`addon.verify`).

Every picture is PNG (drawn with OpenCV/numpy, never matplotlib) embedded as a base64 data URI, so
the file can be mailed or archived on its own.  A small script marks ``<body>`` with
``data-images="loaded"`` once every image decoded (``"broken"`` otherwise), which is
what the headless-browser test reads.  No bpy here: the batch and the tests call it alike.
"""
from __future__ import annotations

import base64
import html
import time
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence

import cv2
import numpy as np

from ..engine import EngineError
from ..engine.fileio import atomic_write_bytes
from ..engine.skeleton import JOINT_NAMES

# BGR colours of the series drawn in plots (colour-blind-safe Okabe-Ito palette).
PALETTE = ((178, 114, 0), (0, 94, 213), (115, 158, 0), (167, 121, 204), (66, 228, 240), (233, 180, 86))
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_GRID = (225, 225, 225)
_AXIS = (60, 60, 60)


# ------------------------------------------------------------------------------ pictures
def png_bytes(image: np.ndarray) -> bytes:
    """Encode a ``(H, W)`` or ``(H, W, 3)`` uint8 BGR image as PNG."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or min(image.shape[:2]) < 1:
        raise EngineError(f"report: cannot encode an image of shape {image.shape} and dtype {image.dtype}")
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise EngineError(f"report: PNG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def data_uri(image: np.ndarray) -> str:
    """``data:image/png;base64,...`` of an image."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(image)).decode("ascii")


def _nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """Round tick values (1, 2, 5 x 10^k steps) covering ``[lo, hi]``."""
    if not np.isfinite(lo) or not np.isfinite(hi) or hi <= lo:
        return np.array([lo]) if np.isfinite(lo) else np.array([0.0])
    raw = (hi - lo) / max(count, 1)
    mag = 10.0 ** np.floor(np.log10(raw))
    step = mag * min((m for m in (1, 2, 5, 10) if m * mag >= raw), default=10)
    start = np.ceil(lo / step) * step
    return np.arange(start, hi + 0.5 * step, step)


def _fmt(v: float) -> str:
    v = float(np.round(v, 9)) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{v:.0f}" if abs(v) >= 10 or v == int(v) else f"{v:.2g}"


def line_plot(series: Sequence[tuple], *, title: str, ylabel: str = "", size=(960, 260),
              marks: Optional[Iterable[int]] = None, ylim: Optional[tuple] = None,
              points: bool = False) -> np.ndarray:
    """Draw curves over frames.

    Parameters
    ----------
    series : sequence of (label, y) with y of shape (N,)
        One curve per entry, x = frame index; NaN leaves a gap.
    title, ylabel : str
    size : (width, height) px
    marks : frame indices drawn as faint vertical lines (e.g. the annotated keyframes)
    ylim : (lo, hi) or None for the data's range
    points : draw dots instead of lines (for an occurrence graph)

    Returns
    -------
    image : ndarray of shape (height, width, 3), uint8 BGR
    """
    width, height = size
    left, right, top, bottom = 64, 14, 30, 34
    img = np.full((height, width, 3), 255, np.uint8)
    n = max((len(y) for _, y in series), default=0)
    finite = np.concatenate([np.asarray(y, float)[np.isfinite(y)] for _, y in series] or [np.zeros(0)])
    if ylim is None:
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        lo = min(lo, 0.0) if lo >= 0 else lo
    else:
        lo, hi = ylim
    if hi <= lo:
        hi = lo + 1.0
    pw, ph = width - left - right, height - top - bottom

    def to_px(x, y):
        px = left + (np.asarray(x, float) / max(n - 1, 1)) * pw
        py = top + (1.0 - (np.asarray(y, float) - lo) / (hi - lo)) * ph
        return px, py

    for v in _nice_ticks(lo, hi):
        _, py = to_px(0, v)
        cv2.line(img, (left, int(py)), (left + pw, int(py)), _GRID, 1)
        cv2.putText(img, _fmt(v), (4, int(py) + 4), _FONT, 0.38, _AXIS, 1, cv2.LINE_AA)
    for v in _nice_ticks(0, max(n - 1, 1), 10):
        px, _ = to_px(v, lo)
        cv2.line(img, (int(px), top + ph), (int(px), top + ph + 4), _AXIS, 1)
        cv2.putText(img, f"{int(v)}", (int(px) - 10, top + ph + 16), _FONT, 0.38, _AXIS, 1, cv2.LINE_AA)
    for f in (marks if marks is not None else ()):
        px, _ = to_px(f, lo)
        cv2.line(img, (int(px), top), (int(px), top + ph), (200, 200, 255), 1)
    cv2.rectangle(img, (left, top), (left + pw, top + ph), _AXIS, 1)

    for s, (label, y) in enumerate(series):
        y = np.asarray(y, float)
        colour = PALETTE[s % len(PALETTE)]
        px, py = to_px(np.arange(len(y)), np.clip(y, lo, hi))
        ok = np.isfinite(y)
        if points:
            for x0, y0 in zip(px[ok], py[ok]):
                cv2.circle(img, (int(round(x0)), int(round(y0))), 2, colour, -1)
        else:
            # Split at NaN so a gap in the data is a gap in the line.
            runs = np.split(np.arange(len(y)), np.flatnonzero(np.diff(ok.astype(int)) != 0) + 1)
            for run in runs:
                if run.size and ok[run[0]]:
                    pts = np.stack([px[run], py[run]], axis=1).round().astype(np.int32)
                    if len(pts) == 1:
                        cv2.circle(img, tuple(int(v) for v in pts[0]), 2, colour, -1)
                    else:
                        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        lx = left + 8 + 170 * s
        cv2.line(img, (lx, 14), (lx + 18, 14), colour, 2)
        cv2.putText(img, label, (lx + 22, 18), _FONT, 0.42, _AXIS, 1, cv2.LINE_AA)
    cv2.putText(img, title, (width - right - 9 * len(title), 18), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if ylabel:
        cv2.putText(img, ylabel, (4, top - 8), _FONT, 0.38, _AXIS, 1, cv2.LINE_AA)
    cv2.putText(img, "frame", (left + pw - 40, height - 4), _FONT, 0.38, _AXIS, 1, cv2.LINE_AA)
    return img


def confidence_image(confidence: np.ndarray, *, size=(960, 260)) -> np.ndarray:
    """Per-frame, per-joint confidence as a heat strip (bright = sure), joints as rows.

    Parameters
    ----------
    confidence : ndarray of shape (N, J) in [0, 1]

    Returns
    -------
    image : ndarray of shape (size[1], size[0], 3), uint8 BGR
    """
    conf = np.asarray(confidence, float)
    if conf.ndim != 2 or conf.shape[1] != len(JOINT_NAMES):
        raise EngineError(f"report: confidence has shape {conf.shape}, expected (N, {len(JOINT_NAMES)})")
    width, height = size
    left, top = 90, 24
    img = np.full((height, width, 3), 255, np.uint8)
    grey = (np.clip(np.nan_to_num(conf.T, nan=0.0), 0, 1) * 255).astype(np.uint8)
    strip = cv2.applyColorMap(cv2.resize(grey, (width - left - 10, height - top - 8),
                                         interpolation=cv2.INTER_NEAREST if conf.shape[0] < width else cv2.INTER_AREA),
                              cv2.COLORMAP_VIRIDIS)
    img[top:top + strip.shape[0], left:left + strip.shape[1]] = strip
    row_h = strip.shape[0] / len(JOINT_NAMES)
    for j, name in enumerate(JOINT_NAMES):
        cv2.putText(img, name, (4, int(top + (j + 0.75) * row_h)), _FONT, 0.34, _AXIS, 1, cv2.LINE_AA)
    cv2.putText(img, f"confidence per joint over {conf.shape[0]} frames (yellow = 1, purple = 0)",
                (left, 16), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


# ------------------------------------------------------------------------------ the page
_STYLE = """
body{font-family:system-ui,sans-serif;margin:24px auto;max-width:1000px;color:#222}
h1{font-size:22px} h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ddd}
table{border-collapse:collapse} td,th{padding:3px 10px;border-bottom:1px solid #eee;text-align:left}
img{max-width:100%;display:block;margin:6px 0} figure{margin:10px 0}
figcaption{font-size:13px;color:#555} .row{display:flex;gap:12px;flex-wrap:wrap}
.row figure{flex:1 1 300px} p.note{font-size:13px;color:#555}
"""
# Marks <body> once every <img> decoded, so a headless browser can tell a page whose
# pictures loaded from one that shows broken-image icons.
_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.dataset.imagesTotal = imgs.length;
  document.body.dataset.imagesOk = ok;
  document.body.dataset.images = (ok === imgs.length) ? 'loaded' : 'broken';
});
"""


def _png_file_uri(path: Path) -> str:
    data = Path(path).read_bytes()
    if not data.startswith(b"\x89PNG"):
        raise EngineError(f"report: {path} is not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _figure(image, caption: str, alt: str) -> str:
    """One embedded picture: an array, a PNG file (embedded as it is) or a ready data URI."""
    if isinstance(image, Path):
        src = _png_file_uri(image)
    elif isinstance(image, str):
        src = image
    else:
        src = data_uri(image)
    return (f'<figure><img src="{src}" alt="{html.escape(alt)}">'
            f'<figcaption>{html.escape(caption)}</figcaption></figure>')


def render_html(*, title: str, headline: Mapping[str, str], sections: Sequence[tuple]) -> str:
    """Assemble the page.

    Parameters
    ----------
    title : str
    headline : mapping of label -> value text, shown as the first table
    sections : sequence of (heading, note, figures) where figures is a sequence of
        (image or data URI, caption) shown side by side

    Returns
    -------
    str, the HTML document
    """
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_STYLE}</style><script>{_SCRIPT}</script></head><body>",
             f"<h1>{html.escape(title)}</h1><table>"]
    parts += [f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in headline.items()]
    parts.append("</table>")
    for heading, note, figures in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2>")
        if note:
            parts.append(f"<p class='note'>{html.escape(note)}</p>")
        parts.append("<div class='row'>" + "".join(_figure(im, cap, heading) for im, cap in figures) + "</div>")
    parts.append(f"<p class='note'>Written {time.strftime('%Y-%m-%d %H:%M:%S')} by Keypose Mocap.</p></body></html>")
    return "".join(parts)


def _common_ylim(per_frame: Mapping[str, np.ndarray]) -> tuple:
    finite = np.concatenate([np.asarray(v, float)[np.isfinite(v)] for v in per_frame.values()] or [np.zeros(1)])
    return (min(0.0, float(finite.min())), float(finite.max()) if finite.size else 1.0)


def build_report(path, *, title: str, headline: Mapping[str, str],
                 matrices: Optional[Mapping[str, object]] = None,
                 occurrence: Optional[Mapping[str, object]] = None,
                 keyframe_sheets: Optional[Mapping[str, object]] = None,
                 per_frame_error: Optional[Mapping[str, np.ndarray]] = None,
                 annotated_frames: Optional[np.ndarray] = None,
                 confidence: Optional[np.ndarray] = None,
                 verify_sheet=None, notes: Sequence[str] = (), extra: Sequence[tuple] = ()) -> Path:
    """Write ``report.html`` with every picture embedded.

    Pictures are (H, W, 3) uint8 arrays or PNG file paths (``Path``): the distance matrices,
    occurrence graphs and keyframe contact sheets come drawn by :mod:`engine.pictures`
    (through the analysis), the verification sheet by :mod:`addon.verify`; the per-frame
    plots are drawn here.

    Parameters
    ----------
    path : output file
    title : str
    headline : mapping label -> text (frames, keyframes, share annotated, errors, time)
    matrices : mapping caption -> picture of a distance matrix D (paper Fig. 3)
    occurrence : mapping caption -> occurrence graph (paper Fig. 6)
    keyframe_sheets : mapping caption -> keyframe contact sheet (paper Fig. 4)
    per_frame_error : mapping label -> (N,) PA-MPJPE in mm (e.g. refined, interpolation alone)
    annotated_frames : (K,) frames drawn as marks on the per-frame plots
    confidence : (N, J) confidence of the 2D joints
    verify_sheet : picture, reconstruction from the reference camera beside the reference view
    notes : lines shown under the headline (warnings, files not written)
    extra : more (heading, note, figures) sections

    Returns
    -------
    Path of the written file.
    """
    sections = []
    if notes:
        sections.append(("Notes", " | ".join(notes), []))
    if matrices:
        sections.append(("Distance matrices",
                         "Pose distance between every pair of frames; dark = same pose. Dark off-diagonal "
                         "stripes are repeated actions (paper Fig. 3); ticks mark the keyframes.",
                         list((im, cap) for cap, im in matrices.items())))
    if occurrence:
        sections.append(("Keyframe occurrence", "The keyframe that represents each frame (paper Fig. 6).",
                         list((im, cap) for cap, im in occurrence.items())))
    if keyframe_sheets:
        sections.append(("Keyframes", "The keyframes annotated (paper Fig. 4).",
                         list((im, cap) for cap, im in keyframe_sheets.items())))
    if per_frame_error:
        from .lift_compare import plot_groups      # the old lift beside the new, when both ran
        groups = plot_groups(per_frame_error)
        ylim = _common_ylim(per_frame_error) if len(groups) > 1 else None
        sections.append(("Error against the truth",
                         "Per-frame PA-MPJPE (mm); red lines are the annotated keyframes."
                         + (" The same 2D joints with Taylor's key poses (the old lift) beside the MAP lift's, "
                            "on one scale." if len(groups) > 1 else ""),
                         [(line_plot(series, title=title, ylabel="mm", marks=annotated_frames, ylim=ylim), title)
                          for title, series in groups]))
    if confidence is not None:
        # Missing joints count as 0: the mean says how much of the body the frame has.
        mean = np.nan_to_num(np.asarray(confidence, float), nan=0.0).mean(axis=1)
        sections.append(("Confidence of the 2D joints", "",
                         [(confidence_image(confidence), "per joint"),
                          (line_plot([("mean over joints", mean)], title="mean confidence", ylim=(0, 1),
                                     marks=annotated_frames), "mean")]))
    if verify_sheet is not None:
        sections.append(("Verification from the reference camera",
                         "Reference view | reconstruction rendered from the reference camera | input frame "
                         "with its 2D joints (paper Fig. 11 and 12).", [(verify_sheet, "verification contact sheet")]))
    sections += list(extra)
    page = render_html(title=title, headline=headline, sections=sections)
    path = atomic_write_bytes(Path(path), page.encode("utf-8"))
    _readable(path)
    return path


def _readable(path: Path) -> None:
    """Atomic writes go through mkstemp (mode 0600); a report is meant to be shared."""
    import os
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)
