"""The composed Stage 3 objective on a small synthetic window (float64)."""

import dataclasses

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from objective_synth import (
    eqx_replace,
    make_window,
    objective_grad,
    objective_terms,
    objective_terms_only,
    objective_value,
    smooth_direction,
)

from grag_jax.hand import hand_forward
from grag_jax.objective import (
    TERM_NAMES,
    LossWeights,
    ObjectiveConfig,
    WindowVariables,
    hand_world,
    stage3_objective,
    stage3_objective_with_terms,
    window_parameters,
)

_terms = objective_terms
_value = objective_value
_grad = objective_grad
_grad_and_value = jax.jit(lambda y, a: (stage3_objective(y, a), jax.grad(stage3_objective)(y, a)))


#: Switches that leave the SoG term alone.
ONLY_SOG = dict(
    use_silhouette=False,
    use_depth=False,
    use_joints2d=False,
    use_contact=False,
    use_smoothness=False,
)


@pytest.fixture(scope="module")
def window():
    return make_window(num_frames=3)


def _perturbed(y, scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    noise = lambda a, s: a + jnp.asarray(rng.normal(size=a.shape) * s * scale, a.dtype)
    return WindowVariables(
        object_rotation=noise(y.object_rotation, 0.03),
        object_translation=noise(y.object_translation, 0.003),
        object_scale=y.object_scale + 0.02 * scale,
        hand_pose=noise(y.hand_pose, 0.05),
        hand_orient=noise(y.hand_orient, 0.03),
        hand_translation=noise(y.hand_translation, 0.003),
        hand_scale=y.hand_scale - 0.01 * scale,
        depth_scale=y.depth_scale + 0.03 * scale,
    )


def test_breakdown_sums_to_total_and_terms_respond(window):
    y, args, _ = window
    total, terms = _terms(y, args)
    assert set(terms) == set(TERM_NAMES)
    np.testing.assert_allclose(float(total), sum(float(v) for v in terms.values()), rtol=1e-12)
    assert float(terms["sog"]) < 0  # -lambda_sog E
    assert float(terms["joints2d"]) < 1e-12  # the data was rendered from y
    for name in ("silhouette", "depth", "contact"):
        assert np.isfinite(float(terms[name])) and float(terms[name]) >= 0
    yp = _perturbed(y)
    _, terms_p = _terms(yp, args)
    # More than a pixel^2 of joint error, in the default normalised units (px^2 / W^2).
    width = args.data.object_sdt.shape[-1]
    assert args.config.image_units == "normalised"
    assert float(terms_p["joints2d"]) > 1.0 / width**2
    assert float(terms_p["smoothness"]) > float(terms["smoothness"])


def test_weights_scale_terms_and_switches_remove_them(window):
    y, args, _ = window
    yp = _perturbed(y)
    _, base = _terms(yp, args)
    joints_doubled = 2 * LossWeights().joints2d
    doubled = args.replace(weights=LossWeights(silhouette=200.0, joints2d=joints_doubled))
    _, t2 = _terms(yp, doubled)
    np.testing.assert_allclose(float(t2["silhouette"]), 2 * float(base["silhouette"]), rtol=1e-12)
    np.testing.assert_allclose(float(t2["joints2d"]), 2 * float(base["joints2d"]), rtol=1e-12)
    off = args.replace(config=args.config.replace(use_silhouette=False, use_contact=False))
    total, t3 = objective_terms_only(yp, off)
    assert float(t3["silhouette"]) == 0.0 and float(t3["contact"]) == 0.0
    np.testing.assert_allclose(float(t3["depth"]), float(base["depth"]), rtol=1e-12)
    np.testing.assert_allclose(float(total), sum(float(v) for v in t3.values()), rtol=1e-12)


def test_the_contour_cell_floor_reaches_the_silhouette_term(window):
    # The window's box is small in the image: a floor of 0 leaves its 61 cells, a floor of
    # many Gaussian radii makes the cells coarse and changes which Gaussians form the
    # outline; nothing else of the objective changes.
    y, args, _ = window
    yp = _perturbed(y)
    floor = lambda cells: args.replace(config=args.config.replace(contour_min_cell=cells))
    _, grid = objective_terms_only(yp, floor(0.0))
    _, coarse = objective_terms_only(yp, floor(8.0))
    assert abs(float(coarse["silhouette"]) - float(grid["silhouette"])) > 1e-3
    for name in ("sog", "depth", "joints2d", "contact", "smoothness"):
        np.testing.assert_allclose(float(coarse[name]), float(grid[name]), rtol=1e-12)
    with pytest.raises(ValueError, match="contour_min_cell"):
        args.config.replace(contour_min_cell=-1.0)


def _only(weights: LossWeights, name: str) -> LossWeights:
    """The weights with every term but ``name`` set to 0 (inner weights kept)."""
    keep = {"sog", "silhouette", "depth", "joints2d", "contact", "smoothness"} - {name}
    return eqx.tree_at(
        lambda w: [getattr(w, k) for k in sorted(keep)], weights, [jnp.zeros(()) for _ in keep]
    )


def _ravel(tree):
    """The leaves of ``tree`` as one flat vector (the layout of ``ravel_pytree``)."""
    return jax.flatten_util.ravel_pytree(tree)[0]


def _hand_only(v: WindowVariables) -> WindowVariables:
    """``v`` with its object components set to zero."""
    return eqx.tree_at(
        lambda t: (t.object_rotation, t.object_translation, t.object_scale),
        v,
        replace_fn=jnp.zeros_like,
    )


def _without_object_rotation(v: WindowVariables) -> WindowVariables:
    """``v`` with its object-rotation component set to zero."""
    return eqx.tree_at(lambda t: t.object_rotation, v, replace_fn=jnp.zeros_like)


def test_every_term_gradient_matches_finite_differences(window):
    """Directional derivatives of every weighted term (the total with the other weights at
    0: the module's compiled programs, new weight values) in reverse mode against central
    differences along random directions (float64). Forward mode of the SoG term's custom
    derivative is checked in test_sog_term.py."""
    y, args, _ = window
    yp = _perturbed(y, seed=2)
    flat, unravel = jax.flatten_util.ravel_pytree(yp)
    rng = np.random.default_rng(0)
    for name in TERM_NAMES:
        only = args.replace(weights=_only(args.weights, name))
        # the term alone is the total with the other weights at 0
        np.testing.assert_allclose(
            float(_terms(yp, only)[0]), float(_terms(yp, args)[1][name]), rtol=1e-12
        )
        if name == "depth":
            # The default holds the object in the depth coupling (coupling_moves_object): its
            # derivative is the joint form's along the hand and the uncoupled term's along the
            # object (test_unbiased_terms.py); the joint form is the one checked here.
            only = only.replace(config=only.config.replace(coupling_moves_object=True))
        value = lambda z, only=only: float(_terms(unravel(z), only)[0])
        g = np.asarray(_ravel(_grad(yp, only)))
        assert np.all(np.isfinite(g))
        checked, skipped = 0, 0
        while checked < 2:
            assert skipped < 4, f"{name}: too many directions cross a discrete selection"
            v = rng.normal(size=flat.shape)
            if name == "contact":
                # The default holds the object in the contact term (contact_moves_object):
                # its derivative is the one along the hand; the joint form's object
                # derivative is checked in test_unbiased_terms.py.
                v = np.asarray(_ravel(_hand_only(unravel(jnp.asarray(v)))))
            if name == "depth" and not args.config.depth_rotation:
                # The default holds the object rotation in the depth term (depth_rotation):
                # its derivative is the one along the other variables; the paper's form is
                # checked against it in test_unbiased_terms.py.
                v = np.asarray(_ravel(_without_object_rotation(unravel(jnp.asarray(v)))))
            v = jnp.asarray(v / np.linalg.norm(v))
            fds = [
                (value(flat + h * v) - value(flat - h * v)) / (2 * h) for h in (1e-7, 2e-7, 4e-7)
            ]
            if abs(fds[0] - fds[2]) / (1.0 + abs(fds[0])) > 1e-4:
                skipped += 1  # a selection (gate, contour, median element) switched: skip
                continue
            np.testing.assert_allclose(
                g @ np.asarray(v), fds[0], rtol=2e-4, atol=1e-5, err_msg=name
            )
            checked += 1


def test_every_term_gradient_in_float32(window):
    """Each term's float32 gradient (the dtype the tracker runs in) against the float64 one
    that the finite-difference test above verifies, at the same point, along random
    directions. (Finite differences in float32 need steps of ~1e-3, across which the
    contour and median selections switch, so they would test the selections, not the
    derivative.)"""
    y, args, _ = window
    to32 = lambda t: jax.tree.map(
        lambda a: a.astype(jnp.float32) if eqx.is_array(a) and a.dtype == jnp.float64 else a, t
    )
    yp = _perturbed(y, seed=2)
    flat64, unravel64 = jax.flatten_util.ravel_pytree(yp)
    flat32, unravel32 = jax.flatten_util.ravel_pytree(to32(yp))
    assert flat32.dtype == jnp.float32
    grad64 = lambda z, a: _ravel(_grad(unravel64(z), a))
    grad32 = jax.jit(jax.grad(lambda z, a: stage3_objective(unravel32(z), a)))
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(4, flat64.shape[0]))
    for name in TERM_NAMES:
        only = args.replace(weights=_only(args.weights, name))
        g64 = np.asarray(grad64(flat64, only))
        g32 = np.asarray(grad32(flat32, to32(only)), np.float64)
        assert np.all(np.isfinite(g32)), name
        scale = np.linalg.norm(g64) + 1e-12
        np.testing.assert_allclose(
            directions @ g32, directions @ g64, atol=2e-2 * scale, rtol=0, err_msg=name
        )


@pytest.mark.slow  # one more full compile (a jvp) for a logging property
def test_terms_carry_no_derivative(window):
    """The breakdown is for logging (like has_aux): its tangents are zero, the total's not."""
    y, args, _ = window
    yp = _perturbed(y, seed=5)
    flat, unravel = jax.flatten_util.ravel_pytree(yp)
    v = jnp.ones_like(flat)
    t_total, t_terms = jax.jvp(
        lambda q: stage3_objective_with_terms(unravel(q), args), (flat,), (v,)
    )[1]
    assert all(float(t_terms[n]) == 0.0 for n in TERM_NAMES)
    assert float(t_total) != 0.0


@pytest.mark.slow
def test_check_grads_on_a_smooth_plane(window):
    """check_grads on the objective (the paper's contact and depth forms) restricted to a
    plane through a smooth point.

    The plane is spanned by two random directions along which no discrete selection switches
    near the point (see objective_synth.fd_check), so the finite differences of check_grads
    see the smooth piece whose gradient autodiff returns.
    """
    y, args, _ = window
    # The paper's forms of contact and depth: the defaults hold the object in the contact
    # term and its rotation in the depth term, so their total's gradient is a partial one.
    args = args.replace(config=args.config.replace(contact_moves_object=True, depth_rotation=True))
    yp = _perturbed(y, seed=3)
    fn = lambda v: stage3_objective(v, args)
    flat, unravel, v1 = smooth_direction(fn, yp, eps=1e-7, seed=0)
    _, _, v2 = smooth_direction(fn, yp, eps=1e-7, seed=1)
    f = jax.jit(lambda ab: fn(unravel(flat + ab[0] * v1 + ab[1] * v2)))
    check_grads(f, (jnp.zeros(2),), order=1, modes=["rev"], eps=1e-7, atol=1e-3, rtol=1e-3)


def test_jit_equals_eager(window):
    y, args, _ = window
    # eager runs op by op (slow): the SoG, 2D-joint and smoothness terms keep it short
    light = args.replace(
        config=ObjectiveConfig(
            num_neighbours=32, use_silhouette=False, use_depth=False, use_contact=False
        )
    )
    yp = _perturbed(y, seed=4)
    eager = stage3_objective_with_terms(yp, light)[1]
    jitted = jax.jit(stage3_objective_with_terms)(yp, light)[1]
    for name in TERM_NAMES:
        np.testing.assert_allclose(float(eager[name]), float(jitted[name]), rtol=1e-10)


@pytest.mark.slow
def test_jit_equals_eager_full_objective(window):
    y, args, _ = window
    yp = _perturbed(y, seed=4)
    np.testing.assert_allclose(
        float(stage3_objective(yp, args)), float(_value(yp, args)), rtol=1e-10
    )


@pytest.mark.slow
def test_vmap_over_windows_equals_loop(window):
    y, args, _ = window
    yp = _perturbed(y, seed=4)
    ys = jax.tree.map(lambda a, b: jnp.stack([a, b]), y, yp)
    datas = jax.tree.map(lambda a: jnp.stack([a, a]), args.data)
    batched = jax.jit(jax.vmap(lambda yy, dd: stage3_objective(yy, args.replace(data=dd))))(
        ys, datas
    )
    np.testing.assert_allclose(
        np.asarray(batched), [float(_value(y, args)), float(_value(yp, args))], rtol=1e-10
    )


def test_no_retrace_when_weights_or_data_values_change(window):
    y, args, _ = window
    traces = []

    @eqx.filter_jit
    def step(yy, aa):
        traces.append(1)  # runs only while tracing
        return stage3_objective(yy, aa)

    step(y, args)
    step(_perturbed(y), args.replace(weights=LossWeights(sog=0.1, depth=10.0, sigma_color=0.2)))
    moved = eqx.tree_at(lambda a: a.data.depth_median, args, args.data.depth_median + 0.01)
    moved = eqx.tree_at(lambda a: a.data.contact, moved, 1.0 - moved.data.contact)
    step(y, moved)
    assert len(traces) == 1
    # A static switch is a new program (smoothness alone: a small one to compile).
    smoothness_only = args.config.replace(use_sog=False, **ONLY_SOG | {"use_smoothness": True})
    step(y, args.replace(config=smoothness_only))
    assert len(traces) == 2


def test_frozen_frame_gets_zero_gradient_but_counts(window):
    y, args, _ = window
    frozen = eqx.tree_at(lambda a: a.data.frozen, args, args.data.frozen.at[0].set(True))
    yp = _perturbed(y, seed=5)
    g = _grad(yp, frozen)
    for leaf in (
        g.object_rotation,
        g.object_translation,
        g.hand_pose,
        g.hand_orient,
        g.hand_translation,
    ):
        assert np.all(np.asarray(leaf[0]) == 0) and np.any(np.asarray(leaf[1:]) != 0)
    assert float(g.object_scale) != 0.0
    np.testing.assert_allclose(float(_terms(yp, frozen)[0]), float(_terms(yp, args)[0]), rtol=1e-12)


def test_exported_parameters_reproduce_the_posed_hand(window):
    y, args, _ = window
    yp = _perturbed(y, seed=6)
    params = window_parameters(yp, args.data.object_rotation_ref, args.data.hand_orient_ref)
    verts, joints = hand_world(yp, args.data.hand_orient_ref, args.hand, args.hand_betas)
    out = hand_forward(
        args.hand,
        args.hand_betas,
        params["hand_pose"],
        params["hand_global_orient"],
        params["hand_transl"],
        params["hand_scale"],
    )
    np.testing.assert_allclose(np.asarray(out.vertices), np.asarray(verts), atol=1e-10)
    np.testing.assert_allclose(np.asarray(out.joints), np.asarray(joints), atol=1e-10)
    r = params["object_R"]
    np.testing.assert_allclose(
        np.einsum("tij,tkj->tik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )


def test_knn_modes_and_anisotropic_variant_agree_roughly(window):
    y, args, _ = window
    only_sog = dict(ONLY_SOG, num_neighbours=32)
    e_table = float(stage3_objective(y, args.replace(config=ObjectiveConfig(**only_sog))))
    e_exact = float(
        stage3_objective(y, args.replace(config=ObjectiveConfig(knn_mode="exact", **only_sog)))
    )
    e_aniso = float(
        stage3_objective(y, args.replace(config=ObjectiveConfig(anisotropic=True, **only_sog)))
    )
    assert e_table < 0 and e_exact < 0 and e_aniso < 0
    np.testing.assert_allclose(e_table, e_exact, rtol=0.02)
    np.testing.assert_allclose(e_aniso, e_table, rtol=0.1)
    normalised = args.replace(config=ObjectiveConfig(sog_normalisation="self", **only_sog))
    _, terms = _terms(y, normalised)
    e_norm = -float(terms["sog"]) / 0.05 / 3
    assert 0.3 < e_norm <= 1.0


def test_normalised_image_units_divide_by_the_width(window):
    y, args, _ = window
    yp = _perturbed(y)
    pixels_args = args.replace(config=args.config.replace(image_units="pixels"))
    _, pixels = objective_terms_only(yp, pixels_args)
    normalised = args.replace(config=args.config.replace(image_units="normalised"))
    _, norm = _terms(yp, normalised)
    width = args.data.object_sdt.shape[-1]
    np.testing.assert_allclose(
        float(norm["silhouette"]), float(pixels["silhouette"]) / width, rtol=1e-10
    )
    np.testing.assert_allclose(
        float(norm["joints2d"]), float(pixels["joints2d"]) / width**2, rtol=1e-10
    )
    for name in ("sog", "depth", "contact", "smoothness"):
        np.testing.assert_allclose(float(norm[name]), float(pixels[name]), rtol=1e-12)
    with pytest.raises(ValueError, match="image_units"):
        args.config.replace(image_units="inches")


@pytest.mark.slow  # two compiles; map vs vmap is also checked in test_frames.py
def test_frame_loops_agree(window):
    """Frames one after another (CPU default) or batched (accelerators): same value, same
    gradient."""
    y, args, _ = window
    yp = _perturbed(y, seed=6)
    out = {}
    for loop in ("map", "vmap"):
        variant = args.replace(config=args.config.replace(frame_loop=loop))
        out[loop] = _grad_and_value(yp, variant)
    np.testing.assert_allclose(float(out["map"][0]), float(out["vmap"][0]), rtol=1e-12)
    for a, b in zip(jax.tree.leaves(out["map"][1]), jax.tree.leaves(out["vmap"][1]), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)


def test_sog_normalisations_and_the_facing_gate(window):
    """ "count" is "self" times the number of valid image Gaussians; the facing gate removes
    the far side's Gaussians, which only ever add (wrong-texture) energy."""
    y, args, _ = window
    only_sog = ONLY_SOG
    energies = {}
    for norm in ("none", "self", "count"):
        for facing in (False, True):
            cfg = ObjectiveConfig(sog_normalisation=norm, sog_facing=facing, **only_sog)
            energies[norm, facing] = -float(_terms(y, args.replace(config=cfg))[1]["sog"])
    valid = np.asarray(args.data.image_sog.valid)
    sigma2 = np.asarray(args.data.image_sog.sigmas) ** 2
    for facing in (False, True):
        assert energies["self", facing] > 0
        # Per frame, count = self x M_t; summed over frames the two differ by the M_t mix.
        per_frame_m = valid.sum(axis=-1)
        lo, hi = per_frame_m.min(), per_frame_m.max()
        assert lo * energies["self", facing] <= energies["count", facing] * (1 + 1e-9)
        assert energies["count", facing] <= hi * energies["self", facing] * (1 + 1e-9)
        e_self_sum = (np.pi * np.where(valid, sigma2, 0.0)).sum(axis=-1)
        assert e_self_sum.min() * energies["self", facing] <= energies["none", facing] * (1 + 1e-9)
    for norm in ("none", "self", "count"):
        assert energies[norm, True] < energies[norm, False]


def test_frame_losses_sum_to_the_objective_without_smoothness(window):
    from grag_jax.objective import stage3_frame_losses

    y, args, _ = window
    yp = _perturbed(y, seed=3)
    per_frame = jax.jit(stage3_frame_losses)(yp, args)
    total, terms = _terms(yp, args)
    assert per_frame.shape == (y.object_translation.shape[0],)
    np.testing.assert_allclose(
        float(jnp.sum(per_frame)), float(total - terms["smoothness"]), rtol=1e-10
    )


def test_neighbour_table_margin_leaves_the_sog_energy_and_gradient_unchanged(window):
    """The table computed near the image SoG only (``neighbour_margin``) gives the same SoG
    value and gradient as the whole-image table, at the truth and a few pixels off it."""
    from grag_jax.objective import preprocess_window

    y_true, args, frames = window
    refs = (np.asarray(args.data.object_rotation_ref), np.asarray(args.data.hand_orient_ref))
    # Fewer neighbours than the window's image Gaussians, so that lists can differ.
    kw = dict(max_image_gaussians=256, num_neighbours=8, dtype=np.float64)
    whole = preprocess_window(frames, *refs, neighbour_margin=0.0, **kw)
    near = preprocess_window(frames, *refs, neighbour_margin=2.0, **kw)
    table_whole, table_near = np.asarray(whole.neighbour_table), np.asarray(near.neighbour_table)
    # The far blocks' lists differ (the margin is in effect) ...
    assert np.any(np.sort(table_whole, -1) != np.sort(table_near, -1))
    only_sog = ObjectiveConfig(num_neighbours=8, **ONLY_SOG)
    for y in (y_true, _perturbed(y_true, scale=2.0)):
        values = []
        for data in (whole, near):
            a = dataclasses.replace(args, data=data, config=only_sog)
            values.append(_grad_and_value(y, a))
        (v0, g0), (v1, g1) = values
        # ... and the energy and its gradient do not see it.
        assert abs(float(v0)) > 0
        np.testing.assert_allclose(float(v1), float(v0), rtol=1e-9)
        flat = lambda g: jax.flatten_util.ravel_pytree(g)[0]
        np.testing.assert_allclose(
            flat(g1), flat(g0), rtol=1e-7, atol=1e-9 * np.abs(flat(g0)).max()
        )


def test_hand_pose_smoothness_enters_the_objective_with_its_weights(window):
    from grag_jax.objective import stage3_frame_smoothness
    from grag_jax.objective._smoothness import hand_pose_smoothness
    from grag_jax.objective._variables import hand_rotations

    # Three frames hold one second difference of the articulation and one change of the
    # angular velocity, each a term that three frames take part in.
    y, args, _ = window
    yp = _perturbed(y, seed=5)
    paper = args.replace(
        weights=eqx_replace(
            args.weights, hand_articulation_smoothness=0.0, hand_orientation_smoothness=0.0
        )
    )
    _, with_pose = _terms(yp, args)
    _, without = _terms(yp, paper)
    w = args.weights
    expected = w.smoothness * hand_pose_smoothness(
        yp.hand_pose,
        hand_rotations(yp.main_hand, args.data.hand_orient_ref),
        args.data.valid,
        w.hand_articulation_smoothness,
        w.hand_orientation_smoothness,
    )
    assert float(expected) > 0
    np.testing.assert_allclose(
        float(with_pose["smoothness"] - without["smoothness"]), float(expected), rtol=1e-9
    )
    # The articulation's derivative carries it; with the paper's smoothness none comes from it.
    grad = jax.jit(jax.grad(lambda v, a: objective_terms_only(v, a)[0]))
    g_pose = grad(yp, args).hand_pose - grad(yp, paper).hand_pose
    assert float(jnp.max(jnp.abs(g_pose))) > 0
    per = jax.jit(stage3_frame_smoothness)(yp, args)
    per_paper = jax.jit(stage3_frame_smoothness)(yp, paper)
    np.testing.assert_allclose(float(jnp.sum(per - per_paper)), 3.0 * float(expected), rtol=1e-9)
