"""Grasp synthesis: place a hand so that its palm and fingers wrap an object.

The construction is geometric and deterministic given a seed:

1. The object's principal axes (PCA of its surface) give a grasp frame: the longest axis runs
   along the hand's knuckle line (pinky -> index), the shortest along the palm normal, so the
   fingers wrap around the object's thinnest section.
2. The object is moved along the palm normal until its surface lies ``palm_gap`` in front of the
   palm vertices.
3. Each finger closes (all three joints together, distal ones a little less) until one of its
   vertices comes within ``contact_gap`` of the object surface; the thumb first swings across
   the palm (opposition), then closes the same way.

Distances to the object use :class:`SurfaceSDF`, a signed distance from dense oriented surface
samples (sign from the nearest sample's normal), exact enough at the millimetre scale of contact.
Hand geometry comes from ``grag_jax.hand`` in its canonical frame: for a right hand the fingers
point along -x, the palm faces -y and the thumb sits on +z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "SurfaceSDF",
    "Grasp",
    "synthesize_grasp",
    "hand_frame",
    "principal_axes",
    "posed_hand",
]

_PAD = 32


_JIT_CACHE: dict = {}


def posed_hand(
    model,
    betas: np.ndarray,
    pose: np.ndarray,
    orient: np.ndarray | None = None,
    transl: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Hand vertices [B, V, 3] and joints [B, 21, 3] for a batch of parameters (numpy, float64).

    Batches are padded to a multiple of 32 and run through one jitted forward pass, so a whole
    sequence costs one compilation instead of an eager op-by-op evaluation.
    """
    import equinox as eqx
    import jax.numpy as jnp

    from ..hand import hand_forward

    pose = np.atleast_2d(np.asarray(pose, np.float64))
    b = len(pose)
    orient = np.zeros((b, 3)) if orient is None else np.atleast_2d(orient)
    transl = np.zeros((b, 3)) if transl is None else np.atleast_2d(transl)
    padded = -(-b // _PAD) * _PAD
    pad = lambda x: np.concatenate([x, np.zeros((padded - b,) + x.shape[1:])])  # noqa: E731
    fn = _JIT_CACHE.get("forward")
    if fn is None:
        fn = eqx.filter_jit(
            lambda m, be, p, o, t: (lambda out: (out.vertices, out.joints))(
                hand_forward(m, be, p, o, t)
            )
        )
        _JIT_CACHE["forward"] = fn
    v, j = fn(
        model,
        jnp.asarray(np.asarray(betas, np.float64)),
        jnp.asarray(pad(pose)),
        jnp.asarray(pad(orient)),
        jnp.asarray(pad(transl)),
    )
    return np.asarray(v, np.float64)[:b], np.asarray(j, np.float64)[:b]


class SurfaceSDF:
    """Approximate signed distance to a triangle mesh (positive outside), from surface samples."""

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, *, num_samples: int = 40000, seed: int = 0
    ):
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        keep = area > 0
        normals = cross[keep] / (2 * area[keep, None])
        rng = np.random.default_rng(seed)
        pick = rng.choice(np.count_nonzero(keep), size=num_samples, p=area[keep] / area[keep].sum())
        r1, r2 = rng.uniform(size=(2, num_samples))
        s1 = np.sqrt(r1)
        w = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
        t = tri[keep][pick]
        pts = np.einsum("nk,nkj->nj", w, t)
        self.points = np.concatenate([pts, v])
        # Vertex normals for the vertex samples: area-weighted face normals.
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, f[keep][:, k], cross[keep])
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)
        self.normals = np.concatenate([normals[pick], vn])
        self.tree = cKDTree(self.points)

    def __call__(self, query: np.ndarray) -> np.ndarray:
        q = np.asarray(query, dtype=np.float64)
        shape = q.shape[:-1]
        q = q.reshape(-1, 3)
        d, i = self.tree.query(q, k=1)
        side = np.sum((q - self.points[i]) * self.normals[i], axis=1)
        return (np.where(side < 0, -d, d)).reshape(shape)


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
    """

    pose: np.ndarray
    open_pose: np.ndarray
    R: np.ndarray
    b: np.ndarray
    finger_angles: np.ndarray
    min_distance: float
    palm_normal_obj: np.ndarray
    lateral_obj: np.ndarray


def _finger_vertex_sets(weights: np.ndarray) -> list[np.ndarray]:
    from ..hand._model import FINGER_JOINTS

    owner = np.argmax(np.asarray(weights), axis=1)
    # The thumb's metacarpal sits against the palm (and the object); only its two distal
    # segments decide when it has closed.
    sets = [
        np.nonzero(np.isin(owner, joints[1:] if k == 0 else joints))[0]
        for k, joints in enumerate(FINGER_JOINTS)
    ]
    return sets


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
    steps: int = 48,
    twist_deg: float = 15.0,
) -> Grasp:
    """A power grasp of the object mesh (object-local ``vertices``, ``faces``) by ``model``.

    Args:
        model: a ``grag_jax.hand.HandModel``.
        betas: hand shape [10].
        seed: chooses the axis signs and a small twist about the knuckle line.
        palm_gap: distance kept between palm and object surface (metres).
        contact_gap: a finger stops closing when within this distance of the surface (metres).
        max_flexion: the largest flexion per joint tried (radians).
        steps: flexion values scanned per finger.
        twist_deg: range of the random rotation of the object about the knuckle line.
    """
    import jax.numpy as jnp

    from ..hand._model import FINGER_JOINTS

    rng = np.random.default_rng(seed)
    side = model.side
    betas = np.asarray(betas, dtype=np.float64)
    sdf = SurfaceSDF(vertices, faces, seed=seed)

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

    # Open pre-grasp: slightly flexed fingers, thumb partly opposed.
    def articulation(angles: np.ndarray, opposition: float) -> np.ndarray:
        pose = np.zeros((len(angles), 45))
        for k, joints in enumerate(FINGER_JOINTS[1:], start=1):
            for q, ratio in zip(joints, (1.0, 1.1, 0.8), strict=True):
                pose[:, 3 * (q - 1) : 3 * q] = (angles[:, k] * ratio)[:, None] * flex_axis
        t1, t2, t3 = FINGER_JOINTS[0]
        # Opposition: swing the thumb about the finger direction towards the palm side.
        opp_axis = fdir if side == "right" else -fdir
        pose[:, 3 * (t1 - 1) : 3 * t1] = opposition * opp_axis + 0.3 * angles[:, :1] * thumb_flex
        pose[:, 3 * (t2 - 1) : 3 * t2] = (0.8 * angles[:, 0])[:, None] * thumb_flex
        pose[:, 3 * (t3 - 1) : 3 * t3] = (0.7 * angles[:, 0])[:, None] * thumb_flex
        return pose

    # Object placement in the canonical hand frame.
    centre, axes, half = principal_axes(np.asarray(vertices))
    signs = rng.choice([-1.0, 1.0], size=2)
    a_lat, a_nrm = signs[0] * axes[0], signs[1] * axes[2]
    # (lat, f, n) is right-handed for a right hand and left-handed for a left one.
    a_f = np.cross(a_nrm, a_lat) * (1.0 if side == "right" else -1.0)
    obj_frame = np.stack([a_lat, a_f, a_nrm])  # rows in object coordinates
    twist = np.radians(rng.uniform(-twist_deg, twist_deg))
    c, s = np.cos(twist), np.sin(twist)
    twist_m = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # about the lateral axis
    hand_axes = np.stack([lat, fdir, nrm])
    # R_oh maps object coordinates to canonical hand coordinates: obj axis k -> hand axis k.
    R_oh = hand_axes.T @ twist_m @ obj_frame
    palm_vertices = np.nonzero(
        (np.argmax(np.asarray(model.weights), axis=1) == 0) & ((v_flat[0] - palm_c) @ nrm > 0.0)
    )[0]
    opposition = 0.9
    open_angles = np.full((1, 5), 0.25)
    v_open = np.asarray(forward(jnp.asarray(articulation(open_angles, opposition)))[0])[0]
    palm_pts = v_open[palm_vertices] if len(palm_vertices) else v_open

    def place(depth: float) -> tuple[np.ndarray, np.ndarray]:
        b_oh = palm_c + nrm * depth - R_oh @ centre
        return R_oh, b_oh

    # Smallest depth along the palm normal with the palm ``palm_gap`` off the surface.
    lo_d, hi_d = 0.0, float(2.0 * np.linalg.norm(half) + 0.05)
    for _ in range(40):
        mid = 0.5 * (lo_d + hi_d)
        R_oh, b_oh = place(mid)
        pts_obj = (palm_pts - b_oh) @ R_oh  # canonical hand -> object coordinates
        if sdf(pts_obj).min() < palm_gap:
            lo_d = mid
        else:
            hi_d = mid
    R_oh, b_oh = place(hi_d)

    # Close every finger: scan the flexion, stop just before contact.
    grid = np.linspace(0.0, max_flexion, steps)
    cand = np.repeat(grid[:, None], 5, axis=1)
    verts = np.asarray(forward(jnp.asarray(articulation(cand, opposition)))[0])
    d_all = sdf((verts - b_oh) @ R_oh)  # [steps, V]
    angles = np.empty(5)
    for k, ids in enumerate(fingers):
        dk = d_all[:, ids].min(axis=1)
        hit = np.nonzero(dk < contact_gap)[0]
        if len(hit) == 0:
            angles[k] = grid[-1]
        else:
            angles[k] = grid[max(hit[0] - 1, 0)] if dk[hit[0]] < -contact_gap else grid[hit[0]]
    pose = articulation(angles[None], opposition)[0]
    open_pose = articulation(np.full((1, 5), 0.15), 0.5 * opposition)[0]
    v_final = np.asarray(forward(jnp.asarray(pose[None]))[0])[0]
    dmin = float(sdf((v_final - b_oh) @ R_oh).min())
    # Object -> hand is x_h = R_oh x_o + b_oh; the grasp stores hand -> object.
    R = R_oh.T
    b = -R_oh.T @ b_oh
    return Grasp(
        pose=pose,
        open_pose=open_pose,
        R=R,
        b=b,
        finger_angles=angles,
        min_distance=dmin,
        palm_normal_obj=R @ nrm,
        lateral_obj=R @ lat,
    )
