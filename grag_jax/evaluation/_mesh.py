"""Ground-truth object meshes for evaluation: any mesh file the format allows.

The sequence format allows the true object shape as OBJ or PLY, textured or not
(docs/FORMAT.md); evaluation needs only its vertices (and faces), so colours, UVs and
materials are ignored and a scene of several parts is merged into one mesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["load_mesh_geometry"]


def load_mesh_geometry(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of an OBJ/PLY/... mesh file.

    Raises ``FileNotFoundError`` or ``ValueError`` naming the file when it is missing, not a
    mesh trimesh can read, or has no vertices.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file not found")
    try:
        mesh = trimesh.load(str(path), process=False, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"{path}: not a readable mesh ({type(err).__name__}: {err})") from None
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), np.int64).reshape(-1, 3)
    if vertices.ndim != 2 or vertices.shape[0] == 0:
        raise ValueError(f"{path}: the mesh has no vertices")
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"{path}: the mesh has non-finite vertices")
    return vertices, faces
