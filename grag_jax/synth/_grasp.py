"""Grasp synthesis: place a hand so that its palm and fingers wrap an object.

The construction is geometric and deterministic given a seed:

1. The object's principal axes (PCA of its surface) give a grasp frame: the longest axis runs
   along the hand's knuckle line (pinky -> index), the shortest along the palm normal, so the
   fingers wrap around the object's thinnest section.
2. The object is moved along the palm normal until its surface lies ``palm_gap`` in front of the
   palm vertices (the thenar eminence included).
3. Each finger closes from slightly extended (all three joints together, distal ones a little
   less) until its closest vertex is ``contact_gap`` from the object surface (a scan for the
   first contact, then a bisection); the thumb swings across the palm (opposition) as it
   closes. A finger that wraps past a thin object without touching closes fully.

`close_on_surface` re-closes a grasp's fingers frame by frame on an object that turns in the
hand (a two-hand twist): each finger stops at its first contact along the grasp's closing path,
so the fingers slide on the surface instead of entering it.

Distances to the object use :class:`MeshSDF`: the exact distance to the triangles, signed by the
generalised winding number, so the palm bisection starts from a correctly "inside" palm and the
fingers stop at the true surface.
Hand geometry comes from ``grag_jax.hand`` in its canonical frame: for a right hand the fingers
point along -x, the palm faces -y and the thumb sits on +z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._mesh_sdf import MeshSDF

__all__ = [
    "Grasp",
    "close_on_surface",
    "synthesize_grasp",
    "hand_frame",
    "principal_axes",
]


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, axes [3, 3] rows sorted by decreasing extent, half extents [3]) of a point set."""
    p = np.asarray(points, dtype=np.float64)
    mean = p.mean(0)
    _, _, vt = np.linalg.svd(p - mean, full_matrices=False)
    proj = (p - mean) @ vt.T
    lo, hi = proj.min(0), proj.max(0)
    half = 0.5 * (hi - lo)
    order = np.argsort(-half)
    axes = vt[order]
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    centre = mean + ((lo + hi) / 2)[order] @ axes
    return centre, axes, half[order]


def hand_frame(joints21: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Palm centre [3] and frame [3, 3] with rows (lateral l, finger f, palm normal n).

    l points from the pinky knuckle to the index knuckle, f from the wrist towards the middle
    knuckle (orthogonalised), n = l x f out of the palm for a right hand (mirrored for a left).
    """
    j = np.asarray(joints21, dtype=np.float64)
    wrist, index1, middle1, ring1, pinky1 = j[0], j[5], j[9], j[13], j[17]
    f = middle1 - wrist
    f /= np.linalg.norm(f)
    lat = index1 - pinky1
    lat -= np.dot(lat, f) * f
    lat /= np.linalg.norm(lat)
    n = np.cross(lat, f) if side == "right" else np.cross(f, lat)
    centre = 0.45 * wrist + 0.55 * (index1 + middle1 + ring1 + pinky1) / 4
    return centre, np.stack([lat, f, n])


@dataclass(frozen=True)
class Grasp:
    """A grasp in the object's frame.

    Hand vertices in object-local coordinates are ``x_obj = R @ x_canon + b`` where ``x_canon``
    are the canonical (identity global orientation, zero translation) articulated vertices.
    ``closing`` [K, 45] samples the closing path from ``open_pose`` (first) to ``pose`` (last)
    along which the fingers were scanned: the thumb's opposition is not linear in the pose
    parameters, so a straight line between the two poses could pass through the object.
    """

    def pose_at(self, closure: np.ndarray) -> np.ndarray:
        """Poses [T, 45] at closures [T] in [0, 1] (0 open, 1 closed), along ``closing``."""
        x = np.clip(np.asarray(closure, np.float64), 0.0, 1.0) * (len(self.closing) - 1)
        lo = np.minimum(np.floor(x).astype(int), len(self.closing) - 2)
        w = (x - lo)[:, None]
        return (1.0 - w) * self.closing[lo] + w * self.closing[lo + 1]

    pose: np.ndarray
    open_pose: np.ndarray
    closing: np.ndarray
    R: np.ndarray
    b: np.ndarray
    finger_angles: np.ndarray
    min_distance: float
    palm_normal_obj: np.ndarray
    lateral_obj: np.ndarray


def _finger_vertex_sets(weights: np.ndarray) -> list[np.ndarray]:
    """Vertices owned (largest skinning weight) by each finger's three joints."""
    from ..hand import FINGER_JOINTS

    owner = np.argmax(np.asarray(weights), axis=1)
    return [np.nonzero(np.isin(owner, joints))[0] for joints in FINGER_JOINTS]


def synthesize_grasp(
    model,
    betas: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    seed: int = 0,
    palm_gap: float = 0.004,
    contact_gap: float = 0.002,
    max_flexion: float = 1.6,
    max_extension: float = 0.5,
    steps: int = 96,
    refine_steps: int = 12,
    twist_deg: float = 15.0,
    open_fraction: float = 0.1,
    attempts: int = 8,
    lateral_axis: int = 0,
    normal_axis: int = 2,
    normal_sign: float | None = None,
) -> Grasp:
    """A power grasp of the object mesh (object-local ``vertices``, ``faces``) by ``model``.

    The palm is placed ``palm_gap`` from the surface; each finger then closes from extended
    (the thumb swinging across the palm as it closes) until its closest vertex is
    ``contact_gap`` from the surface, or to ``max_flexion`` when it wraps past the object
    without touching. Closing stops at the first
    contact, so no finger ends inside the object and the partly open poses on the way there are
    free of the object too.

    Args:
        model: a ``grag_jax.hand.HandModel``.
        betas: hand shape [10].
        seed: chooses the axis signs and a small twist about the knuckle line of each attempt.
        palm_gap: distance kept between the flat hand and the object surface (metres).
        contact_gap: a finger stops closing at this distance from the surface (metres).
        max_flexion: the largest flexion per joint tried (radians).
        max_extension: the largest extension (negative flexion) tried (radians).
        steps: flexion values scanned per finger to find the first contact.
        refine_steps: bisection steps between the last free and the first touching value.
        twist_deg: range of the random rotation of the object about the knuckle line.
        open_fraction: the pre-grasp (reach and release) pose closes each finger this fraction
            of the way from fully extended to its final flexion.
        attempts: seeded placements (axis signs, twist) tried until one touches with at least
            two fingers and does not penetrate.
        lateral_axis, normal_axis: the object's principal axes (0 longest, 2 shortest) laid
            along the knuckle line and the palm normal: the default wraps the fingers around
            the thinnest section; ``normal_axis=0`` puts the palm on an end of the longest axis
            (a second hand's grasp, clear of the first).
        normal_sign: which side the palm comes from (+1: the palm normal runs along the
            axis, so the hand sits on its negative side); None draws it with the seed.
    """
    import jax.numpy as jnp

    from ..hand import FINGER_JOINTS, posed_hand

    rng = np.random.default_rng(seed)
    side = model.side
    betas = np.asarray(betas, dtype=np.float64)
    sdf = MeshSDF(vertices, faces)

    def forward(poses):
        return posed_hand(model, betas, np.asarray(poses))

    flat = np.zeros(45)
    v_flat, j_flat = (np.asarray(a) for a in forward(jnp.asarray(flat[None])))
    palm_c, frame = hand_frame(j_flat[0], side)
    lat, fdir, nrm = frame
    fingers = _finger_vertex_sets(model.weights)

    # Flexion axes per finger in the canonical frame: rotating the finger direction towards the
    # palm normal. For index..pinky that is the knuckle line direction (sign by handedness).
    flex_axis = np.cross(fdir, nrm)
    flex_axis /= np.linalg.norm(flex_axis)
    thumb_dir = j_flat[0, 4] - j_flat[0, 2]
    thumb_dir /= np.linalg.norm(thumb_dir)
    thumb_flex = np.cross(thumb_dir, nrm)
    thumb_flex /= np.linalg.norm(thumb_flex)
    opposition = 0.9
    opp_axis = fdir if side == "right" else -fdir

    def articulation(angles: np.ndarray) -> np.ndarray:
        """Poses [B, 45] from per-finger closing angles [B, 5] (thumb first)."""
        pose = np.zeros((len(angles), 45))
        for k, joints in enumerate(FINGER_JOINTS[1:], start=1):
            for q, ratio in zip(joints, (1.0, 1.1, 0.8), strict=True):
                pose[:, 3 * (q - 1) : 3 * q] = (angles[:, k] * ratio)[:, None] * flex_axis
        t1, t2, t3 = FINGER_JOINTS[0]
        a = angles[:, 0]
        # The thumb opposes (swings about the finger direction across the palm) during the
        # first third of its closing and flexes throughout.
        swing = opposition * np.clip(a / (max_flexion / 3), 0.0, 1.0)
        pose[:, 3 * (t1 - 1) : 3 * t1] = swing[:, None] * opp_axis + (0.3 * a)[:, None] * thumb_flex
        pose[:, 3 * (t2 - 1) : 3 * t2] = (0.8 * a)[:, None] * thumb_flex
        pose[:, 3 * (t3 - 1) : 3 * t3] = (0.7 * a)[:, None] * thumb_flex
        return pose

    centre, axes, half = principal_axes(np.asarray(vertices))
    hand_axes = np.stack([lat, fdir, nrm])
    # The scan starts from extended fingers, so a finger that the rest pose already curls into
    # the object straightens to its first contact instead of staying inside.
    grid = np.linspace(-max_extension, max_flexion, steps)
    owner = np.argmax(np.asarray(model.weights), axis=1)
    # The palm includes the thenar eminence (skinned to the thumb's metacarpal), which bulges
    # towards the object whatever the thumb does.
    thumb_base = FINGER_JOINTS[0][0]
    palm_side = (v_flat[0] - palm_c) @ nrm > 0.0
    palm_ids = np.nonzero(np.isin(owner, (0, thumb_base)) & palm_side)[0]

    def to_object(points: np.ndarray, R_oh: np.ndarray, b_oh: np.ndarray) -> np.ndarray:
        return (points - b_oh) @ R_oh  # canonical hand -> object coordinates

    def attempt(signs: np.ndarray, twist: float):
        """One grasp for one choice of axis signs and twist: (R_oh, b_oh, angles, touching)."""
        # Object placement in the canonical hand frame.
        a_lat, a_nrm = signs[0] * axes[lateral_axis], signs[1] * axes[normal_axis]
        # (lat, f, n) is right-handed for a right hand and left-handed for a left one.
        a_f = np.cross(a_nrm, a_lat) * (1.0 if side == "right" else -1.0)
        obj_frame = np.stack([a_lat, a_f, a_nrm])  # rows in object coordinates
        c, s = np.cos(twist), np.sin(twist)
        twist_m = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # about the lateral axis
        # R_oh maps object coordinates to canonical hand coordinates: obj axis k -> hand axis k.
        R_oh = hand_axes.T @ twist_m @ obj_frame

        def place(depth: float) -> tuple[np.ndarray, np.ndarray]:
            b_oh = palm_c + nrm * depth - R_oh @ centre
            return R_oh, b_oh

        def finger_distances(angles: np.ndarray, b_oh: np.ndarray) -> np.ndarray:
            """Closest distance of each finger [B, 5] when finger k closes to angles[:, k]."""
            verts = np.asarray(forward(jnp.asarray(articulation(angles)))[0])
            d = sdf(to_object(verts, R_oh, b_oh))
            return np.stack([d[:, ids].min(axis=1) for ids in fingers], axis=1)

        # Two rounds: place the palm of the open hand and close the fingers, then place the
        # palm of that closed hand (the thumb's swing moves the thenar) and close again.
        palm_pts = v_flat[0][palm_ids]
        for _ in range(2):
            # Smallest depth along the palm normal with the palm ``palm_gap`` off the surface
            # (at depth 0 the object's centre sits on the palm, inside the object).
            # Two grid passes (64 depths, then 64 within the cell found) in one query each.
            lo_d, hi_d = 0.0, float(2.0 * np.linalg.norm(half) + 0.05)
            for _ in range(2):
                depths = np.linspace(lo_d, hi_d, 64)
                pts = np.stack([to_object(palm_pts, R_oh, place(d)[1]) for d in depths])
                blocked = sdf(pts).min(axis=1) < palm_gap
                last = int(np.nonzero(blocked)[0].max()) if blocked.any() else -1
                if last < 0:
                    hi_d = depths[0]
                    break
                lo_d, hi_d = depths[last], depths[min(last + 1, 63)]
            R_oh, b_oh = place(hi_d)

            # Close every finger: scan to the first value within contact_gap, then bisect
            # between the last free value and that one (the fingers move independently, so
            # all close at once).
            d_grid = finger_distances(np.repeat(grid[:, None], 5, axis=1), b_oh)  # [steps, 5]
            touching = d_grid < contact_gap
            first = np.where(touching.any(axis=0), np.argmax(touching, axis=0), -1)
            lo = grid[np.maximum(first - 1, 0)]
            hi = grid[np.maximum(first, 0)]
            for _ in range(refine_steps):
                mid = 0.5 * (lo + hi)
                free = finger_distances(mid[None], b_oh)[0] >= contact_gap
                lo, hi = np.where(free, mid, lo), np.where(free, hi, mid)
            angles = np.where(first > 0, lo, np.where(first < 0, grid[-1], grid[0]))
            closed = np.asarray(forward(jnp.asarray(articulation(angles[None])))[0])[0]
            palm_pts = closed[palm_ids]
        return R_oh, b_oh, angles, int(np.sum(first > 0))

    # Seeded candidates: the first grasp that touches with at least two fingers and stays out
    # of the object wins (a thin or irregular part can let every finger wrap past, or a
    # concave one let a finger slip through between scan steps); else the best of them.
    best = None
    for _ in range(attempts):
        signs = rng.choice([-1.0, 1.0], size=2)
        if normal_sign is not None:
            signs[1] = normal_sign
        twist = float(np.radians(rng.uniform(-twist_deg, twist_deg)))
        R_oh, b_oh, angles, touching = attempt(signs, twist)
        pose = articulation(angles[None])[0]
        v_final = np.asarray(forward(jnp.asarray(pose[None]))[0])[0]
        dmin = float(sdf(to_object(v_final, R_oh, b_oh)).min())
        ok = touching >= 2 and -0.25 * contact_gap <= dmin <= palm_gap
        score = (ok, touching, -abs(min(dmin, 0.0)))
        if best is None or score > best[0]:
            best = (score, R_oh, b_oh, angles, pose, dmin)
        if ok:
            break
    _, R_oh, b_oh, angles, pose, dmin = best
    # Partly open: between the extended start of the scan and the closed pose, so every finger
    # is still short of its first contact.
    open_angles = grid[0] + open_fraction * (angles - grid[0])
    path = np.linspace(0.0, 1.0, 65)[:, None]
    closing = articulation((1.0 - path) * open_angles[None] + path * angles[None])
    open_pose = closing[0]
    # Object -> hand is x_h = R_oh x_o + b_oh; the grasp stores hand -> object.
    R = R_oh.T
    b = -R_oh.T @ b_oh
    return Grasp(
        pose=pose,
        open_pose=open_pose,
        closing=closing,
        R=R,
        b=b,
        finger_angles=angles,
        min_distance=dmin,
        palm_normal_obj=R @ nrm,
        lateral_obj=R @ lat,
    )


def close_on_surface(
    model,
    betas: np.ndarray,
    grasp: Grasp,
    vertices: np.ndarray,
    faces: np.ndarray,
    R: np.ndarray,
    b: np.ndarray,
    *,
    contact_gap: float = 0.002,
    steps: int = 24,
    refine_steps: int = 10,
) -> np.ndarray:
    """Poses [T, 45] of a hand whose fingers rest on an object that moves in its grip.

    Per frame the hand is placed by ``R`` [T, 3, 3], ``b`` [T, 3] (canonical hand coordinates
    to the object's: ``x_obj = R @ x_canon + b``) and each finger closes independently along
    ``grasp``'s closing path (``grasp.pose_at``) to its first point within ``contact_gap`` of
    the surface (a scan of ``steps`` closures, then a bisection), at most to the grasp's own
    closure: where the object still sits as grasped the pose is ``grasp.pose``, where it has
    turned the fingers open just enough to slide over it.
    """
    import jax.numpy as jnp

    from ..hand import FINGER_JOINTS, posed_hand

    sdf = MeshSDF(vertices, faces)
    betas = np.asarray(betas, dtype=np.float64)
    fingers = _finger_vertex_sets(model.weights)
    slots = np.zeros((len(FINGER_JOINTS), 45), bool)
    for k, joints in enumerate(FINGER_JOINTS):
        for q in joints:
            slots[k, 3 * (q - 1) : 3 * q] = True

    def poses(closure: np.ndarray) -> np.ndarray:
        """Poses [B, 45] with finger k at closure[:, k] along the closing path."""
        out = np.zeros((len(closure), 45))
        for k in range(len(FINGER_JOINTS)):
            out[:, slots[k]] = grasp.pose_at(closure[:, k])[:, slots[k]]
        return out

    def finger_distances(closure: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Closest distance of each finger [B, 5] at ``closure`` [B, 5] in ``frames`` [B]."""
        verts = np.asarray(posed_hand(model, betas, jnp.asarray(poses(closure)))[0])
        local = np.einsum("bij,bvj->bvi", R[frames], verts) + b[frames][:, None]
        d = sdf(local)
        return np.stack([d[:, ids].min(axis=1) for ids in fingers], axis=1)

    n, k = len(R), len(FINGER_JOINTS)
    grid = np.linspace(0.0, 1.0, steps)
    frames = np.repeat(np.arange(n), steps)
    closure = np.repeat(np.tile(grid, n)[:, None], k, axis=1)
    touching = (finger_distances(closure, frames) < contact_gap).reshape(n, steps, k)
    first = np.where(touching.any(axis=1), np.argmax(touching, axis=1), -1)  # [T, 5]
    lo, hi = grid[np.maximum(first - 1, 0)], grid[np.maximum(first, 0)]
    for _ in range(refine_steps):
        mid = 0.5 * (lo + hi)
        free = finger_distances(mid, np.arange(n)) >= contact_gap
        lo, hi = np.where(free, mid, lo), np.where(free, hi, mid)
    return poses(np.where(first > 0, lo, np.where(first < 0, 1.0, 0.0)))
