"""Textured objects for synthetic sequences: procedural ones and YCB scans.

The procedural set (``printed_box``, ``bottle``, ``mug``) is built from code alone, so ``make demo``
needs no data; each has a UV texture with strong, asymmetric colour structure so that a colour
matching objective (SoG) has something to lock onto and no two sides look alike. YCB scans
(textured.obj + texture_map.jpg) are loaded with trimesh when ``../shared/assets/ycb`` is present;
their 4096^2 textures are downsampled (default 1024^2) to keep rendering cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "TexturedMesh",
    "PROCEDURAL_OBJECTS",
    "make_printed_box",
    "make_bottle",
    "make_mug",
    "load_textured_mesh",
    "load_object",
    "ycb_root",
    "ycb_object_ids",
]


@dataclass(frozen=True)
class TexturedMesh:
    """A triangle mesh in its object-local frame (metres) with per-vertex UVs and a texture.

    ``uv`` follows the OBJ convention (v = 0 at the bottom row of ``texture``).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    texture: np.ndarray

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` with a texture visual (vertex order kept)."""
        import trimesh
        from PIL import Image

        visual = trimesh.visual.TextureVisuals(uv=self.uv, image=Image.fromarray(self.texture))
        return trimesh.Trimesh(self.vertices, self.faces, visual=visual, process=False)

    def vertex_colors(self) -> np.ndarray:
        """Texture colour at each vertex, [V, 3] in [0, 1]."""
        h, w = self.texture.shape[:2]
        x = np.clip(((self.uv[:, 0] % 1.0) * (w - 1)).round().astype(int), 0, w - 1)
        y = np.clip(((1.0 - self.uv[:, 1]) * (h - 1)).round().astype(int), 0, h - 1)
        return self.texture[y, x].astype(np.float64) / 255.0

    def write_obj(self, path: str | Path) -> Path:
        """Write ``path`` (.obj) with a .mtl and a .png texture beside it; returns the obj path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tex_name = path.with_suffix(".png").name
        mtl_name = path.with_suffix(".mtl").name
        cv2.imwrite(str(path.with_suffix(".png")), self.texture[:, :, ::-1])
        path.with_suffix(".mtl").write_text(
            f"newmtl material_0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {tex_name}\n"
        )
        lines = [f"mtllib {mtl_name}", "usemtl material_0"]
        lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in self.vertices]
        lines += [f"vt {u:.7f} {v:.7f}" for u, v in self.uv]
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in self.faces + 1]
        path.write_text("\n".join(lines) + "\n")
        return path


# --------------------------------------------------------------------------- textures


def _noise_texture(rng: np.random.Generator, size: int, base, amp: float = 12.0) -> np.ndarray:
    """A base colour with low-frequency noise (paper/plastic look), uint8 [size, size, 3]."""
    low = rng.normal(size=(8, 8, 3)).astype(np.float32)
    low = cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC)
    img = np.asarray(base, np.float32)[None, None] + amp * low
    return np.clip(img, 0, 255).astype(np.uint8)


def _draw_panel(img: np.ndarray, rng: np.random.Generator, palette, text: str) -> None:
    """Draw a 'printed' design (bands, discs, text) into ``img`` in place."""
    h, w = img.shape[:2]
    c = [tuple(int(x) for x in p) for p in palette]
    cv2.rectangle(img, (0, int(0.72 * h)), (w, h), c[1], -1)
    cv2.rectangle(img, (0, int(0.05 * h)), (w, int(0.14 * h)), c[2], -1)
    cv2.circle(img, (int(0.3 * w), int(0.42 * h)), int(0.18 * min(h, w)), c[3], -1)
    cv2.circle(img, (int(0.3 * w), int(0.42 * h)), int(0.09 * min(h, w)), c[0], -1)
    for k in range(4):
        y = int((0.25 + 0.09 * k) * h)
        x0 = int(0.55 * w)
        cv2.rectangle(img, (x0, y), (x0 + int(rng.uniform(0.2, 0.4) * w), y + h // 30), c[2], -1)
    scale = max(w, h) / 260.0
    cv2.putText(
        img,
        text,
        (int(0.06 * w), int(0.88 * h)),
        cv2.FONT_HERSHEY_DUPLEX,
        scale,
        c[0],
        max(1, int(2 * scale)),
        cv2.LINE_AA,
    )


# --------------------------------------------------------------------------- geometry helpers


def _grid_face(origin, du, dv, n: int, uv0, uv_size) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A subdivided planar quad origin + a du + b dv, (a, b) in [0, 1]^2, with UVs in a cell."""
    a, b = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="xy")
    a, b = a.ravel(), b.ravel()
    verts = (
        np.asarray(origin)[None]
        + a[:, None] * np.asarray(du)[None]
        + b[:, None] * np.asarray(dv)[None]
    )
    uv = np.stack([uv0[0] + a * uv_size[0], uv0[1] + b * uv_size[1]], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q00, q01, q10, q11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate(
        [np.stack([q00, q01, q11], -1).reshape(-1, 3), np.stack([q00, q11, q10], -1).reshape(-1, 3)]
    )
    return verts, faces, uv


def _lathe(
    radius: np.ndarray, height: np.ndarray, v_coord: np.ndarray, n_theta: int, u_range=(0.0, 1.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface of revolution about z of a profile (radius[k], height[k]); seam duplicated for UVs.

    The profile runs so that faces are counter-clockwise seen from outside when it goes upwards on
    the outer wall.
    """
    theta = np.linspace(0.0, 2 * np.pi, n_theta + 1)
    rr = np.asarray(radius, np.float64)[:, None] * np.ones_like(theta)[None]
    zz = np.asarray(height, np.float64)[:, None] * np.ones_like(theta)[None]
    verts = np.stack([rr * np.cos(theta)[None], rr * np.sin(theta)[None], zz], -1).reshape(-1, 3)
    uu = u_range[0] + (u_range[1] - u_range[0]) * theta / (2 * np.pi)
    uv = np.stack(np.broadcast_arrays(uu[None, :], np.asarray(v_coord)[:, None]), axis=-1).reshape(
        -1, 2
    )
    nk = len(radius)
    idx = np.arange(nk * (n_theta + 1)).reshape(nk, n_theta + 1)
    q00, q01, q10, q11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate(
        [np.stack([q00, q01, q11], -1).reshape(-1, 3), np.stack([q00, q11, q10], -1).reshape(-1, 3)]
    )
    # Drop degenerate triangles at the poles (radius 0 rows).
    v = verts
    e1, e2 = v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]]
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    return verts, faces[area > 1e-14], uv


def _resample_profile(r: np.ndarray, z: np.ndarray, spacing: float):
    """Insert points along a polyline profile so no segment is longer than ``spacing``."""
    rr, zz = [r[0]], [z[0]]
    for k in range(len(r) - 1):
        seg = float(np.hypot(r[k + 1] - r[k], z[k + 1] - z[k]))
        m = max(1, int(np.ceil(seg / spacing)))
        a = np.arange(1, m + 1) / m
        rr.extend(r[k] + a * (r[k + 1] - r[k]))
        zz.extend(z[k] + a * (z[k + 1] - z[k]))
    return np.asarray(rr), np.asarray(zz)


def _merge(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    verts, faces, uvs, off = [], [], [], 0
    for v, f, uv in parts:
        verts.append(v)
        faces.append(f + off)
        uvs.append(uv)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs)


# --------------------------------------------------------------------------- procedural objects


def make_printed_box(
    size=(0.09, 0.06, 0.16), *, spacing: float = 0.004, texture_size: int = 768, seed: int = 0
) -> TexturedMesh:
    """A printed cardboard box (default 9 x 6 x 16 cm), each side with its own design.

    The texture is a 3 x 2 atlas, one cell per side; every side has a different dominant colour so
    that its orientation is unambiguous from the image.
    """
    rng = np.random.default_rng(seed)
    sx, sy, sz = (float(s) / 2 for s in size)
    cell = texture_size // 3
    tex = np.zeros((2 * cell, 3 * cell, 3), np.uint8)
    side_colors = [
        (200, 40, 40),
        (40, 90, 200),
        (240, 200, 40),
        (40, 160, 80),
        (230, 120, 30),
        (150, 60, 170),
    ]
    words = ["GRAG", "SOG", "JAX", "BOX", "HAND", "TOP"]
    # (origin, du, dv) per side, outward normal = du x dv.
    sides = [
        ((sx, -sy, -sz), (0, 2 * sy, 0), (0, 0, 2 * sz)),  # +x
        ((-sx, sy, -sz), (0, -2 * sy, 0), (0, 0, 2 * sz)),  # -x
        ((sx, sy, -sz), (-2 * sx, 0, 0), (0, 0, 2 * sz)),  # +y
        ((-sx, -sy, -sz), (2 * sx, 0, 0), (0, 0, 2 * sz)),  # -y
        ((-sx, -sy, sz), (2 * sx, 0, 0), (0, 2 * sy, 0)),  # +z
        ((-sx, sy, -sz), (2 * sx, 0, 0), (0, -2 * sy, 0)),  # -z
    ]
    parts = []
    for k, (o, du, dv) in enumerate(sides):
        cx, cy = k % 3, k // 3
        panel = _noise_texture(rng, cell, side_colors[k])
        accents = [side_colors[(k + j) % 6] for j in (1, 2, 3)]
        _draw_panel(panel, rng, [(250, 250, 245), *accents], words[k])
        tex[cy * cell : (cy + 1) * cell, cx * cell : (cx + 1) * cell] = panel
        # Cell (cx, cy) in image rows -> uv v measured from the bottom; inset avoids bleeding.
        eps = 2.0 / texture_size
        uv0 = (cx / 3 + eps, 1.0 - (cy + 1) / 2 + eps)
        uvs = (1 / 3 - 2 * eps, 1 / 2 - 2 * eps)
        nsub = int(np.ceil(max(np.linalg.norm(du), np.linalg.norm(dv)) / spacing))
        parts.append(_grid_face(o, du, dv, nsub, uv0, uvs))
    v, f, uv = _merge(parts)
    return TexturedMesh("printed_box", v, f, uv, tex)


def make_bottle(
    *,
    radius: float = 0.033,
    height: float = 0.2,
    n_theta: int = 96,
    texture_size: int = 768,
    seed: int = 1,
    spacing: float = 0.004,
) -> TexturedMesh:
    """A plastic bottle (body, shoulder, neck, cap) with a printed label on one side.

    Centred at its mid-height; the label covers part of the circumference and a logo breaks the
    rotational symmetry.
    """
    rng = np.random.default_rng(seed)
    h = height
    # Profile from the bottom centre up to the cap centre.
    z = np.array([0, 0, 0.01, 0.55, 0.68, 0.74, 0.78, 0.8, 0.9, 0.9, 1.0, 1.0]) * h
    r = np.array([0, 0.92, 1, 1, 0.8, 0.42, 0.4, 0.42, 0.42, 0.43, 0.43, 0]) * radius
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    vcoord = arc / arc[-1]
    rs, zs = _resample_profile(r, z, spacing)
    arc_s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(rs), np.diff(zs)))])
    v, f, uv = _lathe(rs, zs - h / 2, arc_s / arc_s[-1], n_theta)
    tex = _noise_texture(rng, texture_size, (235, 235, 230), amp=6.0)
    s = texture_size
    row = lambda vv: int((1.0 - vv) * (s - 1))  # noqa: E731
    cap_v = vcoord[7]
    tex[: row(cap_v)] = (30, 90, 200)
    label_top, label_bot = row(vcoord[3] - 0.04), row(vcoord[2] + 0.05)
    label = tex[label_top:label_bot].copy()
    label[:] = (40, 160, 60)
    lw = label.shape[1]
    _draw_panel(
        label[:, : lw // 2],
        rng,
        [(250, 250, 245), (230, 60, 40), (250, 210, 40), (200, 40, 140)],
        "AQUA",
    )
    cv2.rectangle(label, (lw // 2, 0), (lw, label.shape[0] // 5), (250, 210, 40), -1)
    tex[label_top:label_bot] = label
    return TexturedMesh("bottle", v, f, uv, tex)


def make_mug(
    *,
    radius: float = 0.04,
    height: float = 0.095,
    wall: float = 0.005,
    n_theta: int = 96,
    texture_size: int = 768,
    seed: int = 2,
    spacing: float = 0.004,
) -> TexturedMesh:
    """A ceramic mug with a handle on +x and a picture on the side opposite the handle.

    The body is one closed surface of revolution (outer wall, rim, inner wall, inner floor); the
    handle is a tube swept along a half-ellipse whose ends sink into the wall.
    """
    rng = np.random.default_rng(seed)
    h, ri = height, radius - wall
    z = np.array([0.0, 0.0, 0.01, h, h, h - 0.002, wall + 0.004, wall, wall])
    r = np.array([0.0, radius - 0.004, radius, radius, ri, ri, ri, ri - 0.004, 0.0])
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    vcoord = 0.25 + 0.75 * arc / arc[-1]
    rs, zs = _resample_profile(r, z, spacing)
    arc_s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(rs), np.diff(zs)))])
    body = _lathe(rs, zs - h / 2, 0.25 + 0.75 * arc_s / arc_s[-1], n_theta)
    # Handle: tube around a half-ellipse in the x-z plane.
    n_path, n_ring, tube = 40, 16, 0.007
    s = np.linspace(-np.pi / 2, np.pi / 2, n_path)
    cx = radius - 0.004 + 0.032 * np.cos(s)
    cz = 0.033 * np.sin(s)
    path = np.stack([cx, np.zeros_like(cx), cz], 1)
    tang = np.gradient(path, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    side = np.array([0.0, 1.0, 0.0])
    nrm = np.cross(side, tang)
    ang = np.linspace(0, 2 * np.pi, n_ring + 1)
    ring = np.cos(ang)[None, :, None] * nrm[:, None] + np.sin(ang)[None, :, None] * side[None, None]
    hv = (path[:, None] + tube * ring).reshape(-1, 3)
    huv = np.stack(
        np.broadcast_arrays(
            ang[None] / (2 * np.pi), (np.arange(n_path) / (n_path - 1))[:, None] * 0.2
        ),
        -1,
    ).reshape(-1, 2)
    idx = np.arange(n_path * (n_ring + 1)).reshape(n_path, n_ring + 1)
    q00, q01, q10, q11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    hf = np.concatenate(
        [np.stack([q00, q11, q01], -1).reshape(-1, 3), np.stack([q00, q10, q11], -1).reshape(-1, 3)]
    )
    v, f, uv = _merge([body, (hv, hf, huv)])
    st = texture_size
    tex = _noise_texture(rng, st, (245, 240, 225), amp=5.0)
    row = lambda vv: int((1.0 - vv) * (st - 1))  # noqa: E731
    tex[row(0.2) :] = (180, 40, 40)  # handle strip (v < 0.2)
    tex[: row(vcoord[5])] = (170, 200, 215)  # inside glaze (inner wall and floor)
    tex[row(vcoord[4]) : row(vcoord[3]) + 1] = (60, 60, 60)  # rim
    top, bot = row(vcoord[3] - 0.02), row(vcoord[1] + 0.03)
    # Outer wall: picture on the side facing -x (u ~ 0.5), band all round near the top.
    pic = tex[top:bot, int(0.3 * st) : int(0.7 * st)].copy()
    _draw_panel(pic, rng, [(40, 40, 40), (30, 120, 200), (230, 170, 30), (200, 60, 60)], "MUG")
    tex[top:bot, int(0.3 * st) : int(0.7 * st)] = pic
    tex[top : top + st // 40] = (30, 120, 200)
    return TexturedMesh("mug", v, f, uv, tex)


#: The procedural objects by name, each a builder of its mesh and texture.
PROCEDURAL_OBJECTS = {"printed_box": make_printed_box, "bottle": make_bottle, "mug": make_mug}


# --------------------------------------------------------------------------- files and YCB


def ycb_root() -> Path:
    """``../shared/assets/ycb`` relative to the project root (may not exist)."""
    return Path(__file__).resolve().parents[2] / ".." / "shared" / "assets" / "ycb"


def ycb_object_ids() -> list[str]:
    """Ids of the YCB scans available under :func:`ycb_root` (empty when absent)."""
    root = ycb_root()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "textured.obj").is_file())


def load_textured_mesh(path: str | Path, *, texture_size: int | None = 1024) -> TexturedMesh:
    """Load a textured mesh file (e.g. YCB ``textured.obj``) with its UVs and texture image.

    Args:
        path: mesh file readable by trimesh with a UV texture (OBJ + MTL + image).
        texture_size: the texture is resized to this square size (None keeps it).
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file not found")
    mesh = trimesh.load(str(path), process=False, force="mesh")
    visual = mesh.visual
    uv = getattr(visual, "uv", None)
    image = getattr(getattr(visual, "material", None), "image", None)
    if uv is None or image is None:
        raise ValueError(f"{path}: expected a mesh with UV coordinates and a texture image")
    img = np.asarray(image.convert("RGB"))
    if texture_size is not None and img.shape[0] != texture_size:
        img = cv2.resize(img, (texture_size, texture_size), interpolation=cv2.INTER_AREA)
    name = path.parent.name if path.stem == "textured" else path.stem
    return TexturedMesh(
        name,
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.faces, np.int64),
        np.asarray(uv, np.float64),
        img,
    )


def load_object(spec: str, *, seed: int = 0) -> TexturedMesh:
    """An object by procedural name, YCB id (e.g. ``006_mustard_bottle``) or mesh file path."""
    if spec in PROCEDURAL_OBJECTS:
        return (
            PROCEDURAL_OBJECTS[spec](seed=seed)
            if spec == "printed_box"
            else (PROCEDURAL_OBJECTS[spec]())
        )
    candidate = ycb_root() / spec / "textured.obj"
    if candidate.is_file():
        return load_textured_mesh(candidate)
    p = Path(spec)
    if p.is_file():
        return load_textured_mesh(p)
    known = ", ".join(list(PROCEDURAL_OBJECTS) + ycb_object_ids())
    raise ValueError(f"--object {spec!r}: not a procedural object, YCB id or mesh file ({known})")
