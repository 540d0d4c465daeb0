"""Per-window preprocessed data: everything the objective reads that does not depend on y.

:func:`preprocess_window` runs once per window on the host (NumPy, OpenCV, SciPy) and returns a
:class:`WindowData` of fixed shapes, so all windows of a sequence share one compiled objective.
A window shorter than ``window_length`` (the end of a sequence) is padded by repeating its last
frame with ``valid = False``; every term ignores invalid frames.
"""

from __future__ import annotations

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..sog import ImageSoG, build_image_sogs, colour_features
from ._neighbours import build_neighbour_table

__all__ = [
    "HandData",
    "WindowData",
    "pointmap_median_depths",
    "preprocess_window",
    "signed_distance_transform",
]


class HandData(eqx.Module):
    """Preprocessed per-frame arrays of the second hand of a two-hand window (axis T).

    The tracked hand's arrays stay in `WindowData`'s fields (its entries ``[..., 1]`` of
    ``mask_pixels``, ``depth_median``, ``depth_valid``); these are the same arrays for the other
    hand. ``present`` says whether the hand is in the frame: a missing hand's frame contributes
    nothing to any term and no gradient (masked, so windows with and without it share one
    compiled program).
    """

    hand_sdt: Float[Array, "T H W"]
    mask_pixels: Float[Array, " T"]
    depth_median: Float[Array, " T"]  # pointmap median depth in its mask
    depth_valid: Bool[Array, " T"]
    joints2d: Float[Array, "T 21 2"]
    joints2d_conf: Float[Array, "T 21"]
    contact: Float[Array, " T"]
    orient_ref: Float[Array, "T 3"]
    present: Bool[Array, " T"]


class WindowData(eqx.Module):
    """Preprocessed per-frame arrays of one window (leading axis T = frames).

    The object and hand masks are not stored: a pixel is inside mask x exactly when
    ``Phi^x < 0`` (see :func:`signed_distance_transform`). ``occluder_mask`` marks where a
    hand may hide the object: the tracked hand's mask and, in a two-hand sequence, the other
    hand's (a hand the window does not model still covers the object); the visibility gate
    reads it.
    """

    intrinsics: Float[Array, "T 3 3"]
    rotation_wc: Float[Array, "T 3 3"]
    translation_wc: Float[Array, "T 3"]
    image_sog: ImageSoG  # leaves [T, M, ...]
    neighbour_table: Int[Array, "T GY GX k"]
    object_sdt: Float[Array, "T H W"]
    hand_sdt: Float[Array, "T H W"]
    occluder_mask: Bool[Array, "T H W"]  # the tracked hand's mask | every other hand's
    mask_pixels: Float[Array, "T 2"]  # (object, hand) mask pixel counts
    depth_median: Float[Array, "T 2"]  # pointmap median depth in the (object, hand) masks
    depth_valid: Bool[Array, "T 2"]
    depth_map: Float[Array, "T H W"]  # observed z-depth, 0 where invalid
    joints2d: Float[Array, "T 21 2"]
    joints2d_conf: Float[Array, "T 21"]
    contact: Float[Array, " T"]
    valid: Bool[Array, " T"]
    frozen: Bool[Array, " T"]
    object_rotation_ref: Float[Array, "T 3 3"]
    hand_orient_ref: Float[Array, "T 3"]
    neighbour_cell: int = eqx.field(static=True, default=8)
    # The second hand of a two-hand window (None: a single-hand window, today's program).
    other_hand: HandData | None = None

    @property
    def num_frames(self) -> int:
        return int(self.valid.shape[-1])

    @property
    def image_size(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return int(self.object_sdt.shape[-2]), int(self.object_sdt.shape[-1])


def signed_distance_transform(mask: ArrayLike) -> np.ndarray:
    """Signed Euclidean distance to the mask boundary in pixels: negative inside, positive out.

    The boundary lies between pixel centres, so the smallest magnitudes are 0.5 (exact
    ``cv2.DIST_L2``, ``DIST_MASK_PRECISE``): outside ``d_to_mask - 0.5``, inside
    ``-(d_to_background - 0.5)``. An empty mask has no boundary to measure to: it returns
    zeros (callers switch the term off by the mask pixel count, and "inside" is empty); a full
    mask measures the inside distance to the image border.
    """
    mask = np.asarray(mask, bool)
    if mask.ndim != 2:
        raise ValueError(f"signed distance transform: expected a 2D mask, got shape {mask.shape}")
    if not mask.any():
        return np.zeros(mask.shape, np.float32)
    inside = mask.astype(np.uint8)
    if mask.all():
        padded = np.pad(inside, 1)
        d_in = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        return -(d_in - 0.5).astype(np.float32)
    d_out = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_in = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(mask, -(d_in - 0.5), d_out - 0.5).astype(np.float32)


def pointmap_median_depths(depth: ArrayLike, mask: ArrayLike) -> tuple[float, bool]:
    """Median z-depth of valid (finite, > 0) pointmap pixels inside a mask, and whether any."""
    depth = np.asarray(depth)
    sel = np.asarray(mask, bool) & np.isfinite(depth) & (depth > 0)
    if not sel.any():
        return 0.0, False
    return float(np.median(depth[sel])), True


def _optional_field(frames, name):
    value = frames.get(name) if isinstance(frames, dict) else getattr(frames, name, None)
    return None if value is None else np.asarray(value)


def _field(frames, name):
    if isinstance(frames, dict):
        if name not in frames:
            raise ValueError(f"preprocess_window: frames lack the field {name!r}")
        return np.asarray(frames[name])
    if not hasattr(frames, name):
        raise ValueError(f"preprocess_window: frames lack the field {name!r}")
    return np.asarray(getattr(frames, name))


def _table_margin(sigmas, valid, sigmas_out: float) -> float | None:
    """The neighbour table's margin in pixels: ``sigmas_out`` of the frame's largest image
    Gaussian (``build_neighbour_table``); 0 (or no valid Gaussian): every block."""
    if sigmas_out <= 0 or not np.any(valid):
        return None
    return float(sigmas_out * np.max(np.asarray(sigmas)[np.asarray(valid, bool)]))


def preprocess_window(
    frames,
    object_rotation_ref: Float[ArrayLike, "T 3 3"],
    hand_orient_ref: Float[ArrayLike, "T 3"],
    *,
    window_length: int | None = None,
    frozen: ArrayLike | None = None,
    max_image_gaussians: int = 1024,
    num_neighbours: int = 64,
    neighbour_cell: int = 8,
    neighbour_margin: float = 0.0,
    quadtree_kwargs: dict | None = None,
    colour_space: str = "rgb",
    other_hand_orient_ref: Float[ArrayLike, "T 3"] | None = None,
    dtype=np.float32,
) -> WindowData:
    """Preprocess a window of frames (a ``FrameBatch`` or a dict with its field names).

    ``frames`` carries rgb [T,H,W,3] uint8, object_mask and hand_mask [T,H,W] bool, optionally
    other_hand_mask [T,H,W] bool (the hand a two-hand sequence has besides the tracked one;
    None or absent: no other hand), depth
    [T,H,W] (metres, 0 = invalid), K, R_wc, t_wc, joints2d [T,21,2], joints2d_conf [T,21] and
    contact [T]. ``object_rotation_ref`` / ``hand_orient_ref`` are the rotations around which
    the window's rotation variables are deltas (normally the initial poses). ``frozen`` marks
    frames held fixed, normally ``[True, False, ...]`` for every window after the first (the
    frame shared with the previous window; see docs/OBJECTIVE.md). ``colour_space`` maps the
    image Gaussians' colours (``grag_jax.sog.colour_features``); the object SoG's colours must
    have gone through the same map (the tracker does both from ``sog.colour_space``).

    Two hands: ``other_hand_mask`` alone only hides the object (``occluder_mask``). With
    ``other_hand_orient_ref`` [T,3] (the other hand's reference orientation, normally its
    initial one) the window also models the other hand (``WindowData.other_hand``, a
    `HandData`); the frames must then carry ``other_hand_mask``, ``other_joints2d`` [T,21,2],
    ``other_joints2d_conf`` [T,21] and ``other_contact`` [T], and may carry
    ``other_hand_present`` [T] bool (absent: the hand is in every frame).
    """
    rgb = _field(frames, "rgb")
    obj_mask = _field(frames, "object_mask").astype(bool)
    hand_mask = _field(frames, "hand_mask").astype(bool)
    other = _optional_field(frames, "other_hand_mask")
    other_mask = np.zeros_like(hand_mask) if other is None else np.asarray(other, bool)
    depth = _field(frames, "depth")
    t = rgb.shape[0]
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"preprocess_window: rgb must be (T, H, W, 3), got {rgb.shape}")
    h, w = rgb.shape[1:3]
    for name, arr in (
        ("object_mask", obj_mask),
        ("hand_mask", hand_mask),
        ("other_hand_mask", other_mask),
        ("depth", depth),
    ):
        if arr.shape != (t, h, w):
            raise ValueError(f"preprocess_window: {name} must be ({t}, {h}, {w}), got {arr.shape}")
    length = t if window_length is None else int(window_length)
    if not 1 <= t <= length:
        raise ValueError(f"preprocess_window: {t} frames do not fit a window of {length}")
    fields = {
        "intrinsics": (_field(frames, "K"), (3, 3)),
        "rotation_wc": (_field(frames, "R_wc"), (3, 3)),
        "translation_wc": (_field(frames, "t_wc"), (3,)),
        "joints2d": (_field(frames, "joints2d"), (21, 2)),
        "joints2d_conf": (_field(frames, "joints2d_conf"), (21,)),
        "contact": (_field(frames, "contact"), ()),
        "object_rotation_ref": (np.asarray(object_rotation_ref), (3, 3)),
        "hand_orient_ref": (np.asarray(hand_orient_ref), (3,)),
    }
    for name, (arr, shape) in fields.items():
        if arr.shape != (t, *shape):
            raise ValueError(f"preprocess_window: {name} must be {(t, *shape)}, got {arr.shape}")
    sogs, _ = build_image_sogs(
        rgb, obj_mask, max_gaussians=max_image_gaussians, dtype=dtype, **(quadtree_kwargs or {})
    )
    tables = np.stack(
        [
            build_neighbour_table(
                sogs.means[i],
                sogs.valid[i],
                h,
                w,
                k=num_neighbours,
                cell=neighbour_cell,
                margin=_table_margin(sogs.sigmas[i], sogs.valid[i], neighbour_margin),
            )
            for i in range(t)
        ]
    )
    obj_sdt = np.stack([signed_distance_transform(m) for m in obj_mask])
    hand_sdt = np.stack([signed_distance_transform(m) for m in hand_mask])
    med = [
        [pointmap_median_depths(depth[i], m[i]) for m in (obj_mask, hand_mask)] for i in range(t)
    ]
    depth_median = np.array([[v for v, _ in row] for row in med])
    depth_valid = np.array([[ok for _, ok in row] for row in med])
    mask_pixels = np.stack([obj_mask.sum(axis=(1, 2)), hand_mask.sum(axis=(1, 2))], axis=-1)
    depth_map = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    other_fields = None
    if other_hand_orient_ref is not None:
        if other is None:
            raise ValueError("preprocess_window: other_hand_orient_ref needs other_hand_mask")
        present = _optional_field(frames, "other_hand_present")
        other_fields = {
            "joints2d": (_field(frames, "other_joints2d"), (21, 2)),
            "joints2d_conf": (_field(frames, "other_joints2d_conf"), (21,)),
            "contact": (_field(frames, "other_contact"), ()),
            "orient_ref": (np.asarray(other_hand_orient_ref), (3,)),
            "present": (np.ones(t, bool) if present is None else present.astype(bool), ()),
        }
        for name, (arr, shape) in other_fields.items():
            if arr.shape != (t, *shape):
                raise ValueError(
                    f"preprocess_window: the other hand's {name} must be {(t, *shape)}, "
                    f"got {arr.shape}"
                )
        other_med = [pointmap_median_depths(depth[i], other_mask[i]) for i in range(t)]
    frozen_arr = np.zeros(t, bool) if frozen is None else np.asarray(frozen, bool)[:t]
    if frozen_arr.shape != (t,):
        raise ValueError(f"preprocess_window: frozen must have {t} entries, got {frozen_arr.shape}")

    def pad(a):
        a = np.asarray(a)
        if length == t:
            return a
        return np.concatenate([a, np.repeat(a[-1:], length - t, axis=0)], axis=0)

    valid = np.concatenate([np.ones(t, bool), np.zeros(length - t, bool)])
    # device_put, not jnp.asarray: the latter compiles a small program per new shape.
    f = lambda a: jax.device_put(pad(a).astype(dtype))
    other_data = None
    if other_fields is not None:
        other_data = HandData(
            hand_sdt=f(np.stack([signed_distance_transform(m) for m in other_mask])),
            mask_pixels=f(other_mask.sum(axis=(1, 2))),
            depth_median=f(np.array([v for v, _ in other_med])),
            depth_valid=jnp.asarray(pad(np.array([ok for _, ok in other_med], bool))),
            joints2d=f(other_fields["joints2d"][0]),
            joints2d_conf=f(other_fields["joints2d_conf"][0]),
            contact=f(other_fields["contact"][0]),
            orient_ref=f(other_fields["orient_ref"][0]),
            present=jnp.asarray(pad(other_fields["present"][0])),
        )
    return WindowData(
        intrinsics=f(fields["intrinsics"][0]),
        rotation_wc=f(fields["rotation_wc"][0]),
        translation_wc=f(fields["translation_wc"][0]),
        image_sog=ImageSoG(
            means=f(sogs.means),
            sigmas=f(sogs.sigmas),
            colors=f(colour_features(sogs.colors, colour_space)),
            counts=f(sogs.counts),
            valid=jnp.asarray(pad(sogs.valid)),
        ),
        neighbour_table=jnp.asarray(pad(tables)),
        object_sdt=f(obj_sdt),
        hand_sdt=f(hand_sdt),
        occluder_mask=jnp.asarray(pad(hand_mask | other_mask)),
        mask_pixels=f(mask_pixels),
        depth_median=f(depth_median),
        depth_valid=jnp.asarray(pad(depth_valid)),
        depth_map=f(depth_map),
        joints2d=f(fields["joints2d"][0]),
        joints2d_conf=f(fields["joints2d_conf"][0]),
        contact=f(fields["contact"][0]),
        valid=jnp.asarray(valid),
        frozen=jnp.asarray(pad(frozen_arr)),
        object_rotation_ref=f(fields["object_rotation_ref"][0]),
        hand_orient_ref=f(fields["hand_orient_ref"][0]),
        neighbour_cell=int(neighbour_cell),
        other_hand=other_data,
    )
