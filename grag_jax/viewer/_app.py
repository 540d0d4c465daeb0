"""The browser viewer: a viser scene of one sequence's layers with a frame slider and playback.

Scene tree (one group per layer, so a layer toggles as one node)::

    /camera                       frustum with the input frame as its image
    /layers/<key>/hand            posed hand mesh in the layer's colour
    /layers/<key>/joints, /bones  the 21 joints and the skeleton
    /layers/<key>/hand_<side>, /joints_<side>, /bones_<side>
                                  the other hand of a two-hand layer, in a lighter shade
    /layers/<key>/object          object pose (a frame node); below it
        .../object/splats         the Gaussian asset (tracking results), or
        .../object/points         its centres in the layer's colour (init, ground truth)

The camera's image sits on the frustum's far plane, placed just behind the hand and object, so
"view from the camera" shows the 3D layers over the input frame, like an overlay.
"""

from __future__ import annotations

import re
import threading
import time

import numpy as np

from ._scene import ViewerScene
from ._splats import matrix_to_quat_wxyz

__all__ = ["ViewerApp", "layer_key", "start_server"]

#: Longest side of the frame image sent to the browser (pixels); larger frames are shrunk.
IMAGE_MAX_SIDE = 640
#: Object centres drawn for the init / ground-truth object (a subsample of the asset).
POINT_LAYER_SIZE = 3000
_BONES = (
    (0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (0, 9), (9, 10), (10, 11),
    (11, 12), (0, 13), (13, 14), (14, 15), (15, 16), (0, 17), (17, 18), (18, 19), (19, 20),
)  # fmt: skip


def layer_key(name: str) -> str:
    """A scene-node-safe key for a layer name (``ground truth`` -> ``ground_truth``)."""
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_") or "layer"


def start_server(host: str = "127.0.0.1", port: int = 8080):
    """Start the viser server (serves the page at once) and return it."""
    import viser

    server = viser.ViserServer(host=host, port=port, verbose=False)
    # The panel docked at the right edge, so it never covers the scene.
    server.gui.configure_theme(show_share_button=False)
    server.gui.main_panel.dock_right()
    server.scene.set_up_direction("-y")
    return server


def _small_image(rgb: np.ndarray) -> np.ndarray:
    h, w = rgb.shape[:2]
    step = int(np.ceil(max(h, w) / IMAGE_MAX_SIDE))
    return rgb[::step, ::step] if step > 1 else rgb


def _format(value: float, unit: str) -> str:
    return "–" if not np.isfinite(value) else f"{value:.3g}{unit}"


class ViewerApp:
    """Scene nodes and GUI for a `ViewerScene` on a running viser server.

    ``nodes[key]`` holds each layer's handles (``group``, ``hand``, ``joints``, ``bones``,
    ``object`` and ``splats`` or ``points``; ``other_hands``: side -> the ``hand``, ``joints``
    and ``bones`` of a two-hand layer's other hand); ``set_frame`` moves every layer to a frame.
    """

    def __init__(self, scene: ViewerScene, server, *, loading=None):
        self.scene = scene
        self.server = server
        self.frame = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        reader = scene.sequence
        self.K, self.R_wc, self.t_wc = reader.K, reader.R_wc, reader.t_wc
        self.width, self.height = int(reader.meta.width), int(reader.meta.height)
        self._image_depth = self._backdrop_depth()
        if loading is not None:
            loading.remove()
        self._build_gui()
        self._build_scene()
        self.set_frame(0)
        server.on_client_connect(self._on_connect)
        for client in server.get_clients().values():
            self._on_connect(client)
        self._player = threading.Thread(target=self._play_loop, daemon=True)
        self._player.start()

    # -- geometry helpers ---------------------------------------------------------------------

    def camera_pose(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Camera-to-world rotation and the camera centre (world) at ``frame``."""
        R_cw = self.R_wc[frame].T
        return R_cw, -R_cw @ self.t_wc[frame]

    def _backdrop_depth(self) -> float:
        """Camera depth just behind every layer's hand and object over the whole sequence."""
        depths = []
        for la in self.scene.layers:
            joints = [j for _, j in la.hands.values()]
            pts = np.concatenate([*joints, la.object_t[:, None]], axis=1)
            cam = np.einsum("tij,tpj->tpi", self.R_wc, pts) + self.t_wc[:, None]
            depths.append(cam[..., 2].max())
        radius = float(np.linalg.norm(self.scene.splats.centers, axis=1).max())
        scale = max(la.object_scale for la in self.scene.layers)
        return float(max(depths)) + 2.0 * radius * scale + 0.05

    def _frustum_scale(self, fov: float, aspect: float) -> float:
        # viser normalises the frustum to unit volume before scaling: the image plane sits at
        # z = scale / cbrt(tan(fov/2)^2 * aspect / 3); invert that for the wanted depth.
        return self._image_depth * float(np.cbrt(np.tan(fov / 2) ** 2 * aspect / 3.0))

    # -- GUI ----------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        n = self.scene.num_frames
        with gui.add_folder("Playback"):
            self.slider = gui.add_slider("frame", 0, max(n - 1, 1), 1, 0, disabled=n < 2)
            self.playing = gui.add_checkbox("play", False)
            self.fps = gui.add_number("fps", float(self.scene.fps), min=0.5, max=120.0, step=0.5)
            self.view_camera = gui.add_button("view from the camera")
            self.view_side = gui.add_button("view from the side")
        with gui.add_folder("Layers"):
            self.layer_toggles = {}
            for la in self.scene.layers:
                key = layer_key(la.name)
                self.layer_toggles[key] = gui.add_checkbox(
                    la.name, la.kind == "result", hint=f"{la.kind} layer"
                )
            self.part_toggles = {
                part: gui.add_checkbox(label, True)
                for part, label in (
                    ("hand", "hand mesh"),
                    ("joints", "joints"),
                    ("object", "object"),
                    ("camera", "camera and frame"),
                )
            }
        with gui.add_folder("This frame"):
            self.numbers = gui.add_markdown("")
        self.slider.on_update(lambda _: self._on_slider())
        self.view_camera.on_click(lambda event: self.look_from_camera(event.client))
        self.view_side.on_click(lambda event: self.look_from_side(event.client))
        for toggle in (*self.layer_toggles.values(), *self.part_toggles.values()):
            toggle.on_update(lambda _: self._apply_visibility())

    # -- scene --------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        add = self.server.scene
        fy = self.K[0, 1, 1]
        self.fov = float(2.0 * np.arctan(self.height / (2.0 * fy)))
        aspect = self.width / self.height
        self.camera = add.add_camera_frustum(
            "/camera",
            fov=self.fov,
            aspect=aspect,
            scale=self._frustum_scale(self.fov, aspect),
            thickness=0.002,
            color=(40, 40, 40),
            image=_small_image(self.scene.frame_rgb(0)),
            format="jpeg",
            jpeg_quality=85,
        )
        splats = self.scene.splats
        rng = np.random.default_rng(0)
        point_sel = rng.permutation(splats.num_splats)[:POINT_LAYER_SIZE]
        self.nodes: dict[str, dict] = {}
        for la in self.scene.layers:
            key = layer_key(la.name)
            base = f"/layers/{key}"
            color = np.asarray(la.color, np.uint8)
            h = {"group": add.add_frame(base, show_axes=False)}
            h.update(self._add_hand(la, la.side, base, ""))
            h["other_hands"] = {
                side: self._add_hand(la, side, base, f"_{side}") for side in la.other_hands
            }
            h["object"] = add.add_frame(f"{base}/object", show_axes=False)
            s = la.object_scale
            if la.kind == "result":
                opac = splats.opacities[:, None].astype(np.float32)
                h["splats"] = add.add_gaussian_splats(
                    f"{base}/object/splats",
                    centers=(s * splats.centers).astype(np.float32),
                    covariances=(s * s * splats.covariances).astype(np.float32),
                    rgbs=splats.colors.astype(np.float32),
                    opacities=opac,
                )
            else:
                h["points"] = add.add_point_cloud(
                    f"{base}/object/points",
                    (s * splats.centers[point_sel]).astype(np.float32),
                    colors=np.broadcast_to(color, (len(point_sel), 3)),
                    point_size=0.003,
                    point_shape="circle",
                )
            self.nodes[key] = h
        self._apply_visibility()

    def _add_hand(self, la, side: str, base: str, suffix: str) -> dict:
        """The mesh, joints and bones nodes of ``la``'s hand ``side`` (names end in ``suffix``)."""
        add = self.server.scene
        verts, joints = la.hands[side]
        color = la.hand_color(side)
        rgb = np.asarray(color, np.uint8)
        return {
            "hand": add.add_mesh_simple(
                f"{base}/hand{suffix}",
                verts[0],
                self.scene.faces(side),
                color=color,
                opacity=None if la.kind == "result" else 0.6,
                side="double",
            ),
            "joints": add.add_point_cloud(
                f"{base}/joints{suffix}",
                joints[0].astype(np.float32),
                colors=np.broadcast_to(rgb // 2, (21, 3)),
                point_size=0.004,
                point_shape="circle",
                precision="float32",
            ),
            "bones": add.add_line_segments(
                f"{base}/bones{suffix}",
                self._bones(joints[0]),
                colors=np.broadcast_to(rgb, (len(_BONES), 2, 3)),
                thickness=2.0,
                thickness_units="screen",
            ),
        }

    def _on_slider(self) -> None:
        # set_frame itself moves the slider; only a change from elsewhere needs a redraw.
        if int(self.slider.value) != self.frame:
            self.set_frame(int(self.slider.value))

    @staticmethod
    def _bones(joints: np.ndarray) -> np.ndarray:
        idx = np.asarray(_BONES)
        return np.stack([joints[idx[:, 0]], joints[idx[:, 1]]], axis=1).astype(np.float32)

    def _apply_visibility(self) -> None:
        # Every leaf gets its effective visibility (layer on and part on): viser's splat pass
        # draws Gaussians whatever their parent's visibility.
        parts = {k: bool(t.value) for k, t in self.part_toggles.items()}
        self.camera.visible = parts["camera"]
        for key, h in self.nodes.items():
            on = bool(self.layer_toggles[key].value)
            h["group"].visible = on
            for hand in (h, *h["other_hands"].values()):
                hand["hand"].visible = on and parts["hand"]
                hand["joints"].visible = hand["bones"].visible = on and parts["joints"]
            h["object"].visible = on and parts["object"]
            for leaf in ("splats", "points"):
                if leaf in h:
                    h[leaf].visible = on and parts["object"]

    def set_frame(self, frame: int) -> None:
        """Move every layer, the camera and its image to ``frame``; refresh the numbers."""
        frame = int(np.clip(frame, 0, self.scene.num_frames - 1))
        with self._lock, self.server.atomic():
            self.frame = frame
            for la in self.scene.layers:
                h = self.nodes[layer_key(la.name)]
                for side, (verts, joints) in la.hands.items():
                    hand = h if side == la.side else h["other_hands"][side]
                    hand["hand"].vertices = verts[frame]
                    hand["joints"].points = joints[frame].astype(np.float32)
                    hand["bones"].points = self._bones(joints[frame])
                h["object"].wxyz = matrix_to_quat_wxyz(la.object_R[frame])
                h["object"].position = la.object_t[frame]
            R_cw, centre = self.camera_pose(frame)
            self.camera.wxyz = matrix_to_quat_wxyz(R_cw)
            self.camera.position = centre
            self.camera.image = _small_image(self.scene.frame_rgb(frame))
            self.numbers.content = self.frame_numbers(frame)
        if int(self.slider.value) != frame:
            self.slider.value = frame

    def refresh_numbers(self) -> None:
        """Redraw the per-frame numbers (after metrics were added to the layers)."""
        self.numbers.content = self.frame_numbers(self.frame)

    def frame_numbers(self, frame: int) -> str:
        """Markdown table of the per-frame numbers of every layer at ``frame``."""
        columns = (
            ("window_loss", "loss", ""),
            ("cd_h_sq_cm2", "CD_h", " cm²"),
            ("rot_err_deg", "rot", "°"),
            ("trans_err_mm", "trans", " mm"),
            ("mpjpe_mm", "MPJPE", " mm"),
            ("mpjpe_mm_left", "MPJPE L", " mm"),
            ("mpjpe_mm_right", "MPJPE R", " mm"),
        )
        layers = [la for la in self.scene.layers if la.metrics]
        used = [c for c in columns if any(c[0] in la.metrics for la in layers)]
        lines = [f"**frame {frame} / {self.scene.num_frames - 1}**", ""]
        if not used:
            return "\n".join(lines + ["(no per-frame numbers: no loss history or ground truth)"])
        lines.append("| layer | " + " | ".join(c[1] for c in used) + " |")
        lines.append("|---" * (len(used) + 1) + "|")
        for la in layers:
            cells = [
                _format(float(la.metrics[k][frame]), unit) if k in la.metrics else "–"
                for k, _, unit in used
            ]
            lines.append(f"| {la.name} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    # -- cameras ------------------------------------------------------------------------------

    def look_from_camera(self, client) -> None:
        """Put a browser's view at the sequence camera of the current frame."""
        if client is None:
            return
        R_cw, centre = self.camera_pose(self.frame)
        with client.atomic():
            client.camera.fov = self.fov
            client.camera.wxyz = matrix_to_quat_wxyz(R_cw)
            client.camera.position = centre

    def look_from_side(self, client) -> None:
        """An oblique view of the hand and object: the camera swung 40 degrees around them."""
        if client is None:
            return
        R_cw, centre = self.camera_pose(self.frame)
        la = self.scene.layers[0]
        target = 0.5 * (la.joints[self.frame].mean(0) + la.object_t[self.frame])
        dist = float(np.linalg.norm(target - centre))
        a = np.radians(40.0)
        # In camera coordinates: back from the target, swung about the camera's y axis, raised.
        offset_c = 1.2 * dist * np.array([np.sin(a), -0.35, -np.cos(a)])
        with client.atomic():
            client.camera.fov = self.fov
            client.camera.up_direction = R_cw @ np.array([0.0, -1.0, 0.0])
            client.camera.position = target + R_cw @ offset_c
            client.camera.look_at = target

    def _on_connect(self, client) -> None:
        self.look_from_side(client)

    # -- playback -----------------------------------------------------------------------------

    def _play_loop(self) -> None:
        last = time.perf_counter()
        while not self._stop.is_set():
            period = 1.0 / max(float(self.fps.value), 0.5)
            if not self.playing.value:
                time.sleep(0.05)
                last = time.perf_counter()
                continue
            wait = last + period - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            last = time.perf_counter()
            self.set_frame((self.frame + 1) % self.scene.num_frames)

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    def close(self) -> None:
        """Stop playback and the server."""
        self._stop.set()
        self._player.join(timeout=2.0)
        self.server.stop()
