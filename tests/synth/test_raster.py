"""The z-buffer renderer against analytic geometry."""

from __future__ import annotations

import numpy as np

from grag_jax.synth import RenderMesh, make_printed_box, render_scene


def _camera(w=160, h=120, f=150.0):
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]), w, h


def test_triangle_mask_matches_edge_test_and_depth_is_the_plane():
    K, w, h = _camera()
    tri = np.array([[-0.05, -0.04, 0.5], [0.06, -0.03, 0.6], [0.0, 0.05, 0.55]])
    r = render_scene([RenderMesh(tri, np.array([[0, 1, 2]]), 1)], K, np.eye(3), np.zeros(3), w, h)
    uv = tri[:, :2] / tri[:, 2:] * K[0, 0] + K[:2, 2]
    vv, uu = np.mgrid[0:h, 0:w]
    p = np.stack([uu, vv], -1).astype(float)

    def edge(a, b):
        return (b[0] - a[0]) * (p[..., 1] - a[1]) - (b[1] - a[1]) * (p[..., 0] - a[0])

    e = np.stack([edge(uv[0], uv[1]), edge(uv[1], uv[2]), edge(uv[2], uv[0])])
    inside = np.all(e >= 0, 0) | np.all(e <= 0, 0)
    assert r.mask(1).sum() > 200
    assert np.array_equal(r.mask(1), inside)
    # Back-projected pixels lie on the triangle's plane.
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    z = r.depth[inside]
    rays = np.stack(
        [(uu[inside] - K[0, 2]) / K[0, 0], (vv[inside] - K[1, 2]) / K[1, 1], np.ones(inside.sum())],
        1,
    )
    pts = rays * z[:, None]
    np.testing.assert_allclose((pts - tri[0]) @ n / np.linalg.norm(n), 0.0, atol=1e-6)


def test_nearer_mesh_occludes_farther_one():
    K, w, h = _camera()
    quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    far = RenderMesh(quad * 0.8 + [0, 0, 0.8], faces, 1)
    near = RenderMesh(quad * 0.05 + [0, 0, 0.4], faces, 2)
    r = render_scene([far, near], K, np.eye(3), np.zeros(3), w, h)
    c = (h // 2, w // 2)
    assert r.label[c] == 2 and abs(r.depth[c] - 0.4) < 1e-6
    assert r.label[5, 5] == 1 and abs(r.depth[5, 5] - 0.8) < 1e-6
    # The same with the meshes given in the opposite order.
    r2 = render_scene([near, far], K, np.eye(3), np.zeros(3), w, h)
    assert np.array_equal(r.label, r2.label)


def test_box_depth_backprojects_onto_its_surface_and_texture_is_used():
    K, w, h = _camera()
    box = make_printed_box()
    R = np.array([[0.8, -0.6, 0], [0.6, 0.8, 0], [0, 0, 1.0]]) @ np.array(
        [[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]
    )
    t = np.array([0.0, 0.0, 0.45])
    verts = box.vertices @ R.T + t
    r = render_scene(
        [RenderMesh(verts, box.faces, 1, uv=box.uv, texture=box.texture)],
        K,
        np.eye(3),
        np.zeros(3),
        w,
        h,
    )
    m = r.mask(1)
    vv, uu = np.nonzero(m)
    z = r.depth[m].astype(np.float64)
    pts = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], 1)
    local = (pts - t) @ R
    half = np.array([0.045, 0.03, 0.08])
    # On the surface of the box: inside it, and on one face (max normalised coord = 1).
    q = np.abs(local) / half
    assert np.all(q <= 1 + 1e-4)
    np.testing.assert_allclose(q.max(1), 1.0, atol=1e-4 / 0.03)
    # Textured: many distinct colours on the object.
    assert len(np.unique(r.rgb[m].reshape(-1, 3) // 16, axis=0)) > 10
