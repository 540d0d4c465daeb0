"""Silhouette (contour-generator) vertices seen from a camera."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from grag_jax.geometry import vertex_normals
from grag_jax.hand import default_hand, silhouette_weights
from grag_jax.hand._preview import look_at


def test_contour_vertices_are_perpendicular_to_the_view_and_view_sign_symmetric():
    hand = default_hand()
    v = np.asarray(hand.v_template)
    centre = v.mean(0)
    sets = []
    oblique = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
    for direction in (oblique, -oblique):
        eye = centre + 1e3 * direction  # far away: nearly orthographic
        r_wc, t_wc = look_at(eye, centre, np.array([1.0, 0.0, 0.0]))
        w = np.asarray(silhouette_weights(jnp.asarray(v), hand, jnp.asarray(r_wc), t_wc))
        assert set(np.unique(w)) <= {0.0, 1.0}
        sets.append(w > 0)
        n = vertex_normals(v, hand.faces)
        cos = np.abs(n @ direction)
        assert 20 < (w > 0).sum() < 0.5 * len(v)
        assert cos[w > 0].mean() < 0.5 * cos.mean()
    jaccard = (sets[0] & sets[1]).sum() / (sets[0] | sets[1]).sum()
    assert jaccard > 0.9


def test_batched_over_frames_and_jittable():
    hand = default_hand()
    v = jnp.stack([hand.v_template, hand.v_template + 0.01])
    r = jnp.stack([jnp.eye(3), jnp.eye(3)])
    t = jnp.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5]])
    w = jax.jit(lambda v, r, t: silhouette_weights(v, hand, r, t))(v, r, t)
    assert w.shape == (2, hand.num_vertices)
    np.testing.assert_array_equal(w[0], silhouette_weights(v[0], hand, r[0], t[0]))
