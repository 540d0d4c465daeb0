"""A procedural, MANO-shaped hand built by code: the embedded default model.

MANO's licence forbids shipping it, so the project generates its own hand: 16 joints on MANO's
kinematic tree, 45 articulation parameters, 10 shape directions and a closed genus-0 mesh of
about 750 vertices (palm, four fingers and a thumb with rounded phalanges and fingertip caps).
Everything is deterministic (no randomness), in metres, in MANO's canonical frame (flat right
hand, fingers along -x, palm facing -y, thumb towards +z, wrist at `CANONICAL_WRIST_RIGHT`).

Construction: the palm is a tube of rounded-rectangle cross sections swept from the wrist to
the knuckle line and capped at the wrist. Its last cross section is partitioned into four
12-point loops, one per finger (neighbouring fingers share a short "web" column), and each
finger is a tube of elliptic rings along its bones ending in a hemispherical cap. The thumb is a
tube grown from a 12-point hole cut in the palm's radial-palmar side. The mesh is therefore
watertight and manifold by construction.

Shape directions (one unit ~ one standard deviation of adult hands, about 4-8 %):
0 overall size, 1 finger length, 2 palm width, 3 finger thickness, 4 palm length, 5 thumb length,
6 palm thickness, 7 index length, 8 ring length, 9 little-finger length. ``shapedirs`` is the
central difference of the generator at +-1 unit (the generator is close to linear there).

Rigging: skinning weights blend smoothly across each joint (a few millimetres either side), the
joint regressor is `regressor_row` over the ring of vertices around each joint (exact at rest),
pose blend shapes are zero (plain LBS), and the pose PCA is the identity basis with a zero mean
(PCA coefficients equal axis-angles; the flat hand is the mean).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._model import (
    CANONICAL_WRIST_RIGHT,
    MANO_PARENTS,
    NUM_BETAS,
    NUM_JOINTS,
    NUM_POSE,
    HandModel,
    mirror_hand,
)
from ._rigging import contact_ids_from_zones, geometric_contact_zones, regressor_row

# Anatomical axes of the right hand in the canonical frame.
_DIST = np.array([-1.0, 0.0, 0.0])
_DORS = np.array([0.0, 1.0, 0.0])
_RAD = np.array([0.0, 0.0, 1.0])

_RING = 12  # points per finger / thumb ring
_PALM_S = np.array([0.0, 0.16, 0.33, 0.5, 0.67, 0.84, 1.0])


@dataclass(frozen=True)
class _Finger:
    name: str
    joints: tuple[int, int, int]  # MANO native joint ids, proximal to distal
    mcp: tuple[float, float, float]  # (along, radial, dorsal) offsets from the wrist joint
    spread_deg: float  # rotation toward the radial side in the palm plane
    lengths: tuple[float, float, float]  # proximal, middle, distal (to the fingertip surface)
    radii: tuple[float, float, float]


_FINGERS = (
    _Finger("index", (1, 2, 3), (0.086, 0.022, -0.001), 4.0, (0.041, 0.025, 0.022),
            (0.0090, 0.0082, 0.0075)),
    _Finger("middle", (4, 5, 6), (0.091, 0.001, 0.0), 0.0, (0.045, 0.028, 0.023),
            (0.0093, 0.0085, 0.0077)),
    _Finger("ring", (10, 11, 12), (0.086, -0.019, -0.002), -5.0, (0.042, 0.027, 0.022),
            (0.0087, 0.0080, 0.0073)),
    _Finger("pinky", (7, 8, 9), (0.076, -0.036, -0.005), -11.0, (0.033, 0.020, 0.020),
            (0.0076, 0.0070, 0.0065)),
)  # fmt: skip

# Thumb: carpometacarpal joint offset and three bone directions (along, radial, dorsal).
_THUMB_CMC = (0.027, 0.023, -0.011)
_THUMB_DIRS = ((0.58, 0.72, -0.38), (0.78, 0.56, -0.28), (0.86, 0.46, -0.22))
_THUMB_LENGTHS = (0.040, 0.032, 0.029)
_THUMB_RADII = (0.0128, 0.0105, 0.0095)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _step(t: np.ndarray | float, t0: float, half_width: float) -> np.ndarray:
    """0 before ``t0 - half_width``, 1 after ``t0 + half_width``, smooth in between."""
    return _smoothstep((np.asarray(t) - t0 + half_width) / (2.0 * half_width))


def _dims(betas: np.ndarray) -> dict[str, float]:
    b = np.asarray(betas, dtype=np.float64)
    return {
        "size": 1.0 + 0.04 * b[0],
        "finger_len": 1.0 + 0.05 * b[1],
        "palm_width": 1.0 + 0.05 * b[2],
        "finger_thick": 1.0 + 0.06 * b[3],
        "palm_len": 1.0 + 0.04 * b[4],
        "thumb_len": 1.0 + 0.06 * b[5],
        "palm_thick": 1.0 + 0.08 * b[6],
        "index_len": 1.0 + 0.05 * b[7],
        "ring_len": 1.0 + 0.05 * b[8],
        "pinky_len": 1.0 + 0.06 * b[9],
    }


class _Builder:
    """Accumulates vertices (with skinning weights) and quads/triangles."""

    def __init__(self):
        self.points: list[np.ndarray] = []
        self.weights: list[np.ndarray] = []
        self.faces: list[tuple[int, int, int]] = []

    def add(self, p: np.ndarray, w: dict[int, float]) -> int:
        self.points.append(np.asarray(p, dtype=np.float64))
        row = np.zeros(NUM_JOINTS)
        for j, x in w.items():
            row[j] += x
        self.weights.append(row / row.sum())
        return len(self.points) - 1

    def tube(self, ring_a: list[int], ring_b: list[int]) -> None:
        n = len(ring_a)
        for m in range(n):
            a0, a1 = ring_a[m], ring_a[(m + 1) % n]
            b0, b1 = ring_b[m], ring_b[(m + 1) % n]
            self.faces.append((a0, a1, b1))
            self.faces.append((a0, b1, b0))

    def fan(self, ring: list[int], apex: int) -> None:
        n = len(ring)
        for m in range(n):
            self.faces.append((ring[m], ring[(m + 1) % n], apex))


def _point(wrist: np.ndarray, along: float, radial: float, dorsal: float) -> np.ndarray:
    return wrist + along * _DIST + radial * _RAD + dorsal * _DORS


def _build(betas: np.ndarray):
    """The hand mesh for shape ``betas``: topology is the same for every ``betas``."""
    d = _dims(betas)
    size = d["size"]
    wrist = np.array(CANONICAL_WRIST_RIGHT)
    lw = lambda x: x * size * d["palm_width"]  # lateral (width) scaling
    ll = lambda x: x * size * d["palm_len"]  # along-palm scaling
    lt = lambda x: x * size * d["palm_thick"]  # palm thickness scaling
    len_scale = {"index": d["index_len"], "middle": 1.0, "ring": d["ring_len"],
                 "pinky": d["pinky_len"]}  # fmt: skip

    b = _Builder()
    joints = np.zeros((NUM_JOINTS, 3))
    joint_candidates: dict[int, list[int]] = {}
    joints[0] = wrist

    # --- finger frames and knuckle line --------------------------------------------------
    fingers = []
    for f in _FINGERS:
        mcp = _point(wrist, ll(f.mcp[0]), lw(f.mcp[1]), lt(f.mcp[2]))
        phi = np.deg2rad(f.spread_deg)
        e_a = np.cos(phi) * _DIST + np.sin(phi) * _RAD
        e_n = _DORS
        e_w = np.cross(e_n, e_a)  # radial side for this (left-handed) anatomical frame
        if e_w @ _RAD < 0:
            e_w = -e_w
        lengths = np.array(f.lengths) * size * d["finger_len"] * len_scale[f.name]
        radii = 1.1 * np.array(f.radii) * size * d["finger_thick"]
        fingers.append((f, mcp, e_a, e_w, e_n, lengths, radii))

    # Lateral boundaries of the four finger sectors at the knuckle line (radial -> ulnar).
    ws = [lw(f.mcp[1]) for f in _FINGERS]
    rs = [fr[6][0] for fr in fingers]
    bounds = [ws[0] + 1.25 * rs[0]]
    bounds += [0.5 * (ws[k] + ws[k + 1]) for k in range(3)]
    bounds += [ws[3] - 1.3 * rs[3]]
    # Distal end of the palm (along-axis) as a function of the lateral coordinate.
    end_w = [bounds[0]] + ws + [bounds[-1]]
    end_a = (
        [ll(_FINGERS[0].mcp[0]) - 0.006 * size]
        + [ll(f.mcp[0]) + 0.004 * size for f in _FINGERS]
        + [ll(_FINGERS[3].mcp[0]) - 0.004 * size]
    )
    order = np.argsort(end_w)
    a_end = lambda w: float(np.interp(w, np.asarray(end_w)[order], np.asarray(end_a)[order]))

    # Lateral layout of the 13 dorsal/palmar points (3 per finger sector).
    lat_dist = np.concatenate(
        [np.linspace(bounds[k], bounds[k + 1], 4)[:-1] for k in range(4)] + [[bounds[4]]]
    )
    wrist_half = lw(0.027)
    wrist_centre = lw(-0.003)
    lat_wrist = wrist_centre + (lat_dist - lat_dist.mean()) / np.ptp(lat_dist) * 2 * wrist_half
    a_start = ll(-0.012)
    thick_profile = lambda s: lt(0.0165 + (0.0145 - 0.0165) * min(s / 0.5, 1.0)
                                 + (0.0125 - 0.0145) * max((s - 0.5) / 0.5, 0.0))  # fmt: skip

    def palm_weight(along: float, radial_idx: float) -> dict[int, float]:
        """Wrist weight, blending into the nearest finger's first joint near the knuckles."""
        k = min(int(radial_idx) // 3, 3)
        f = fingers[k][0]
        t = along - ll(f.mcp[0])
        w1 = 0.5 * float(_step(t, -0.006 * size, 0.012 * size))
        return {0: 1.0 - w1, f.joints[0]: w1}

    # --- palm rings ------------------------------------------------------------------------
    palm_rings: list[list[int]] = []
    for s in _PALM_S:
        sl = 1.0 - (1.0 - s) ** 2  # the palm widens quickly past the wrist
        lat = (1 - sl) * lat_wrist + sl * lat_dist
        half = 0.5 * (lat.max() - lat.min())
        centre = 0.5 * (lat.max() + lat.min())
        thick = thick_profile(s)
        ring: list[int] = []

        def along_at(w, extra=0.0, s=s):
            return (1 - s) * a_start + s * a_end(w) + extra

        def bump(u):
            return (1.0 - np.abs(0.88 * u) ** 4) ** 0.25

        dorsal = []
        palmar = []
        for m, w in enumerate(lat):
            u = (w - centre) / half
            a = along_at(w)
            # The back of the hand arches slightly across the knuckles.
            nd = thick * bump(u) + 0.15 * thick * (1 - u * u) * s
            npm = -thick * bump(u) - 0.1 * thick * (1 - u * u) * (1 - abs(2 * s - 1))
            dorsal.append(b.add(_point(wrist, a, w, nd), palm_weight(a, m)))
            palmar.append(b.add(_point(wrist, a, w, npm), palm_weight(a, m)))
        side = []
        for w_edge, m_edge, sign in ((lat[-1], 12, -1.0), (lat[0], 0, 1.0)):
            a = along_at(w_edge)
            for nn in (0.42, -0.42) if sign < 0 else (-0.42, 0.42):
                p = _point(wrist, a, w_edge + sign * 0.3 * thick, nn * thick)
                side.append(b.add(p, palm_weight(a, m_edge)))
        # Loop: dorsal radial->ulnar, ulnar side top->bottom, palmar ulnar->radial,
        # radial side bottom->top.
        ring = dorsal + side[:2] + palmar[::-1] + side[2:]
        palm_rings.append(ring)
    joint_candidates[0] = palm_rings[0] + palm_rings[1]

    # --- thumb hole in the palm's radial-palmar side ----------------------------------------
    loop_len = len(palm_rings[0])  # 30
    hole_cols = [26, 27, 28, 29]  # palmar[1], palmar[0], radial side bottom, radial side top
    hole_rows = [1, 2, 3, 4]
    removed = {palm_rings[r][c] for r in hole_rows[1:-1] for c in hole_cols[1:-1]}
    hole = (
        [palm_rings[hole_rows[0]][c] for c in hole_cols]
        + [palm_rings[r][hole_cols[-1]] for r in hole_rows[1:-1]]
        + [palm_rings[hole_rows[-1]][c] for c in hole_cols[::-1]]
        + [palm_rings[r][hole_cols[0]] for r in hole_rows[-2:0:-1]]
    )
    skip_cells = {(r, c) for r in hole_rows[:-1] for c in hole_cols[:-1]}
    for r in range(len(palm_rings) - 1):
        ra, rb = palm_rings[r], palm_rings[r + 1]
        for m in range(loop_len):
            if (r, m) in skip_cells:
                continue
            a0, a1 = ra[m], ra[(m + 1) % loop_len]
            b0, b1 = rb[m], rb[(m + 1) % loop_len]
            b.faces.append((a0, a1, b1))
            b.faces.append((a0, b1, b0))

    # --- wrist cap ---------------------------------------------------------------------------
    r0 = palm_rings[0]
    ctr = np.mean([b.points[i] for i in r0], axis=0)
    inner = []
    for i in r0:
        p = ctr + 0.62 * (b.points[i] - ctr) - 0.006 * size * _DIST
        inner.append(b.add(p, {0: 1.0}))
    b.tube(inner, r0)
    apex = b.add(ctr - 0.009 * size * _DIST, {0: 1.0})
    b.fan(inner[::-1], apex)

    # --- fingers -----------------------------------------------------------------------------
    distal = palm_rings[-1]
    dorsal_idx = list(range(13))
    palmar_idx = [27 - m for m in range(13)]  # palmar[m] sits at loop index 27 - m
    thick_end = thick_profile(1.0)
    webs = {}
    for k in (1, 2, 3):
        w = bounds[k]
        a = a_end(w) + 0.008 * size
        n_f = 0.5 * (fingers[k - 1][1] - wrist) @ _DORS + 0.5 * (fingers[k][1] - wrist) @ _DORS
        jk = {0: 0.5, fingers[k - 1][0].joints[0]: 0.25, fingers[k][0].joints[0]: 0.25}
        top = b.add(_point(wrist, a, w, n_f + 0.30 * thick_end), jk)
        bottom = b.add(_point(wrist, a, w, n_f - 0.38 * thick_end), jk)
        webs[k] = (top, bottom)
    tips = []
    for k, (f, mcp, e_a, e_w, e_n, lengths, radii) in enumerate(fingers):
        top_d = [distal[dorsal_idx[3 * k + m]] for m in range(4)]
        bot_p = [distal[palmar_idx[3 * k + m]] for m in range(4)]
        right = list(webs[k + 1]) if k < 3 else [distal[13], distal[14]]
        left = list(webs[k][::-1]) if k > 0 else [distal[28], distal[29]]
        ring0 = top_d + right + bot_p[::-1] + left
        rel = np.array([b.points[i] for i in ring0]) - mcp
        phis = np.unwrap(np.arctan2(rel @ e_n, rel @ e_w))
        l1, l2, l3 = lengths
        r1, r2, r3 = radii
        t_cap = l1 + l2 + l3 - r3
        j1, j2, j3 = f.joints
        ring_specs = [
            (0.30 * l1, 1.00 * r1),
            (0.65 * l1, 0.96 * r1),
            (l1, 1.02 * 0.5 * (r1 + r2)),
            (l1 + 0.5 * l2, 0.96 * r2),
            (l1 + l2, 1.01 * 0.5 * (r2 + r3)),
            (l1 + l2 + 0.45 * (t_cap - l1 - l2), 0.98 * r3),
            (t_cap, r3),
            (t_cap + r3 * np.sin(np.deg2rad(40)), r3 * np.cos(np.deg2rad(40))),
            (t_cap + r3 * np.sin(np.deg2rad(70)), r3 * np.cos(np.deg2rad(70))),
        ]
        prev = ring0
        ring_at: dict[str, list[int]] = {}
        for t, r in ring_specs:
            s1 = float(_step(t, 0.0, 0.008 * size))
            s2 = float(_step(t, l1, 0.006 * size))
            s3 = float(_step(t, l1 + l2, 0.005 * size))
            w = {0: 1 - s1, j1: s1 - s2, j2: s2 - s3, j3: s3}
            centre = mcp + t * e_a
            ring = []
            for phi in phis:
                # Slightly wider than thick; the palmar side is fuller (finger pads).
                rn = r * (0.90 if np.sin(phi) > 0 else 0.98)
                p = centre + 1.06 * r * np.cos(phi) * e_w + rn * np.sin(phi) * e_n
                ring.append(b.add(p, w))
            b.tube(prev, ring)
            prev = ring
            if np.isclose(t, l1):
                ring_at["pip"] = ring
            if np.isclose(t, l1 + l2):
                ring_at["dip"] = ring
            if np.isclose(t, 0.30 * l1):
                ring_at["mcp"] = ring
        tip = b.add(mcp + (l1 + l2 + l3) * e_a, {j3: 1.0})
        b.fan(prev, tip)
        tips.append(tip)
        joints[j1] = mcp
        joints[j2] = mcp + l1 * e_a
        joints[j3] = mcp + (l1 + l2) * e_a
        joint_candidates[j1] = ring0 + ring_at["mcp"]
        joint_candidates[j2] = ring_at["pip"]
        joint_candidates[j3] = ring_at["dip"]

    # --- thumb -------------------------------------------------------------------------------
    cmc = _point(wrist, ll(_THUMB_CMC[0]), lw(_THUMB_CMC[1]), lt(_THUMB_CMC[2]))
    dirs = [_unit(a * _DIST + r * _RAD + n * _DORS) for a, r, n in _THUMB_DIRS]
    tl = np.array(_THUMB_LENGTHS) * size * d["thumb_len"]
    tr = np.array(_THUMB_RADII) * size * d["finger_thick"]
    knots = [cmc, cmc + tl[0] * dirs[0], cmc + tl[0] * dirs[0] + tl[1] * dirs[1]]
    tip_pos = knots[2] + tl[2] * dirs[2]
    e_a0 = dirs[0]
    e_n0 = _unit(_DORS - e_a0 * (e_a0 @ _DORS))
    e_w0 = np.cross(e_n0, e_a0)
    hole_pts = np.array([b.points[i] for i in hole])
    rel = hole_pts - hole_pts.mean(axis=0)
    phis = np.arctan2(rel @ e_n0, rel @ e_w0)
    if np.median(np.diff(np.unwrap(phis))) < 0:
        hole = hole[::-1]
        phis = phis[::-1]
    phis = np.unwrap(phis)
    for i in hole:  # the hole rim starts to follow the thumb's metacarpal
        w = b.weights[i]
        b.weights[i] = 0.75 * w + 0.25 * np.eye(NUM_JOINTS)[13]

    def thumb_pos(t):
        if t <= tl[0]:
            return cmc + t * dirs[0], dirs[0]
        if t <= tl[0] + tl[1]:
            return knots[1] + (t - tl[0]) * dirs[1], _unit(dirs[0] + dirs[1]) if np.isclose(
                t, tl[0]
            ) else dirs[1]
        return knots[2] + (t - tl[0] - tl[1]) * dirs[2], dirs[2]

    t_end = tl.sum()
    t_cap = t_end - tr[2]
    thumb_specs = [
        (0.50 * tl[0], tr[0]),
        (tl[0], 1.02 * 0.5 * (tr[0] + tr[1])),
        (tl[0] + 0.5 * tl[1], 0.97 * tr[1]),
        (tl[0] + tl[1], 1.01 * 0.5 * (tr[1] + tr[2])),
        (tl[0] + tl[1] + 0.45 * (t_cap - tl[0] - tl[1]), 0.98 * tr[2]),
        (t_cap, tr[2]),
        (t_cap + tr[2] * np.sin(np.deg2rad(40)), tr[2] * np.cos(np.deg2rad(40))),
        (t_cap + tr[2] * np.sin(np.deg2rad(70)), tr[2] * np.cos(np.deg2rad(70))),
    ]
    prev = list(hole)
    thumb_rings = []
    for t, r in thumb_specs:
        s1 = float(_step(t, 0.0, 0.02 * size))
        s2 = float(_step(t, tl[0], 0.007 * size))
        s3 = float(_step(t, tl[0] + tl[1], 0.006 * size))
        w = {0: 1 - s1, 13: s1 - s2, 14: s2 - s3, 15: s3}
        centre, e_a = thumb_pos(t)
        e_n = _unit(_DORS - e_a * (e_a @ _DORS))
        e_w = np.cross(e_n, e_a)
        ring = []
        for phi in phis:
            rn = r * (0.88 if np.sin(phi) > 0 else 1.0)
            p = centre + 1.05 * r * np.cos(phi) * e_w + rn * np.sin(phi) * e_n
            ring.append(b.add(p, w))
        b.tube(prev, ring)
        prev = ring
        thumb_rings.append(ring)
    thumb_tip = b.add(tip_pos, {15: 1.0})
    b.fan(prev, thumb_tip)
    joints[13], joints[14], joints[15] = knots[0], knots[1], knots[2]
    joint_candidates[13] = list(hole) + thumb_rings[0]
    joint_candidates[14] = thumb_rings[1]
    joint_candidates[15] = thumb_rings[3]

    # --- compact away the vertices inside the thumb hole --------------------------------------
    points = np.array(b.points)
    weights = np.array(b.weights)
    keep = np.array([i not in removed for i in range(len(points))])
    new_index = np.cumsum(keep) - 1
    faces = new_index[np.array(b.faces)]
    remap = lambda ids: [int(new_index[i]) for i in ids]
    candidates = {j: remap(c) for j, c in joint_candidates.items()}
    tip_ids = [int(new_index[i]) for i in [thumb_tip] + tips]
    return points[keep], faces.astype(np.int32), weights[keep], joints, candidates, tip_ids


def _orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip all faces if the mesh's signed volume is negative (inward winding)."""
    v = vertices[faces]
    volume = np.einsum("fi,fi->f", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0
    return faces if volume > 0 else faces[:, ::-1].copy()


#: Environment variable naming the folder of the procedural hand's stored arrays (or ``off``).
HAND_CACHE_ENV = "GRAG_JAX_HAND_CACHE"
_CACHE_OFF = frozenset({"off", "none", "0", "false", "no"})
# The generator's inputs: a change to any of these modules (or to numpy) builds it afresh.
_GENERATOR_SOURCES = ("_procedural.py", "_rigging.py", "_model.py")


def _hand_cache_file() -> Path | None:
    """Where the generated arrays are kept between processes (``None``: not kept).

    Building the hand runs the generator 21 times (the rest shape and the central differences
    of ten shape directions), most of a second on two cores, in every process that needs a
    hand; the arrays depend only on the generator's code, so they are kept in the user's cache
    (``$GRAG_JAX_HAND_CACHE``, else ``$XDG_CACHE_HOME/grag_jax/hand``) under a name that hashes
    that code and the numpy version.
    """
    setting = os.environ.get(HAND_CACHE_ENV, "").strip()
    if setting.lower() in _CACHE_OFF and setting:
        return None
    if setting:
        folder = Path(setting).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        folder = Path(base) / "grag_jax" / "hand"
    digest = hashlib.sha256(np.__version__.encode())
    here = Path(__file__).resolve().parent
    for name in _GENERATOR_SOURCES:
        digest.update((here / name).read_bytes())
    return folder / f"procedural-right-{digest.hexdigest()[:20]}.npz"


def _read_stored(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.array(data[k]) for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None  # absent, or unreadable: build it again
    if set(arrays) != set(_STORED_KEYS):
        return None
    for key in ("fingertip_ids", "contact_ids"):
        arrays[key] = tuple(int(i) for i in arrays[key])
    return arrays


def _store(path: Path, arrays: dict) -> None:
    # Written under a private name and renamed, so a reader never sees half a file; a cache
    # that cannot be written (read-only home, full disk) only means the next process builds.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


_STORED_KEYS = (
    "v_template",
    "shapedirs",
    "posedirs",
    "j_regressor",
    "weights",
    "hands_components",
    "hands_mean",
    "faces",
    "fingertip_ids",
    "contact_ids",
)


@functools.lru_cache(maxsize=1)
def _procedural_right_arrays() -> dict:
    path = _hand_cache_file()
    stored = None if path is None else _read_stored(path)
    if stored is not None:
        return stored
    arrays = _generate_right_arrays()
    if path is not None:
        _store(path, arrays)
    return arrays


def _generate_right_arrays() -> dict:
    """Run the generator: the right hand's arrays at rest, with its shape directions."""
    zero = np.zeros(NUM_BETAS)
    verts, faces, weights, joints, candidates, tip_ids = _build(zero)
    faces = _orient_outward(verts, faces)
    shapedirs = np.zeros((len(verts), 3, NUM_BETAS))
    for k in range(NUM_BETAS):
        e = np.zeros(NUM_BETAS)
        e[k] = 1.0
        shapedirs[:, :, k] = 0.5 * (_build(e)[0] - _build(-e)[0])
    regressor = np.zeros((NUM_JOINTS, len(verts)))
    for j in range(NUM_JOINTS):
        ids = np.asarray(candidates[j])
        regressor[j, ids] = regressor_row(verts, ids, joints[j])
    zones = geometric_contact_zones(verts, faces, weights, joints, "right")
    return dict(
        v_template=verts,
        shapedirs=shapedirs,
        posedirs=np.zeros((len(verts), 3, 9 * (NUM_JOINTS - 1))),
        j_regressor=regressor,
        weights=weights,
        hands_components=np.eye(NUM_POSE),
        hands_mean=np.zeros(NUM_POSE),
        faces=faces,
        fingertip_ids=tuple(tip_ids),
        contact_ids=contact_ids_from_zones(zones),
    )


def default_hand(side: str = "right") -> HandModel:
    """The embedded procedural hand (deterministic), right or left (the mirrored right).

    The geometry is generated once and kept, per process and in the user's cache between
    processes (``$GRAG_JAX_HAND_CACHE``; ``off`` builds it in every process); the arrays take
    the current JAX default float dtype (float64 when x64 is enabled).
    """
    if side not in ("right", "left"):
        raise ValueError(f"default_hand: side must be 'right' or 'left', got {side!r}")
    right = HandModel(
        **_procedural_right_arrays(), parents=MANO_PARENTS, side="right", name="procedural-right"
    )
    if side == "right":
        return right
    return mirror_hand(right, name="procedural-left")
