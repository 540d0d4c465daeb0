"""Per-source readers: frames and resampling, masks, DA3 rescaling, rigid changes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_png
from scipy.spatial.transform import Rotation

from grag_jax.adapters import (
    AdapterError,
    FrameSource,
    align_to_frames,
    camera_change,
    depth_to_pointmap,
    read_frames,
    read_label_masks,
    read_mask_folder,
    resample_indices,
    rescale_intrinsics,
    resize_nearest,
    transform_mano,
)
from grag_jax.geometry import project_camera_points
from grag_jax.hand import default_hand, hand_forward, rest_joints


def test_resample_nearest_timestamp():
    np.testing.assert_array_equal(resample_indices(31, 30.0, 10.0), np.arange(0, 31, 3))
    # 25 -> 10 fps: times 0, .1, .2 ...; source times k / 25; ties (2.5, 7.5) go earlier.
    np.testing.assert_array_equal(resample_indices(11, 25.0, 10.0), [0, 2, 5, 7, 10])
    np.testing.assert_array_equal(resample_indices(5, 10.0, 10.0), np.arange(5))
    # Upsampling repeats frames.
    np.testing.assert_array_equal(resample_indices(3, 5.0, 10.0), [0, 0, 1, 1, 2])
    with pytest.raises(AdapterError):
        resample_indices(0, 30.0, 10.0)


def test_image_folder_with_source_fps(tmp_path):
    for i in range(9):
        write_png(tmp_path / "img" / f"frame_{i}.png", np.full((4, 6, 3), 20 * i, np.uint8))
    write_png(tmp_path / "img" / "frame_10.png", np.full((4, 6, 3), 200, np.uint8))
    src = read_frames(tmp_path / "img", fps=10.0, source_fps=20.0)
    # Natural order: frame_10 is the last (10th) image, not the third.
    np.testing.assert_array_equal(src.source_indices, [0, 2, 4, 6, 8])
    np.testing.assert_array_equal(src.rgb[:, 0, 0, 0], [0, 40, 80, 120, 160])
    np.testing.assert_allclose(src.frame_times, [0, 0.1, 0.2, 0.3, 0.4])
    assert src.num_source_frames == 10


def test_align_to_frames():
    src = FrameSource(
        np.zeros((3, 1, 1, 3), np.uint8), np.array([0, 3, 6]), np.zeros(3), 30.0, 8, 10.0
    )
    np.testing.assert_array_equal(align_to_frames(np.arange(3), src, what="x"), [0, 1, 2])
    np.testing.assert_array_equal(align_to_frames(np.arange(8) * 10, src, what="x"), [0, 30, 60])
    with pytest.raises(AdapterError, match="depth: has 5 frames; expected 3"):
        align_to_frames(np.arange(5), src, what="depth")


def test_resize_nearest_is_centre_aligned():
    img = np.arange(6).reshape(2, 3)
    up = resize_nearest(img, 4, 6)
    np.testing.assert_array_equal(up, np.kron(img, np.ones((2, 2), int)))
    down = resize_nearest(np.arange(16).reshape(4, 4), 2, 2)
    np.testing.assert_array_equal(down, [[5, 7], [13, 15]])


def test_masks(tmp_path):
    m = np.zeros((5, 7), np.uint8)
    m[1:3, 2:5] = 1
    write_png(tmp_path / "bin" / "0.png", m)
    write_png(tmp_path / "bin" / "1.png", m * 255)
    colour = np.zeros((5, 7, 3), np.uint8)
    colour[1:3, 2:5, 0] = 200  # red only
    write_png(tmp_path / "bin" / "2.png", colour)
    masks = read_mask_folder(tmp_path / "bin")
    assert masks.dtype == bool and masks.shape == (3, 5, 7)
    assert all(np.array_equal(masks[i], m > 0) for i in range(3))
    big = read_mask_folder(tmp_path / "bin", size=(10, 14))
    np.testing.assert_array_equal(big[0], np.kron(m > 0, np.ones((2, 2), bool)))
    labels = np.zeros((5, 7), np.uint8)
    labels[0, :] = 50
    labels[1, :] = 150
    labels[2, :] = 250
    write_png(tmp_path / "lab" / "0000.png", labels)
    obj, hand = read_label_masks(tmp_path / "lab", hand_side="left")
    assert obj[0, 0, 0] and hand[0, 2, 0] and not hand[0, 1, 0]
    labels[4, 4] = 77
    write_png(tmp_path / "lab" / "0001.png", labels)
    with pytest.raises(AdapterError, match=r"0001\.png: label values \[77\]"):
        read_label_masks(tmp_path / "lab")


def test_rescaled_intrinsics_map_pixel_areas():
    K = np.array([[30.0, 0.0, 13.5], [0.0, 31.0, 10.0], [0.0, 0.0, 1.0]])
    K2 = rescale_intrinsics(K, (21, 28), (63, 112))
    rng = np.random.default_rng(0)
    Xc = rng.normal(size=(20, 3)) + np.array([0, 0, 3.0])
    uv, _, _ = project_camera_points(K, Xc)
    uv2, _, _ = project_camera_points(K2, Xc)
    np.testing.assert_allclose(
        np.asarray(uv2), (np.asarray(uv) + 0.5) * [4.0, 3.0] - 0.5, atol=1e-12
    )
    # Round trip back to the processed size.
    np.testing.assert_allclose(rescale_intrinsics(K2, (63, 112), (21, 28)), K, atol=1e-12)


def test_pointmap_backprojection():
    K = np.array([[40.0, 0.0, 9.5], [0.0, 42.0, 7.0], [0.0, 0.0, 1.0]])
    depth = np.random.default_rng(1).uniform(0.3, 2.0, size=(15, 20))
    depth[3, 4] = 0.0
    depth[5, 6] = np.nan
    pm = depth_to_pointmap(K, depth)
    v, u = np.mgrid[0:15, 0:20]
    ok = np.isfinite(depth) & (depth > 0)
    uv, z, _ = project_camera_points(K, pm[ok])
    np.testing.assert_allclose(np.asarray(uv), np.stack([u[ok], v[ok]], -1), atol=1e-9)
    np.testing.assert_allclose(np.asarray(z), depth[ok], atol=1e-12)
    assert np.all(pm[~ok] == 0)


def test_transform_mano_moves_the_whole_hand():
    rng = np.random.default_rng(2)
    model = default_hand("right")
    betas, pose = 0.5 * rng.normal(size=10), 0.3 * rng.normal(size=45)
    orient, transl = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    Q = Rotation.random(2, random_state=3).as_matrix()
    q = rng.normal(size=(2, 3))
    for scale in (1.3,):  # a non-unit scale exercises the s (Q J0 - J0) term
        before = hand_forward(model, betas, pose, orient, transl, scale)
        j0 = np.asarray(rest_joints(model, betas)[0])
        o2, t2 = transform_mano(orient, transl, Q, q, j0, scale)
        after = hand_forward(model, betas, pose, o2, t2, scale)
        moved = np.einsum("tij,tvj->tvi", Q, np.asarray(before.vertices)) + q[:, None]
        np.testing.assert_allclose(np.asarray(after.vertices), moved, atol=1e-10)


def test_camera_change():
    rng = np.random.default_rng(4)
    Ra, Rb = Rotation.random(2, random_state=5).as_matrix()
    ta, tb = rng.normal(size=(2, 3))
    Q, q = camera_change(Ra, ta, Rb, tb)
    X = rng.normal(size=3)
    np.testing.assert_allclose(Rb @ (Q @ X + q) + tb, Ra @ X + ta, atol=1e-12)
