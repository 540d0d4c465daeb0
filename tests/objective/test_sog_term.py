"""SoG alignment energy: closed-form derivative, maximum at the true pose, sweeps."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from objective_synth import fd_check, make_window, objective_terms, rotation

from grag_jax.geometry import so3_log
from grag_jax.objective import ObjectiveConfig, isotropic_overlap, sog_energy
from grag_jax.objective._overlap import colour_kernel, self_overlap

SOG_ONLY = dict(
    use_silhouette=False,
    use_depth=False,
    use_joints2d=False,
    use_contact=False,
    use_smoothness=False,
    num_neighbours=32,
    sog_normalisation="none",  # E_t in pixel^2: the bound below is sum_i E_ii
)


def _random_frame(seed=0, n=60, m=40, k=16):
    rng = np.random.default_rng(seed)
    uv = jnp.asarray(rng.uniform(0, 40, (n, 2)))
    var = jnp.asarray(rng.uniform(2, 12, n))
    col = jnp.asarray(rng.uniform(size=(n, 3)))
    mu = jnp.asarray(rng.uniform(0, 40, (m, 2)))
    sig = jnp.asarray(rng.uniform(1, 4, m))
    icol = jnp.asarray(np.clip(np.asarray(col[:m]) + rng.normal(scale=0.05, size=(m, 3)), 0, 1))
    valid = jnp.asarray(rng.uniform(size=m) > 0.1)
    gate = jnp.asarray(rng.uniform(size=n) > 0.1)
    return uv, var, gate, col, mu, sig, icol, valid, k


def _reference_energy(uv, var, gate, col, mu, sig, icol, valid, k):
    """The paper's formula with plain autodiff and the exact k-NN (for comparison)."""
    from grag_jax.sog import knn_image_gaussians

    idx, ok = knn_image_gaussians(uv, mu, valid, k=k)
    e = colour_kernel(icol[idx], col[:, None], 0.15) * isotropic_overlap(
        mu[idx], sig[idx] ** 2, uv[:, None], var[:, None]
    )
    e = jnp.where(ok & gate[:, None] & valid[idx], e, 0.0)
    s = jnp.zeros(mu.shape[0]).at[idx.reshape(-1)].add(e.reshape(-1))
    return jnp.sum(jnp.where(valid, jnp.minimum(s, self_overlap(sig**2)), 0.0))


def test_closed_form_derivative_matches_autodiff_of_the_formula():
    uv, var, gate, col, mu, sig, icol, valid, k = _random_frame()
    ours = lambda p, v: sog_energy(p, v, gate, col, mu, sig, icol, valid, 0.15, num_neighbours=k)[0]
    ref = lambda p, v: _reference_energy(p, v, gate, col, mu, sig, icol, valid, k)
    np.testing.assert_allclose(float(ours(uv, var)), float(ref(uv, var)), rtol=1e-12)
    g1 = jax.grad(ours, argnums=(0, 1))(uv, var)
    g2 = jax.grad(ref, argnums=(0, 1))(uv, var)
    for a, b in zip(g1, g2, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)
    # forward mode through the custom JVP, and finite differences
    t = jax.jvp(ours, (uv, var), (jnp.ones_like(uv), jnp.ones_like(var)))[1]
    np.testing.assert_allclose(float(t), float(jnp.sum(g2[0]) + jnp.sum(g2[1])), rtol=1e-10)
    fd_check(lambda x: ours(x["uv"], x["var"]), {"uv": uv, "var": var}, eps=1e-6, rtol=1e-6)


def test_energy_is_bounded_by_the_self_overlap_and_gated():
    uv, var, gate, col, mu, sig, icol, valid, k = _random_frame(seed=1)
    e, e_self = sog_energy(uv, var, gate, col, mu, sig, icol, valid, 0.15, num_neighbours=k)
    assert 0 < float(e) <= float(e_self)
    np.testing.assert_allclose(float(e_self), float(jnp.sum(jnp.where(valid, jnp.pi * sig**2, 0))))
    e0, _ = sog_energy(
        uv, var, jnp.zeros_like(gate), col, mu, sig, icol, valid, 0.15, num_neighbours=k
    )
    assert float(e0) == 0.0
    g = jax.grad(
        lambda p: sog_energy(
            p, var, jnp.zeros_like(gate), col, mu, sig, icol, valid, 0.15, num_neighbours=k
        )[0]
    )(uv)
    assert np.all(np.asarray(g) == 0)


@pytest.fixture(scope="module")
def sog_frame():
    """One frame whose image SoG is the visible part of the object SoG at the true pose.

    The image Gaussians are the projections (centre, footprint, colour) of the front-facing
    object Gaussians, so E_t reaches its upper bound sum_i E_ii exactly at the true pose. The
    object Gaussians are small relative to their spacing (no saturation of the min), so the
    energy must fall as soon as the pose moves.
    """
    from grag_jax.objective import build_neighbour_table
    from grag_jax.objective._sog_term import project_object_gaussians
    from grag_jax.sog import ImageSoG, ObjectSoG

    y, args, _ = make_window(
        num_frames=1,
        height=200,
        width=260,
        n_side=12,
        hand_offset=(0.3, 0.3, 0.3),
        config=ObjectiveConfig(**SOG_ONLY),
    )
    sog = args.object_sog
    sog = ObjectSoG(means=sog.means, radii=0.4 * sog.radii, colors=sog.colors)
    d = args.data
    rot = np.asarray(d.object_rotation_ref[0])
    pts = np.asarray(sog.means) @ rot.T + np.asarray(y.object_translation[0])
    uv, var, _, _ = project_object_gaussians(
        jnp.asarray(pts), sog.radii, d.intrinsics[0], d.rotation_wc[0], d.translation_wc[0]
    )
    normals = np.asarray(args.object_shape.normals) @ rot.T
    # clearly front-facing only: a face seen edge-on would pile its Gaussians into a strip
    # far denser than any quadtree produces
    front = np.sum(normals * pts / np.linalg.norm(pts, axis=1, keepdims=True), axis=1) < -0.3
    m = 512
    n = int(front.sum())
    assert n <= m
    means = np.zeros((m, 2))
    means[:n] = np.asarray(uv)[front]
    sig = np.ones(m)
    sig[:n] = np.sqrt(np.asarray(var))[front]
    col = np.zeros((m, 3))
    col[:n] = np.asarray(sog.colors)[front]
    valid = np.arange(m) < n
    h, w = d.image_size
    table = build_neighbour_table(means, valid, h, w, k=32, cell=4)
    img = ImageSoG(
        means=jnp.asarray(means)[None],
        sigmas=jnp.asarray(sig)[None],
        colors=jnp.asarray(col)[None],
        counts=jnp.ones((1, m)),
        valid=jnp.asarray(valid)[None],
    )
    data = eqx.tree_at(
        lambda dd: (dd.image_sog, dd.neighbour_table), d, (img, jnp.asarray(table)[None])
    )
    data = dataclasses.replace(data, neighbour_cell=4)
    return y, args.replace(data=data, object_sog=sog)


def _energy(y, args):
    return -float(objective_terms(y, args)[1]["sog"]) / float(args.weights.sog)


def _rotated(y, args, axis_angle):
    # a rotation delta in the world frame, applied on top of the reference
    delta = jnp.asarray(so3_log(jnp.asarray(rotation(axis_angle))))[None]
    return eqx.tree_at(lambda v: v.object_rotation, y, y.object_rotation + delta)


def test_sog_energy_is_maximal_at_the_true_pose_and_falls_off(sog_frame):
    y, args = sog_frame
    e0 = _energy(y, args)
    upper = float(
        jnp.sum(jnp.where(args.data.image_sog.valid, jnp.pi * args.data.image_sog.sigmas**2, 0.0))
    )
    np.testing.assert_allclose(e0, upper, rtol=1e-9)  # the bound is attained
    for axis in (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])):
        values = [_energy(_rotated(y, args, a * axis), args) for a in (0.05, 0.1, 0.2, 0.35)]
        assert e0 > values[0] and np.all(np.diff(values) < 0), (axis, e0, values)
    # along the optical axis a shift changes the image far less (a 1% scale change per 4 mm)
    for axis, steps in (
        (np.array([1.0, 0, 0]), (0.002, 0.004, 0.008, 0.016)),
        (np.array([0, 1.0, 0]), (0.002, 0.004, 0.008, 0.016)),
        (np.array([0, 0, 1.0]), (0.01, 0.02, 0.04, 0.08)),
    ):
        values = []
        for d in steps:
            moved = eqx.tree_at(
                lambda v: v.object_translation,
                y,
                y.object_translation + jnp.asarray(d * axis)[None],
            )
            values.append(_energy(moved, args))
        # the min() may stay saturated for the smallest shift (0.7 px): never above the top
        assert e0 >= values[0] > values[1] and np.all(np.diff(values) < 0), (axis, e0, values)


def test_table_neighbours_agree_with_exact_knn_near_the_true_pose(sog_frame):
    y, args = sog_frame
    exact = args.replace(config=args.config.replace(knn_mode="exact"))
    np.testing.assert_allclose(_energy(y, args), _energy(y, exact), rtol=0.02)
