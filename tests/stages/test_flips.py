"""The quaternion consistency check that undoes orientation flips."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grag_jax.geometry import quat_to_matrix
from grag_jax.stages import (
    FLIP_GROUP,
    align_quaternion_signs,
    fix_orientation_flips,
    fix_quaternion_flips,
)


def _smooth_trajectory(num=60, seed=0):
    rng = np.random.default_rng(seed)
    start = Rotation.random(random_state=seed)
    omega = rng.normal(size=3)
    omega *= np.deg2rad(8.0) / np.linalg.norm(omega)  # 8 degrees per frame
    steps = [start]
    for _ in range(num - 1):
        wobble = rng.normal(size=3) * np.deg2rad(1.5)
        steps.append(Rotation.from_rotvec(omega + wobble) * steps[-1])
    return np.stack([r.as_matrix() for r in steps])


def _inject(rot, frames, which):
    out = rot.copy()
    group = np.asarray(FLIP_GROUP)
    for t, g in zip(frames, which, strict=True):
        out[t] = out[t] @ group[g]
    return out


def test_flip_group_is_closed_and_self_inverse():
    group = np.asarray(FLIP_GROUP)
    for i in range(4):
        np.testing.assert_allclose(group[i] @ group[i], np.eye(3))
        for j in range(4):
            np.testing.assert_allclose(group[i] @ group[j], group[i ^ j])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_injected_flips_are_repaired_exactly(seed):
    truth = _smooth_trajectory(seed=seed)
    rng = np.random.default_rng(100 + seed)
    # Isolated flips, a run of flips, and flips of every axis (never frame 0 here).
    frames = [5, 6, 7, 8, 20, 33, 34, 50, 59]
    which = rng.integers(1, 4, size=len(frames))
    which[:4] = which[0]  # a run of the same flip
    noisy = _inject(truth, frames, which)
    fixed, correction, flipped = fix_orientation_flips(noisy)
    np.testing.assert_allclose(np.asarray(fixed), truth, atol=1e-12)
    np.testing.assert_array_equal(np.nonzero(np.asarray(flipped))[0], frames)
    np.testing.assert_array_equal(np.asarray(correction)[frames], which)


def test_flipped_first_frame_is_the_one_corrected():
    truth = _smooth_trajectory(num=30, seed=5)
    noisy = _inject(truth, [0, 1], [2, 2])
    fixed, _, flipped = fix_orientation_flips(noisy)
    np.testing.assert_allclose(np.asarray(fixed), truth, atol=1e-12)
    np.testing.assert_array_equal(np.nonzero(np.asarray(flipped))[0], [0, 1])


def test_clean_trajectory_is_untouched():
    truth = _smooth_trajectory(seed=9)
    fixed, _, flipped = fix_orientation_flips(truth)
    assert not np.asarray(flipped).any()
    np.testing.assert_array_equal(np.asarray(fixed), truth)


def test_quaternion_interface_and_signs():
    truth = _smooth_trajectory(num=40, seed=3)
    noisy = _inject(truth, [10, 11, 25], [1, 1, 3])
    quat = Rotation.from_matrix(noisy).as_quat(scalar_first=True)
    rng = np.random.default_rng(0)
    quat *= np.where(rng.random(40) < 0.5, -1.0, 1.0)[:, None]  # random sign flips
    fixed_q, flipped = fix_quaternion_flips(quat)
    fixed_q = np.asarray(fixed_q)
    np.testing.assert_allclose(np.asarray(quat_to_matrix(fixed_q)), truth, atol=1e-10)
    assert np.all(np.sum(fixed_q[1:] * fixed_q[:-1], axis=1) > 0)
    np.testing.assert_array_equal(np.nonzero(np.asarray(flipped))[0], [10, 11, 25])
    aligned = np.asarray(align_quaternion_signs(quat))
    assert np.all(np.sum(aligned[1:] * aligned[:-1], axis=1) >= 0)
    np.testing.assert_allclose(np.abs(np.sum(aligned * quat, axis=1)), 1.0, atol=1e-12)
