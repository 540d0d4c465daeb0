"""Stage 1-2 error models: what the tracker receives instead of the ground truth.

A synthetic sequence stores the exact ground truth beside a corrupted copy that imitates the
upstream models (SAM3D object layout, Dyn-HaMR hand, Depth Anything pointmaps, a 2D keypoint
detector, a VLM contact flag). Each error source has one documented parameter in
:class:`NoiseLevel`; the named levels in :data:`NOISE_LEVELS` ("none", "light", "medium",
"heavy") are the presets the CLI and the benchmark suite use. Temporal structure matters for a
tracker, so most errors are a per-sequence bias plus a slowly drifting component plus per-frame
jitter rather than white noise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "NoiseLevel",
    "NOISE_LEVELS",
    "noise_level",
    "smooth_noise",
    "perturb_object_poses",
    "perturb_hand",
    "perturb_depth",
    "perturb_joints2d",
    "perturb_contact",
    "perturb_asset",
    "perturb_masks",
    "perturb_occluded_joints2d",
    "with_mask_noise",
    "with_occluded_joints",
]


@dataclass(frozen=True)
class NoiseLevel:
    """Magnitudes of every simulated Stage 1-2 error (angles in degrees, lengths in metres).

    Object layout (SAM3D-like):
        object_rot_bias_deg: constant rotation error of the whole sequence (random axis).
        object_rot_drift_deg: slowly varying rotation error (std, correlated over ~8 frames).
        object_rot_jitter_deg: per-frame rotation jitter (std per axis).
        object_flip_prob: per-frame probability of a 180 degree flip about a principal axis of
            the object (the flips Stage 2's quaternion check is meant to undo).
        object_ray_rel_sigma: depth error along the viewing ray, std as a fraction of the depth,
            on top of the part explained by the scale error (bias + drift).
        object_lateral_sigma: translation error perpendicular to the ray (std, metres).
        object_scale_error: (low, high) range of |s_init / s_gt - 1|; the sign is random.
        scale_depth_coupling: fraction of the scale error that also moves the object along the
            ray (monocular scale-depth ambiguity: a bigger object further away looks the same).
        asset_size_error: (low, high) range of |a - 1| for the asset's size a x the true size
            (random sign): a single-image 3D generator gets the form right and the size only
            roughly, so ``gt.object_scale = 1 / a`` maps the asset to the true object.
        asset_shape_sigma: amplitude of the smooth displacement of the Gaussian asset (metres).
        asset_color_sigma: per-Gaussian colour noise plus a global colour cast (RGB in [0, 1]).
    Hand (Dyn-HaMR-like):
        hand_transl_sigma: translation bias + drift (std per axis, metres); the depth component
            is doubled, as monocular hand depth is the least certain.
        hand_transl_jitter: per-frame translation jitter (metres).
        hand_orient_sigma_deg: global orientation error (degrees, bias + jitter).
        hand_pose_sigma: articulation error per joint axis (radians, smooth + jitter).
        hand_betas_sigma: error of the 10 shape coefficients.
    Observations:
        depth_rel_sigma: per-pixel relative depth noise (std).
        depth_scale_error: global scale error of the pointmap, |scale - 1| (random sign).
        depth_hole_fraction: fraction of pixels set to 0 (invalid).
        joints2d_sigma_px: 2D joint noise (std, pixels).
        joints2d_dropout: probability that a joint is missing (confidence 0).
        contact_wrong_fraction: fraction of frames whose contact flag is wrong, taken
            preferentially next to the true contact transitions (where a VLM errs).
        joints2d_occluded_sigma_px: a detector's error on the joints the image does not show
            (behind the object, the other hand, or the hand's own palm and fingers): their
            detections are drawn afresh around the true projection with this std (pixels) and
            their confidence is halved, as keypoint detectors guess occluded joints with low
            confidence.
        mask_boundary_px: a segmenter's boundary error: each mask's outline moves in and out
            by a smooth random field of this std (pixels), drawn afresh every frame.
        mask_bias_px: a per-mask, per-sequence growth (+) or shrinkage (-) of the outline of
            this magnitude (pixels, random sign): a segmenter that cuts tight or loose.
        The named levels keep exact masks (0 and 0) and occluded joints like visible ones
        (0), so their sequences and every figure measured on them stay as they were;
        ``--mask-noise`` and ``--occluded-joints`` (``synth``, ``suite.py``) add those errors
        on top of a level.
    """

    name: str = "custom"
    object_rot_bias_deg: float = 0.0
    object_rot_drift_deg: float = 0.0
    object_rot_jitter_deg: float = 0.0
    object_flip_prob: float = 0.0
    object_ray_rel_sigma: float = 0.0
    object_lateral_sigma: float = 0.0
    object_scale_error: tuple[float, float] = (0.0, 0.0)
    scale_depth_coupling: float = 0.5
    asset_size_error: tuple[float, float] = (0.0, 0.0)
    asset_shape_sigma: float = 0.0
    asset_color_sigma: float = 0.0
    hand_transl_sigma: float = 0.0
    hand_transl_jitter: float = 0.0
    hand_orient_sigma_deg: float = 0.0
    hand_pose_sigma: float = 0.0
    hand_betas_sigma: float = 0.0
    depth_rel_sigma: float = 0.0
    depth_scale_error: float = 0.0
    depth_hole_fraction: float = 0.0
    joints2d_sigma_px: float = 0.0
    joints2d_dropout: float = 0.0
    contact_wrong_fraction: float = 0.0
    joints2d_occluded_sigma_px: float = 0.0
    mask_boundary_px: float = 0.0
    mask_bias_px: float = 0.0

    def replace(self, **changes) -> NoiseLevel:
        return dataclasses.replace(self, **changes)


#: The named Stage 1-2 error models of ``synth --noise`` (``none``: exact inputs).
NOISE_LEVELS: dict[str, NoiseLevel] = {
    "none": NoiseLevel(name="none"),
    "light": NoiseLevel(
        name="light",
        object_rot_bias_deg=4.0,
        object_rot_drift_deg=2.0,
        object_rot_jitter_deg=1.0,
        object_flip_prob=0.0,
        object_ray_rel_sigma=0.02,
        object_lateral_sigma=0.004,
        object_scale_error=(0.10, 0.15),
        asset_size_error=(0.05, 0.10),
        asset_shape_sigma=0.002,
        asset_color_sigma=0.04,
        hand_transl_sigma=0.006,
        hand_transl_jitter=0.002,
        hand_orient_sigma_deg=3.0,
        hand_pose_sigma=0.06,
        hand_betas_sigma=0.2,
        depth_rel_sigma=0.01,
        depth_scale_error=0.03,
        depth_hole_fraction=0.01,
        joints2d_sigma_px=1.5,
        joints2d_dropout=0.02,
        contact_wrong_fraction=0.03,
    ),
    "medium": NoiseLevel(
        name="medium",
        object_rot_bias_deg=8.0,
        object_rot_drift_deg=4.0,
        object_rot_jitter_deg=2.0,
        object_flip_prob=0.03,
        object_ray_rel_sigma=0.04,
        object_lateral_sigma=0.008,
        object_scale_error=(0.10, 0.30),
        asset_size_error=(0.10, 0.20),
        asset_shape_sigma=0.004,
        asset_color_sigma=0.08,
        hand_transl_sigma=0.012,
        hand_transl_jitter=0.004,
        hand_orient_sigma_deg=6.0,
        hand_pose_sigma=0.12,
        hand_betas_sigma=0.4,
        depth_rel_sigma=0.02,
        depth_scale_error=0.06,
        depth_hole_fraction=0.03,
        joints2d_sigma_px=3.0,
        joints2d_dropout=0.05,
        contact_wrong_fraction=0.06,
    ),
    "heavy": NoiseLevel(
        name="heavy",
        object_rot_bias_deg=15.0,
        object_rot_drift_deg=7.0,
        object_rot_jitter_deg=4.0,
        object_flip_prob=0.08,
        object_ray_rel_sigma=0.08,
        object_lateral_sigma=0.015,
        object_scale_error=(0.20, 0.30),
        asset_size_error=(0.15, 0.25),
        asset_shape_sigma=0.007,
        asset_color_sigma=0.12,
        hand_transl_sigma=0.025,
        hand_transl_jitter=0.008,
        hand_orient_sigma_deg=10.0,
        hand_pose_sigma=0.2,
        hand_betas_sigma=0.8,
        depth_rel_sigma=0.04,
        depth_scale_error=0.12,
        depth_hole_fraction=0.08,
        joints2d_sigma_px=6.0,
        joints2d_dropout=0.12,
        contact_wrong_fraction=0.12,
    ),
}


def noise_level(spec: str | NoiseLevel) -> NoiseLevel:
    """A named level (``none``, ``light``, ``medium``, ``heavy``) or a NoiseLevel unchanged."""
    if isinstance(spec, NoiseLevel):
        return spec
    try:
        return NOISE_LEVELS[spec]
    except KeyError as err:
        raise ValueError(f"noise level {spec!r}: expected one of {sorted(NOISE_LEVELS)}") from err


def with_mask_noise(spec: str | NoiseLevel, pixels: float) -> str | NoiseLevel:
    """``spec`` with a segmenter's errors of ``pixels`` added (boundary std and bias alike).

    0 returns ``spec`` itself, so a named level stays a name (and its sequences unchanged).
    The level keeps its name with ``+masks<pixels>`` appended, as ``meta.json`` records it.
    """
    if pixels == 0:
        return spec
    level = noise_level(spec)
    return level.replace(
        name=f"{level.name}+masks{pixels:g}", mask_boundary_px=pixels, mask_bias_px=pixels
    )


def with_occluded_joints(spec: str | NoiseLevel, pixels: float) -> str | NoiseLevel:
    """``spec`` with occluded 2D joints detected ``pixels`` off (std) at half confidence.

    0 returns ``spec`` itself; otherwise the level's name gets ``+occluded<pixels>``.
    """
    if pixels == 0:
        return spec
    level = noise_level(spec)
    return level.replace(name=f"{level.name}+occluded{pixels:g}", joints2d_occluded_sigma_px=pixels)


def smooth_noise(
    rng: np.random.Generator, num_frames: int, dim: int, sigma: float, correlation: float = 8.0
) -> np.ndarray:
    """Temporally correlated Gaussian noise [T, dim] with marginal std ``sigma``.

    White noise filtered by a Gaussian kernel of std ``correlation`` frames, renormalised so that
    the per-frame standard deviation stays ``sigma`` whatever the sequence length.
    """
    if sigma == 0.0 or num_frames == 0:
        return np.zeros((num_frames, dim))
    half = int(3 * correlation) + 1
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / correlation) ** 2)
    kernel /= np.sqrt(np.sum(kernel**2))
    white = rng.normal(size=(num_frames + 2 * half, dim))
    out = np.stack([np.convolve(white[:, d], kernel, mode="valid") for d in range(dim)], axis=1)
    return sigma * out[:num_frames]


def _random_rotvec(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return np.radians(angle_deg) * axis


def perturb_object_poses(
    rng: np.random.Generator,
    level: NoiseLevel,
    R: np.ndarray,
    t: np.ndarray,
    scale: float,
    camera_centres: np.ndarray,
    principal_axes: np.ndarray,
    object_centre_local: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Corrupt object poses as a per-frame 6D layout estimator would.

    The error is applied about the object's centre (not the mesh origin, which may be far from
    the geometry for scans). Translation errors are mostly along the ray from the camera centre
    to the object centre; a share ``scale_depth_coupling`` of the scale error moves the object
    along that ray too.

    Args:
        R, t: ground truth [T, 3, 3], [T, 3]. scale: ground-truth scale.
        camera_centres: [T, 3] camera centres in the world.
        principal_axes: [3, 3] rows = object-local principal axes (flip axes).
        object_centre_local: [3] object-local centre.
    Returns:
        (R_init, t_init, scale_init, flipped [T] bool).
    """
    n = len(R)
    lo, hi = level.object_scale_error
    e_s = rng.uniform(lo, hi) * rng.choice([-1.0, 1.0])
    scale_init = float(scale * (1.0 + e_s))
    bias = Rotation.from_rotvec(_random_rotvec(rng, level.object_rot_bias_deg))
    drift = smooth_noise(rng, n, 3, np.radians(level.object_rot_drift_deg))
    jitter = rng.normal(size=(n, 3)) * np.radians(level.object_rot_jitter_deg)
    err = Rotation.from_rotvec(drift + jitter) * bias
    flipped = rng.uniform(size=n) < level.object_flip_prob
    flip_axis = principal_axes[rng.integers(0, 3, size=n)]
    R_flip = Rotation.from_rotvec(np.pi * flip_axis).as_matrix()
    # World rotation error about the object centre; flips in the object's own frame.
    R_init = err.as_matrix() @ R
    R_init = np.where(flipped[:, None, None], R_init @ R_flip, R_init)

    c_gt = scale * np.einsum("tij,j->ti", R, object_centre_local) + t
    ray = c_gt - camera_centres
    dist = np.linalg.norm(ray, axis=1, keepdims=True)
    ray_dir = ray / dist
    ray_err = level.scale_depth_coupling * e_s + rng.normal() * level.object_ray_rel_sigma
    ray_err = ray_err + smooth_noise(rng, n, 1, level.object_ray_rel_sigma, 6.0)[:, 0]
    ray_err = ray_err + rng.normal(size=n) * 0.3 * level.object_ray_rel_sigma
    lateral = rng.normal(size=3) * level.object_lateral_sigma + smooth_noise(
        rng, n, 3, level.object_lateral_sigma
    )
    lateral -= np.sum(lateral * ray_dir, axis=1, keepdims=True) * ray_dir
    c_init = c_gt + ray_dir * (ray_err[:, None] * dist) + lateral
    t_init = c_init - scale_init * np.einsum("tij,j->ti", R_init, object_centre_local)
    return R_init, t_init, scale_init, flipped


def perturb_hand(
    rng: np.random.Generator,
    level: NoiseLevel,
    pose: np.ndarray,
    global_orient: np.ndarray,
    transl: np.ndarray,
    betas: np.ndarray,
    camera_forward: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Corrupt MANO-style hand parameters (pose [T,45], orient [T,3], transl [T,3], betas [10]).

    The orientation error is a rotation about the wrist's own frame composed onto the true one;
    a hand translation error mostly along the camera's forward axis ([T, 3] unit vectors).
    """
    n = len(pose)
    pose_n = pose + smooth_noise(rng, n, pose.shape[1], level.hand_pose_sigma, 5.0)
    pose_n = pose_n + 0.3 * level.hand_pose_sigma * rng.normal(size=pose.shape)
    o_bias = _random_rotvec(rng, level.hand_orient_sigma_deg)
    o_err = Rotation.from_rotvec(
        o_bias[None] + smooth_noise(rng, n, 3, np.radians(0.5 * level.hand_orient_sigma_deg))
    )
    orient_n = (Rotation.from_rotvec(global_orient) * o_err).as_rotvec()
    tb = rng.normal(size=3) * level.hand_transl_sigma + smooth_noise(
        rng, n, 3, level.hand_transl_sigma
    )
    depth_extra = np.sum(tb * camera_forward, axis=1, keepdims=True) * camera_forward
    transl_n = transl + tb + depth_extra + rng.normal(size=(n, 3)) * level.hand_transl_jitter
    betas_n = betas + rng.normal(size=betas.shape) * level.hand_betas_sigma
    return pose_n, orient_n, transl_n, betas_n


def perturb_depth(
    rng: np.random.Generator, level: NoiseLevel, depth: np.ndarray, global_scale: float
) -> np.ndarray:
    """A noisy depth map: global scale, relative per-pixel noise, and holes (0 = invalid)."""
    d = depth.astype(np.float64) * global_scale
    d = d * (1.0 + level.depth_rel_sigma * rng.normal(size=depth.shape))
    holes = rng.uniform(size=depth.shape) < level.depth_hole_fraction
    d = np.where((depth > 0) & ~holes, d, 0.0)
    return np.maximum(d, 0.0).astype(np.float32)


def perturb_joints2d(
    rng: np.random.Generator, level: NoiseLevel, joints2d: np.ndarray, visible: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Detector-like 2D joints [T, 21, 2] and confidences [T, 21] from the true projections.

    Joints the image does not show (``visible`` False: behind the camera or outside the
    picture) and random dropouts get confidence 0; the others get a confidence in [0.6, 1]
    that decreases with their simulated error.
    """
    noise = rng.normal(size=joints2d.shape) * level.joints2d_sigma_px
    j = joints2d + noise
    err = np.linalg.norm(noise, axis=-1)
    conf = np.clip(1.0 - err / (10.0 * max(level.joints2d_sigma_px, 1e-6)), 0.6, 1.0)
    drop = (rng.uniform(size=conf.shape) < level.joints2d_dropout) | ~visible
    conf = np.where(drop, 0.0, conf)
    return j, conf.astype(np.float32)


def perturb_occluded_joints2d(
    rng: np.random.Generator,
    level: NoiseLevel,
    true_uv: np.ndarray,
    joints2d: np.ndarray,
    conf: np.ndarray,
    occluded: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The detections of the joints the image does not show ([T, 21] ``occluded``) redrawn.

    An occluded joint that is detected (confidence > 0) is placed at its true projection plus
    noise of std ``joints2d_occluded_sigma_px`` and its confidence halved; every other joint
    keeps its detection. Unchanged with the std 0.
    """
    if level.joints2d_occluded_sigma_px == 0.0:
        return joints2d, conf
    guess = true_uv + rng.normal(size=true_uv.shape) * level.joints2d_occluded_sigma_px
    redraw = occluded & (conf > 0)
    j = np.where(redraw[..., None], guess, joints2d)
    c = np.where(redraw, 0.5 * conf, conf)
    return j, c.astype(np.float32)


def perturb_contact(rng: np.random.Generator, level: NoiseLevel, contact: np.ndarray) -> np.ndarray:
    """Flip the contact flag on a fraction of frames, preferring frames near transitions."""
    c = np.asarray(contact, dtype=np.float32).copy()
    n = len(c)
    k = int(round(level.contact_wrong_fraction * n))
    if k == 0:
        return c
    edges = np.nonzero(np.diff(c) != 0)[0]
    dist = (
        np.min(np.abs(np.arange(n)[:, None] - edges[None]), axis=1)
        if len(edges)
        else (np.full(n, n))
    )
    weight = np.exp(-dist / 2.0) + 0.05
    pick = rng.choice(n, size=min(k, n), replace=False, p=weight / weight.sum())
    c[pick] = 1.0 - c[pick]
    return c


def perturb_asset(
    rng: np.random.Generator, level: NoiseLevel, means: np.ndarray, colors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A shape- and colour-perturbed copy of a Gaussian asset (object-local means [N, 3]).

    Shape: a smooth displacement field (a sum of random low-frequency sinusoids of the position,
    wavelength ~ the object size) with amplitude ``asset_shape_sigma``, as generated assets get
    the overall form right and the details wrong. Colour: a global cast plus per-Gaussian noise.
    """
    means = np.asarray(means, dtype=np.float64)
    extent = float(np.max(np.ptp(means, axis=0)))
    disp = np.zeros_like(means)
    for _ in range(6):
        freq = rng.normal(size=3) * (2 * np.pi / max(extent, 1e-3))
        phase = rng.uniform(0, 2 * np.pi)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        disp += np.sin(means @ freq + phase)[:, None] * direction[None]
    disp *= level.asset_shape_sigma / max(np.sqrt(np.mean(np.sum(disp**2, axis=1))), 1e-12)
    cast = rng.normal(size=3) * 0.5 * level.asset_color_sigma
    col = colors + cast[None] + rng.normal(size=colors.shape) * level.asset_color_sigma
    return means + disp, np.clip(col, 0.0, 1.0)


def perturb_masks(
    rng: np.random.Generator,
    level: NoiseLevel,
    masks: dict[str, np.ndarray],
    bias: dict[str, float],
) -> dict[str, np.ndarray]:
    """Segmenter-like copies of one frame's exact masks ({name: [H, W] bool}, disjoint).

    Each outline moves to where the mask's signed distance (pixels, positive outside) equals
    ``bias[name]`` plus a smooth field of std ``mask_boundary_px`` (bicubic upsampling of white
    noise on a grid of about 24 px, so the outline wobbles over tens of pixels, not pixel by
    pixel). A pixel that two grown masks both claim stays with the mask it truly belongs to,
    or with neither where it is background, so the masks stay disjoint as a per-object
    segmenter's instance masks are after their overlap is resolved.
    """
    import cv2

    masks = {name: np.asarray(m, dtype=bool) for name, m in masks.items()}
    if level.mask_boundary_px == 0.0 and not any(bias.values()):
        return {name: m.copy() for name, m in masks.items()}
    out = {}
    for name, m in masks.items():
        h, w = m.shape
        if not m.any():
            out[name] = m.copy()
            continue
        u8 = m.astype(np.uint8)
        outside = cv2.distanceTransform(1 - u8, cv2.DIST_L2, 5)
        inside = cv2.distanceTransform(u8, cv2.DIST_L2, 5)
        signed = np.where(m, 0.5 - inside, outside - 0.5)
        grid = (max(2, h // 24 + 2), max(2, w // 24 + 2))
        coarse = rng.normal(size=grid).astype(np.float32)
        field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        field *= level.mask_boundary_px / max(float(np.std(field)), 1e-6)
        out[name] = signed < bias[name] + field
    names = list(out)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            both = out[a] & out[b]
            out[a] = out[a] & ~(both & ~masks[a])
            out[b] = out[b] & ~(both & ~masks[b])
    return out
