"""The hand model pytree: MANO's parameterisation, whatever mesh carries it.

A `HandModel` holds exactly what MANO's forward pass needs (template, blend shapes, joint
regressor, skinning weights, kinematic tree, pose PCA) plus the vertex ids that the tracker's
losses use (fingertips, contact zones). Arrays are JAX leaves; topology (faces, parents, ids,
side) is static host-side data, so a model can be closed over or passed through
``eqx.filter_jit`` without retracing.

Joint conventions (shared by every model, whatever its source):

- 16 native joints in MANO's order: wrist, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3,
  with parents `MANO_PARENTS`. Pose vectors (45 = 15 x 3 axis-angle) follow this order.
- The 21 output joints are wrist, thumb1-4, index1-4, middle1-4, ring1-4, pinky1-4, where the
  "4" joints are fingertip vertices (`fingertip_ids`, ordered thumb, index, middle, ring, pinky).

Canonical frame (MANO's): a right hand at rest is flat with its fingers pointing along -x, the
palm facing -y and the thumb on the +z side; the wrist joint sits near `CANONICAL_WRIST_RIGHT`.
A left hand is the mirror image in x.
"""

from __future__ import annotations

import hashlib
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

NUM_JOINTS = 16
NUM_BETAS = 10
NUM_POSE = 45

#: MANO's kinematic tree over its 16 native joints.
MANO_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

#: Names of the 16 native joints, in MANO's order.
MANO_JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)  # fmt: skip

#: Native joints of each finger (proximal to distal), fingers ordered thumb..pinky.
FINGER_JOINTS: tuple[tuple[int, int, int], ...] = (
    (13, 14, 15),  # thumb
    (1, 2, 3),  # index
    (4, 5, 6),  # middle
    (10, 11, 12),  # ring
    (7, 8, 9),  # pinky
)
#: The five fingers, thumb first, in the order of the finger chains above.
FINGER_NAMES: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")

#: Names of the 21 output joints.
JOINT_NAMES_21: tuple[str, ...] = ("wrist",) + tuple(
    f"{finger}{k}" for finger in FINGER_NAMES for k in (1, 2, 3, 4)
)

#: Skeleton edges over the 21 joints of `JOINT_NAMES_21` (wrist, then 4 joints per finger,
#: thumb..pinky): each finger's chain from the wrist to its tip, for drawing skeletons.
HAND_BONES: tuple[tuple[int, int], ...] = tuple(
    (0 if k == 0 else 1 + 4 * f + k - 1, 1 + 4 * f + k) for f in range(5) for k in range(4)
)

#: MANO's fingertip vertices (thumb, index, middle, ring, pinky) on its 778-vertex topology.
MANO_FINGERTIP_IDS: tuple[int, ...] = (744, 320, 443, 554, 671)

#: Approximate wrist-joint position of MANO's right hand at rest; the procedural hand and
#: glTF hands aligned to the canonical frame put their wrist here, so translations fitted for
#: one model (e.g. Dyn-HaMR's) place another in the same spot.
CANONICAL_WRIST_RIGHT: tuple[float, float, float] = (0.0957, 0.0064, 0.0062)


def _joints21_index() -> np.ndarray:
    """Where each of the 21 output joints comes from in ``concat(joints16, tips5)``."""
    order = [0]
    for finger, joints in enumerate(FINGER_JOINTS):
        order.extend(joints)
        order.append(NUM_JOINTS + finger)
    return np.asarray(order, dtype=np.int32)


JOINTS21_FROM_16_PLUS_TIPS: np.ndarray = _joints21_index()


class FrozenArray:
    """A read-only numpy array that hashes by content, so it can be a static pytree field."""

    __slots__ = ("_array", "_hash")

    def __init__(self, array: np.ndarray):
        arr = np.array(array, copy=True)
        arr.setflags(write=False)
        self._array = arr
        digest = hashlib.sha1(arr.tobytes()).hexdigest()
        self._hash = hash((arr.shape, arr.dtype.str, digest))

    @property
    def array(self) -> np.ndarray:
        return self._array

    def __array__(self, dtype=None, copy=None):
        return self._array if dtype is None else self._array.astype(dtype)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FrozenArray):
            return NotImplemented
        return (
            self._hash == other._hash
            and self._array.shape == other._array.shape
            and np.array_equal(self._array, other._array)
        )

    def __repr__(self) -> str:
        return f"FrozenArray(shape={self._array.shape}, dtype={self._array.dtype})"


class HandModel(eqx.Module):
    """A MANO-compatible hand: the arrays of MANO's forward pass plus static topology.

    ``posedirs`` is indexed by the flattened ``(R_j - I)`` of joints 1..15 (MANO's pose
    feature, 135 = 15 x 9); ``shapedirs`` by the 10 betas. ``hands_components`` rows are PCA
    directions of the 45-d articulation, ``hands_mean`` its mean (the "hands_mean" convention).
    """

    v_template: Float[Array, "V 3"]
    shapedirs: Float[Array, "V 3 10"]
    posedirs: Float[Array, "V 3 135"]
    j_regressor: Float[Array, "16 V"]
    weights: Float[Array, "V 16"]
    hands_components: Float[Array, "45 45"]
    hands_mean: Float[Array, "45"]
    faces_frozen: FrozenArray = eqx.field(static=True)
    parents: tuple[int, ...] = eqx.field(static=True)
    fingertip_ids: tuple[int, ...] = eqx.field(static=True)
    contact_ids: tuple[int, ...] = eqx.field(static=True)
    side: Literal["right", "left"] = eqx.field(static=True)
    name: str = eqx.field(static=True)

    def __init__(
        self,
        *,
        v_template,
        shapedirs,
        posedirs,
        j_regressor,
        weights,
        hands_components,
        hands_mean,
        faces,
        parents=MANO_PARENTS,
        fingertip_ids,
        contact_ids,
        side: str = "right",
        name: str = "hand",
    ):
        v_template = np.asarray(v_template)
        num_v = v_template.shape[0]
        expected = {
            "v_template": (v_template, (num_v, 3)),
            "shapedirs": (shapedirs, (num_v, 3, NUM_BETAS)),
            "posedirs": (posedirs, (num_v, 3, 9 * (NUM_JOINTS - 1))),
            "j_regressor": (j_regressor, (NUM_JOINTS, num_v)),
            "weights": (weights, (num_v, NUM_JOINTS)),
            "hands_components": (hands_components, (NUM_POSE, NUM_POSE)),
            "hands_mean": (hands_mean, (NUM_POSE,)),
        }
        for field, (value, shape) in expected.items():
            if tuple(np.shape(value)) != shape:
                raise ValueError(
                    f"hand model '{name}': field '{field}' has shape {tuple(np.shape(value))}, "
                    f"expected {shape}"
                )
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= num_v:
            raise ValueError(
                f"hand model '{name}': field 'faces' must be int [F, 3] indices into {num_v} "
                f"vertices, got shape {faces.shape}"
            )
        if tuple(parents) != MANO_PARENTS:
            raise ValueError(
                f"hand model '{name}': field 'parents' must be MANO's kinematic tree "
                f"{MANO_PARENTS}, got {tuple(parents)}"
            )
        if len(fingertip_ids) != 5:
            raise ValueError(f"hand model '{name}': 'fingertip_ids' needs 5 vertex ids")
        if side not in ("right", "left"):
            raise ValueError(f"hand model '{name}': 'side' must be 'right' or 'left', got {side!r}")
        # device_put of a converted NumPy array: jnp.asarray would compile one small
        # conversion program per array shape.
        as_float = lambda x: jax.device_put(np.asarray(x, dtype=_float_dtype()))
        self.v_template = as_float(v_template)
        self.shapedirs = as_float(shapedirs)
        self.posedirs = as_float(posedirs)
        self.j_regressor = as_float(j_regressor)
        self.weights = as_float(weights)
        self.hands_components = as_float(hands_components)
        self.hands_mean = as_float(hands_mean)
        self.faces_frozen = FrozenArray(faces.astype(np.int32))
        self.parents = tuple(int(p) for p in parents)
        self.fingertip_ids = tuple(int(i) for i in fingertip_ids)
        self.contact_ids = tuple(int(i) for i in contact_ids)
        self.side = side  # type: ignore[assignment]
        self.name = str(name)

    @property
    def faces(self) -> np.ndarray:
        """Triangle indices, int32 [F, 3], outward-facing (counter-clockwise seen from outside)."""
        return self.faces_frozen.array

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])


class HandOutput(eqx.Module):
    """Posed hand: mesh vertices and the 21 joints (wrist, thumb1-4, ..., pinky1-4)."""

    vertices: Float[Array, "*batch V 3"]
    joints: Float[Array, "*batch 21 3"]


def _float_dtype():
    # float64 when x64 is on (tests, finite differences), float32 otherwise.
    return jnp.asarray(0.0).dtype


def _mirror_pose_sign() -> np.ndarray:
    # Reflecting space in x maps a rotation vector (a, b, c) to (a, -b, -c).
    return np.tile(np.array([1.0, -1.0, -1.0]), NUM_POSE // 3)


def mirror_hand(model: HandModel, *, name: str | None = None) -> HandModel:
    """The mirror image of a hand in the x = 0 plane (a right hand becomes a left one).

    This is the relation between MANO's right and left models: vertices reflect in x, face
    winding flips, rotation vectors map ``(a, b, c) -> (a, -b, -c)`` (so a pose of the right
    hand mirrored gives the left hand's pose), and pose blend shapes are conjugated by the
    reflection so ``forward(mirror(m), mirror(pose)) == mirror(forward(m, pose))``.
    """
    m = np.array([-1.0, 1.0, 1.0])
    v = np.asarray(model.v_template) * m
    shapedirs = np.asarray(model.shapedirs) * m[None, :, None]
    # Pose feature entry (a, b) of (R - I) picks up m_a m_b under R -> M R M.
    ab_sign = np.outer(m, m).reshape(9)
    feat_sign = np.tile(ab_sign, NUM_JOINTS - 1)
    posedirs = np.asarray(model.posedirs) * m[None, :, None] * feat_sign[None, None, :]
    sign = _mirror_pose_sign()
    comps = np.asarray(model.hands_components) * sign[None, :]
    mean = np.asarray(model.hands_mean) * sign
    side = "left" if model.side == "right" else "right"
    return HandModel(
        v_template=v,
        shapedirs=shapedirs,
        posedirs=posedirs,
        j_regressor=np.asarray(model.j_regressor),
        weights=np.asarray(model.weights),
        hands_components=comps,
        hands_mean=mean,
        faces=model.faces[:, ::-1],
        parents=model.parents,
        fingertip_ids=model.fingertip_ids,
        contact_ids=model.contact_ids,
        side=side,
        name=name if name is not None else f"{model.name}-mirrored",
    )


def mirror_pose(pose: Float[Array, "*batch n"]) -> Float[Array, "*batch n"]:
    """Mirror axis-angle vectors (any multiple of 3 entries) in x: ``(a, b, c) -> (a, -b, -c)``."""
    pose = jnp.asarray(pose)
    n = pose.shape[-1]
    if n % 3:
        raise ValueError(f"mirror_pose: last axis must hold 3-vectors, got length {n}")
    return pose * jnp.tile(jnp.array([1.0, -1.0, -1.0], dtype=pose.dtype), n // 3)
