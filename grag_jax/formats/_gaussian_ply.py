"""3D Gaussian Splatting PLY files: read, validate, write.

The layout is the one written by the reference 3DGS code, by SAM 3D Objects and by most splat
editors: one ``vertex`` element with ``x y z``, optionally ``nx ny nz``, ``f_dc_0..2``, optionally
``f_rest_*``, ``opacity``, ``scale_0..2`` and ``rot_0..3``. Any further property is ignored.
Values are stored in their optimisation parametrisation and converted on read:

* colour = clip(0.5 + C0 * f_dc, 0, 1) with C0 = 0.28209479 (the degree-0 SH basis), so the
  view-dependent ``f_rest_*`` terms are dropped;
* scale = exp(scale_*) (the file stores log scales);
* opacity = sigmoid(opacity) (the file stores a logit);
* rotation = rot_0..3 as a (w, x, y, z) quaternion, normalised (files store it unnormalised).

Binary little-endian, binary big-endian and ASCII files are read; binary little-endian (default)
and ASCII are written.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float

__all__ = [
    "SH_C0",
    "GaussianCloud",
    "GaussianPlyError",
    "read_gaussian_ply",
    "write_gaussian_ply",
]

SH_C0 = 0.28209479177387814
"""Degree-0 real spherical-harmonic basis value 1 / (2 sqrt(pi))."""

_REQUIRED = (
    ("x", "y", "z"),
    ("f_dc_0", "f_dc_1", "f_dc_2"),
    ("opacity",),
    ("scale_0", "scale_1", "scale_2"),
    ("rot_0", "rot_1", "rot_2", "rot_3"),
)

_PLY_TYPES = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}  # fmt: skip

# Probabilities written to file are clipped away from {0, 1} so their logit stays finite.
_OPACITY_EPS = 1e-7
_MAX_HEADER_BYTES = 1 << 20


class GaussianPlyError(ValueError):
    """A file is not a readable 3DGS PLY (truncated, malformed, or missing Gaussian fields)."""


class GaussianCloud(eqx.Module):
    """A set of anisotropic 3D Gaussians in linear (not log / logit) parametrisation.

    Fields hold NumPy arrays when produced by :func:`read_gaussian_ply`; any array type works.
    """

    means: Float[Array, "N 3"]
    colors: Float[Array, "N 3"]
    opacities: Float[Array, " N"]
    scales: Float[Array, "N 3"]
    rotations: Float[Array, "N 4"]

    def __check_init__(self):
        n = self.means.shape[0] if self.means.ndim == 2 else -1
        expected = {
            "means": (n, 3),
            "colors": (n, 3),
            "opacities": (n,),
            "scales": (n, 3),
            "rotations": (n, 4),
        }
        for name, shape in expected.items():
            got = tuple(getattr(self, name).shape)
            if got != shape or n < 0:
                raise ValueError(
                    f"GaussianCloud.{name} must have shape {shape} with N = len(means), got {got}"
                )

    @property
    def num_gaussians(self) -> int:
        return int(self.means.shape[0])


def _parse_header(path: Path, data: bytes):
    if not data.startswith(b"ply"):
        raise GaussianPlyError(f"{path}: not a PLY file (missing 'ply' magic at byte 0)")
    end = re.search(rb"end_header[ \t]*\r?\n", data[:_MAX_HEADER_BYTES])
    if end is None:
        raise GaussianPlyError(f"{path}: PLY header has no 'end_header' line")
    header = data[: end.end()].decode("ascii", errors="replace")
    fmt = None
    elements: list[dict] = []
    for lineno, raw in enumerate(header.splitlines()[1:], start=2):
        parts = raw.split()
        if not parts or parts[0] in ("comment", "obj_info", "end_header"):
            continue
        if parts[0] == "format":
            if len(parts) != 3:
                raise GaussianPlyError(f"{path}: header line {lineno}: malformed format {raw!r}")
            fmt = parts[1]
        elif parts[0] == "element":
            if len(parts) != 3 or not parts[2].isdigit():
                raise GaussianPlyError(f"{path}: header line {lineno}: malformed element {raw!r}")
            elements.append({"name": parts[1], "count": int(parts[2]), "props": []})
        elif parts[0] == "property":
            if not elements:
                raise GaussianPlyError(f"{path}: header line {lineno}: property before any element")
            if len(parts) >= 2 and parts[1] == "list":
                if len(parts) != 5:
                    raise GaussianPlyError(
                        f"{path}: header line {lineno}: malformed list property {raw!r}"
                    )
                elements[-1]["props"].append((parts[4], "list", parts[2], parts[3]))
                continue
            if len(parts) != 3 or parts[1] not in _PLY_TYPES:
                raise GaussianPlyError(
                    f"{path}: header line {lineno}: unknown property {raw!r} "
                    f"(expected 'property <type> <name>' with type in {sorted(_PLY_TYPES)})"
                )
            elements[-1]["props"].append((parts[2], _PLY_TYPES[parts[1]]))
        else:
            raise GaussianPlyError(f"{path}: header line {lineno}: unexpected {raw!r}")
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        raise GaussianPlyError(
            f"{path}: unsupported or missing PLY format {fmt!r} "
            "(expected binary_little_endian, binary_big_endian or ascii)"
        )
    return fmt, elements, end.end()


def _vertex_table(path: Path, data: bytes) -> tuple[dict[str, np.ndarray], int]:
    fmt, elements, offset = _parse_header(path, data)
    names = [e["name"] for e in elements]
    if "vertex" not in names:
        raise GaussianPlyError(f"{path}: no 'vertex' element (elements: {names})")
    vidx = names.index("vertex")
    vertex = elements[vidx]
    if any(len(p) != 2 for p in vertex["props"]):
        raise GaussianPlyError(f"{path}: element 'vertex' has list properties; not a 3DGS PLY")
    present = [p[0] for p in vertex["props"]]
    missing = [name for group in _REQUIRED for name in group if name not in present]
    if missing:
        raise GaussianPlyError(
            f"{path}: not a 3DGS Gaussian PLY: element 'vertex' lacks properties {missing} "
            f"(has {present})"
        )
    n = vertex["count"]
    if fmt == "ascii":
        lines = data[offset:].decode("ascii", errors="replace").splitlines()
        skip = 0
        for e in elements[:vidx]:
            skip += e["count"]
        rows = lines[skip : skip + n]
        if len(rows) < n:
            raise GaussianPlyError(
                f"{path}: truncated: header declares {n} vertices, file has {len(rows)} rows"
            )
        width = len(vertex["props"])
        try:
            table = np.array([r.split()[:width] for r in rows], dtype=np.float64)
        except ValueError as exc:
            raise GaussianPlyError(f"{path}: malformed ASCII vertex row ({exc})") from None
        if table.shape != (n, width):
            raise GaussianPlyError(
                f"{path}: malformed ASCII vertex data: expected {width} values per row"
            )
        return {name: table[:, i] for i, name in enumerate(present)}, n
    endian = "<" if fmt == "binary_little_endian" else ">"
    for e in elements[:vidx]:
        if any(len(p) != 2 for p in e["props"]):
            raise GaussianPlyError(
                f"{path}: element {e['name']!r} with list properties precedes 'vertex'; "
                "cannot locate the vertex data"
            )
        offset += e["count"] * np.dtype([(p[0], endian + p[1]) for p in e["props"]]).itemsize
    dtype = np.dtype([(p[0], endian + p[1]) for p in vertex["props"]])
    need = n * dtype.itemsize
    have = len(data) - offset
    if have < need:
        raise GaussianPlyError(
            f"{path}: truncated: {n} vertices of {dtype.itemsize} bytes need {need} bytes "
            f"after the header, file has {max(have, 0)}"
        )
    rec = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
    return {name: rec[name] for name in present}, n


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # Split by sign so that exp never overflows.
    out = np.empty_like(x)
    pos = x >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-x[pos]))
    ex = np.exp(x[~pos])
    out[~pos] = ex / (1.0 + ex)
    return out


def read_gaussian_ply(path: str | os.PathLike) -> GaussianCloud:
    """Read a 3DGS PLY into a float32 :class:`GaussianCloud` (see the module docstring).

    Raises :class:`GaussianPlyError` naming the file and the problem when the file is not a
    PLY, is truncated, lacks a Gaussian property, or holds non-finite values or zero quaternions.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        raise GaussianPlyError(f"{path}: not a regular file (a folder, named pipe or device?)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise GaussianPlyError(f"{path}: cannot read ({exc.strerror})") from None
    table, n = _vertex_table(path, data)

    def cols(names):
        return np.stack([np.asarray(table[k], dtype=np.float64) for k in names], axis=-1)

    for group in _REQUIRED:
        block = cols(group)
        bad = ~np.isfinite(block)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=-1))
            raise GaussianPlyError(
                f"{path}: {rows.size} vertices have non-finite {'/'.join(group)} "
                f"(first at vertex {rows[0]})"
            )
    means = cols(_REQUIRED[0])
    colors = np.clip(0.5 + SH_C0 * cols(_REQUIRED[1]), 0.0, 1.0)
    opacities = _sigmoid(cols(_REQUIRED[2])[:, 0])
    # Clamp log scales before exp so that absurd values (>1e30 m) do not overflow float32.
    scales = np.exp(np.clip(cols(_REQUIRED[3]), -80.0, 80.0))
    quat = cols(_REQUIRED[4])
    norm = np.linalg.norm(quat, axis=-1, keepdims=True)
    zero = norm[:, 0] <= 1e-12
    if zero.any():
        raise GaussianPlyError(
            f"{path}: {int(zero.sum())} vertices have a zero quaternion rot_0..3 "
            f"(first at vertex {int(np.flatnonzero(zero)[0])})"
        )
    f32 = np.float32
    return GaussianCloud(
        means=means.astype(f32).reshape(n, 3),
        colors=colors.astype(f32).reshape(n, 3),
        opacities=opacities.astype(f32).reshape(n),
        scales=scales.astype(f32).reshape(n, 3),
        rotations=(quat / norm).astype(f32).reshape(n, 4),
    )


def write_gaussian_ply(
    path: str | os.PathLike, cloud: GaussianCloud, *, binary: bool = True, normals: bool = True
) -> Path:
    """Write ``cloud`` as a standard 3DGS PLY (SH degree 0), inverting the read conversion.

    ``normals`` adds ``nx ny nz`` = 0 as the reference 3DGS code and SAM 3D Objects do.
    Opacities are clipped to [1e-7, 1 - 1e-7] so that their logit is finite; colours exactly
    0 or 1 round-trip exactly because reading clips to [0, 1].
    """
    path = Path(path)
    means = np.asarray(cloud.means, dtype=np.float64)
    n = means.shape[0]
    colors = np.asarray(cloud.colors, dtype=np.float64)
    opac = np.clip(np.asarray(cloud.opacities, dtype=np.float64), _OPACITY_EPS, 1 - _OPACITY_EPS)
    scales = np.asarray(cloud.scales, dtype=np.float64)
    quat = np.asarray(cloud.rotations, dtype=np.float64)
    if np.any(scales <= 0) or not np.all(np.isfinite(scales)):
        raise ValueError(f"{path}: GaussianCloud.scales must be finite and positive")
    columns: list[tuple[str, np.ndarray]] = [(k, means[:, i]) for i, k in enumerate("xyz")]
    if normals:
        columns += [(k, np.zeros(n)) for k in ("nx", "ny", "nz")]
    f_dc = (colors - 0.5) / SH_C0
    columns += [(f"f_dc_{i}", f_dc[:, i]) for i in range(3)]
    columns += [("opacity", np.log(opac) - np.log1p(-opac))]
    log_s = np.log(scales)
    columns += [(f"scale_{i}", log_s[:, i]) for i in range(3)]
    columns += [(f"rot_{i}", quat[:, i]) for i in range(4)]
    fmt = "binary_little_endian" if binary else "ascii"
    header = "ply\nformat {} 1.0\nelement vertex {}\n{}end_header\n".format(
        fmt, n, "".join(f"property float {k}\n" for k, _ in columns)
    )
    table = np.stack([c for _, c in columns], axis=-1).astype(np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(table.astype("<f4").tobytes())
        else:
            # repr-precision float32 text (9 significant digits) round-trips float32 exactly.
            np.savetxt(fh, table, fmt="%.9g")
    return path
