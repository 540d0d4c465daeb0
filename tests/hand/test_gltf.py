"""glTF skinned hand: the file's bind pose and the glTF skinning formula are reproduced."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from grag_jax.hand import (
    CANONICAL_WRIST_RIGHT,
    MANO_JOINT_NAMES,
    MANO_PARENTS,
    WEBXR_JOINT_MAP,
    GLTFFormatError,
    hand_forward,
    load_gltf_hand,
    read_gltf_skin,
    rest_joints,
)

pytestmark = pytest.mark.assets


@pytest.fixture(scope="module")
def path(shared_assets):
    return shared_assets / "hands" / "webxr_generic_hand_right.glb"


def test_bind_pose_is_reproduced(path):
    skin = read_gltf_skin(path)
    # The file's node pose is its bind pose: world(node) @ inverseBind = identity.
    identity = np.broadcast_to(np.eye(4), skin.inverse_bind.shape)
    np.testing.assert_allclose(skin.node_world @ skin.inverse_bind, identity, atol=1e-5)
    model = load_gltf_hand(path, frame="file", weld=False)
    out = hand_forward(model, jnp.zeros(10), jnp.zeros(45), jnp.zeros(3), jnp.zeros(3))
    np.testing.assert_allclose(out.vertices, skin.positions, atol=1e-9)
    bind = np.linalg.inv(skin.inverse_bind)
    names = list(skin.joint_names)
    for j, name in enumerate(MANO_JOINT_NAMES):
        k = names.index(WEBXR_JOINT_MAP[name])
        np.testing.assert_allclose(rest_joints(model)[j], bind[k, :3, 3], atol=1e-9)


def _mano_of_skin_joint(name: str) -> int:
    for j, mano in enumerate(MANO_JOINT_NAMES):
        if WEBXR_JOINT_MAP[mano] == name:
            return j
    finger = name.split("-")[0]
    if name.endswith("-tip"):  # moves with the distal joint of its finger
        return MANO_JOINT_NAMES.index(f"{finger}3")
    return 0  # the finger metacarpals are rigid with the wrist in MANO's tree


def test_posed_skeleton_matches_gltf_skinning_formula(path):
    skin = read_gltf_skin(path)
    model = load_gltf_hand(path, frame="file", weld=False)
    rng = np.random.default_rng(0)
    pose = rng.normal(scale=0.35, size=45)
    go, tr = rng.normal(scale=0.5, size=3), rng.normal(scale=0.05, size=3)
    ours = hand_forward(model, jnp.zeros(10), jnp.asarray(pose), jnp.asarray(go), jnp.asarray(tr))
    # Independent formulation: each MANO joint rotates its subtree about its bind position.
    bind = np.linalg.inv(skin.inverse_bind)
    centres = np.zeros((16, 3))
    for j, name in enumerate(MANO_JOINT_NAMES):
        centres[j] = bind[list(skin.joint_names).index(WEBXR_JOINT_MAP[name]), :3, 3]
    rotvecs = np.concatenate([go[None], pose.reshape(15, 3)])
    chain = [None] * 16
    for j in range(16):
        about = np.eye(4)
        about[:3, :3] = Rotation.from_rotvec(rotvecs[j]).as_matrix()
        about[:3, 3] = centres[j] - about[:3, :3] @ centres[j]
        chain[j] = about if MANO_PARENTS[j] < 0 else chain[MANO_PARENTS[j]] @ about
    shift = np.eye(4)
    shift[:3, 3] = tr
    posed_world = np.stack(
        [shift @ chain[_mano_of_skin_joint(n)] @ bind[k] for k, n in enumerate(skin.joint_names)]
    )
    # glTF: v' = sum_i w_i * world(joint_i) @ inverseBind(joint_i) @ v
    joint_mats = posed_world @ skin.inverse_bind
    vh = np.concatenate([skin.positions, np.ones((len(skin.positions), 1))], 1)
    per = np.einsum("vkab,vb->vka", joint_mats[skin.joints], vh)[..., :3]
    expected = np.einsum("vk,vka->va", skin.weights, per)
    np.testing.assert_allclose(ours.vertices, expected, atol=1e-6)


def test_mano_frame_and_welded_mesh(path):
    model = load_gltf_hand(path)
    j = np.asarray(rest_joints(model))
    np.testing.assert_allclose(j[0], CANONICAL_WRIST_RIGHT, atol=1e-9)
    distal = (j[4] - j[0]) / np.linalg.norm(j[4] - j[0])
    np.testing.assert_allclose(distal, [-1.0, 0.0, 0.0], atol=1e-9)
    assert j[1, 2] > j[7, 2]  # index on the thumb (+z) side, pinky on the other
    mesh = trimesh.Trimesh(np.asarray(model.v_template), model.faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    tips = np.asarray(model.v_template)[list(model.fingertip_ids)]
    assert 0.17 < np.linalg.norm(tips[2] - j[0]) < 0.2
    assert len(model.contact_ids) > 50


def test_left_file_and_bad_files(path, tmp_path):
    left = load_gltf_hand(path.with_name("webxr_generic_hand_left.glb"))
    assert left.side == "left"
    np.testing.assert_allclose(
        rest_joints(left)[0], np.array(CANONICAL_WRIST_RIGHT) * [-1, 1, 1], atol=1e-9
    )
    bad = tmp_path / "hand.glb"
    bad.write_bytes(b"not a gltf")
    with pytest.raises(GLTFFormatError, match="hand.glb"):
        load_gltf_hand(bad, side="right")
    with pytest.raises(GLTFFormatError, match="no skin joint for MANO joint 'wrist'"):
        load_gltf_hand(path, joint_map={"wrist": "forearm"})
