"""Ground-truth grasps and contact, per object: the hand touches as docs/SYNTH.md states.

The distances here are computed independently of the generator's ``MeshSDF``: unsigned from
dense surface samples (a k-d tree), signed by libigl's exact (not hierarchical) winding number.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from grag_jax.synth import CONTACT_THRESHOLD, MeshSDF, SynthConfig, build_scene, ycb_object_ids

PALM_GAP, CONTACT_GAP = 0.004, 0.002  # docs/SYNTH.md
YCB = (
    "003_cracker_box",
    "006_mustard_bottle",
    "011_banana",
    "021_bleach_cleanser",
    "025_mug",
    "035_power_drill",
    "037_scissors",
)


def _independent_sdf(vertices, faces, query, samples=200_000, seed=0):
    """Signed distance from surface samples (unsigned) and the exact winding number (sign)."""
    import igl

    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(faces), size=samples, p=area / area.sum())
    r1, r2 = rng.uniform(size=(2, samples))
    s1 = np.sqrt(r1)
    w = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
    pts = np.concatenate([np.einsum("nk,nkj->nj", w, tri[pick]), vertices])
    d, _ = cKDTree(pts).query(query.reshape(-1, 3))
    wn = igl.winding_number(
        np.ascontiguousarray(vertices, np.float64),
        np.ascontiguousarray(faces, np.int64),
        np.ascontiguousarray(query.reshape(-1, 3), np.float64),
    )
    return np.where(np.abs(wn) > 0.5, -d, d).reshape(query.shape[:-1])


def _check_object(name: str, seed: int):
    scene = build_scene(SynthConfig(object=name, num_frames=20, seed=seed, noise="none"))
    obj = scene.obj
    local = np.einsum("tji,tvj->tvi", scene.object_R, scene.hand.vertices - scene.object_t[:, None])
    d_gen = MeshSDF(obj.vertices, obj.faces)(local)
    # Independent distances at each frame's 32 closest vertices (the minimum is among them).
    near = np.argsort(d_gen, axis=1)[:, :32]
    q = np.take_along_axis(local, near[..., None], axis=1)
    d_ind = _independent_sdf(obj.vertices, obj.faces, q)
    np.testing.assert_allclose(d_ind, np.take_along_axis(d_gen, near, 1), atol=1e-3)
    min_d = d_ind.min(axis=1)
    contact = scene.hand.contact.astype(bool)
    phase = scene.hand.phase

    # The flag is the true distance against the threshold (up to the sampling tolerance).
    clear = np.abs(min_d - CONTACT_THRESHOLD) > 1e-3
    np.testing.assert_array_equal(contact[clear], (min_d < CONTACT_THRESHOLD)[clear])
    # Reach starts and release ends away from the object; the hand holds it while manipulating.
    assert 0 < contact.sum() < len(contact)
    assert not contact[0] and not contact[-1]
    assert contact[phase == 2].all()
    # Contact frames: the closest vertex within 1 cm, at most 1.5 mm inside (the bisection
    # stops fingers at the gap; a thumb closing can press the thenar slightly in).
    assert np.all(min_d[contact] < 0.01)
    assert np.all(min_d[contact] > -1.5e-3)
    assert np.all(min_d[~contact] > CONTACT_THRESHOLD - 1e-3)
    # While held: at least two fingers rest on the surface (their closest vertex at the 2 mm
    # gap).
    from grag_jax.hand._model import FINGER_JOINTS

    owner = np.argmax(np.asarray(scene.hand.model.weights), axis=1)
    held = np.nonzero(phase == 2)[0]
    touching = [
        np.abs(d_gen[held][:, np.isin(owner, joints)].min(axis=1) - CONTACT_GAP) < 0.5e-3
        for joints in FINGER_JOINTS
    ]
    assert np.all(np.sum(touching, axis=0) >= 2)
    # The palm (the root joint's vertices and the thenar eminence) rests at the palm gap.
    palm = d_gen[held][:, np.isin(owner, (0, FINGER_JOINTS[0][0]))].min(axis=1)
    assert np.all(palm < PALM_GAP + 1e-3)


@pytest.mark.parametrize(
    ("name", "seed"), [("printed_box", 0), ("printed_box", 1), ("bottle", 0), ("mug", 0)]
)
def test_procedural_grasps_touch_as_documented(name, seed):
    _check_object(name, seed)


@pytest.mark.slow  # every YCB scan (about 2 minutes); the procedural grasps run always
@pytest.mark.assets
@pytest.mark.parametrize("name", YCB)
def test_ycb_grasps_touch_as_documented(name):
    if name not in ycb_object_ids():
        pytest.skip(f"YCB scan {name} not available (optional shared assets)")
    _check_object(name, 0)


def test_mesh_sdf_sign_far_from_a_box_corner():
    """The case that broke the old sample-normal sign: points far off a box's edges and corners."""
    from grag_jax.synth import make_printed_box

    box = make_printed_box()
    sdf = MeshSDF(box.vertices, box.faces)
    lo, hi = box.vertices.min(0), box.vertices.max(0)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    directions = np.array([[1, 1, 1], [1, -1, 1], [-1, 1, 0], [1, 0, -1], [0, -1, -1]], float)
    for k in (1.0, 1.5, 3.0):
        far = centre + directions * half * k + np.sign(directions) * 0.1
        assert np.all(sdf(far) > 0.09)
    assert sdf(centre[None])[0] == pytest.approx(-half.min(), abs=1e-3)
    # A mesh given with inward-facing triangles reads the same.
    flipped = MeshSDF(box.vertices, box.faces[:, ::-1])
    pts = centre + np.random.default_rng(0).normal(size=(200, 3)) * half
    np.testing.assert_allclose(flipped(pts), sdf(pts), atol=1e-9)
