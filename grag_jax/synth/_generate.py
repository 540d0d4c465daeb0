"""Generate a synthetic hand-object sequence with exact ground truth, in the sequence format.

The scene is built in a z-up "scene" frame (object resting near the origin, a camera looking at
it) and written in the format's world frame, which is the first camera's frame (as Depth
Anything's cameras are): a static camera then has R_wc = I and t_wc = 0.

Per frame the renderer draws object and hand into one z-buffer (so masks respect mutual
occlusion), with the object's texture and Lambertian shading, in front of a textured backdrop
plane. The files the tracker reads carry the errors of :mod:`grag_jax.synth._noise`; ``gt/``
holds the truth: object poses and the scale that maps the (deliberately mis-sized) Gaussian asset
to the true object, hand parameters, 3D joints and vertices, contact flags from the exact
hand-object distance, and the true object mesh (metres).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import vertex_normals
from ._grasp import principal_axes, synthesize_grasp
from ._mesh_sdf import MeshSDF
from ._noise import (
    NoiseLevel,
    noise_level,
    perturb_asset,
    perturb_contact,
    perturb_depth,
    perturb_hand,
    perturb_joints2d,
    perturb_object_poses,
)
from ._objects import TexturedMesh, load_object
from ._raster import Backdrop, RenderMesh, render_scene
from ._trajectory import camera_path, phase_schedule

__all__ = [
    "SynthConfig",
    "SynthScene",
    "build_scene",
    "render_frame",
    "generate_sequence",
    "CONTACT_THRESHOLD",
]

#: A frame is "in contact" when some hand vertex is within this distance of the object (m).
CONTACT_THRESHOLD = 0.005
HAND_LABEL, OBJECT_LABEL = 2, 1
SKIN = (0.86, 0.66, 0.54)


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic sequence (together with the seed, reproducibly).

    Attributes:
        object: procedural name (printed_box, bottle, mug), YCB id or textured mesh path.
        num_frames: N frames.
        width, height: image size in pixels.
        fps: frame rate written to meta.json (the paper resamples to 10 fps).
        seed: seeds the grasp, the motion, the camera shake and every noise draw.
        camera: ``static``, ``orbit`` or ``handheld``.
        occlusion: ``light`` (hand grasps from the side) or ``heavy`` (hand between camera and
            object, its back to the camera).
        noise: a named noise level or a NoiseLevel (see docs/SYNTH.md).
        hand_side: ``right`` or ``left``.
        hand_model: the hand that grasps, as ``meta.json: hand_model`` names it: ``procedural``
            or a MANO .pkl / glTF .glb path (`grag_jax.hand.load_hand_model`).
        focal_scale: fx = fy = focal_scale * width.
        camera_distance: metres from the camera to the object at rest.
        rotation_deg: object rotation during manipulation (degrees).
        lift: how high the object is lifted during manipulation (metres).
        num_gaussians: Gaussians of the object asset written to object/gaussians.ply.
    """

    object: str = "printed_box"
    num_frames: int = 40
    width: int = 640
    height: int = 480
    fps: float = 10.0
    seed: int = 0
    camera: str = "static"
    occlusion: str = "light"
    noise: str | NoiseLevel = "medium"
    hand_side: str = "right"
    hand_model: str = "procedural"
    focal_scale: float = 1.1
    camera_distance: float = 0.55
    rotation_deg: float = 70.0
    lift: float = 0.08
    num_gaussians: int = 6000

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["noise"] = dataclasses.asdict(noise_level(self.noise))
        return d


@dataclass
class SynthScene:
    """The ground truth of a sequence in the world frame (first camera), before rendering."""

    config: SynthConfig
    obj: TexturedMesh
    hand_model: object
    K: np.ndarray
    R_wc: np.ndarray
    t_wc: np.ndarray
    object_R: np.ndarray
    object_t: np.ndarray
    hand_pose: np.ndarray
    hand_global_orient: np.ndarray
    hand_transl: np.ndarray
    hand_betas: np.ndarray
    hand_vertices: np.ndarray
    joints3d: np.ndarray
    contact: np.ndarray
    min_distance: np.ndarray
    phase: np.ndarray
    backdrop: Backdrop
    object_normals: np.ndarray


def _frame_from(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation with rows (a, b', a x b') where b' is b orthogonalised against a."""
    a = a / np.linalg.norm(a)
    b = b - np.dot(b, a) * a
    b = b / np.linalg.norm(b)
    return np.stack([a, b, np.cross(a, b)])


def _hand_params(model, betas, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(global_orient, transl) so that hand_forward gives A x_canon + b (scale 1).

    MANO rotates about the rest wrist joint j0: V = R (x - j0) + j0 + transl.
    """
    from ..hand import rest_joints

    j0 = np.asarray(rest_joints(model, np.asarray(betas)))[0]
    orient = Rotation.from_matrix(A).as_rotvec()
    transl = b - (j0 - np.einsum("tij,j->ti", A, j0))
    return orient, transl


def build_scene(config: SynthConfig) -> SynthScene:
    """Grasp, motion and cameras of a sequence (no rendering, no noise)."""
    from ..hand import load_hand_model, posed_hand

    cfg = config
    if cfg.occlusion not in ("light", "heavy"):
        raise ValueError(f"occlusion {cfg.occlusion!r}: expected light or heavy")
    if cfg.num_frames < 2:
        raise ValueError(f"num_frames must be >= 2, got {cfg.num_frames}")
    rng = np.random.default_rng(cfg.seed)
    obj = load_object(cfg.object, seed=cfg.seed)
    model = load_hand_model(cfg.hand_model, cfg.hand_side)
    betas = np.clip(rng.normal(size=10) * 0.5, -1.5, 1.5)
    grasp = synthesize_grasp(model, betas, obj.vertices, obj.faces, seed=cfg.seed)
    n = cfg.num_frames
    centre_local, _, half = principal_axes(obj.vertices)

    # Scene frame: z up. Camera azimuth 90 deg: it sits on +y looking towards -y.
    az, el = 90.0 + rng.uniform(-15, 15), rng.uniform(18, 30)
    cam_dir = np.array([np.cos(np.radians(az)), np.sin(np.radians(az)), 0.0])  # object -> camera
    right = np.cross(cam_dir, [0.0, 0.0, 1.0])  # image right direction (horizontal)
    side = 1.0 if cfg.hand_side == "right" else -1.0
    # Palm normal (hand -> object) in the scene at rest.
    d = -side * right if cfg.occlusion == "light" else -cam_dir
    d = Rotation.from_rotvec([0, 0, np.radians(rng.uniform(-15, 15))]).apply(d)
    up = np.array([0.0, 0.0, 1.0])
    tilt = Rotation.from_rotvec(d * np.radians(rng.uniform(-20, 20))).apply(up)
    # Object rest rotation: grasp lateral axis -> (tilted) up, palm normal -> d.
    U = _frame_from(grasp.lateral_obj, grasp.palm_normal_obj)
    W = _frame_from(tilt, d)
    R0 = W.T @ U
    c0 = np.array([0.0, 0.0, 0.0])  # object centre at rest, scene frame

    ph = phase_schedule(n)
    # Manipulation: rotate about the object centre, lift and carry.
    axis = rng.normal(size=3)
    axis[2] += 1.5  # mostly about the vertical, as turning an object to look at it
    axis /= np.linalg.norm(axis)
    carry = np.cross(up, d) * rng.uniform(-0.06, 0.06) + d * rng.uniform(-0.03, 0.03)
    m = ph.manipulate
    R_obj = Rotation.from_rotvec(np.outer(m, axis) * np.radians(cfg.rotation_deg)).as_matrix()
    c_t = c0[None] + np.outer(np.sin(np.pi * m) * cfg.lift, up) + np.outer(m, carry)
    object_R = R_obj @ R0
    object_t = c_t - np.einsum("tij,j->ti", object_R, centre_local)

    # Hand: rigid with the object while grasping; offset before reach and after release.
    A_grasp = np.einsum("tij,jk->tik", object_R, grasp.R)
    b_grasp = np.einsum("tij,j->ti", object_R, grasp.b) + object_t
    d_t = np.einsum("tij,j->ti", R_obj, d)
    # 1 far, 0 at the grasp. On release the fingers open before the hand withdraws, so fingers
    # wrapped around the far side are not dragged through the object.
    withdraw = np.clip((ph.release - 0.4) / 0.6, 0.0, 1.0)
    away = 1.0 - ph.reach + withdraw * withdraw * (3.0 - 2.0 * withdraw)
    offset = away[:, None] * (-0.14 * d_t + 0.05 * up[None])
    turn = Rotation.from_rotvec(np.outer(away, up) * np.radians(25.0)).as_matrix()
    wrist0 = np.einsum("tij,j->ti", A_grasp, posed_hand(model, betas, grasp.pose)[1][0, 0])
    hand_A = np.einsum("tij,tjk->tik", turn, A_grasp)
    # Turn about the wrist (not the canonical origin) so the hand swings naturally.
    hand_b = np.einsum("tij,tj->ti", turn, b_grasp - (wrist0 + b_grasp)) + (wrist0 + b_grasp)
    hand_b = hand_b + offset
    closed = np.clip(ph.grasp - ph.release, 0.0, 1.0)
    hand_pose = grasp.pose_at(closed)

    # Cameras around the object's mean position (scene frame), then world = first camera.
    target = c_t.mean(0) + np.array([0, 0, 0.01])
    R_cs, t_cs = camera_path(
        rng, n, cfg.camera, target, distance=cfg.camera_distance, azimuth_deg=az, elevation_deg=el
    )
    Rw, tw = R_cs[0], t_cs[0]  # scene -> world (first camera)
    R_wc = np.einsum("tij,kj->tik", R_cs, Rw)
    t_wc = t_cs - np.einsum("tij,j->ti", R_wc, tw)
    object_R_w = np.einsum("ij,tjk->tik", Rw, object_R)
    object_t_w = object_t @ Rw.T + tw
    hand_A_w = np.einsum("ij,tjk->tik", Rw, hand_A)
    hand_b_w = hand_b @ Rw.T + tw
    orient, transl = _hand_params(model, betas, hand_A_w, hand_b_w)
    hv, joints = posed_hand(model, betas, hand_pose, orient, transl)

    # True contact from the geometry: hand vertices in the object frame against its surface.
    sdf = MeshSDF(obj.vertices, obj.faces)
    local = np.einsum("tji,tvj->tvi", object_R_w, hv - object_t_w[:, None])
    min_d = sdf(local).min(axis=1)
    contact = (min_d < CONTACT_THRESHOLD).astype(np.float32)

    fx = cfg.focal_scale * cfg.width
    K = np.array([[fx, 0, (cfg.width - 1) / 2], [0, fx, (cfg.height - 1) / 2], [0, 0, 1.0]])
    # Backdrop: a wall 0.45 m behind the object, facing the first camera.
    obj_w = Rw @ c0 + tw
    normal = -obj_w / np.linalg.norm(obj_w)
    backdrop = Backdrop(point=obj_w - 0.45 * normal, normal=normal)
    return SynthScene(
        config=cfg,
        obj=obj,
        hand_model=model,
        K=np.tile(K, (n, 1, 1)),
        R_wc=R_wc,
        t_wc=t_wc,
        object_R=object_R_w,
        object_t=object_t_w,
        hand_pose=hand_pose,
        hand_global_orient=orient,
        hand_transl=transl,
        hand_betas=betas,
        hand_vertices=hv,
        joints3d=joints,
        contact=contact,
        min_distance=min_d,
        phase=ph.label,
        backdrop=backdrop,
        object_normals=vertex_normals(obj.vertices, obj.faces),
    )


def render_frame(scene: SynthScene, i: int, *, width: int | None = None, height: int | None = None):
    """Render frame ``i`` of a scene (object label 1, hand label 2)."""
    cfg = scene.config
    obj = scene.obj
    verts = obj.vertices @ scene.object_R[i].T + scene.object_t[i]
    normals = scene.object_normals @ scene.object_R[i].T
    meshes = [
        RenderMesh(verts, obj.faces, OBJECT_LABEL, uv=obj.uv, texture=obj.texture, normals=normals),
        RenderMesh(scene.hand_vertices[i], scene.hand_model.faces, HAND_LABEL, color=SKIN),
    ]
    return render_scene(
        meshes,
        scene.K[i],
        scene.R_wc[i],
        scene.t_wc[i],
        width or cfg.width,
        height or cfg.height,
        backdrop=scene.backdrop,
    )


def _project(K, R_wc, t_wc, X):
    xc = np.einsum("tij,tkj->tki", R_wc, X) + t_wc[:, None]
    z = xc[..., 2]
    safe = np.where(z > 1e-6, z, 1.0)
    uv = np.stack(
        [
            K[:, None, 0, 0] * xc[..., 0] / safe + K[:, None, 0, 2],
            K[:, None, 1, 1] * xc[..., 1] / safe + K[:, None, 1, 2],
        ],
        -1,
    )
    return uv, z > 1e-6


def generate_sequence(
    config: SynthConfig, out_dir: str | Path, *, overwrite: bool = False, progress: bool = False
) -> Path:
    """Build, render, corrupt and write a sequence to ``out_dir``; returns its path."""
    from ..formats import GaussianCloud, HandObjectState, SequenceMeta, SequenceWriter
    from ..sog import gaussian_cloud_from_mesh

    cfg = config
    level = noise_level(cfg.noise)
    scene = build_scene(cfg)
    n = cfg.num_frames
    rng = np.random.default_rng([cfg.seed, 1])

    # The Gaussian asset is the true shape at a x its size (a generated asset's size is only
    # roughly right), so the scale that maps it to the true object is 1 / a.
    lo, hi = level.asset_size_error
    asset_size = 1.0 + rng.uniform(lo, hi) * rng.choice([-1.0, 1.0])
    gt_scale = 1.0 / asset_size

    # Initialisation (what Stages 1-2 would give), in the asset's coordinates.
    cam_centres = -np.einsum("tji,tj->ti", scene.R_wc, scene.t_wc)
    centre_local, axes, _ = principal_axes(scene.obj.vertices)
    R_i, t_i, s_i, flipped = perturb_object_poses(
        rng,
        level,
        scene.object_R,
        scene.object_t,
        gt_scale,
        cam_centres,
        axes,
        asset_size * centre_local,
    )
    cam_fwd = scene.R_wc[:, 2, :]
    pose_i, orient_i, transl_i, betas_i = perturb_hand(
        rng,
        level,
        scene.hand_pose,
        scene.hand_global_orient,
        scene.hand_transl,
        scene.hand_betas,
        cam_fwd,
    )
    init = HandObjectState(
        object_R=R_i,
        object_t=t_i,
        object_scale=s_i,
        hand_pose=pose_i,
        hand_global_orient=orient_i,
        hand_transl=transl_i,
        hand_betas=betas_i,
        hand_scale=float(1.0 + rng.uniform(-0.01, 0.01) * (level.hand_betas_sigma > 0)),
    )
    gt = HandObjectState(
        object_R=scene.object_R,
        object_t=scene.object_t,
        object_scale=gt_scale,
        hand_pose=scene.hand_pose,
        hand_global_orient=scene.hand_global_orient,
        hand_transl=scene.hand_transl,
        hand_betas=scene.hand_betas,
        hand_scale=1.0,
        joints3d=scene.joints3d,
        contact=scene.contact,
    )
    uv, vis = _project(scene.K, scene.R_wc, scene.t_wc, scene.joints3d)
    j2d, conf = perturb_joints2d(rng, level, uv, vis)
    contact_obs = perturb_contact(rng, level, scene.contact)
    depth_scale = 1.0 + level.depth_scale_error * rng.choice([-1.0, 1.0])

    cloud = gaussian_cloud_from_mesh(
        scene.obj.to_trimesh(), num_gaussians=cfg.num_gaussians, seed=cfg.seed
    )
    means, colors = perturb_asset(rng, level, np.asarray(cloud.means), np.asarray(cloud.colors))
    asset = GaussianCloud(
        means=(asset_size * means).astype(np.float32),
        colors=colors.astype(np.float32),
        opacities=np.asarray(cloud.opacities),
        scales=(asset_size * np.asarray(cloud.scales)).astype(np.float32),
        rotations=np.asarray(cloud.rotations),
    )

    meta = SequenceMeta(
        num_frames=n,
        fps=cfg.fps,
        width=cfg.width,
        height=cfg.height,
        hand_side=cfg.hand_side,
        hand_model=cfg.hand_model,
        gt_object_mesh="gt/object_mesh.obj",
        source={
            "generator": "grag_jax.synth",
            "config": cfg.to_json(),
            "object": scene.obj.name,
            "flipped_init_frames": np.nonzero(flipped)[0].tolist(),
            "depth_scale": depth_scale,
            "asset_size": asset_size,
            "phase": scene.phase.tolist(),
            "gt_min_hand_object_distance_m": [round(float(x), 6) for x in scene.min_distance],
        },
    )
    out_dir = Path(out_dir)
    with SequenceWriter(out_dir, meta, overwrite=overwrite) as writer:
        for i in range(n):
            r = render_frame(scene, i)
            depth_obs = perturb_depth(rng, level, r.depth, depth_scale)
            writer.write_frame(i, r.rgb, r.label == OBJECT_LABEL, r.label == HAND_LABEL, depth_obs)
            if progress:
                print(f"frame {i + 1}/{n}", flush=True)
        writer.write_cameras(scene.K, scene.R_wc, scene.t_wc)
        writer.write_joints2d(j2d, conf)
        writer.write_contact(flags=contact_obs)
        writer.write_init(init)
        writer.write_gaussians(asset)
        writer.write_ground_truth(gt, scene.hand_vertices)
        scene.obj.write_obj(writer.path / "gt" / "object_mesh.obj")
        # Noise-free observations, for tests and for separating error sources.
        np.savez(
            writer.path / "gt" / "observations.npz",
            joints2d=uv.astype(np.float32),
            joints2d_visible=vis,
            contact_observed=contact_obs,
            init_flipped=flipped,
        )
        (writer.path / "gt" / "README.txt").write_text(
            "Ground truth of a grag_jax synthetic sequence; the config is in meta.json "
            "source.config.\n" + json.dumps({"object": scene.obj.name}) + "\n"
        )
    return out_dir
