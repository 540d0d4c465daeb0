"""The procedural default hand: closed, MANO-shaped, deterministic, with real dimensions."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import trimesh

from grag_jax.hand import (
    FINGER_JOINTS,
    HAND_CACHE_ENV,
    default_hand,
    geometric_contact_zones,
    hand_forward,
    rest_joints,
)
from grag_jax.hand._procedural import (
    _build,
    _generate_right_arrays,
    _hand_cache_file,
    _procedural_right_arrays,
    _read_stored,
)


def test_closed_genus_zero_mesh_of_several_hundred_vertices():
    hand = default_hand()
    mesh = trimesh.Trimesh(np.asarray(hand.v_template), hand.faces, process=False)
    assert 600 <= hand.num_vertices <= 1000
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2  # genus 0
    assert mesh.volume > 0  # outward normals
    assert len(np.unique(hand.faces, axis=0)) == len(hand.faces)


def test_deterministic():
    a = _build(np.zeros(10))
    b = _build(np.zeros(10))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_mano_like_rest_pose_and_dimensions():
    hand = default_hand()
    j = np.asarray(rest_joints(hand))
    v = np.asarray(hand.v_template)
    tips = v[list(hand.fingertip_ids)]
    # Flat right hand: fingers along -x, thumb towards +z, palm facing -y.
    assert np.all(tips[1:, 0] < j[0, 0] - 0.14)
    assert tips[0, 2] > tips[4, 2] + 0.08
    assert j[13, 1] < j[0, 1]  # the thumb sits on the palmar side
    wrist_to_middle_tip = np.linalg.norm(tips[2] - j[0])
    assert 0.18 <= wrist_to_middle_tip <= 0.195
    # Each fingertip is the most distal vertex of its finger's last phalanx.
    dominant = np.argmax(np.asarray(hand.weights), axis=1)
    for tip, (_, j2, j3) in zip(tips, FINGER_JOINTS, strict=True):
        bone = j[j3] - j[j2]
        along = (v[dominant == j3] - j[j3]) @ bone
        assert np.isclose((tip - j[j3]) @ bone, along.max(), atol=1e-12)


def test_shape_directions_change_lengths_and_widths():
    hand = default_hand()

    def finger_length(betas):
        out = hand_forward(hand, jnp.asarray(betas), jnp.zeros(45), jnp.zeros(3), jnp.zeros(3))
        return float(jnp.linalg.norm(out.joints[12] - out.joints[9]))

    def width(betas):  # knuckle line, index to little finger
        out = hand_forward(hand, jnp.asarray(betas), jnp.zeros(45), jnp.zeros(3), jnp.zeros(3))
        return float(jnp.linalg.norm(out.joints[5] - out.joints[17]))

    e = np.eye(10)
    assert finger_length(2 * e[1]) > 1.08 * finger_length(np.zeros(10))
    assert width(2 * e[2]) > 1.05 * width(np.zeros(10))
    for k in range(10):
        assert np.abs(np.asarray(hand.shapedirs[:, :, k])).max() > 5e-4  # every direction acts


def test_contact_zones_cover_pads_and_palm():
    hand = default_hand()
    zones = geometric_contact_zones(
        np.asarray(hand.v_template), hand.faces, np.asarray(hand.weights),
        np.asarray(rest_joints(hand)), "right",
    )  # fmt: skip
    for name in ("thumb", "index", "middle", "ring", "pinky", "palm"):
        assert len(zones[name]) >= 4, name
    v = np.asarray(hand.v_template)
    ids = np.asarray(hand.contact_ids)
    finger_ids = np.concatenate([zones[n] for n in ("index", "middle", "ring", "pinky")])
    assert np.all(v[finger_ids, 1] < np.asarray(rest_joints(hand))[[2, 5, 8, 11], 1].max())
    assert set(finger_ids) <= set(ids)


def _stored_equals_generated(stored: dict, generated: dict) -> None:
    assert set(stored) == set(generated)
    for key, value in generated.items():
        if isinstance(value, tuple):
            assert stored[key] == value, key
        else:
            assert stored[key].dtype == np.asarray(value).dtype, key
            np.testing.assert_array_equal(stored[key], value, err_msg=key)


def test_hand_cache_keeps_the_generated_arrays_exactly(tmp_path, monkeypatch):
    monkeypatch.setenv(HAND_CACHE_ENV, str(tmp_path))
    path = _hand_cache_file()
    assert path.parent == tmp_path
    generated = _generate_right_arrays()
    _procedural_right_arrays.cache_clear()
    try:
        first = _procedural_right_arrays()  # builds and stores
        assert path.is_file()
        _stored_equals_generated(first, generated)
        _procedural_right_arrays.cache_clear()
        _stored_equals_generated(_procedural_right_arrays(), generated)  # read back
        # A damaged file is rebuilt, not trusted, and replaced by a good one.
        path.write_bytes(b"not an npz")
        _procedural_right_arrays.cache_clear()
        _stored_equals_generated(_procedural_right_arrays(), generated)
        _stored_equals_generated(_read_stored(path), generated)
        # A file with other keys (another generator's) is not used.
        np.savez(path, v_template=np.zeros((3, 3)))
        assert _read_stored(path) is None
    finally:
        _procedural_right_arrays.cache_clear()


def test_hand_cache_off_and_unwritable(tmp_path, monkeypatch):
    monkeypatch.setenv(HAND_CACHE_ENV, "off")
    assert _hand_cache_file() is None
    blocked = tmp_path / "file"
    blocked.write_text("a file where the folder would go")
    monkeypatch.setenv(HAND_CACHE_ENV, str(blocked / "sub"))
    _procedural_right_arrays.cache_clear()
    try:
        arrays = _procedural_right_arrays()  # builds; the store fails quietly
        assert not (blocked / "sub").exists()
        assert arrays["v_template"].shape[0] == default_hand().num_vertices
    finally:
        _procedural_right_arrays.cache_clear()


def test_hand_cache_key_follows_the_generator_code(tmp_path, monkeypatch):
    monkeypatch.setenv(HAND_CACHE_ENV, str(tmp_path))
    import grag_jax.hand._procedural as procedural

    before = _hand_cache_file()
    monkeypatch.setattr(procedural, "_GENERATOR_SOURCES", ("_procedural.py", "_rigging.py"))
    assert _hand_cache_file() != before
