"""Load a glTF 2.0 skinned hand (JOINTS_0 / WEIGHTS_0 / inverseBindMatrices) as a `HandModel`.

The skin's joints are matched to MANO's 16 joints by name (the WebXR hand-profile names by
default, or a ``joint_map``); skin joints with no MANO counterpart (the four finger
metacarpals, fingertip joints) hand their weights to the MANO joint they move with: the
nearest mapped ancestor in the node hierarchy, or for a flat hierarchy the mapped joint with
the nearest bind position. The rest pose is the bind pose (``inverse(inverseBindMatrix)``),
the 16 rest joints are the bind positions of the mapped joints (reproduced exactly by the
joint regressor), fingertips are the vertices farthest along each distal bone. glTF carries
no shape space or pose correctives: shape and pose blend shapes are zero and the pose PCA is
the identity.

With ``frame="mano"`` (default) the hand is moved rigidly into MANO's canonical frame (wrist at
`CANONICAL_WRIST_RIGHT`, fingers along -x for a right hand, palm facing -y) so MANO parameters
(Dyn-HaMR's, the sequence format's) pose it sensibly; ``frame="file"`` keeps the file's frame.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._model import (
    CANONICAL_WRIST_RIGHT,
    FINGER_JOINTS,
    MANO_JOINT_NAMES,
    MANO_PARENTS,
    NUM_BETAS,
    NUM_JOINTS,
    NUM_POSE,
    HandModel,
)
from ._rigging import contact_ids_from_zones, geometric_contact_zones, palmar_direction
from ._rigging import regressor_row as _regressor_row

#: MANO joint name -> WebXR hand-profile joint name (immersive-web/webxr-input-profiles).
WEBXR_JOINT_MAP: dict[str, str] = {
    "wrist": "wrist",
    "thumb1": "thumb-metacarpal",
    "thumb2": "thumb-phalanx-proximal",
    "thumb3": "thumb-phalanx-distal",
    **{
        f"{finger}{k}": f"{finger}-finger-phalanx-{part}"
        for finger in ("index", "middle", "ring", "pinky")
        for k, part in ((1, "proximal"), (2, "intermediate"), (3, "distal"))
    },
}

_FINGER_WORDS = {"thumb": 0, "index": 1, "middle": 2, "ring": 3, "pinky": 4, "little": 4}
_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
              5126: np.float32}  # fmt: skip
_NUM = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class GLTFFormatError(ValueError):
    """The file is not a usable skinned glTF hand."""


@dataclass(frozen=True)
class GLTFSkin:
    """The raw skinned mesh of a glTF file (in the file's frame)."""

    positions: np.ndarray  # [V, 3] bind-pose vertices
    faces: np.ndarray  # [F, 3]
    joints: np.ndarray  # [V, 4] indices into the skin's joint list
    weights: np.ndarray  # [V, 4]
    inverse_bind: np.ndarray  # [J, 4, 4]
    joint_names: tuple[str, ...]
    joint_parents: tuple[int, ...]  # parent skin joint of each joint, -1 if none
    node_world: np.ndarray  # [J, 4, 4] world matrices of the joints in the file's node pose
    mesh_name: str


def _read_json_and_buffers(path: Path) -> tuple[dict, list[bytes]]:
    raw = path.read_bytes()
    if raw[:4] == b"glTF":
        _, version, _length = struct.unpack_from("<III", raw, 0)
        if version != 2:
            raise GLTFFormatError(f"{path}: glTF version {version}, expected 2")
        offset, doc, bin_chunk = 12, None, None
        while offset + 8 <= len(raw):
            chunk_len, chunk_type = struct.unpack_from("<II", raw, offset)
            data = raw[offset + 8 : offset + 8 + chunk_len]
            if chunk_type == 0x4E4F534A:
                doc = json.loads(data)
            elif chunk_type == 0x004E4942:
                bin_chunk = data
            offset += 8 + chunk_len
        if doc is None:
            raise GLTFFormatError(f"{path}: GLB without a JSON chunk")
    else:
        try:
            doc = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GLTFFormatError(f"{path}: neither a GLB nor a glTF JSON file") from exc
        bin_chunk = None
    buffers = []
    for i, buf in enumerate(doc.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if bin_chunk is None:
                raise GLTFFormatError(f"{path}: buffer {i} has no uri and no GLB binary chunk")
            buffers.append(bin_chunk)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((path.parent / uri).read_bytes())
    return doc, buffers


def _accessor(doc: dict, buffers: list[bytes], index: int, path: Path) -> np.ndarray:
    acc = doc["accessors"][index]
    if "sparse" in acc:
        raise GLTFFormatError(f"{path}: accessor {index} is sparse (not supported)")
    dtype = np.dtype(_COMPONENT[acc["componentType"]])
    n = _NUM[acc["type"]]
    count = acc["count"]
    view = doc["bufferViews"][acc["bufferView"]]
    data = buffers[view["buffer"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    stride = view.get("byteStride", 0) or dtype.itemsize * n
    rows = np.ndarray(
        (count, n), dtype=dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize)
    ).copy()
    if acc.get("normalized") and dtype.kind in "ui":
        rows = rows.astype(np.float64) / np.iinfo(dtype).max
    return rows


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    x, y, z, w = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = rot * np.asarray(node.get("scale", [1.0, 1.0, 1.0]))
    m[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return m


def read_gltf_skin(path: str | Path) -> GLTFSkin:
    """The first skinned triangle mesh of a .glb/.gltf file, with its skin."""
    path = Path(path)
    doc, buffers = _read_json_and_buffers(path)
    nodes = doc.get("nodes", [])
    parent_of = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world: dict[int, np.ndarray] = {}

    def world_of(i: int) -> np.ndarray:
        if i not in world:
            local = _local_matrix(nodes[i])
            world[i] = world_of(parent_of[i]) @ local if i in parent_of else local
        return world[i]

    skinned = [i for i, n in enumerate(nodes) if "mesh" in n and "skin" in n]
    if not skinned:
        raise GLTFFormatError(f"{path}: no skinned mesh (a node with both 'mesh' and 'skin')")
    node = nodes[skinned[0]]
    skin = doc["skins"][node["skin"]]
    mesh = doc["meshes"][node["mesh"]]
    prims = [p for p in mesh["primitives"] if p.get("mode", 4) == 4]
    if not prims:
        raise GLTFFormatError(f"{path}: mesh '{mesh.get('name')}' has no triangle primitive")
    positions, faces, joints, weights = [], [], [], []
    base = 0
    for prim in prims:
        attrs = prim["attributes"]
        for key in ("POSITION", "JOINTS_0", "WEIGHTS_0"):
            if key not in attrs:
                raise GLTFFormatError(f"{path}: primitive lacks attribute '{key}'")
        pos = _accessor(doc, buffers, attrs["POSITION"], path).astype(np.float64)
        if "indices" in prim:
            idx = _accessor(doc, buffers, prim["indices"], path).reshape(-1, 3).astype(np.int64)
        else:
            idx = np.arange(len(pos)).reshape(-1, 3)
        positions.append(pos)
        faces.append(idx + base)
        joints.append(_accessor(doc, buffers, attrs["JOINTS_0"], path).astype(np.int64))
        weights.append(_accessor(doc, buffers, attrs["WEIGHTS_0"], path).astype(np.float64))
        base += len(pos)
    joint_nodes = skin["joints"]
    if "inverseBindMatrices" in skin:
        ibm = _accessor(doc, buffers, skin["inverseBindMatrices"], path).astype(np.float64)
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major storage
    else:
        ibm = np.tile(np.eye(4), (len(joint_nodes), 1, 1))
    node_to_joint = {n: k for k, n in enumerate(joint_nodes)}
    parents = []
    for n in joint_nodes:
        p = parent_of.get(n)
        while p is not None and p not in node_to_joint:
            p = parent_of.get(p)
        parents.append(-1 if p is None else node_to_joint[p])
    w = np.concatenate(weights)
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    return GLTFSkin(
        positions=np.concatenate(positions),
        faces=np.concatenate(faces),
        joints=np.concatenate(joints),
        weights=w,
        inverse_bind=ibm,
        joint_names=tuple(nodes[n].get("name", f"node{n}") for n in joint_nodes),
        joint_parents=tuple(parents),
        node_world=np.stack([world_of(n) for n in joint_nodes]),
        mesh_name=str(node.get("name", mesh.get("name", ""))),
    )


def _normalise(name: str) -> str:
    n = name.lower().replace("_", "-").replace(" ", "-").replace(".", "-")
    for prefix in ("right-", "left-", "r-", "l-", "hand-"):
        if n.startswith(prefix):
            n = n[len(prefix) :]
    return n


def fingertips_from_bones(
    vertices: np.ndarray, weights: np.ndarray, joints16: np.ndarray
) -> tuple[int, ...]:
    """Per finger (thumb..pinky), the vertex farthest along its distal bone among the vertices
    skinned mostly to the distal joint."""
    dominant = np.argmax(weights, axis=1)
    tips = []
    for _, j2, j3 in FINGER_JOINTS:
        direction = joints16[j3] - joints16[j2]
        direction = direction / np.linalg.norm(direction)
        cand = np.flatnonzero(dominant == j3)
        if len(cand) == 0:
            cand = np.arange(len(vertices))
        tips.append(int(cand[np.argmax((vertices[cand] - joints16[j3]) @ direction)]))
    return tuple(tips)


def _infer_side(path: Path, skin: GLTFSkin) -> str:
    for text in (path.stem.lower(), skin.mesh_name.lower()):
        if "left" in text or text.startswith("l_") or text.startswith("l-"):
            return "left"
        if "right" in text or text.startswith("r_") or text.startswith("r-"):
            return "right"
    raise GLTFFormatError(
        f"{path}: cannot tell a left from a right hand from the names; pass side='left'/'right'"
    )


def _canonical_transform(joints16: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    distal = joints16[4] - joints16[0]
    distal /= np.linalg.norm(distal)
    palmar = palmar_direction(joints16, side)
    palmar -= distal * (palmar @ distal)
    palmar /= np.linalg.norm(palmar)
    src = np.stack([distal, palmar, np.cross(distal, palmar)], axis=1)
    sx = -1.0 if side == "right" else 1.0
    t_d, t_p = np.array([sx, 0.0, 0.0]), np.array([0.0, -1.0, 0.0])
    dst = np.stack([t_d, t_p, np.cross(t_d, t_p)], axis=1)
    rot = dst @ src.T
    wrist = np.array(CANONICAL_WRIST_RIGHT) * np.array([-sx, 1.0, 1.0])
    return rot, wrist - rot @ joints16[0]


def load_gltf_hand(
    path: str | Path,
    *,
    side: str | None = None,
    frame: str = "mano",
    joint_map: dict[str, str] | None = None,
    weld: bool = True,
) -> HandModel:
    """A `HandModel` from a skinned glTF 2.0 hand (.glb or .gltf).

    Args:
        side: "right"/"left"; default from the file or mesh name.
        frame: "mano" (move into MANO's canonical frame) or "file" (keep the file's frame).
        joint_map: MANO joint name (``MANO_JOINT_NAMES``) -> skin joint name; defaults to
            `WEBXR_JOINT_MAP`. Names are compared case-insensitively, ignoring "_"/"-"/" ".
        weld: merge vertices at identical positions (glTF splits vertices at UV seams), so the
            mesh is closed where the artist's surface is; ``False`` keeps the file's vertices.
    """
    path = Path(path)
    if frame not in ("mano", "file"):
        raise ValueError(f"load_gltf_hand: frame must be 'mano' or 'file', got {frame!r}")
    skin = read_gltf_skin(path)
    side = side or _infer_side(path, skin)
    mapping = joint_map or WEBXR_JOINT_MAP
    by_name = {_normalise(n): k for k, n in enumerate(skin.joint_names)}
    bind = np.linalg.inv(skin.inverse_bind)  # bind-pose world matrix of each skin joint
    mano_of_skin = np.full(len(skin.joint_names), -1)
    for j, mano_name in enumerate(MANO_JOINT_NAMES):
        key = _normalise(mapping.get(mano_name, ""))
        if key not in by_name:
            raise GLTFFormatError(
                f"{path}: no skin joint for MANO joint '{mano_name}' (looked for "
                f"'{mapping.get(mano_name)}'; the skin has {list(skin.joint_names)})"
            )
        mano_of_skin[by_name[key]] = j
    mapped = np.flatnonzero(mano_of_skin >= 0)
    for k in np.flatnonzero(mano_of_skin < 0):
        p = skin.joint_parents[k]
        while p >= 0 and mano_of_skin[p] < 0:
            p = skin.joint_parents[p]
        if p >= 0:
            mano_of_skin[k] = mano_of_skin[p]
            continue
        # Flat hierarchy: by name (a finger's metacarpal moves with the wrist, its tip with
        # the distal joint), else the nearest bind position among the wrist and the joints
        # of the finger the name mentions (all mapped joints when it names none).
        name = _normalise(skin.joint_names[k])
        finger = next((f for f in _FINGER_WORDS if f in name), None)
        allowed = {0}
        if finger is not None:
            allowed |= set(FINGER_JOINTS[_FINGER_WORDS[finger]])
        if finger is not None and "metacarpal" in name:
            mano_of_skin[k] = 0  # MANO's tree has no finger metacarpals: rigid with the wrist
            continue
        if finger is not None and ("tip" in name or "end" in name):
            mano_of_skin[k] = FINGER_JOINTS[_FINGER_WORDS[finger]][2]
            continue
        cand = [m for m in mapped if finger is None or mano_of_skin[m] in allowed]
        d = np.linalg.norm(bind[cand, :3, 3] - bind[k, :3, 3], axis=1)
        mano_of_skin[k] = mano_of_skin[cand[int(np.argmin(d))]]
    joints16 = np.zeros((NUM_JOINTS, 3))
    for k in mapped:
        joints16[mano_of_skin[k]] = bind[k, :3, 3]
    num_v = len(skin.positions)
    weights = np.zeros((num_v, NUM_JOINTS))
    for c in range(skin.joints.shape[1]):
        np.add.at(weights, (np.arange(num_v), mano_of_skin[skin.joints[:, c]]), skin.weights[:, c])
    positions, faces = skin.positions, skin.faces
    if weld:
        key = np.round(positions / 1e-7).astype(np.int64)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        counts = np.bincount(inverse)
        merged_w = np.zeros((len(first), NUM_JOINTS))
        np.add.at(merged_w, inverse, weights)
        weights = merged_w / counts[:, None]
        positions = positions[first]
        faces = inverse[faces]
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                      & (faces[:, 0] != faces[:, 2])]  # fmt: skip
    if frame == "mano":
        rot, trans = _canonical_transform(joints16, side)
        positions = positions @ rot.T + trans
        joints16 = joints16 @ rot.T + trans
    regressor = np.zeros((NUM_JOINTS, len(positions)))
    for j in range(NUM_JOINTS):
        near = np.argsort(np.linalg.norm(positions - joints16[j], axis=1))[:24]
        regressor[j, near] = _regressor_row(positions, near, joints16[j])
    tips = fingertips_from_bones(positions, weights, joints16)
    zones = geometric_contact_zones(positions, faces, weights, joints16, side)
    return HandModel(
        v_template=positions,
        shapedirs=np.zeros((len(positions), 3, NUM_BETAS)),
        posedirs=np.zeros((len(positions), 3, 9 * (NUM_JOINTS - 1))),
        j_regressor=regressor,
        weights=weights,
        hands_components=np.eye(NUM_POSE),
        hands_mean=np.zeros(NUM_POSE),
        faces=faces,
        parents=MANO_PARENTS,
        fingertip_ids=tips,
        contact_ids=contact_ids_from_zones(zones),
        side=side,
        name=f"gltf:{path.stem}",
    )
