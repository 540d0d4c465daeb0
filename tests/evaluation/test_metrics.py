"""Metric functions on cases whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grag_jax.evaluation import (
    acceleration_error_ms2,
    chamfer_distance,
    contact_deviation_mm,
    hand_relative_chamfer,
    icp_similarity,
    is_success,
    motion_deviation_mm,
    mpjpe_mm,
    mrrpe_mm,
    object_chamfer_after_icp,
    penetration_depth_mm,
    rotation_error_deg,
    scale_error_pct,
    translation_error_mm,
    umeyama,
)


def _box_points(n=1500, seed=0, size=(0.09, 0.06, 0.16)):
    """Points on the surface of an asymmetric box (no rotational symmetry)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.5, 0.5, size=(n, 3))
    axis = rng.integers(0, 3, size=n)
    p[np.arange(n), axis] = np.sign(p[np.arange(n), axis]) * 0.5
    return p * np.asarray(size)


def test_identical_sets_give_zero_and_full_fscore():
    x = _box_points()
    r = chamfer_distance(x, x)
    assert r.cd_sq_cm2 == 0.0 and r.cd_cm == 0.0
    assert r.f5 == pytest.approx(100.0) and r.f10 == pytest.approx(100.0)


def test_single_point_chamfer_in_both_units():
    # One point each, 1 cm apart: each direction contributes 1 cm (1 cm^2 squared).
    r = chamfer_distance(np.array([[0.0, 0, 0]]), np.array([[0.01, 0, 0]]))
    assert r.cd_cm == pytest.approx(2.0)
    assert r.cd_sq_cm2 == pytest.approx(2.0)
    # 3 cm apart: plain 6 cm, squared 18 cm^2, and outside both F-score thresholds.
    r = chamfer_distance(np.array([[0.0, 0, 0]]), np.array([[0.03, 0, 0]]))
    assert r.cd_cm == pytest.approx(6.0) and r.cd_sq_cm2 == pytest.approx(18.0)
    assert r.f10 == 0.0


def test_umeyama_recovers_similarity():
    x = _box_points()
    R = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    s, t = 1.25, np.array([0.1, -0.2, 0.3])
    s2, R2, t2 = umeyama(x, s * x @ R.T + t)
    assert s2 == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, t, atol=1e-9)


def test_icp_aligns_rotated_scaled_copy():
    x = _box_points(seed=1)
    R = Rotation.from_rotvec([2.0, 0.5, -1.0]).as_matrix()  # far from the identity
    y = 0.8 * x @ R.T + np.array([0.5, 0.1, -0.3])
    a = icp_similarity(x, y, seed=0)
    assert a.scale == pytest.approx(0.8, rel=1e-3)
    r = object_chamfer_after_icp(x, y)
    assert r.cd_sq_cm2 < 1e-3 and r.f10 == pytest.approx(100.0)


def test_identical_meshes_after_icp():
    x = _box_points(seed=2)
    r = object_chamfer_after_icp(x, x.copy())
    assert r.cd_sq_cm2 == pytest.approx(0.0, abs=1e-10)
    assert r.f10 == pytest.approx(100.0) and r.f5 == pytest.approx(100.0)


def test_hand_relative_chamfer_known_translation():
    obj = _box_points(n=400)[None].repeat(3, 0)
    wrist = np.zeros((3, 3))
    d = np.array([0.0, 0.02, 0.0])  # 2 cm
    # Object moved, wrist kept: a 2 cm shift. For a single point the chamfer is exact.
    one = np.zeros((3, 1, 3))
    res = hand_relative_chamfer(one + d, wrist, one, wrist)
    assert all(r.cd_cm == pytest.approx(4.0) for r in res)
    assert all(r.cd_sq_cm2 == pytest.approx(8.0) for r in res)
    # Object and wrist moved together: hand-relative geometry unchanged, CD_h = 0.
    res = hand_relative_chamfer(obj + d, wrist + d, obj, wrist)
    assert all(r.cd_sq_cm2 == pytest.approx(0.0, abs=1e-12) for r in res)


def test_mrrpe_known_translation():
    h = np.zeros((4, 3))
    o = np.tile([0.1, 0.0, 0.5], (4, 1))
    d = np.array([0.003, 0.004, 0.0])  # 5 mm
    np.testing.assert_allclose(mrrpe_mm(h, o + d, h, o), 5.0)
    np.testing.assert_allclose(mrrpe_mm(h + d, o + d, h, o), 0.0, atol=1e-12)


def test_acceleration_constant_velocity_is_zero_and_quadratic_is_exact():
    t = np.arange(10) / 10.0
    gt = np.random.default_rng(0).normal(size=(10, 5, 3))
    vel = np.array([0.3, -0.1, 0.2])
    pred = gt + t[:, None, None] * vel
    acc = acceleration_error_ms2(pred, gt, fps=10.0)
    assert np.isnan(acc[0]) and np.isnan(acc[-1])
    np.testing.assert_allclose(acc[1:-1], 0.0, atol=1e-9)
    a = np.array([0.0, 0.0, 2.0])  # 2 m/s^2
    pred = gt + 0.5 * t[:, None, None] ** 2 * a
    np.testing.assert_allclose(acceleration_error_ms2(pred, gt, 10.0)[1:-1], 2.0, rtol=1e-9)


def test_mpjpe_is_root_relative():
    j = np.random.default_rng(0).normal(size=(2, 21, 3))
    np.testing.assert_allclose(mpjpe_mm(j + np.array([1.0, 2, 3]), j), 0.0, atol=1e-9)
    k = j.copy()
    k[:, 5] += np.array([0.021, 0, 0])  # one joint 21 mm off
    np.testing.assert_allclose(mpjpe_mm(k, j), 1.0)


def test_contact_and_motion_deviation():
    n = 20
    obj = np.zeros((n, 2, 3))
    obj[:, 1] = [0.1, 0, 0]
    hand = np.zeros((n, 1, 3))
    hand[:, 0] = [0.001, 0, 0]  # 1 mm from object vertex 0
    idx = np.zeros((n, 1), int)
    contact = np.ones((n, 1), bool)
    np.testing.assert_allclose(contact_deviation_mm(hand, obj, idx, contact), 1.0)
    # Moving together: no motion deviation; hand drifting 1 mm a frame: 1 mm.
    move = np.arange(n)[:, None, None] * np.array([0.0, 0.002, 0.0])
    assert motion_deviation_mm(hand + move, obj + move, idx, contact, obj[0])[0] == (
        pytest.approx(0.0, abs=1e-9)
    )
    drift = np.arange(n)[:, None, None] * np.array([0.0, 0.0, 0.001])
    np.testing.assert_allclose(
        motion_deviation_mm(hand + move + drift, obj + move, idx, contact, obj[0]), [1.0]
    )
    # Windows shorter than 15 frames are not scored.
    short = contact.copy()
    short[10] = False
    assert motion_deviation_mm(hand, obj, idx, short, obj[0]).size == 0


def test_pose_errors_and_success():
    R = Rotation.from_rotvec([0.0, 0.0, np.radians(30)]).as_matrix()
    assert rotation_error_deg(R, np.eye(3)) == pytest.approx(30.0)
    assert translation_error_mm(np.array([0.003, 0.004, 0]), np.zeros(3)) == pytest.approx(5.0)
    assert scale_error_pct(1.2, 1.0) == pytest.approx(20.0)
    assert is_success(np.array([1.0, 2.0]))
    assert not is_success(np.array([1.0, 2000.0]))
    assert not is_success(np.array([1.0, np.nan]))


def test_penetration_depth_of_a_posed_scaled_object():
    """The deepest vertex inside, in world millimetres, through the object's pose and scale."""
    R = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()[None]
    t = np.array([[0.1, -0.05, 0.6]])
    s = 2.0

    def unit_ball(x):  # radius 0.05 in object units: 0.1 m in the world at s = 2
        return np.linalg.norm(x, axis=-1) - 0.05

    # Along a world direction from the centre: 0.093 m is 7 mm deep, 0.099 1 mm, 0.12 outside.
    d = np.array([0.6, 0.0, 0.8])
    hand = t[:, None] + np.array([0.093, 0.12, 0.099])[None, :, None] * d
    assert penetration_depth_mm(hand, R, t, s, unit_ball) == pytest.approx([7.0])
    assert penetration_depth_mm(hand[:, 1:], R, t, s, unit_ball) == pytest.approx([1.0])
    assert penetration_depth_mm(hand[:, 1:2], R, t, s, unit_ball) == pytest.approx([0.0])


def test_penetration_depth_with_the_mesh_sdf():
    """On a cube mesh (the evaluator's case): a vertex 4 mm under a face reads 4 mm."""
    import trimesh

    from grag_jax.synth import MeshSDF

    cube = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    sdf = MeshSDF(np.asarray(cube.vertices), np.asarray(cube.faces))
    hand = np.array([[[0.0, 0.0, 0.046], [0.0, 0.0, 0.2]], [[0.0, 0.0, 0.06], [0.3, 0.0, 0.0]]])
    pen = penetration_depth_mm(hand, np.stack([np.eye(3)] * 2), np.zeros((2, 3)), 1.0, sdf)
    np.testing.assert_allclose(pen, [4.0, 0.0], atol=1e-6)
