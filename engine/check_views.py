"""3D a user can check with one camera: the reconstruction seen from the side and from above.

Real footage has no second camera, so a knee that comes out 35 cm toward the camera looks
right in the input view.  Two virtual orthographic views show it: a *side* view looking along
the person's hip axis (depth becomes horizontal) and a *top* view looking down (depth becomes
vertical), both placed from the person's median facing over the clip so they do not swing with
each frame.  Each picture is the input frame with its 2D joints | side | top, each view at one
scale for the whole clip (motion compares across frames).  Drawn with OpenCV: no Blender.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .skeleton import JOINT_INDEX, LINKS

RIGHT_COLOUR, LEFT_COLOUR, MID_COLOUR = (60, 60, 230), (60, 200, 60), (230, 200, 60)  # BGR


def facing_axes(joints_3d: np.ndarray) -> np.ndarray:
    """(3, 3) rows: the person's left (hip axis), up, forward, from the median over frames.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, 15, 3)
        Camera frame: x right, y down, z away from the camera.

    Returns
    -------
    ndarray of shape (3, 3)
        Orthonormal rows ``left``, ``up`` (= -y), ``forward``; left and forward horizontal.

    Examples
    --------
    >>> import numpy as np
    >>> from keypose.engine.skeleton import JOINT_INDEX
    >>> x = np.zeros((1, 15, 3))
    >>> x[0, JOINT_INDEX["l_hip"]], x[0, JOINT_INDEX["r_hip"]] = (1, 0, 0), (-1, 0, 0)   # facing the camera
    >>> np.round(facing_axes(x), 6)[2]            # forward points toward the camera (-z)
    array([ 0.,  0., -1.])
    """
    X = np.asarray(joints_3d, float)
    hips = X[:, JOINT_INDEX["l_hip"]] - X[:, JOINT_INDEX["r_hip"]]
    hips = hips[np.isfinite(hips).all(axis=1)]
    left = np.median(hips, axis=0) if len(hips) else np.array([1.0, 0.0, 0.0])
    left[1] = 0.0
    if np.linalg.norm(left) < 1e-9:
        left = np.array([1.0, 0.0, 0.0])
    left /= np.linalg.norm(left)
    up = np.array([0.0, -1.0, 0.0])
    forward = np.cross(left, up)       # left x up: facing the camera when left is +x
    return np.stack([left, up, forward])


VIEWS = ("side", "top")
MARGIN = 0.85
"""Share of a view's tile the clip's whole motion spans."""


def view_basis(axes: np.ndarray, view: str) -> np.ndarray:
    """(3, 3) rows: a view's image right, image up and the direction toward its viewer.

    Parameters
    ----------
    axes : ndarray of shape (3, 3)
        :func:`facing_axes` rows ``left``, ``up``, ``forward`` (camera frame).
    view : {'side', 'top'}
        ``side``: the person's front to the right, up up (seen from their right-hand side);
        ``top``: seen from above, their left to the right and their front down the image.

    Returns
    -------
    ndarray of shape (3, 3)
        Right-handed rows (right x up = toward the viewer): a camera's x, y and z axes with
        Blender's convention (looking down its -z).
    """
    left, up, forward = np.asarray(axes, float)
    right, image_up = (forward, up) if view == "side" else (left, -forward)
    return np.stack([right, image_up, np.cross(right, image_up)])


def _project(points: np.ndarray, axes: np.ndarray, view: str) -> np.ndarray:
    """(..., 2) view coordinates (right, up) of camera-frame points."""
    return np.asarray(points, float) @ view_basis(axes, view)[:2].T


def view_extent(joints_3d: np.ndarray, axes: np.ndarray, view: str) -> tuple:
    """``(centre (2,), span)``: the middle and the larger side of the clip's motion in a view."""
    p = _project(np.asarray(joints_3d, float), axes, view).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    lo, hi = (p.min(axis=0), p.max(axis=0)) if len(p) else (np.zeros(2), np.ones(2))
    return 0.5 * (lo + hi), float(max((hi - lo).max(), 1e-9))


def view_camera(joints_3d: np.ndarray, axes: np.ndarray, view: str) -> dict:
    """An orthographic camera that sees what the check picture's view shows.

    Parameters
    ----------
    joints_3d : ndarray of shape (N, 15, 3)
    axes : ndarray of shape (3, 3)
        :func:`facing_axes`.
    view : {'side', 'top'}

    Returns
    -------
    dict
        ``basis (3, 3)`` (:func:`view_basis`), ``target (3,)`` the point at the tile's centre
        (at the motion's mean depth along the view), ``width`` of the square it sees (the
        motion spans :data:`MARGIN` of it), ``depth`` of the motion along the view.
    """
    X = np.asarray(joints_3d, float).reshape(-1, 3)
    X = X[np.isfinite(X).all(axis=1)]
    basis = view_basis(axes, view)
    centre, span = view_extent(X, axes, view)
    toward = X @ basis[2] if len(X) else np.zeros(1)
    target = centre[0] * basis[0] + centre[1] * basis[1] + 0.5 * (toward.min() + toward.max()) * basis[2]
    return {"basis": basis, "target": target, "width": span / MARGIN, "depth": float(np.ptp(toward))}


def _draw_skeleton(canvas, pts2d: np.ndarray, thickness: int = 2) -> None:
    for a, b in LINKS:
        pa, pb = pts2d[a], pts2d[b]
        if not (np.isfinite(pa).all() and np.isfinite(pb).all()):
            continue
        name = _names()[b]
        colour = RIGHT_COLOUR if name.startswith("r_") else LEFT_COLOUR if name.startswith("l_") else MID_COLOUR
        cv2.line(canvas, tuple(int(round(v)) for v in pa), tuple(int(round(v)) for v in pb), colour, thickness,
                 cv2.LINE_AA)


def _names():
    from .skeleton import JOINT_NAMES
    return JOINT_NAMES


def view_frames(joints_3d: np.ndarray, axes: np.ndarray, size: int):
    """Per view, a function from camera-frame joints (15, 3) to tile pixels, one scale for the clip."""
    out = {}
    for view in VIEWS:
        centre, span = view_extent(joints_3d, axes, view)
        scale = MARGIN * size / span

        def to_px(X, view=view, scale=scale, centre=centre):
            q = _project(np.asarray(X, float), axes, view)
            return np.stack([size / 2 + (q[:, 0] - centre[0]) * scale, size / 2 - (q[:, 1] - centre[1]) * scale], 1)
        out[view] = to_px
    return out


def check_picture(image: np.ndarray, joints_2d: np.ndarray, joints_3d: np.ndarray, views: dict,
                  frame: int) -> np.ndarray:
    """(H, W + 2H, 3) uint8: the input frame with its 2D joints | side view | top view.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR, or None (a grey tile)
    joints_2d : ndarray of shape (15, 2)
    joints_3d : ndarray of shape (15, 3)
    views : dict
        :func:`view_frames` for the tile size H.
    frame : int
        Shown in the corner.
    """
    h = image.shape[0] if image is not None else 256
    left = image.copy() if image is not None else np.full((h, h, 3), 90, np.uint8)
    _draw_skeleton(left, np.asarray(joints_2d, float))
    tiles = [left]
    for view in ("side", "top"):
        tile = np.full((h, h, 3), 245, np.uint8)
        cv2.line(tile, (h // 2, 0), (h // 2, h), (215, 215, 215), 1)
        cv2.line(tile, (0, h // 2), (h, h // 2), (215, 215, 215), 1)
        _draw_skeleton(tile, views[view](joints_3d))
        label = "side (the person's front to the right)" if view == "side" else "top (the person's front down)"
        cv2.putText(tile, label, (6, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
        tiles.append(tile)
    out = np.hstack(tiles)
    cv2.putText(out, f"frame {frame}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.putText(out, f"frame {frame}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def write_check_views(source, joints_2d: np.ndarray, joints_3d: np.ndarray, folder, every: int,
                      first_frame: int = 0, columns: int = 2) -> dict:
    """Write ``check_XXXXX.png`` every ``every`` frames and ``check_sheet.png`` into ``folder``.

    Parameters
    ----------
    source : FrameSource (the run's frames)
    joints_2d : ndarray of shape (N, 15, 2)
    joints_3d : ndarray of shape (N, 15, 3)
    folder : path
    every : int
    first_frame : int
        Video number of row 0 (file names and captions use the video's numbering).
    columns : int
        Pictures per row of the sheet.

    Returns
    -------
    dict
        ``{"frames": [paths], "sheet": path}``.
    """
    from .fileio import atomic_write_bytes
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = len(joints_3d)
    picks = list(range(0, n, max(1, int(every))))
    h = int(source.size[1])
    views = view_frames(joints_3d, facing_axes(joints_3d), h)
    pics, paths = [], []
    for i in picks:
        pic = check_picture(source.read(i), joints_2d[i], joints_3d[i], views, first_frame + i)
        path = folder / f"check_{first_frame + i:05d}.png"
        atomic_write_bytes(path, cv2.imencode(".png", pic)[1].tobytes())
        pics.append(pic)
        paths.append(path)
    rows = [np.hstack(pics[r:r + columns] + [np.zeros_like(pics[0])] * (columns - len(pics[r:r + columns])))
            for r in range(0, len(pics), columns)]
    sheet = np.vstack(rows)
    if sheet.shape[1] > 2400:  # a sheet a browser shows at once
        f = 2400 / sheet.shape[1]
        sheet = cv2.resize(sheet, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    sheet_path = folder / "check_sheet.png"
    atomic_write_bytes(sheet_path, cv2.imencode(".png", sheet)[1].tobytes())
    return {"frames": paths, "sheet": sheet_path}
