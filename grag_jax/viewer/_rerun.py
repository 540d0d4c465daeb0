"""The viewer's layers as a Rerun recording (``.rrd``), for tools built on Rerun.

Entity tree, on the ``frame`` timeline (sequence time) with the world in the sequence's frame
(OpenCV camera axes, so "down" is +y)::

    world/camera                    camera-to-world transform per frame
    world/camera/image              pinhole (K) and the input frame (JPEG)
    world/<key>/hand                posed hand mesh, in the layer's colour
    world/<key>/joints, /bones      the 21 joints and the skeleton
    world/<key>/hand_<side>, /joints_<side>, /bones_<side>
                                    the other hand of a two-hand layer, in a lighter shade
    world/<key>/object              object pose per frame (translation, scale * rotation)
    world/<key>/object/splats       the Gaussian asset as ellipsoids (logged once, static)
    metrics/<name>/<key>            per-frame numbers (loss, CD_h, errors) as scalars
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._app import _BONES, layer_key
from ._scene import ViewerScene

__all__ = ["write_recording"]

#: Splats logged per object (the most opaque); ellipsoids are heavy in Rerun's viewer.
RERUN_SPLATS = 6000


def write_recording(scene: ViewerScene, out: str | Path, *, progress: bool = True) -> Path:
    """Write every layer over time to the Rerun file ``out`` (atomically). Returns ``out``."""
    import cv2
    import rerun as rr
    from tqdm import tqdm

    from ._splats import most_opaque

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.partial.rrd")
    rec = rr.RecordingStream("grag_jax")
    rec.save(str(tmp))
    try:
        reader = scene.sequence
        w, h = int(reader.meta.width), int(reader.meta.height)
        rec.log("world", rr.ViewCoordinates.RDF, static=True)
        s = scene.splats
        keep = most_opaque(s.opacities, RERUN_SPLATS)
        quat_xyzw = _axes_to_xyzw(s.axes[keep])
        half = np.linalg.norm(s.axes[keep], axis=1)  # per-axis std (column norms)
        idx = np.asarray(_BONES)
        for la in scene.layers:
            key = layer_key(la.name)
            if la.kind == "result":
                colors = (s.colors[keep] * 255).astype(np.uint8)
            else:
                colors = np.broadcast_to(np.asarray(la.color, np.uint8), (len(keep), 3))
            rec.log(
                f"world/{key}/object/splats",
                rr.Ellipsoids3D(
                    centers=s.centers[keep],
                    half_sizes=1.5 * half,
                    quaternions=quat_xyzw,
                    colors=colors,
                    fill_mode="solid",
                ),
                static=True,
            )
        frames = range(scene.num_frames)
        for i in tqdm(frames, desc="rerun recording", unit="frame", disable=not progress):
            rec.set_time("frame", sequence=i)
            R_cw = reader.R_wc[i].T
            rec.log(
                "world/camera",
                rr.Transform3D(translation=-R_cw @ reader.t_wc[i], mat3x3=R_cw),
            )
            rec.log(
                "world/camera/image",
                rr.Pinhole(image_from_camera=reader.K[i], resolution=[w, h]),
            )
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(scene.frame_rgb(i), cv2.COLOR_RGB2BGR))
            if ok:
                rec.log(
                    "world/camera/image",
                    rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"),
                )
            for la in scene.layers:
                key = layer_key(la.name)
                for side, (verts, joints) in la.hands.items():
                    suffix = "" if side == la.side else f"_{side}"
                    color = la.hand_color(side)
                    rec.log(
                        f"world/{key}/hand{suffix}",
                        rr.Mesh3D(
                            vertex_positions=verts[i],
                            triangle_indices=scene.faces(side),
                            albedo_factor=np.asarray(color, np.uint8),
                        ),
                    )
                    j = joints[i]
                    rec.log(
                        f"world/{key}/joints{suffix}", rr.Points3D(j, colors=color, radii=0.003)
                    )
                    rec.log(
                        f"world/{key}/bones{suffix}",
                        rr.LineStrips3D(np.stack([j[idx[:, 0]], j[idx[:, 1]]], 1), colors=color),
                    )
                rec.log(
                    f"world/{key}/object",
                    rr.Transform3D(
                        translation=la.object_t[i], mat3x3=la.object_scale * la.object_R[i]
                    ),
                )
                for name, values in la.metrics.items():
                    if np.isfinite(values[i]):
                        rec.log(f"metrics/{name}/{key}", rr.Scalars(float(values[i])))
        rec.flush()
    finally:
        rec.disconnect()
    if not tmp.is_file():
        raise OSError(f"{out}: the Rerun recording was not written")
    os.replace(tmp, out)
    return out


def _axes_to_xyzw(axes: np.ndarray) -> np.ndarray:
    """(x, y, z, w) quaternions of the rotations R = axes / column norms (proper rotations)."""
    from ._splats import matrix_to_quat_wxyz

    R = axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
    det = np.linalg.det(R)
    R[det < 0, :, 2] *= -1
    wxyz = np.stack([matrix_to_quat_wxyz(r) for r in R])
    return wxyz[:, [1, 2, 3, 0]]
