"""Object SoG: farthest-point sampling, conversion from Gaussian assets and from meshes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from grag_jax.formats import GaussianCloud, read_gaussian_ply, write_gaussian_ply
from grag_jax.sog import (
    ObjectSoG,
    farthest_point_sampling,
    gaussian_cloud_from_mesh,
    gaussian_cloud_from_object_sog,
    object_sog_from_gaussians,
    object_sog_from_mesh,
)


def test_fps_on_a_line():
    pts = np.stack([np.arange(11.0), np.zeros(11), np.zeros(11)], axis=1)
    # 0 and 10 tie as farthest from the centroid 5: the lower index goes first.
    assert farthest_point_sampling(pts, 3).tolist() == [0, 10, 5]


def test_fps_picks_cube_corners():
    rng = np.random.default_rng(0)
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=3)))
    # Inner points within 0.5 of the centre are < sqrt(3) - 0.5 < 2 (the cube's edge) from
    # every corner, so each corner beats them as long as one is unpicked.
    inner = rng.normal(size=(500, 3))
    inner *= rng.uniform(0, 0.5, (500, 1)) / np.linalg.norm(inner, axis=1, keepdims=True)
    pts = np.concatenate([inner[:200], corners, inner[200:]])
    idx = farthest_point_sampling(pts, 8)
    assert sorted(idx.tolist()) == list(range(200, 208))
    far = np.argmax(((pts - pts.mean(0)) ** 2).sum(1))
    assert idx[0] == far


def test_fps_all_when_fewer_and_deterministic():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(30, 3))
    idx = farthest_point_sampling(pts, 100)
    assert sorted(idx.tolist()) == list(range(30))
    np.testing.assert_array_equal(farthest_point_sampling(pts, 10), idx[:10])


def test_fps_separation_property():
    # FPS invariant: every pick is at least as far from the earlier picks as any later
    # point ever is from the picked set; so pairwise separation >= final covering radius.
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(2000, 3))
    idx = farthest_point_sampling(pts, 50)
    sel = pts[idx]
    cover = np.sqrt(((pts[:, None] - sel[None]) ** 2).sum(-1)).min(1).max()
    pair = np.sqrt(((sel[:, None] - sel[None]) ** 2).sum(-1))
    pair[np.diag_indices(50)] = np.inf
    assert pair.min() >= cover - 1e-12
    # and the picks are far better spread than a random subset
    rand = pts[rng.choice(2000, 50, replace=False)]
    cover_rand = np.sqrt(((pts[:, None] - rand[None]) ** 2).sum(-1)).min(1).max()
    assert cover < 0.8 * cover_rand


def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    rot = np.zeros((n, 4), np.float32)
    rot[:, 0] = 1
    return GaussianCloud(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        colors=rng.uniform(size=(n, 3)).astype(np.float32),
        opacities=rng.uniform(size=n).astype(np.float32),
        scales=rng.uniform(0.01, 0.05, (n, 3)).astype(np.float32),
        rotations=rot,
    )


def test_object_sog_from_gaussians():
    cloud = _cloud()
    sog = object_sog_from_gaussians(cloud, num_gaussians=50, gamma=2.0)
    assert isinstance(sog, ObjectSoG) and sog.num_gaussians == 50
    idx = farthest_point_sampling(cloud.means, 50)
    np.testing.assert_array_equal(sog.means, cloud.means[idx])
    np.testing.assert_array_equal(sog.colors, cloud.colors[idx])
    np.testing.assert_allclose(sog.radii, 2.0 * cloud.scales[idx].mean(1), rtol=1e-6)
    assert object_sog_from_gaussians(cloud, num_gaussians=5000).num_gaussians == 300


def test_opacity_threshold():
    cloud = _cloud()
    sog = object_sog_from_gaussians(cloud, num_gaussians=1000, opacity_threshold=0.5)
    keep = cloud.opacities >= 0.5
    assert sog.num_gaussians == keep.sum()
    assert {tuple(m) for m in sog.means.tolist()} == {tuple(m) for m in cloud.means[keep].tolist()}
    with pytest.raises(ValueError, match="removes all 300"):
        object_sog_from_gaussians(cloud, opacity_threshold=2.0)


def test_object_sog_ply_round_trip(tmp_path):
    sog = object_sog_from_gaussians(_cloud(), num_gaussians=100)
    path = write_gaussian_ply(tmp_path / "o.ply", gaussian_cloud_from_object_sog(sog))
    back = object_sog_from_gaussians(read_gaussian_ply(path), num_gaussians=100)
    order = farthest_point_sampling(sog.means, 100)  # FPS of an FPS set reorders it
    np.testing.assert_array_equal(back.means, np.asarray(sog.means)[order])
    np.testing.assert_allclose(back.radii, np.asarray(sog.radii)[order], rtol=1e-6)
    np.testing.assert_allclose(back.colors, np.asarray(sog.colors)[order], atol=3e-7)


def _two_colour_box():
    # One midpoint subdivision puts an edge along x = 0, so no triangle straddles the halves.
    mesh = trimesh.creation.box(extents=(0.2, 0.1, 0.05)).subdivide()
    colours = np.where(mesh.triangles_center[:, :1] > 0, [[255, 0, 0, 255]], [[0, 0, 255, 255]])
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=colours.astype(np.uint8))
    return mesh


def test_cloud_from_mesh_face_colours():
    mesh = _two_colour_box()
    cloud = gaussian_cloud_from_mesh(mesh, num_gaussians=400, seed=3)
    assert cloud.num_gaussians == 400
    # Centres lie on the box surface: one coordinate at its half extent.
    on_face = np.abs(np.abs(cloud.means) / np.array([0.1, 0.05, 0.025]) - 1.0).min(axis=1)
    assert on_face.max() < 1e-6
    right = cloud.means[:, 0] > 1e-6
    left = cloud.means[:, 0] < -1e-6
    np.testing.assert_array_equal(cloud.colors[right], np.tile([1.0, 0.0, 0.0], (right.sum(), 1)))
    np.testing.assert_array_equal(cloud.colors[left], np.tile([0.0, 0.0, 1.0], (left.sum(), 1)))
    # Evenly spaced: the isotropic scale is ~ half the spacing sqrt(area / n).
    spacing = np.sqrt(mesh.area / 400)
    assert 0.25 * spacing < np.median(cloud.scales) < 1.0 * spacing
    np.testing.assert_array_equal(cloud.scales[:, 0], cloud.scales[:, 2])
    again = gaussian_cloud_from_mesh(mesh, num_gaussians=400, seed=3)
    np.testing.assert_array_equal(cloud.means, again.means)


def test_cloud_from_textured_mesh():
    from PIL import Image

    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = verts[:, :2].copy()
    tex = np.zeros((8, 8, 3), np.uint8)
    tex[:, :4] = [0, 255, 0]  # u < 0.5 green
    tex[:, 4:] = [255, 255, 0]  # u >= 0.5 yellow
    mesh = trimesh.Trimesh(verts, faces, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(tex))
    cloud = gaussian_cloud_from_mesh(mesh, num_gaussians=200)
    x = cloud.means[:, 0]
    np.testing.assert_array_equal(cloud.colors[x < 0.49], np.tile([0, 1, 0], ((x < 0.49).sum(), 1)))
    np.testing.assert_array_equal(cloud.colors[x > 0.51], np.tile([1, 1, 0], ((x > 0.51).sum(), 1)))


def test_object_sog_from_mesh_matches_ply_path(tmp_path):
    mesh = _two_colour_box()
    sog = object_sog_from_mesh(mesh, num_gaussians=300, seed=1)
    cloud = gaussian_cloud_from_mesh(mesh, num_gaussians=300, seed=1)
    via_file = object_sog_from_gaussians(
        read_gaussian_ply(write_gaussian_ply(tmp_path / "box.ply", cloud)), num_gaussians=300
    )
    np.testing.assert_array_equal(sog.means, via_file.means)
    np.testing.assert_allclose(sog.radii, via_file.radii, rtol=1e-6)
    np.testing.assert_allclose(
        sog.radii, 1.75 * cloud.scales[:, 0][farthest_point_sampling(cloud.means, 300)], rtol=1e-6
    )


@pytest.mark.assets
def test_real_donut(shared_assets):
    cloud = read_gaussian_ply(shared_assets / "splats" / "donut_3dgs.ply")
    sog = object_sog_from_gaussians(cloud)
    assert sog.num_gaussians == 2000
    assert np.all(np.isfinite(sog.radii)) and np.all(sog.radii > 0)
    assert np.all(sog.colors >= 0) and np.all(sog.colors <= 1)
    lo, hi = cloud.means.min(0), cloud.means.max(0)
    assert np.all(sog.means >= lo) and np.all(sog.means <= hi)
    # FPS keeps the extremes of the asset: the SoG's bounding box is the cloud's, within 1 cm.
    np.testing.assert_allclose(sog.means.min(0), lo, atol=0.01)
    np.testing.assert_allclose(sog.means.max(0), hi, atol=0.01)
    # Median radius: millimetres, as for a 0.2 m object made of 2000 primitives.
    assert 1e-3 < np.median(sog.radii) < 2e-2


@pytest.mark.assets
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # OBJ load
def test_real_ycb_mug(shared_assets, tmp_path):
    mesh = trimesh.load(shared_assets / "ycb" / "025_mug" / "textured.obj", force="mesh")
    cloud = gaussian_cloud_from_mesh(mesh, num_gaussians=2000)
    from scipy.spatial import cKDTree

    dense, _ = trimesh.sample.sample_surface(mesh, 200_000, seed=5)
    dist, _ = cKDTree(dense).query(cloud.means)
    assert dist.max() < 3e-3  # on the surface, up to the dense sampling's own spacing
    mean = cloud.colors.mean(0)
    assert mean[0] > 2 * mean[1] and mean[0] > 2 * mean[2]  # the YCB mug is red
    path = write_gaussian_ply(tmp_path / "m.ply", cloud)
    sog = object_sog_from_gaussians(read_gaussian_ply(path))
    assert sog.num_gaussians == 2000 and 5e-4 < np.median(sog.radii) < 1e-2
