"""Shared helpers of the objective tests: finite differences and small synthetic scenes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from grag_jax.objective import stage3_objective_with_terms

# The compiled program the objective tests share. Compilation is most of the suite's time;
# one jitted function means one compile per shape and switch set, within a test process and,
# through the persistent cache, across the test workers (eager calls of the whole objective
# take seconds each). Value, terms and gradient come from the one program (the terms are
# the auxiliary output of the gradient, as they carry no derivative), so a test that needs
# two of them compiles the objective once.
_value_terms_grad = jax.jit(jax.value_and_grad(stage3_objective_with_terms, has_aux=True))


# The forward pass alone, for a switch set that a test reads only the terms of: a program
# without the gradient compiles in a fraction of the time (no sharing to lose there).
_terms_only = jax.jit(stage3_objective_with_terms)


def objective_terms_only(y, args):
    """``(total, terms)`` from the forward program alone (no gradient compiled)."""
    return _terms_only(y, args)


def objective_terms(y, args):
    """``(total, terms)`` of `stage3_objective_with_terms`, from the shared program."""
    return _value_terms_grad(y, args)[0]


def objective_value(y, args):
    """The objective's value, from the shared program."""
    return _value_terms_grad(y, args)[0][0]


def objective_grad(y, args):
    """The objective's gradient in ``y``, from the shared program."""
    return _value_terms_grad(y, args)[1]


def _smooth_along(f, flat, v, eps, tol):
    """Whether f is smooth (crosses no discrete selection) on [-4 eps, 4 eps] along v.

    Central differences with steps eps, 2 eps and 4 eps agree to O(eps^2) on a smooth piece;
    a jump inside the interval makes them differ by the jump over the step.
    """
    fds = np.array(
        [
            (float(f(flat + h * v)) - float(f(flat - h * v))) / (2 * h)
            for h in (eps, 2 * eps, 4 * eps)
        ]
    )
    spread = np.max(fds) - np.min(fds)
    return spread <= tol * (1.0 + np.max(np.abs(fds))), fds


def fd_check(fn, x, *, num_dirs=3, eps=1e-6, rtol=1e-5, atol=1e-7, seed=0, max_tries=None):
    """Compare ``grad(fn)(x) . v`` with central differences along random unit directions.

    The objective is piecewise smooth: discrete selections (visibility gate, contour and
    silhouette sets, neighbour lists, median element) change value without a gradient, as
    in the paper. A direction along which the function is not smooth on [-4 eps, 4 eps]
    (one-sided slopes disagree) has crossed such a switch; it is skipped and counted, and at
    most a third of the directions may be skipped. Returns the list of (ad, fd) pairs.
    """
    flat, unravel = ravel_pytree(x)
    f = jax.jit(lambda z: fn(unravel(z)))
    g = jax.jit(jax.grad(lambda z: fn(unravel(z))))(flat)
    assert np.all(np.isfinite(np.asarray(g))), "non-finite gradient"
    rng = np.random.default_rng(seed)
    pairs, skipped = [], 0
    max_tries = max_tries or 3 * num_dirs
    while len(pairs) < num_dirs:
        assert len(pairs) + skipped < max_tries, f"too many non-smooth directions ({skipped})"
        v = rng.normal(size=flat.shape)
        v /= np.linalg.norm(v)
        v = jnp.asarray(v, flat.dtype)
        smooth, _ = _smooth_along(f, flat, v, eps, tol=max(rtol, 1e-4))
        if not smooth:
            skipped += 1
            continue
        fd = (f(flat + eps * v) - f(flat - eps * v)) / (2 * eps)
        ad = jnp.dot(g, v)
        np.testing.assert_allclose(float(ad), float(fd), rtol=rtol, atol=atol)
        pairs.append((float(ad), float(fd)))
    assert skipped <= max(1, num_dirs // 3) or skipped < len(pairs), f"{skipped} skipped"
    return pairs


def smooth_direction(fn, x, *, eps=1e-6, seed=0, tries=10):
    """A random unit direction along which fn is smooth near x (see `fd_check`)."""
    flat, unravel = ravel_pytree(x)
    f = jax.jit(lambda z: fn(unravel(z)))
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        v = rng.normal(size=flat.shape)
        v = jnp.asarray(v / np.linalg.norm(v), flat.dtype)
        if _smooth_along(f, flat, v, eps, tol=1e-4)[0]:
            return flat, unravel, v
    raise AssertionError("no smooth direction found")


def box_surface_points(n_side=12, size=(0.08, 0.06, 0.04)):
    """Points on the surface of a box (object-local), colours by face, and radii (host)."""
    hx, hy, hz = (s / 2 for s in size)
    palette = np.array(
        [
            [0.9, 0.1, 0.1],
            [0.1, 0.8, 0.2],
            [0.1, 0.2, 0.9],
            [0.9, 0.8, 0.1],
            [0.8, 0.2, 0.8],
            [0.1, 0.8, 0.8],
        ]
    )
    pts, cols = [], []
    g = (np.arange(n_side) + 0.5) / n_side * 2 - 1
    a, b = np.meshgrid(g, g, indexing="ij")
    a, b = a.ravel(), b.ravel()
    for axis in range(3):
        for sgn in (-1.0, 1.0):
            p = np.zeros((a.size, 3))
            others = [i for i in range(3) if i != axis]
            half = np.array([hx, hy, hz])
            p[:, axis] = sgn * half[axis]
            p[:, others[0]] = a * half[others[0]]
            p[:, others[1]] = b * half[others[1]]
            pts.append(p)
            # a checker of two shades per face gives the quadtree texture to split on
            shade = np.where((np.floor((a + 1) * 2) + np.floor((b + 1) * 2)) % 2 == 0, 1.0, 0.6)
            cols.append(palette[2 * axis + (sgn > 0)][None] * shade[:, None])
    pts = np.concatenate(pts)
    cols = np.concatenate(cols)
    spacing = 2 * max(hx, hy, hz) / n_side
    radii = np.full(len(pts), 0.6 * spacing)
    return pts, cols, radii


def look_at_camera(width=160, height=120, f=150.0):
    """Intrinsics and an identity world-to-camera (camera at the world origin)."""
    k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return k, np.eye(3), np.zeros(3)


def rotation(axis_angle):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(axis_angle, float)).as_matrix()


def rasterise_mesh_mask(vertices_world, faces, k, r_wc, t_wc, height, width):
    """Binary mask of a triangle mesh seen by a pinhole camera (host, OpenCV fillPoly)."""
    import cv2

    cam = np.asarray(vertices_world) @ np.asarray(r_wc).T + np.asarray(t_wc)
    uv = cam[:, :2] / cam[:, 2:3] * np.diag(k)[:2] + k[:2, 2]
    mask = np.zeros((height, width), np.uint8)
    tris = np.round(uv[np.asarray(faces)] * 16).astype(np.int32)
    cv2.fillPoly(mask, list(tris), 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def make_window(
    num_frames=3,
    height=120,
    width=160,
    n_side=8,
    hand_offset=(0.11, 0.0, 0.05),
    contact=1.0,
    dtype=np.float64,
    config=None,
):
    """A small synthetic window: a coloured box and the default hand, seen by a fixed camera.

    Returns ``(y_true, args)``; the data is rendered from ``y_true`` (image SoG from a splat of
    the object SoG, masks from projected geometry, joints from the true hand), so every data
    term is at (or near) its optimum at ``y_true``.
    """
    import cv2

    from grag_jax.hand import default_hand, hand_forward
    from grag_jax.objective import (
        LossWeights,
        ObjectiveArgs,
        ObjectiveConfig,
        WindowVariables,
        build_object_shape,
        preprocess_window,
    )
    from grag_jax.sog import ObjectSoG, render_object_sog

    pts, cols, radii = box_surface_points(n_side=n_side)
    sog = ObjectSoG(
        means=jnp.asarray(pts, dtype),
        radii=jnp.asarray(radii, dtype),
        colors=jnp.asarray(cols, dtype),
    )
    shape = build_object_shape(pts, grid_size=24, dtype=dtype)
    hand = default_hand("right")
    betas = jnp.zeros(10, dtype)
    k, r_wc, t_wc = look_at_camera(width, height)
    t = num_frames
    obj_rot = np.stack([rotation([0.3 + 0.05 * i, 0.5, 0.1]) for i in range(t)])
    obj_t = np.stack([[0.0 + 0.004 * i, 0.01, 0.42] for i in range(t)])
    hand_pose = np.zeros((t, 45))
    # a generic orientation: no face of the hand is exactly edge-on to the camera
    hand_orient = np.tile(np.array([0.35, -0.25, 1.45]), (t, 1))
    rest = hand_forward(hand, betas, jnp.zeros(45), jnp.asarray(hand_orient[0]), jnp.zeros(3))
    wrist = np.asarray(rest.joints[0])
    hand_t = np.stack([obj_t[i] + np.asarray(hand_offset) - wrist for i in range(t)])
    frames = {
        k_: []
        for k_ in (
            "rgb",
            "object_mask",
            "hand_mask",
            "depth",
            "K",
            "R_wc",
            "t_wc",
            "joints2d",
            "joints2d_conf",
            "contact",
        )
    }
    for i in range(t):
        rgb, alpha = render_object_sog(
            sog, k, r_wc, t_wc, obj_rot[i], obj_t[i], 1.0, height=height, width=width
        )
        # the silhouette of a box is the convex hull of its projected surface points
        cam = np.asarray(pts) @ obj_rot[i].T + obj_t[i]
        puv = cam[:, :2] / cam[:, 2:3] * np.diag(k)[:2] + k[:2, 2]
        hull = cv2.convexHull(np.round(puv * 16).astype(np.int32))
        obj_mask = np.zeros((height, width), np.uint8)
        cv2.fillConvexPoly(obj_mask, hull, 1, lineType=cv2.LINE_8, shift=4)
        obj_mask = obj_mask.astype(bool)
        del alpha
        out = hand_forward(
            hand,
            betas,
            jnp.asarray(hand_pose[i]),
            jnp.asarray(hand_orient[i]),
            jnp.asarray(hand_t[i]),
        )
        hmask = rasterise_mesh_mask(
            np.asarray(out.vertices), hand.faces, k, r_wc, t_wc, height, width
        )
        obj_mask = obj_mask & ~hmask
        obj_z = (np.asarray(pts) @ obj_rot[i].T + obj_t[i])[:, 2]
        depth = np.zeros((height, width), np.float32)
        depth[obj_mask] = np.median(obj_z) - 0.01
        depth[hmask] = float(np.median(np.asarray(out.vertices)[:, 2]))
        j = np.asarray(out.joints)
        uv = j[:, :2] / j[:, 2:3] * np.diag(k)[:2] + k[:2, 2]
        frames["rgb"].append(np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8))
        frames["object_mask"].append(obj_mask)
        frames["hand_mask"].append(hmask)
        frames["depth"].append(depth)
        frames["K"].append(k)
        frames["R_wc"].append(r_wc)
        frames["t_wc"].append(t_wc)
        frames["joints2d"].append(uv)
        frames["joints2d_conf"].append(np.ones(21))
        frames["contact"].append(contact)
    frames = {k_: np.stack(v) for k_, v in frames.items()}
    data = preprocess_window(
        frames, obj_rot, hand_orient, max_image_gaussians=256, num_neighbours=32, dtype=dtype
    )
    y = WindowVariables.initial(obj_t, 1.0, hand_pose, hand_t, 1.0, dtype=dtype)
    args = ObjectiveArgs(
        data=data,
        object_sog=sog,
        object_shape=shape,
        hand=hand,
        hand_betas=betas,
        weights=LossWeights(),
        config=config or ObjectiveConfig(num_neighbours=32),
    )
    return y, args, frames


def add_other_hand(
    window, offset=(-0.11, 0.0, 0.05), orient=(0.35, 0.25, -1.45), contact=1.0, present=None
):
    """Extend a `make_window` result by a second (left) hand placed at ``offset`` from the
    object, rendered the way `make_window` renders the tracked hand (its mask cut out of the
    object's, its depth, its true joints).

    Returns ``(y, args, frames, single)``: the two-hand window and, from the same frames
    preprocessed without the other hand's fields, the single-hand window's ``(y, args)``
    (its ``other_hand_mask`` still hides the object, as today).
    """
    from grag_jax.hand import default_hand, hand_forward
    from grag_jax.objective import HandVariables, preprocess_window

    y, args, frames = window
    d = args.data
    dtype = np.asarray(d.object_sdt).dtype
    left = default_hand("left")
    betas = jnp.zeros(10, dtype)
    t, height, width = d.object_sdt.shape
    obj_t = np.asarray(y.object_translation)
    orient = np.tile(np.asarray(orient, float), (t, 1))
    rest = hand_forward(left, betas, jnp.zeros(45), jnp.asarray(orient[0]), jnp.zeros(3))
    wrist = np.asarray(rest.joints[0])
    pose = np.zeros((t, 45))
    transl = np.stack([obj_t[i] + np.asarray(offset) - wrist for i in range(t)])
    frames = {k: np.array(v) for k, v in frames.items()}
    masks, joints = [], []
    for i in range(t):
        k, r_wc, t_wc = frames["K"][i], frames["R_wc"][i], frames["t_wc"][i]
        out = hand_forward(
            left, betas, jnp.asarray(pose[i]), jnp.asarray(orient[i]), jnp.asarray(transl[i])
        )
        mask = rasterise_mesh_mask(
            np.asarray(out.vertices), left.faces, k, r_wc, t_wc, height, width
        )
        frames["object_mask"][i] &= ~mask
        frames["depth"][i][mask] = float(np.median(np.asarray(out.vertices)[:, 2]))
        j = np.asarray(out.joints)
        joints.append(j[:, :2] / j[:, 2:3] * np.diag(k)[:2] + k[:2, 2])
        masks.append(mask)
    frames["other_hand_mask"] = np.stack(masks)
    frames["other_joints2d"] = np.stack(joints)
    frames["other_joints2d_conf"] = np.ones((t, 21))
    frames["other_contact"] = np.full(t, contact)
    if present is not None:
        frames["other_hand_present"] = np.asarray(present, bool)
    kw = dict(max_image_gaussians=256, num_neighbours=32, dtype=dtype)
    refs = (np.asarray(d.object_rotation_ref), np.asarray(d.hand_orient_ref))
    data = preprocess_window(frames, *refs, other_hand_orient_ref=orient, **kw)
    single_frames = {k: v for k, v in frames.items() if not k.startswith("other_j")}
    single_data = preprocess_window(single_frames, *refs, **kw)
    other = HandVariables.initial(pose, transl, 1.0, dtype=dtype)
    two = args.replace(data=data, other_hand_model=left, other_hand_betas=betas)
    return (
        eqx_replace(y, other_hand=other),
        two,
        frames,
        (y, args.replace(data=single_data)),
    )


def eqx_replace(module, **changes):
    """A copy of an equinox module with some fields replaced."""
    import dataclasses

    return dataclasses.replace(module, **changes)
