"""The procedural default hand: closed, MANO-shaped, deterministic, with real dimensions."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import trimesh

from grag_jax.hand import (
    FINGER_JOINTS,
    default_hand,
    geometric_contact_zones,
    hand_forward,
    rest_joints,
)
from grag_jax.hand._procedural import _build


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
