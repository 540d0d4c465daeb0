"""HOLD build folders: IDR-style cameras, hands_mean-relative MANO, object poses."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import write_png
from scipy.spatial.transform import Rotation

from grag_jax.adapters import AdapterError, decompose_projection, import_hold
from grag_jax.formats import open_sequence, read_gaussian_ply, validate_sequence
from grag_jax.geometry import project_points
from grag_jax.hand import default_hand, hand_forward

H, W, N = 30, 40, 3


def _mano_like_model(seed=0):
    # A hand model with a non-zero hands_mean, like MANO's, so the convention matters.
    rng = np.random.default_rng(seed)
    model = default_hand("right")
    return eqx.tree_at(lambda m: m.hands_mean, model, jnp.asarray(0.3 * rng.normal(size=45)))


def _write_hold(root, seed=0):
    """A HOLD build/ folder as build_dataset.py writes it, and reference pixels."""
    rng = np.random.default_rng(seed)
    K = np.array([[60.0, 0.0, 19.7], [0.0, 58.0, 14.2], [0.0, 0.0, 1.0]])
    shift = np.array([0.01, -0.02, 0.4])
    # HOLD: static camera, world = OpenGL-like (extrinsic rows 1:3 negated), shifted.
    extr = np.eye(4)
    extr[1:3] *= -1
    extr[:3, 3] = -extr[:3, :3] @ (-shift)
    P = np.eye(4)
    P[:3, :3] = K
    world_mat = P @ extr
    scale_mat = np.diag([2.5, 2.5, 2.5, 1.0])  # normalisation only; not needed for pixels
    cameras = {}
    for i in range(N):
        cameras[f"scale_mat_{i}"] = scale_mat
        cameras[f"world_mat_{i}"] = world_mat
    # Object in HOLD's world; the camera looks down -z, so z_cam = -z_world - 0.4 (~0.45 m).
    cano = rng.normal(size=(80, 3)) * 0.4
    norm_mat = np.diag([8.0, 8.0, 8.0, 1.0])
    norm_mat[:3, 3] = [0.1, 0.2, -0.1]
    rot = Rotation.from_rotvec(np.outer(np.arange(N), [0.05, 0.02, 0.0])) * Rotation.random(
        random_state=seed
    )
    obj_trans = np.stack([[0.0, 0.0, -0.85 - 0.01 * i] for i in range(N)])
    object_poses = np.concatenate([rot.as_rotvec(), obj_trans], axis=1)
    # Hand: HOLD articulation is relative to hands_mean (flat_hand_mean=False).
    hand_rel = 0.2 * rng.normal(size=(N, 45))
    orient = Rotation.random(N, random_state=seed + 3).as_rotvec()
    hand_trans = np.stack([[0.03, 0.0, -0.86] for _ in range(N)])
    betas = 0.3 * rng.normal(size=10)
    data = {
        "seq_name": "test",
        "cameras": cameras,
        "scene_bounding_sphere": 6.0,
        "max_radius_ratio": 3.0,
        "entities": {
            "right": {
                "hand_poses": np.concatenate([orient, hand_rel], 1),
                "hand_trans": hand_trans,
                "mean_shape": betas,
            },
            "object": {
                "obj_scale": 0.9,
                "pts.cano": cano,
                "norm_mat": norm_mat,
                "object_poses": object_poses,
            },
        },
        "normalize_shift": shift,
    }
    build = root / "build"
    build.mkdir(parents=True)
    np.save(build / "data.npy", data, allow_pickle=True)
    for i in range(N):
        rgb = rng.integers(0, 255, (H, W, 3)).astype(np.uint8)
        write_png(build / "image" / f"{i:04d}.png", rgb)
        labels = np.zeros((H, W), np.uint8)
        labels[5:20, 20:35] = 50
        labels[8:18, 5 : 20 - 3 * i] = 150
        labels[0:3, 0:3] = 250  # the other hand, ignored
        write_png(build / "mask" / f"{i:04d}.png", labels)
    (build / "corres.txt").write_text("".join(f"frame{i}.jpg\n" for i in range(N)))

    # Reference pixels, in HOLD's conventions: P applied to homogeneous world points.
    def pix(X):
        Xh = np.concatenate([X, np.ones((len(X), 1))], 1) @ world_mat.T
        return Xh[:, :2] / Xh[:, 2:3]

    local = (np.linalg.inv(norm_mat) @ np.c_[cano, np.ones(len(cano))].T).T[:, :3]
    obj_px = [pix(rot[i].apply(0.9 * local) + obj_trans[i]) for i in range(N)]
    model = _mano_like_model()
    joints = hand_forward(model, betas, hand_rel, orient, hand_trans, add_mean=True).joints
    hand_px = [pix(np.asarray(joints[i])) for i in range(N)]
    return build, local, np.stack(obj_px), np.stack(hand_px), K


def test_decompose_projection_recovers_k_r_t():
    rng = np.random.default_rng(1)
    K = np.array([[500.0, 0.3, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])
    R = Rotation.random(random_state=2).as_matrix()
    t = rng.normal(size=3)
    for scale in (1.0, -3.0):
        P = scale * K @ np.c_[R, t]
        K2, R2, t2 = decompose_projection(P)
        np.testing.assert_allclose(K2, K, atol=1e-9)
        np.testing.assert_allclose(R2, R, atol=1e-12)
        np.testing.assert_allclose(t2, t, atol=1e-12)


def test_hold_import(tmp_path):
    build, local, obj_px, hand_px, K = _write_hold(tmp_path)
    model = _mano_like_model()
    out = import_hold(tmp_path / "seq", build, hand_model=model)
    assert validate_sequence(out) == []
    reader = open_sequence(out)
    np.testing.assert_allclose(reader.K, np.broadcast_to(K, (N, 3, 3)), atol=1e-9)
    init = reader.init()
    for t in range(N):
        Xw = init.object_scale * local @ init.object_R[t].T + init.object_t[t]
        uv, _, _ = project_points(reader.K[t], reader.R_wc[t], reader.t_wc[t], Xw)
        np.testing.assert_allclose(np.asarray(uv), obj_px[t], atol=1e-6)
    # The articulation is stored flat (HOLD's + hands_mean): with add_mean=False it poses the
    # same hand, whose joints were projected into joints2d.
    np.testing.assert_allclose(reader.joints2d, hand_px, atol=1e-3)
    joints = hand_forward(
        model, init.hand_betas, init.hand_pose, init.hand_global_orient, init.hand_transl
    ).joints
    for t in range(N):
        uv, _, _ = project_points(reader.K[t], reader.R_wc[t], reader.t_wc[t], joints[t])
        np.testing.assert_allclose(np.asarray(uv), hand_px[t], atol=1e-6)
    # Masks from the labels: right hand only; contact from proximity (gap grows 0, 3, 6 px).
    batch = reader.frames(0, N)
    assert batch.hand_mask[0, 10, 10] and not batch.hand_mask[0, 1, 1]
    np.testing.assert_array_equal(reader.contact, [1, 0, 0])
    assert np.all(batch.depth == 0)
    cloud = read_gaussian_ply(reader.gaussians_path)
    np.testing.assert_allclose(np.asarray(cloud.means), local, atol=1e-6)


def test_hold_import_records_the_mano_file_it_was_given(tmp_path, write_mano_pkl):
    """A model given by path is written to meta.json as that path, so tracking and evaluation
    load the model the parameters refer to."""
    from grag_jax.hand import load_hand_model

    build, *_ = _write_hold(tmp_path)
    model = _mano_like_model()
    path = write_mano_pkl(tmp_path / "MANO_RIGHT.pkl", model)
    reader = open_sequence(import_hold(tmp_path / "seq", build, hand_model=str(path)))
    assert reader.meta.hand_model == str(path.resolve())
    back = load_hand_model(reader.meta.hand_model, reader.meta.hand_side, root=reader.root)
    np.testing.assert_allclose(back.hands_mean, model.hands_mean)
    with pytest.raises(AdapterError, match="hand_model"):
        import_hold(tmp_path / "seq2", build, hand_model="mano-right")


def test_hold_missing_field(tmp_path):
    build, *_ = _write_hold(tmp_path)
    data = np.load(build / "data.npy", allow_pickle=True).item()
    del data["entities"]["object"]["object_poses"]
    np.save(build / "data.npy", data, allow_pickle=True)
    with pytest.raises(AdapterError, match="entities.object.object_poses"):
        import_hold(tmp_path / "seq", build)
