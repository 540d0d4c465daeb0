"""Named articulations of any `HandModel`: flexion about anatomical axes, open / fist / pinch.

Flexion axes are derived from the model's own rest joints (``cross(bone, palm normal)``), so the
same angles curl the fingers of the procedural hand, MANO or a glTF hand, right or left.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._forward import hand_forward, rest_joints
from ._model import FINGER_JOINTS, MANO_PARENTS, NUM_POSE, HandModel
from ._rigging import palmar_direction

#: Names of the articulations `preset_pose` builds.
PRESET_POSES: tuple[str, ...] = ("open", "fist", "pinch")


def flexion_axes(model: HandModel) -> np.ndarray:
    """Unit flexion axis [16, 3] of every native joint at rest (row 0, the wrist, is unused)."""
    joints = np.asarray(rest_joints(model), dtype=np.float64)
    palmar = palmar_direction(joints, model.side)
    axes = np.zeros((16, 3))
    for finger in FINGER_JOINTS:
        chain = list(finger)
        for k, j in enumerate(chain):
            child = chain[k + 1] if k + 1 < len(chain) else None
            bone = (
                joints[child] - joints[j]
                if child is not None
                else joints[j] - joints[MANO_PARENTS[j]]
            )
            bone /= np.linalg.norm(bone)
            axis = np.cross(bone, palmar)
            axes[j] = axis / np.linalg.norm(axis)
    return axes


def pose_from_flexion(model: HandModel, angles: Float[np.ndarray, "5 3"]) -> np.ndarray:
    """45-d axis-angle pose from flexion angles (radians) per finger (thumb..pinky) and joint."""
    axes = flexion_axes(model)
    pose = np.zeros((16, 3))
    for finger, finger_angles in zip(FINGER_JOINTS, np.asarray(angles), strict=True):
        for j, a in zip(finger, finger_angles, strict=True):
            pose[j] = a * axes[j]
    return pose[1:].reshape(NUM_POSE)


def _pinch(model: HandModel) -> np.ndarray:
    """Index flexed moderately; the thumb solved (gradient descent) to touch the index tip."""
    index = np.deg2rad([[0, 0, 0], [40, 50, 30], [15, 20, 10], [10, 15, 8], [8, 12, 6]])
    base = jnp.asarray(pose_from_flexion(model, index))
    thumb_slots = np.concatenate([np.arange(3 * (j - 1), 3 * j) for j in FINGER_JOINTS[0]])
    zeros3 = jnp.zeros(3)

    # The model is an argument rather than a closure: closed-over arrays would become XLA
    # constants, which makes compilation several times slower.
    def loss(thumb, model):
        pose = base.at[thumb_slots].set(thumb)
        out = hand_forward(model, jnp.zeros(10), pose, zeros3, zeros3)
        gap = out.joints[4] - out.joints[8]  # thumb tip to index tip
        return jnp.sum(gap**2) * 1e4 + 1e-3 * jnp.sum(thumb**2)

    grad = jax.jit(jax.value_and_grad(loss))
    thumb = jnp.asarray(pose_from_flexion(model, np.deg2rad([[30, 30, 30]] + [[0, 0, 0]] * 4)))[
        thumb_slots
    ]
    step = 0.5
    value, g = grad(thumb, model)
    for _ in range(400):
        trial = thumb - step * g
        trial_value, trial_g = grad(trial, model)
        if trial_value < value:
            thumb, value, g = trial, trial_value, trial_g
            step *= 1.2
        else:
            step *= 0.5
    return np.asarray(base.at[thumb_slots].set(thumb))


def preset_pose(model: HandModel, name: str) -> Float[Array, "45"]:
    """A named 45-d articulation (flat-hand convention): "open", "fist" or "pinch"."""
    if name == "open":
        return jnp.zeros(NUM_POSE)
    if name == "fist":
        angles = np.deg2rad([[25, 40, 45], [80, 95, 60], [85, 95, 60], [85, 95, 60], [85, 90, 60]])
        return jnp.asarray(pose_from_flexion(model, angles))
    if name == "pinch":
        return jnp.asarray(_pinch(model))
    raise ValueError(f"preset_pose: unknown pose {name!r}, expected one of {PRESET_POSES}")
