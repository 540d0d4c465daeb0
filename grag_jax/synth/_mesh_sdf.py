"""Exact signed distance to a triangle mesh, for ground truth (host-side, numpy).

The distance is the exact point-to-triangle distance (libigl's AABB tree). The sign comes from
the generalised winding number (Jacobson et al. 2013, libigl's fast hierarchical evaluation):
a point is inside where the mesh winds around it, which is right for closed meshes and stays
right for the open, seam-split meshes that scans and UV-mapped models are (none of the YCB scans
nor our procedural objects is watertight, so ray parity would be unreliable). A sign from the
nearest surface sample's normal, the obvious shortcut, is wrong far from edges and concave
parts: a point 10 cm from a box corner can read as deep inside.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MeshSDF", "mesh_distance"]


class MeshSDF:
    """Signed distance to a triangle mesh in metres, positive outside.

    Args:
        vertices: [V, 3] mesh vertices.
        faces: [F, 3] triangle indices. Degenerate (zero-area) triangles are dropped; a mesh
            whose faces point inwards (negative signed volume) is reoriented, so "inside"
            always means inside the solid.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise ValueError(f"MeshSDF: expected vertices [V >= 3, 3], got {v.shape}")
        if len(f) == 0 or f.min() < 0 or f.max() >= len(v):
            raise ValueError("MeshSDF: faces must index the vertices and be non-empty")
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        keep = np.linalg.norm(cross, axis=1) > 0
        f = f[keep]
        # Signed volume by the divergence theorem; < 0 means the normals point inwards.
        volume = np.sum(np.einsum("fi,fi->f", tri[keep, 0], cross[keep])) / 6.0
        if volume < 0:
            f = f[:, ::-1]
        self.vertices = v
        self.faces = np.ascontiguousarray(f)
        import igl

        # One AABB tree for every query (building it is most of the cost of a small query).
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.faces)

    def closest(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(signed distance [...], closest surface point [..., 3])`` of query points [..., 3]."""
        import igl

        q = np.asarray(query, dtype=np.float64)
        shape = q.shape[:-1]
        flat = np.ascontiguousarray(q.reshape(-1, 3))
        if len(flat) == 0:
            return np.zeros(shape), np.zeros(shape + (3,))
        sq, _, closest = self._tree.squared_distance(self.vertices, self.faces, flat)
        winding = igl.fast_winding_number(self.vertices, self.faces, flat)
        dist = np.where(winding > 0.5, -1.0, 1.0) * np.sqrt(np.maximum(sq, 0.0))
        return dist.reshape(shape), closest.reshape(shape + (3,))

    def __call__(self, query: np.ndarray) -> np.ndarray:
        """Signed distance [...] of query points [..., 3]."""
        return self.closest(query)[0]


def mesh_distance(
    vertices_a: np.ndarray, faces_a: np.ndarray, vertices_b: np.ndarray, faces_b: np.ndarray
) -> np.ndarray:
    """Smallest signed distance [T] between two meshes posed per frame ([T, V, 3] each).

    The closest vertex of either mesh to the other's surface (`MeshSDF` both ways), negative
    when they interpenetrate: the hand-hand clearance of a two-hand sequence.
    """
    out = np.empty(len(vertices_a))
    for t, (va, vb) in enumerate(zip(vertices_a, vertices_b, strict=True)):
        out[t] = min(MeshSDF(va, faces_a)(vb).min(), MeshSDF(vb, faces_b)(va).min())
    return out
