"""Shaded previews of a hand mesh: a numpy/OpenCV painter's-algorithm renderer.

No rasteriser dependency: triangles are sorted far-to-near and filled with OpenCV, with
Lambert shading from a head light plus an ambient term. Good enough to see that a mesh looks
like a hand and that poses do what they should.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ._model import HandModel


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R_wc, t_wc), OpenCV convention, of a camera at ``eye`` facing ``target``.

    ``up`` is the world direction that appears upwards in the image.
    """
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r_wc = np.stack([x, y, z])
    return r_wc, -r_wc @ eye


def render_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    r_wc: np.ndarray,
    t_wc: np.ndarray,
    *,
    size: int = 512,
    fov_deg: float = 30.0,
    color: tuple[float, float, float] = (0.86, 0.67, 0.55),
    background: tuple[int, int, int] = (255, 255, 255),
    highlight: np.ndarray | None = None,
) -> np.ndarray:
    """RGB uint8 image [size, size, 3] of the mesh seen by a pinhole camera.

    ``highlight`` optionally lists vertex ids drawn as small dots on top (e.g. contact zones).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    cam = v @ np.asarray(r_wc).T + np.asarray(t_wc)
    focal = 0.5 * size / np.tan(np.deg2rad(fov_deg) / 2)
    z = np.maximum(cam[:, 2], 1e-6)
    uv = np.stack([focal * cam[:, 0] / z + size / 2, focal * cam[:, 1] / z + size / 2], -1)
    tri = cam[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    view = tri.mean(axis=1)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    facing = -(normals * view).sum(1)  # > 0 for faces turned toward the camera
    img = np.zeros((size, size, 3), dtype=np.uint8)
    img[:] = background
    order = np.argsort(-tri[:, :, 2].mean(1))
    base = np.array(color)
    shift = 4
    for i in order:
        if facing[i] <= 0:
            continue
        shade = 0.25 + 0.75 * facing[i] ** 0.8
        c = np.clip(base * shade * 255, 0, 255).astype(int)
        pts = np.round(uv[f[i]] * (1 << shift)).astype(np.int32)
        cv2.fillConvexPoly(img, pts, tuple(int(x) for x in c[::-1]), cv2.LINE_AA, shift)
    if highlight is not None:
        for i in np.asarray(highlight):
            if cam[i, 2] > 0:
                p = tuple(int(x) for x in np.round(uv[i]))
                cv2.circle(img, p, 2, (40, 40, 200), -1, cv2.LINE_AA)
    return img[:, :, ::-1].copy()  # OpenCV draws BGR


def preview_views(vertices: np.ndarray, faces: np.ndarray, *, size: int = 400) -> np.ndarray:
    """Three views side by side (palm, back, three-quarter from the thumb side) of a hand in
    the canonical frame, fingers pointing up."""
    v = np.asarray(vertices)
    centre = 0.5 * (v.min(0) + v.max(0))
    radius = 1.25 * np.linalg.norm(v.max(0) - v.min(0)) / 2
    dist = radius / np.tan(np.deg2rad(15))
    views = [
        (np.array([0.0, -1.0, 0.0]), np.array([-1.0, 0.0, 0.0])),  # palm side
        (np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])),  # back of the hand
        (np.array([0.25, -0.6, 0.76]), np.array([-1.0, 0.0, 0.0])),  # thumb side, 3/4
    ]
    tiles = []
    for direction, up in views:
        direction = direction / np.linalg.norm(direction)
        r_wc, t_wc = look_at(centre + dist * direction, centre, up)
        tiles.append(render_mesh(v, faces, r_wc, t_wc, size=size))
    return np.concatenate(tiles, axis=1)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB uint8 image to PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.asarray(image)[:, :, ::-1]):
        raise OSError(f"could not write PNG to {path}")
    return path


def render_model_preview(model: HandModel, vertices: np.ndarray, *, size: int = 400) -> np.ndarray:
    """`preview_views` of posed ``vertices`` of ``model``."""
    return preview_views(np.asarray(vertices), model.faces, size=size)


def render_preset_poses(model: HandModel, out_dir: str | Path, *, size: int = 400) -> list[Path]:
    """Render `PRESET_POSES` (open, fist, pinch) to ``hand_<pose>.png`` plus a combined sheet.

    Left hands are mirrored into a right hand's view so the same cameras frame them.
    """
    import jax.numpy as jnp

    from ._forward import hand_forward
    from ._poses import PRESET_POSES, preset_pose

    out_dir = Path(out_dir)
    written, rows = [], []
    flip = np.array([-1.0, 1.0, 1.0]) if model.side == "left" else np.ones(3)
    faces = model.faces if model.side == "right" else model.faces[:, ::-1]
    for name in PRESET_POSES:
        pose = preset_pose(model, name)
        out = hand_forward(model, jnp.zeros(10), pose, jnp.zeros(3), jnp.zeros(3))
        image = preview_views(np.asarray(out.vertices) * flip, faces, size=size)
        written.append(write_png(out_dir / f"hand_{name}.png", image))
        rows.append(image)
    written.append(write_png(out_dir / "hand_preview.png", np.concatenate(rows, axis=0)))
    return written
