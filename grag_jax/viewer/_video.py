"""Overlay videos: each input frame with the layers' hand mesh and object splats drawn over it.

Every panel is rendered with the project's own z-buffer rasteriser
(`grag_jax.synth.render_scene`) from the sequence camera: the posed hand mesh in its layer's
colour (a two-hand layer's other hand in its lighter shade) and the object's Gaussians as small
shaded octahedra in their own colours, so hands and object occlude each other correctly. The
rendering is blended over the input frame and the panels (by default the initialisation, then
each result) are placed side by side. Frames are encoded as H.264 (yuv420p, the profile
browsers play) with PyAV.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._scene import Layer, ViewerScene
from ._splats import most_opaque

__all__ = [
    "HAND_LABEL",
    "OBJECT_LABEL",
    "OTHER_HAND_LABEL",
    "OVERLAY_ALPHA",
    "overlay_panel",
    "overlay_frame",
    "write_overlay_video",
]

#: Opacity of the drawn hand and object over the input frame.
OVERLAY_ALPHA = 0.8
#: Splats drawn per object in the video (the most opaque; keeps a frame fast to rasterise).
VIDEO_SPLATS = 4000
#: Label of the layer's own hand in the label image `overlay_panel` returns (0: background).
HAND_LABEL = 1
#: Label of the object in the label image `overlay_panel` returns.
OBJECT_LABEL = 2
#: Label of the layer's other hand (a two-hand estimate) in the label image.
OTHER_HAND_LABEL = 3


def overlay_panel(
    scene: ViewerScene, layer: Layer, frame: int, rgb: np.ndarray, *, splats=None
) -> tuple[np.ndarray, np.ndarray]:
    """The input frame ``rgb`` with ``layer``'s hand and object drawn over it.

    Returns (image [H, W, 3] uint8, label [H, W]: 1 the layer's hand (``layer.side``),
    2 object, 3 the other hand of a two-hand layer, 0 input frame).
    """
    from ..synth import RenderMesh, render_scene

    reader = scene.sequence
    splats = scene.splats if splats is None else splats
    verts, faces, uv, texture = splats.mesh(
        layer.object_scale, layer.object_R[frame], layer.object_t[frame]
    )
    meshes = [
        RenderMesh(
            vertices=np.asarray(hand_verts[frame], np.float64),
            faces=scene.faces(side),
            label=HAND_LABEL if side == layer.side else OTHER_HAND_LABEL,
            color=tuple(c / 255.0 for c in layer.hand_color(side)),
        )
        for side, (hand_verts, _) in layer.hands.items()
    ]
    meshes.append(
        RenderMesh(vertices=verts, faces=faces, label=OBJECT_LABEL, uv=uv, texture=texture)
    )
    h, w = rgb.shape[:2]
    out = render_scene(meshes, reader.K[frame], reader.R_wc[frame], reader.t_wc[frame], w, h)
    drawn = (out.label > 0)[..., None]
    blend = OVERLAY_ALPHA * out.rgb.astype(np.float32) + (1 - OVERLAY_ALPHA) * rgb
    image = np.where(drawn, blend, rgb).round().clip(0, 255).astype(np.uint8)
    return image, out.label


def _caption(image: np.ndarray, text: str) -> np.ndarray:
    import cv2

    img = image.copy()
    scale = max(0.35, image.shape[0] / 600)
    org = (6, int(18 * scale / 0.45))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def overlay_frame(scene: ViewerScene, frame: int, layers: list[Layer], *, splats=None):
    """Side-by-side panels of ``layers`` at ``frame``, each captioned with its name."""
    rgb = scene.frame_rgb(frame)
    panels = [
        _caption(overlay_panel(scene, la, frame, rgb, splats=splats)[0], f"{la.name}  {frame}")
        for la in layers
    ]
    return np.concatenate(panels, axis=1)


def write_overlay_video(
    scene: ViewerScene,
    out: str | Path,
    *,
    layers: list[str] | None = None,
    fps: float | None = None,
    progress: bool = True,
) -> Path:
    """Write the overlay of ``layers`` (default: init, then every result) as an H.264 MP4.

    The file is written under a temporary name and renamed when complete. Returns ``out``.
    """
    import av
    from tqdm import tqdm

    out = Path(out)
    if layers is None:
        chosen = [la for la in scene.layers if la.kind == "init"]
        chosen += [la for la in scene.layers if la.kind == "result"]
    else:
        chosen = [scene.layer(name) for name in layers]
    if not chosen:
        raise ValueError("write_overlay_video: no layer to draw")
    splats = _video_splats(scene)
    fps = float(scene.fps if fps is None else fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.partial.mp4")
    first = overlay_frame(scene, 0, chosen, splats=splats)
    # yuv420p needs even sizes: pad by one pixel of black where needed.
    h, w = first.shape[:2]
    eh, ew = h + h % 2, w + w % 2
    # faststart: the index goes before the data, so a browser plays while downloading.
    container = av.open(str(tmp), mode="w", format="mp4", options={"movflags": "+faststart"})
    try:
        stream = container.add_stream("libx264", rate=_fps_fraction(fps))
        stream.width, stream.height, stream.pix_fmt = ew, eh, "yuv420p"
        stream.options = {"crf": "20", "preset": "veryfast"}
        frames = range(scene.num_frames)
        bar = tqdm(frames, desc="overlay video", unit="frame", disable=not progress)
        for i in bar:
            img = first if i == 0 else overlay_frame(scene, i, chosen, splats=splats)
            if (eh, ew) != (h, w):
                img = np.pad(img, ((0, eh - h), (0, ew - w), (0, 0)))
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    except BaseException:
        container.close()
        tmp.unlink(missing_ok=True)
        raise
    container.close()
    os.replace(tmp, out)
    return out


def _fps_fraction(fps: float):
    from fractions import Fraction

    return Fraction(fps).limit_denominator(1001)


def _video_splats(scene: ViewerScene):
    """The scene's splats cut to the `VIDEO_SPLATS` most opaque."""
    from dataclasses import replace

    s = scene.splats
    if s.num_splats <= VIDEO_SPLATS:
        return s
    keep = most_opaque(s.opacities, VIDEO_SPLATS)
    return replace(
        s,
        centers=s.centers[keep],
        covariances=s.covariances[keep],
        colors=s.colors[keep],
        opacities=s.opacities[keep],
        axes=s.axes[keep],
    )
