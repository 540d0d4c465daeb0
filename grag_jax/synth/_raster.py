"""A vectorised numpy z-buffer rasteriser for textured triangle meshes.

Every mesh of a scene goes into one z-buffer, so mutual occlusion between hand and object is exact
at pixel resolution. Per triangle the renderer enumerates the integer pixel centres inside its
screen bounding box (all triangles at once, with ``np.repeat``), tests them with edge functions,
interpolates 1/z linearly in screen space (perspective-correct barycentrics), and keeps the
nearest sample per pixel with a stable sort. Pixel centres sit at integer coordinates (u = column,
v = row), the OpenCV pinhole convention used across grag_jax. Shading is Lambertian with an
ambient term and two-sided normals; colour comes from a UV texture (bilinear) or a flat colour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import vertex_normals

__all__ = ["RenderMesh", "Backdrop", "RenderResult", "render_scene"]

# Candidates processed per chunk: bounds the memory of the pixel enumeration (~100 bytes each).
_CHUNK_CANDIDATES = 2_000_000


@dataclass(frozen=True)
class RenderMesh:
    """One mesh of a scene, in world coordinates.

    Attributes:
        vertices: [V, 3] world positions (metres).
        faces: [F, 3] int vertex indices.
        label: id written into the label map for this mesh's pixels (0 is the background).
        uv: [V, 2] texture coordinates in [0, 1] (OBJ convention: v = 0 at the image bottom).
        texture: [H, W, 3] uint8 texture image, used with ``uv``.
        color: flat RGB in [0, 1], used where there is no texture.
        normals: optional [V, 3] vertex normals; computed from the faces when absent.
    """

    vertices: np.ndarray
    faces: np.ndarray
    label: int
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    normals: np.ndarray | None = None


@dataclass(frozen=True)
class Backdrop:
    """An infinite textured plane behind the scene (label 0), evaluated analytically per pixel.

    The plane passes through ``point`` with normal ``normal`` (world); its colour is a smooth
    procedural pattern of the in-plane coordinates (so a moving camera sees it move).
    """

    point: np.ndarray
    normal: np.ndarray
    base_color: tuple[float, float, float] = (0.55, 0.5, 0.45)
    pattern_scale: float = 0.08


@dataclass
class RenderResult:
    """Rendered images. ``depth`` is camera z in metres (0 where nothing was hit)."""

    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    face: np.ndarray
    bary: np.ndarray = field(repr=False)

    def mask(self, label: int) -> np.ndarray:
        return self.label == label


def _sample_texture(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup of [H, W, 3] uint8 ``tex`` at [N, 2] uv (wrapping u, clamping v)."""
    h, w = tex.shape[:2]
    x = (uv[:, 0] % 1.0) * (w - 1)
    y = (1.0 - np.clip(uv[:, 1], 0.0, 1.0)) * (h - 1)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    t = tex.astype(np.float32) / 255.0
    top = t[y0, x0] * (1 - fx) + t[y0, x1] * fx
    bot = t[y1, x0] * (1 - fx) + t[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def _rasterise(
    uvz: np.ndarray, faces: np.ndarray, width: int, height: int, near: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest triangle per pixel. Returns (pixel index, depth, face index, bary [N, 3])."""
    tri = uvz[faces]  # [F, 3, 3] (u, v, z)
    z = tri[:, :, 2]
    ok = np.all(z > near, axis=1)
    u, v = tri[:, :, 0], tri[:, :, 1]
    umin = np.ceil(u.min(1)).astype(np.int64).clip(0, width)
    umax = np.floor(u.max(1)).astype(np.int64).clip(-1, width - 1)
    vmin = np.ceil(v.min(1)).astype(np.int64).clip(0, height)
    vmax = np.floor(v.max(1)).astype(np.int64).clip(-1, height - 1)
    area = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    bw = umax - umin + 1
    bh = vmax - vmin + 1
    ok &= (bw > 0) & (bh > 0) & (np.abs(area) > 1e-12)
    fid = np.nonzero(ok)[0]
    counts = (bw * bh)[fid]

    best_depth = np.full(width * height, np.inf)
    best_face = np.full(width * height, -1, dtype=np.int64)
    best_bary = np.zeros((width * height, 3))
    if len(fid) == 0:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))

    # Split the faces into chunks of bounded candidate count.
    cum = np.cumsum(counts)
    bounds = [0]
    while bounds[-1] < len(fid):
        base = cum[bounds[-1] - 1] if bounds[-1] > 0 else 0
        nxt = int(np.searchsorted(cum, base + _CHUNK_CANDIDATES, side="right"))
        bounds.append(max(nxt, bounds[-1] + 1))
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        f = fid[a:b]
        c = counts[a:b]
        rep = np.repeat(np.arange(len(f)), c)
        start = np.cumsum(c) - c
        local = np.arange(int(c.sum())) - np.repeat(start, c)
        fw = bw[f][rep]
        px = umin[f][rep] + local % fw
        py = vmin[f][rep] + local // fw
        ff = f[rep]
        tu, tv, tz = u[ff], v[ff], z[ff]
        # Edge functions (barycentric numerators) for each candidate pixel centre.
        w0 = (tu[:, 1] - px) * (tv[:, 2] - py) - (tu[:, 2] - px) * (tv[:, 1] - py)
        w1 = (tu[:, 2] - px) * (tv[:, 0] - py) - (tu[:, 0] - px) * (tv[:, 2] - py)
        w2 = (tu[:, 0] - px) * (tv[:, 1] - py) - (tu[:, 1] - px) * (tv[:, 0] - py)
        ar = area[ff]
        b0, b1, b2 = w0 / ar, w1 / ar, w2 / ar
        inside = (b0 >= 0) & (b1 >= 0) & (b2 >= 0)
        if not inside.any():
            continue
        b0, b1, b2 = b0[inside], b1[inside], b2[inside]
        tz = tz[inside]
        inv_z = b0 / tz[:, 0] + b1 / tz[:, 1] + b2 / tz[:, 2]
        depth = 1.0 / inv_z
        pb = np.stack([b0 / tz[:, 0], b1 / tz[:, 1], b2 / tz[:, 2]], axis=1) * depth[:, None]
        pix = py[inside] * width + px[inside]
        order = np.argsort(depth, kind="stable")
        upix, first = np.unique(pix[order], return_index=True)
        sel = order[first]
        better = depth[sel] < best_depth[upix]
        upix, sel = upix[better], sel[better]
        best_depth[upix] = depth[sel]
        best_face[upix] = ff[inside][sel]
        best_bary[upix] = pb[sel]
    hit = np.nonzero(best_face >= 0)[0]
    return hit, best_depth[hit], best_face[hit], best_bary[hit]


def _backdrop(
    backdrop: Backdrop, K: np.ndarray, R_wc: np.ndarray, t_wc: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Depth [H*W] and shaded colour [H*W, 3] of the backdrop plane."""
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays_c = np.stack(
        [(uu.ravel() - K[0, 2]) / K[0, 0], (vv.ravel() - K[1, 2]) / K[1, 1], np.ones(uu.size)],
        axis=1,
    )
    n_c = R_wc @ np.asarray(backdrop.normal, dtype=np.float64)
    p_c = R_wc @ np.asarray(backdrop.point, dtype=np.float64) + t_wc
    denom = rays_c @ n_c
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(np.abs(denom) > 1e-9, (p_c @ n_c) / denom, np.inf)
    depth = np.where(depth > 0, depth, np.inf)
    pts_c = rays_c * np.where(np.isfinite(depth), depth, 0.0)[:, None]
    pts_w = (pts_c - t_wc) @ R_wc  # X_w = R_wc^T (X_c - t)
    n = np.asarray(backdrop.normal, dtype=np.float64)
    a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    s = (pts_w @ a) / backdrop.pattern_scale
    r = (pts_w @ b) / backdrop.pattern_scale
    pattern = 0.08 * np.sin(s) * np.cos(0.7 * r) + 0.05 * np.sin(0.37 * s + 1.3 * r)
    base = np.asarray(backdrop.base_color)
    col = np.clip(base[None] * (1.0 + pattern[:, None]) + 0.03 * np.sin(2.1 * r)[:, None], 0, 1)
    return depth, col


def render_scene(
    meshes: list[RenderMesh],
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    width: int,
    height: int,
    *,
    backdrop: Backdrop | None = None,
    light_dir: tuple[float, float, float] = (-0.3, -0.5, 1.0),
    ambient: float = 0.35,
    near: float = 1e-3,
) -> RenderResult:
    """Render meshes (and an optional backdrop) into one z-buffer.

    Args:
        meshes: the scene's meshes in world coordinates.
        K, R_wc, t_wc: pinhole intrinsics and world-to-camera pose (X_c = R_wc X_w + t_wc).
        width, height: image size in pixels.
        backdrop: optional plane behind everything (label 0, finite depth).
        light_dir: direction the light travels in camera coordinates (from the light into the
            scene); the default lights from the upper left of the camera.
        ambient: ambient fraction of the Lambertian shading.
        near: triangles with a vertex closer than this (metres) are skipped.
    Returns:
        RenderResult with rgb [H, W, 3] uint8, depth [H, W] float32 (0 = empty), label [H, W]
        int16 (mesh labels, 0 elsewhere), face [H, W] int64 index into the concatenated faces of
        ``meshes`` (-1 elsewhere), bary [H, W, 3] perspective-correct barycentrics.
    """
    K = np.asarray(K, dtype=np.float64)
    R_wc = np.asarray(R_wc, dtype=np.float64)
    t_wc = np.asarray(t_wc, dtype=np.float64)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    verts_w = (
        np.concatenate([np.asarray(m.vertices, np.float64) for m in meshes])
        if meshes
        else (np.zeros((0, 3)))
    )
    faces = (
        np.concatenate(
            [np.asarray(m.faces, np.int64) + o for m, o in zip(meshes, offsets[:-1], strict=True)]
        )
        if meshes
        else np.zeros((0, 3), np.int64)
    )
    face_mesh = (
        np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
        if meshes
        else np.zeros(0, np.int64)
    )

    xc = verts_w @ R_wc.T + t_wc
    zc = xc[:, 2]
    safe = np.where(zc > near, zc, 1.0)
    u = K[0, 0] * xc[:, 0] / safe + K[0, 2]
    v = K[1, 1] * xc[:, 1] / safe + K[1, 2]
    uvz = np.stack([u, v, zc], 1)
    pix, depth, face, bary = _rasterise(uvz, faces, width, height, near)

    npx = width * height
    rgb = np.zeros((npx, 3))
    depth_img = np.zeros(npx)
    label = np.zeros(npx, dtype=np.int16)
    face_img = np.full(npx, -1, dtype=np.int64)
    bary_img = np.zeros((npx, 3))

    if backdrop is not None:
        bd_depth, bd_col = _backdrop(backdrop, K, R_wc, t_wc, width, height)
        vis = np.isfinite(bd_depth)
        depth_img[vis] = bd_depth[vis]
        rgb[vis] = bd_col[vis]
        # Meshes behind the backdrop are hidden by it.
        keep = ~(vis[pix] & (bd_depth[pix] < depth))
        pix, depth, face, bary = pix[keep], depth[keep], face[keep], bary[keep]

    light = -np.asarray(light_dir, dtype=np.float64)
    light /= np.linalg.norm(light)
    for i, m in enumerate(meshes):
        sel = face_mesh[face] == i
        if not sel.any():
            continue
        p, f, b = pix[sel], face[sel] - 0, bary[sel]
        local_faces = faces[f] - offsets[i]
        normals = m.normals if m.normals is not None else vertex_normals(m.vertices, m.faces)
        n_c = np.einsum("nk,nkj->nj", b, np.asarray(normals)[local_faces]) @ R_wc.T
        n_c /= np.maximum(np.linalg.norm(n_c, axis=1, keepdims=True), 1e-12)
        # Two-sided lighting: orient each normal towards the camera.
        pts_c = np.einsum("nk,nkj->nj", b, xc[faces[f]])
        n_c = np.where((np.sum(n_c * pts_c, axis=1) > 0)[:, None], -n_c, n_c)
        shade = ambient + (1.0 - ambient) * np.clip(n_c @ light, 0.0, 1.0)
        if m.uv is not None and m.texture is not None:
            uv = np.einsum("nk,nkj->nj", b, np.asarray(m.uv, np.float64)[local_faces])
            col = _sample_texture(np.asarray(m.texture), uv)
        else:
            col = np.broadcast_to(np.asarray(m.color, dtype=np.float64), (len(p), 3))
        rgb[p] = np.clip(col * shade[:, None], 0.0, 1.0)
        label[p] = m.label
    depth_img[pix] = depth
    face_img[pix] = face
    bary_img[pix] = bary

    return RenderResult(
        rgb=(rgb.reshape(height, width, 3) * 255.0 + 0.5).astype(np.uint8),
        depth=depth_img.reshape(height, width).astype(np.float32),
        label=label.reshape(height, width),
        face=face_img.reshape(height, width),
        bary=bary_img.reshape(height, width, 3),
    )
