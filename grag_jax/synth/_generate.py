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
from ._grasp import close_on_surface, principal_axes, synthesize_grasp
from ._mesh_sdf import MeshSDF, mesh_distance
from ._noise import (
    NoiseLevel,
    noise_level,
    perturb_asset,
    perturb_contact,
    perturb_depth,
    perturb_hand,
    perturb_joints2d,
    perturb_masks,
    perturb_object_poses,
    perturb_occluded_joints2d,
)
from ._objects import TexturedMesh, load_object
from ._raster import Backdrop, RenderMesh, render_scene
from ._trajectory import SCENARIOS, bimanual_schedule, camera_path, phase_schedule

__all__ = [
    "HAND_CLEARANCE",
    "HandTrack",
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
        hands: None or ``hand_side`` for one hand (``"left"`` / ``"right"`` set ``hand_side``),
            ``"both"`` for a two-hand sequence (``hand_side`` then names the hand a
            single-hand consumer reads).
        scenario: with two hands, one of ``SCENARIOS`` (default ``handover``).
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
    hands: str | None = None
    scenario: str | None = None

    def __post_init__(self):
        # One hand is always stored as hands=None, so a single-hand config (and its meta.json)
        # is the same however it was asked for.
        if self.hands not in (None, "right", "left", "both"):
            raise ValueError(f"hands {self.hands!r}: expected right, left or both")
        if self.hands in ("right", "left"):
            object.__setattr__(self, "hand_side", self.hands)
            object.__setattr__(self, "hands", None)
        if self.hands is None and self.scenario is not None:
            raise ValueError(f"scenario {self.scenario!r} needs hands='both'")
        if self.hands == "both":
            object.__setattr__(self, "scenario", self.scenario or SCENARIOS[0])
            if self.scenario not in SCENARIOS:
                raise ValueError(
                    f"scenario {self.scenario!r}: expected one of {', '.join(SCENARIOS)}"
                )

    @property
    def sides(self) -> tuple[str, ...]:
        """The hands in the sequence, ``hand_side`` first (it draws from the main stream)."""
        if self.hands != "both":
            return (self.hand_side,)
        return (self.hand_side, "left" if self.hand_side == "right" else "right")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["noise"] = dataclasses.asdict(noise_level(self.noise))
        if self.hands is None:
            del d["hands"], d["scenario"]
        return d


@dataclass
class HandTrack:
    """The ground truth of one hand of a sequence, in the world frame (first camera).

    ``label`` is its id in the rendered label map; ``phase`` its per-frame phase (0 reach,
    1 grasp, 2 hold or manipulate, 3 release); ``min_distance`` the true closest distance of
    its vertices to the object surface, from which ``contact`` follows.
    """

    side: str
    label: int
    model: object
    pose: np.ndarray
    global_orient: np.ndarray
    transl: np.ndarray
    betas: np.ndarray
    vertices: np.ndarray
    joints3d: np.ndarray
    contact: np.ndarray
    min_distance: np.ndarray
    phase: np.ndarray


@dataclass
class SynthScene:
    """The ground truth of a sequence in the world frame (first camera), before rendering.

    ``hands`` maps each side of ``config.sides`` to its `HandTrack` (``hand_side``'s first);
    ``hand_hand_distance`` is the two hands' true per-frame clearance (None with one hand).
    """

    config: SynthConfig
    obj: TexturedMesh
    K: np.ndarray
    R_wc: np.ndarray
    t_wc: np.ndarray
    object_R: np.ndarray
    object_t: np.ndarray
    hands: dict[str, HandTrack]
    backdrop: Backdrop
    object_normals: np.ndarray
    hand_hand_distance: np.ndarray | None = None

    @property
    def hand(self) -> HandTrack:
        """The ``hand_side`` hand (the only one of a single-hand sequence)."""
        return self.hands[self.config.hand_side]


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


def _check_config(cfg: SynthConfig) -> None:
    if cfg.occlusion not in ("light", "heavy"):
        raise ValueError(f"occlusion {cfg.occlusion!r}: expected light or heavy")
    if cfg.num_frames < 2:
        raise ValueError(f"num_frames must be >= 2, got {cfg.num_frames}")


def _view(rng: np.random.Generator) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Camera azimuth and elevation (degrees) in the z-up scene frame, the direction from the
    object to the camera and the image's right direction (horizontal)."""
    # Azimuth 90 deg: the camera sits on +y looking towards -y.
    az, el = 90.0 + rng.uniform(-15, 15), rng.uniform(18, 30)
    cam_dir = np.array([np.cos(np.radians(az)), np.sin(np.radians(az)), 0.0])  # object -> camera
    right = np.cross(cam_dir, [0.0, 0.0, 1.0])  # image right direction (horizontal)
    return az, el, cam_dir, right


def _rest_rotation(rng: np.random.Generator, grasp, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The object's rest rotation that lays ``grasp``'s lateral axis along the (randomly
    tilted) vertical and its palm normal along ``d`` (randomly turned about the vertical), and
    that palm normal direction in the scene."""
    d = Rotation.from_rotvec([0, 0, np.radians(rng.uniform(-15, 15))]).apply(d)
    up = np.array([0.0, 0.0, 1.0])
    tilt = Rotation.from_rotvec(d * np.radians(rng.uniform(-20, 20))).apply(up)
    U = _frame_from(grasp.lateral_obj, grasp.palm_normal_obj)
    W = _frame_from(tilt, d)
    return W.T @ U, d


def _follow_object(model, betas, grasp, object_R, object_t, R_move, d, away, closed):
    """Scene-frame placement (A [T, 3, 3], b [T, 3]: canonical hand -> scene) and pose [T, 45]
    of a hand that holds the object at ``grasp`` where ``away`` is 0 and stands off it as
    ``away`` goes to 1 (0.14 m back along its approach direction ``d`` turned with the object's
    motion ``R_move``, 5 cm up, turned 25 degrees about its wrist), fingers at ``closed``."""
    from ..hand import posed_hand

    up = np.array([0.0, 0.0, 1.0])
    A_grasp = np.einsum("tij,jk->tik", object_R, grasp.R)
    b_grasp = np.einsum("tij,j->ti", object_R, grasp.b) + object_t
    d_t = np.einsum("tij,j->ti", R_move, d)
    offset = away[:, None] * (-0.14 * d_t + 0.05 * up[None])
    turn = Rotation.from_rotvec(np.outer(away, up) * np.radians(25.0)).as_matrix()
    wrist0 = np.einsum("tij,j->ti", A_grasp, posed_hand(model, betas, grasp.pose)[1][0, 0])
    hand_A = np.einsum("tij,tjk->tik", turn, A_grasp)
    # Turn about the wrist (not the canonical origin) so the hand swings naturally.
    hand_b = np.einsum("tij,tj->ti", turn, b_grasp - (wrist0 + b_grasp)) + (wrist0 + b_grasp)
    hand_b = hand_b + offset
    return hand_A, hand_b, grasp.pose_at(closed)


def _cameras(rng, cfg: SynthConfig, target, az, el):
    """Scene-to-world (Rw, tw; world = the first camera) and the cameras (R_wc, t_wc)."""
    R_cs, t_cs = camera_path(
        rng,
        cfg.num_frames,
        cfg.camera,
        target,
        distance=cfg.camera_distance,
        azimuth_deg=az,
        elevation_deg=el,
    )
    Rw, tw = R_cs[0], t_cs[0]  # scene -> world (first camera)
    R_wc = np.einsum("tij,kj->tik", R_cs, Rw)
    t_wc = t_cs - np.einsum("tij,j->ti", R_wc, tw)
    return Rw, tw, R_wc, t_wc


def _hand_track(side, label, model, betas, hand_A, hand_b, pose, phase, Rw, tw, world_object):
    """A hand's `HandTrack` from its scene-frame placement, with contact from the true
    distance of its vertices to the object (``world_object``: sdf, R [T, 3, 3], t [T, 3])."""
    from ..hand import posed_hand

    hand_A_w = np.einsum("ij,tjk->tik", Rw, hand_A)
    hand_b_w = hand_b @ Rw.T + tw
    orient, transl = _hand_params(model, betas, hand_A_w, hand_b_w)
    hv, joints = posed_hand(model, betas, pose, orient, transl)
    sdf, object_R_w, object_t_w = world_object
    # True contact from the geometry: hand vertices in the object frame against its surface.
    local = np.einsum("tji,tvj->tvi", object_R_w, hv - object_t_w[:, None])
    min_d = sdf(local).min(axis=1)
    contact = (min_d < CONTACT_THRESHOLD).astype(np.float32)
    return HandTrack(
        side=side,
        label=label,
        model=model,
        pose=pose,
        global_orient=orient,
        transl=transl,
        betas=betas,
        vertices=hv,
        joints3d=joints,
        contact=contact,
        min_distance=min_d,
        phase=phase,
    )


def _world_scene(cfg, obj, Rw, tw, R_wc, t_wc, object_R, object_t, hand_placements):
    """The `SynthScene` in the world frame from the scene-frame object and hand placements.

    ``hand_placements``: per side (``cfg.sides`` order) the arguments of `_hand_track` after
    the label: (model, betas, hand_A, hand_b, pose, phase).
    """
    n = cfg.num_frames
    object_R_w = np.einsum("ij,tjk->tik", Rw, object_R)
    object_t_w = object_t @ Rw.T + tw
    world_object = (MeshSDF(obj.vertices, obj.faces), object_R_w, object_t_w)
    hands = {
        side: _hand_track(side, HAND_LABEL + k, *hand_placements[side], Rw, tw, world_object)
        for k, side in enumerate(cfg.sides)
    }
    fx = cfg.focal_scale * cfg.width
    K = np.array([[fx, 0, (cfg.width - 1) / 2], [0, fx, (cfg.height - 1) / 2], [0, 0, 1.0]])
    # Backdrop: a wall 0.45 m behind the object (its rest position is the scene origin),
    # facing the first camera.
    obj_w = tw
    normal = -obj_w / np.linalg.norm(obj_w)
    backdrop = Backdrop(point=obj_w - 0.45 * normal, normal=normal)
    distance = None
    if len(hands) == 2:
        a, b = hands.values()
        distance = mesh_distance(a.vertices, a.model.faces, b.vertices, b.model.faces)
    return SynthScene(
        config=cfg,
        obj=obj,
        K=np.tile(K, (n, 1, 1)),
        R_wc=R_wc,
        t_wc=t_wc,
        object_R=object_R_w,
        object_t=object_t_w,
        hands=hands,
        backdrop=backdrop,
        object_normals=vertex_normals(obj.vertices, obj.faces),
        hand_hand_distance=distance,
    )


def build_scene(config: SynthConfig) -> SynthScene:
    """Grasp, motion and cameras of a sequence (no rendering, no noise).

    The hand is loaded and posed in float64 whatever JAX's x64 setting, so that a sequence
    depends on its config alone: posed in JAX's default float32, the grasp's finger closures
    (a bisection against the object's surface) moved by about 1e-5 rad and the vertices by
    under a micrometre, and the written depth, ground truth, initialisation and 2D joints
    differed from those of a process with x64 on.
    """
    import jax

    with jax.enable_x64(True):
        return _build_scene(config)


def _build_scene(config: SynthConfig) -> SynthScene:
    from ..hand import load_hand_model

    cfg = config
    _check_config(cfg)
    if cfg.hands == "both":
        return _build_bimanual_scene(cfg)
    rng = np.random.default_rng(cfg.seed)
    obj = load_object(cfg.object, seed=cfg.seed)
    model = load_hand_model(cfg.hand_model, cfg.hand_side)
    betas = np.clip(rng.normal(size=10) * 0.5, -1.5, 1.5)
    grasp = synthesize_grasp(model, betas, obj.vertices, obj.faces, seed=cfg.seed)
    n = cfg.num_frames
    centre_local, _, half = principal_axes(obj.vertices)

    az, el, cam_dir, right = _view(rng)
    side = 1.0 if cfg.hand_side == "right" else -1.0
    # Palm normal (hand -> object) in the scene at rest.
    d = -side * right if cfg.occlusion == "light" else -cam_dir
    # Object rest rotation: grasp lateral axis -> (tilted) up, palm normal -> d.
    R0, d = _rest_rotation(rng, grasp, d)
    up = np.array([0.0, 0.0, 1.0])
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
    # 1 far, 0 at the grasp. On release the fingers open before the hand withdraws, so fingers
    # wrapped around the far side are not dragged through the object.
    withdraw = np.clip((ph.release - 0.4) / 0.6, 0.0, 1.0)
    away = 1.0 - ph.reach + withdraw * withdraw * (3.0 - 2.0 * withdraw)
    closed = np.clip(ph.grasp - ph.release, 0.0, 1.0)
    hand_A, hand_b, hand_pose = _follow_object(
        model, betas, grasp, object_R, object_t, R_obj, d, away, closed
    )

    # Cameras around the object's mean position (scene frame), then world = first camera.
    target = c_t.mean(0) + np.array([0, 0, 0.01])
    Rw, tw, R_wc, t_wc = _cameras(rng, cfg, target, az, el)
    placement = (model, betas, hand_A, hand_b, hand_pose, ph.label)
    return _world_scene(
        cfg, obj, Rw, tw, R_wc, t_wc, object_R, object_t, {cfg.hand_side: placement}
    )


#: Smallest clearance between the two hands' held grasps (m); closer placements are retried.
HAND_CLEARANCE = 0.005


def _two_hand_grasps(models, betas, obj, rng, twist_angle):
    """Each hand's grasp on an end of the object's longest axis (the right hand's palm on the
    negative end, the left's on the positive), retried with new seeds until the two held hands
    keep `HAND_CLEARANCE` apart (at every angle of the right hand's turn of ``twist_angle``
    radians about the long axis)."""
    from ..hand import posed_hand

    centre, axes, _ = principal_axes(obj.vertices)
    best = None
    for _ in range(4):
        grasps, held = {}, {}
        for side, sign in (("right", 1.0), ("left", -1.0)):
            grasps[side] = synthesize_grasp(
                models[side],
                betas,
                obj.vertices,
                obj.faces,
                seed=int(rng.integers(2**31)),
                lateral_axis=1,
                normal_axis=0,
                normal_sign=sign,
            )
            g = grasps[side]
            held[side] = np.asarray(posed_hand(models[side], betas, g.pose[None])[0])[0]
            held[side] = held[side] @ g.R.T + g.b  # object coordinates
        turns = Rotation.from_rotvec(np.outer(np.linspace(0.0, 1.0, 4), axes[0]) * twist_angle)
        right = np.stack([r.apply(held["right"] - centre) + centre for r in turns])
        left = np.repeat(held["left"][None], len(right), axis=0)
        gap = float(mesh_distance(right, models["right"].faces, left, models["left"].faces).min())
        if best is None or gap > best[0]:
            best = (gap, grasps)
        if gap >= HAND_CLEARANCE:
            break
    return best[1]


def _build_bimanual_scene(cfg: SynthConfig) -> SynthScene:
    """Two hands on the object's two ends, following ``cfg.scenario`` (`bimanual_schedule`).

    The object's long axis lies across the image (``heavy`` occlusion: turned towards the
    camera, the right hand in front), the right hand on the image's right. Hands that hold it
    move rigidly with it; in ``twist`` the object turns about its long axis in the left hand's
    grip: the left hand stays put, its palm on the end face the object turns about, and its
    fingers re-close on the turning surface each frame (`close_on_surface`).
    """
    from ..hand import load_hand_model

    rng = np.random.default_rng([cfg.seed, 3])
    n = cfg.num_frames
    obj = load_object(cfg.object, seed=cfg.seed)
    models = {side: load_hand_model(cfg.hand_model, side) for side in ("left", "right")}
    betas = np.clip(rng.normal(size=10) * 0.5, -1.5, 1.5)  # one person: one shape
    sched = bimanual_schedule(cfg.scenario, n)
    angle = np.radians(cfg.rotation_deg)
    grasps = _two_hand_grasps(models, betas, obj, rng, angle if cfg.scenario == "twist" else 0.0)
    centre_local, axes, _ = principal_axes(obj.vertices)

    az, el, cam_dir, right = _view(rng)
    d = -right if cfg.occlusion == "light" else (-right - cam_dir) / np.sqrt(2.0)
    R0, d = _rest_rotation(rng, grasps["right"], d)
    up = np.array([0.0, 0.0, 1.0])
    m = sched.motion
    if cfg.scenario == "twist":
        # About the object's own long axis, in place.
        axis = R0 @ axes[0]
        c_t = np.zeros((n, 3))
    else:
        axis = rng.normal(size=3)
        axis[2] += 1.5
        axis /= np.linalg.norm(axis)
        # handover carries the object towards the left hand; carry moves it anywhere.
        carry = np.cross(up, d) * rng.uniform(-0.04, 0.04) + d * rng.uniform(0.0, 0.06)
        if cfg.scenario == "carry":
            carry = np.cross(up, d) * rng.uniform(-0.06, 0.06) + d * rng.uniform(-0.05, 0.05)
        c_t = np.outer(np.sin(np.pi * m) * cfg.lift, up) + np.outer(m, carry)
    R_move = Rotation.from_rotvec(np.outer(m, axis) * angle).as_matrix()
    object_R = R_move @ R0
    object_t = c_t - np.einsum("tij,j->ti", object_R, centre_local)

    placements = {}
    for side in cfg.sides:
        g, s = grasps[side], sched.hands[side]
        d_side = R0 @ g.palm_normal_obj
        if side == sched.holder:
            # The holder keeps its rest placement; the object turns in its grip.
            rest_R, rest_t = np.repeat(R0[None], n, 0), np.repeat(object_t[:1], n, 0)
            hand_A, hand_b, _ = _follow_object(
                models[side], betas, g, rest_R, rest_t, rest_R @ R0.T, d_side, s.away, s.closed
            )
            # Canonical hand -> object coordinates, per frame.
            rel_R = np.einsum("tji,tjk->tik", object_R, hand_A)
            rel_b = np.einsum("tji,tj->ti", object_R, hand_b - object_t)
            pose = close_on_surface(models[side], betas, g, obj.vertices, obj.faces, rel_R, rel_b)
        else:
            hand_A, hand_b, pose = _follow_object(
                models[side], betas, g, object_R, object_t, R_move, d_side, s.away, s.closed
            )
        placements[side] = (models[side], betas, hand_A, hand_b, pose, s.label)

    target = c_t.mean(0) + np.array([0, 0, 0.01])
    Rw, tw, R_wc, t_wc = _cameras(rng, cfg, target, az, el)
    return _world_scene(cfg, obj, Rw, tw, R_wc, t_wc, object_R, object_t, placements)


def render_frame(scene: SynthScene, i: int, *, width: int | None = None, height: int | None = None):
    """Render frame ``i`` of a scene (object label 1, each hand its `HandTrack.label`: 2 for
    ``hand_side``'s, 3 for the other), every mesh in one z-buffer."""
    cfg = scene.config
    obj = scene.obj
    verts = obj.vertices @ scene.object_R[i].T + scene.object_t[i]
    normals = scene.object_normals @ scene.object_R[i].T
    meshes = [
        RenderMesh(verts, obj.faces, OBJECT_LABEL, uv=obj.uv, texture=obj.texture, normals=normals)
    ] + [
        RenderMesh(h.vertices[i], h.model.faces, h.label, color=SKIN) for h in scene.hands.values()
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


def _joints_hidden(
    render, label: int, uv: np.ndarray, z: np.ndarray, joints: np.ndarray, vertices: np.ndarray
) -> np.ndarray:
    """[J] bool: the joints of the hand drawn with ``label`` that ``render`` does not show.

    A joint (projection ``uv`` [J, 2], camera depth ``z`` [J]) is hidden where the surface the
    image shows at its pixel lies in front of it and is another mesh's (the object, the other
    hand), or the hand's own nearer than the skin over that joint can be (the palm over the
    fingers curled behind it). A joint lies inside its finger or palm, about as deep as its
    distance ``r`` to the nearest vertex (``joints`` [J, 3], ``vertices`` [V, 3], metres) on
    the thin side and deeper on the other, so its own skin may be max(2.5 cm, 2 r + 5 mm) in
    front of it; another mesh hides it only more than 5 mm in front (a fingertip pressed on the
    object's near side is seen). The backdrop never hides a joint.
    """
    h, w = render.label.shape
    col = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
    row = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
    lab, dep = render.label[row, col], render.depth[row, col]
    depth_in_skin = np.min(np.linalg.norm(joints[:, None] - vertices[None], axis=-1), axis=1)
    own_skin = np.maximum(0.025, 2.0 * depth_in_skin + 0.005)
    other = (lab != label) & (lab != 0)
    return (dep > 0) & np.where(other, dep < z - 0.005, dep < z - own_skin)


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


def _observe_hand(rng, level: NoiseLevel, scene: SynthScene, hand: HandTrack, object_init):
    """One hand's Stage 1-2 inputs from its truth: its initialisation (`perturb_hand`, with the
    object's initialisation ``object_init``), its ground-truth state, the true and detected 2D
    joints and the observed contact flags; every draw from ``rng``, in this order."""
    from ..formats import HandObjectState

    R_i, t_i, s_i, gt_scale = object_init
    cam_fwd = scene.R_wc[:, 2, :]
    pose_i, orient_i, transl_i, betas_i = perturb_hand(
        rng, level, hand.pose, hand.global_orient, hand.transl, hand.betas, cam_fwd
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
        hand_pose=hand.pose,
        hand_global_orient=hand.global_orient,
        hand_transl=hand.transl,
        hand_betas=hand.betas,
        hand_scale=1.0,
        joints3d=hand.joints3d,
        contact=hand.contact,
    )
    uv, in_front = _project(scene.K, scene.R_wc, scene.t_wc, hand.joints3d)
    # A detector sees only what the image shows: a joint outside the picture (a hand that
    # reaches in or leaves) is not detected, whatever its true projection.
    width, height = scene.config.width, scene.config.height
    inside = (uv[..., 0] >= -0.5) & (uv[..., 0] < width - 0.5)
    inside &= (uv[..., 1] >= -0.5) & (uv[..., 1] < height - 0.5)
    vis = in_front & inside
    j2d, conf = perturb_joints2d(rng, level, uv, vis)
    contact_obs = perturb_contact(rng, level, hand.contact)
    return {
        "init": init,
        "gt": gt,
        "uv": uv,
        "visible": vis,
        "joints2d": j2d,
        "conf": conf,
        "contact": contact_obs,
    }


def generate_sequence(
    config: SynthConfig, out_dir: str | Path, *, overwrite: bool = False, progress: bool = False
) -> Path:
    """Build, render, corrupt and write a sequence to ``out_dir``; returns its path.

    With two hands each hand gets its own Stage 1-2 errors at the same level, drawn
    independently: ``hand_side``'s from the same stream as a single hand's, the other's from a
    generator of its own (so adding a hand changes nothing of the first hand's draws).
    """
    from ..formats import GaussianCloud, SequenceMeta, SequenceWriter
    from ..sog import gaussian_cloud_from_mesh

    cfg = config
    level = noise_level(cfg.noise)
    scene = build_scene(cfg)
    n = cfg.num_frames
    rng = np.random.default_rng([cfg.seed, 1])
    two = cfg.hands == "both"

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
    obs = {
        side: _observe_hand(
            rng if k == 0 else np.random.default_rng([cfg.seed, 2]),
            level,
            scene,
            scene.hands[side],
            (R_i, t_i, s_i, gt_scale),
        )
        for k, side in enumerate(cfg.sides)
    }

    def per_hand(value):
        """A per-hand value as the writer takes it: a mapping with two hands, else the value."""
        values = {side: value(side) for side in cfg.sides}
        return values if two else values[cfg.hand_side]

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

    source = {
        "generator": "grag_jax.synth",
        "config": cfg.to_json(),
        "object": scene.obj.name,
        "flipped_init_frames": np.nonzero(flipped)[0].tolist(),
        "depth_scale": depth_scale,
        "asset_size": asset_size,
        "phase": per_hand(lambda side: scene.hands[side].phase.tolist()),
        "gt_min_hand_object_distance_m": per_hand(
            lambda side: [round(float(x), 6) for x in scene.hands[side].min_distance]
        ),
    }
    if two:
        source["scenario"] = cfg.scenario
        source["gt_min_hand_hand_distance_m"] = [
            round(float(x), 6) for x in scene.hand_hand_distance
        ]
    meta = SequenceMeta(
        num_frames=n,
        fps=cfg.fps,
        width=cfg.width,
        height=cfg.height,
        hand_side=cfg.hand_side,
        hand_model=cfg.hand_model,
        gt_object_mesh="gt/object_mesh.obj",
        source=source,
        hands=tuple(sorted(cfg.sides)) if two else None,
    )
    # The masks' errors draw from a stream of their own, so that exact masks (every named
    # level) leave every other draw of the sequence as it was.
    mask_rng = np.random.default_rng([cfg.seed, 3])
    mask_bias = {
        name: level.mask_bias_px * float(mask_rng.choice([-1.0, 1.0]))
        for name in ("object", *cfg.sides)
    }
    # Which joints each frame hides (`_joints_hidden`), from the joints' camera depths.
    joints_z = {
        side: (
            np.einsum("tij,tkj->tki", scene.R_wc, scene.hands[side].joints3d) + scene.t_wc[:, None]
        )[..., 2]
        for side in cfg.sides
    }
    hidden = {side: np.zeros(joints_z[side].shape, bool) for side in cfg.sides}
    out_dir = Path(out_dir)
    with SequenceWriter(out_dir, meta, overwrite=overwrite) as writer:
        for i in range(n):
            r = render_frame(scene, i)
            depth_obs = perturb_depth(rng, level, r.depth, depth_scale)
            exact = {"object": r.label == OBJECT_LABEL}
            exact.update({side: r.label == scene.hands[side].label for side in cfg.sides})
            masks = perturb_masks(mask_rng, level, exact, mask_bias)
            for side in cfg.sides:
                hand = scene.hands[side]
                hidden[side][i] = _joints_hidden(
                    r,
                    hand.label,
                    obs[side]["uv"][i],
                    joints_z[side][i],
                    hand.joints3d[i],
                    hand.vertices[i],
                )
            hand_masks = per_hand(lambda side, masks=masks: masks[side])
            writer.write_frame(i, r.rgb, masks["object"], hand_masks, depth_obs)
            if progress:
                print(f"frame {i + 1}/{n}", flush=True)
        writer.write_cameras(scene.K, scene.R_wc, scene.t_wc)
        # Occluded joints' detections from a stream of their own (unchanged at every named
        # level, whose occluded joints are detected like visible ones).
        joint_rng = np.random.default_rng([cfg.seed, 4])
        for side in cfg.sides:
            obs[side]["joints2d"], obs[side]["conf"] = perturb_occluded_joints2d(
                joint_rng,
                level,
                obs[side]["uv"],
                obs[side]["joints2d"],
                obs[side]["conf"],
                hidden[side] & obs[side]["visible"],
            )
        writer.write_joints2d(
            per_hand(lambda side: obs[side]["joints2d"]), per_hand(lambda side: obs[side]["conf"])
        )
        writer.write_contact(flags=per_hand(lambda side: obs[side]["contact"]))
        writer.write_init(per_hand(lambda side: obs[side]["init"]))
        writer.write_gaussians(asset)
        writer.write_ground_truth(
            per_hand(lambda side: obs[side]["gt"]),
            per_hand(lambda side: scene.hands[side].vertices),
        )
        scene.obj.write_obj(writer.path / "gt" / "object_mesh.obj")
        # Noise-free observations, for tests and for separating error sources (with two
        # hands each hand's under its prefix, as in joints2d.npz).
        observations = {}
        for side in cfg.sides:
            prefix = f"{side}_" if two else ""
            observations[prefix + "joints2d"] = obs[side]["uv"].astype(np.float32)
            observations[prefix + "joints2d_visible"] = obs[side]["visible"]
            observations[prefix + "joints2d_hidden"] = hidden[side]
            observations[prefix + "contact_observed"] = obs[side]["contact"]
        np.savez(writer.path / "gt" / "observations.npz", **observations, init_flipped=flipped)
        (writer.path / "gt" / "README.txt").write_text(
            "Ground truth of a grag_jax synthetic sequence; the config is in meta.json "
            "source.config.\n" + json.dumps({"object": scene.obj.name}) + "\n"
        )
    return out_dir
