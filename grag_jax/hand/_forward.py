"""MANO's forward pass in JAX: blend shapes, joint regression, kinematic chain, batched LBS.

``world = scale * MANO(betas, pose, global_orient) + transl``: the global rotation turns the
hand about its rest wrist joint (as in MANO), the scale is about the model origin, and the
translation is added last, so parameters fitted with the official MANO layer (Dyn-HaMR, HOLD,
smplx) mean the same thing here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..geometry import so3_exp
from ._model import JOINTS21_FROM_16_PLUS_TIPS, NUM_JOINTS, NUM_POSE, HandModel, HandOutput


def full_pose(
    model: HandModel,
    pose: Float[ArrayLike, "*batch n"],
    *,
    pca: bool = False,
    add_mean: bool = False,
) -> Float[Array, "*batch 45"]:
    """The 45-d axis-angle articulation from ``pose``.

    With ``pca=True``, ``pose`` holds the first ``n <= 45`` PCA coefficients and the articulation
    is ``pose @ hands_components[:n]``. With ``add_mean=True`` the model's ``hands_mean`` is
    added (MANO's default, ``flat_hand_mean=False``); without it a zero articulation is the flat
    hand (the convention of Dyn-HaMR's ``pose_body`` and of this project's sequence format).
    """
    pose = jnp.asarray(pose)
    n = pose.shape[-1]
    if pca:
        if n > NUM_POSE:
            raise ValueError(f"hand_forward: {n} PCA coefficients given, the model has {NUM_POSE}")
        theta = pose @ model.hands_components[:n].astype(pose.dtype)
    else:
        if n != NUM_POSE:
            raise ValueError(
                f"hand_forward: pose must hold {NUM_POSE} axis-angle values (15 joints x 3), "
                f"got {n}; pass pca=True for PCA coefficients"
            )
        theta = pose
    if add_mean:
        theta = theta + model.hands_mean.astype(theta.dtype)
    return theta


def _rest_joints(model: HandModel, v_shaped: Array) -> Array:
    return model.j_regressor.astype(v_shaped.dtype) @ v_shaped


def _kinematic_chain(
    model: HandModel, rotations: Float[Array, "16 3 3"], joints: Float[Array, "16 3"]
) -> tuple[Float[Array, "16 3 3"], Float[Array, "16 3"]]:
    """Global rotation and position of every joint; a trace-time loop over the 16 joints."""
    g_rot = [rotations[0]]
    g_pos = [joints[0]]
    for j in range(1, NUM_JOINTS):
        p = model.parents[j]
        g_rot.append(g_rot[p] @ rotations[j])
        g_pos.append(g_rot[p] @ (joints[j] - joints[p]) + g_pos[p])
    return jnp.stack(g_rot), jnp.stack(g_pos)


def _forward_single(
    model: HandModel,
    betas: Array,
    theta: Array,
    global_orient: Array,
    transl: Array,
    scale: Array,
) -> HandOutput:
    dtype = theta.dtype
    v_template = model.v_template.astype(dtype)
    v_shaped = v_template + jnp.einsum("vck,k->vc", model.shapedirs.astype(dtype), betas)
    rest_joints = _rest_joints(model, v_shaped)
    axis_angles = jnp.concatenate([global_orient[None], theta.reshape(NUM_JOINTS - 1, 3)], 0)
    rotations = so3_exp(axis_angles)
    pose_feature = (rotations[1:] - jnp.eye(3, dtype=dtype)).reshape(-1)
    v_posed = v_shaped + jnp.einsum("vcp,p->vc", model.posedirs.astype(dtype), pose_feature)
    g_rot, g_pos = _kinematic_chain(model, rotations, rest_joints)
    # Relative transforms A_j: rest pose -> posed, so each vertex moves by sum_j w_j A_j.
    a_trans = g_pos - jnp.einsum("jab,jb->ja", g_rot, rest_joints)
    weights = model.weights.astype(dtype)
    blend_rot = jnp.einsum("vj,jab->vab", weights, g_rot)
    blend_trans = weights @ a_trans
    vertices = jnp.einsum("vab,vb->va", blend_rot, v_posed) + blend_trans
    tips = vertices[jnp.asarray(model.fingertip_ids)]
    joints = jnp.concatenate([g_pos, tips], 0)[JOINTS21_FROM_16_PLUS_TIPS]
    return HandOutput(vertices=scale * vertices + transl, joints=scale * joints + transl)


def hand_forward(
    model: HandModel,
    betas: Float[ArrayLike, "*batch 10"],
    pose: Float[ArrayLike, "*batch n"],
    global_orient: Float[ArrayLike, "*batch 3"],
    transl: Float[ArrayLike, "*batch 3"],
    scale: Float[ArrayLike, "*batch"] | float = 1.0,
    *,
    pca: bool = False,
    add_mean: bool = False,
) -> HandOutput:
    """Posed vertices and 21 joints of ``model``.

    Args:
        betas: shape coefficients (10).
        pose: articulation, 45 axis-angle values in MANO's joint order, or with ``pca=True`` the
            first n PCA coefficients.
        global_orient: root rotation vector (about the rest wrist joint).
        transl: translation added after scaling.
        scale: global scale about the model origin.
        pca, add_mean: pose conventions, see `full_pose`.

    Any leading batch axes (e.g. frames) are vmapped; ``betas`` and ``scale`` broadcast.
    """
    pose = jnp.asarray(pose)
    dtype = jnp.result_type(pose.dtype, jnp.asarray(global_orient).dtype, float)
    pose = pose.astype(dtype)
    global_orient = jnp.asarray(global_orient, dtype=dtype)
    transl = jnp.asarray(transl, dtype=dtype)
    betas = jnp.asarray(betas, dtype=dtype)
    scale = jnp.asarray(scale, dtype=dtype)
    batch = jnp.broadcast_shapes(
        pose.shape[:-1], global_orient.shape[:-1], transl.shape[:-1], betas.shape[:-1], scale.shape
    )
    theta = full_pose(model, pose, pca=pca, add_mean=add_mean)
    theta = jnp.broadcast_to(theta, batch + theta.shape[-1:])
    global_orient = jnp.broadcast_to(global_orient, batch + (3,))
    transl = jnp.broadcast_to(transl, batch + (3,))
    betas = jnp.broadcast_to(betas, batch + betas.shape[-1:])
    scale = jnp.broadcast_to(scale, batch)
    fn = lambda b, t, g, tr, s: _forward_single(model, b, t, g, tr, s)
    for _ in batch:
        fn = jax.vmap(fn)
    return fn(betas, theta, global_orient, transl, scale)


def rest_joints(model: HandModel, betas: Float[ArrayLike, "10"] | None = None) -> Array:
    """The 16 native joints of the shaped rest hand (``J_regressor @ v_shaped``)."""
    v = model.v_template
    if betas is not None:
        betas = jnp.asarray(betas, dtype=v.dtype)
        v = v + jnp.einsum("vck,k->vc", model.shapedirs, betas)
    return _rest_joints(model, v)
