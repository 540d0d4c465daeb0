"""Load the official MANO_RIGHT.pkl / MANO_LEFT.pkl without chumpy.

The official files are Python-2 pickles in which several arrays are chumpy ``Ch`` objects and
the joint regressor is a ``scipy.sparse`` matrix. A restricted unpickler maps every ``chumpy``
class to a stand-in that keeps the pickled state (a ``Ch``'s value is its ``x`` entry), maps
``scipy.sparse`` classes to the installed scipy, allows numpy's reconstruction helpers, and
refuses everything else, so loading neither needs chumpy nor executes arbitrary code.

MANO's licence forbids redistribution: users point to their own copy.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import numpy as np

from ._model import (
    MANO_FINGERTIP_IDS,
    MANO_PARENTS,
    NUM_BETAS,
    NUM_JOINTS,
    NUM_POSE,
    HandModel,
    mirror_hand,
)
from ._rigging import contact_ids_from_zones, geometric_contact_zones

#: Keys every MANO pkl must hold.
REQUIRED_KEYS = (
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_table",
    "f",
)


class MANOFormatError(ValueError):
    """The file is not a MANO hand model (or is damaged)."""


class _ChumpyStandIn:
    """Holds the pickled state of a chumpy object; `value()` recovers its array."""

    def __init__(self, *args, **kwargs):
        self._state = {}
        self._args = args

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2:
            merged = {}
            for part in state:
                if isinstance(part, dict):
                    merged.update(part)
            state = merged
        self._state = state if isinstance(state, dict) else {"x": state}

    def value(self) -> np.ndarray:
        state = getattr(self, "_state", {})
        for key in ("x", "_x", "a"):
            if key in state:
                inner = state[key]
                return inner.value() if isinstance(inner, _ChumpyStandIn) else np.asarray(inner)
        raise MANOFormatError(
            f"a chumpy object has no stored value (state keys: {sorted(state)[:8]})"
        )


_ALLOWED_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("_codecs", "encode"),
    ("numpy", "dtype"),
    ("copy_reg", "_reconstructor"),
    ("copyreg", "_reconstructor"),
    ("__builtin__", "object"),
    ("builtins", "object"),
    ("__builtin__", "set"),
    ("builtins", "set"),
    ("__builtin__", "frozenset"),
    ("builtins", "frozenset"),
}


class _MANOUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStandIn
        if module.startswith("scipy.sparse"):
            import scipy.sparse

            if re.fullmatch(r"(csc|csr|coo|lil|dok|bsr|dia)_(matrix|array)", name):
                return getattr(scipy.sparse, name)
        if (module, name) in _ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load global {module}.{name}")


def _as_array(value, key: str, path: Path) -> np.ndarray:
    if isinstance(value, _ChumpyStandIn):
        value = value.value()
    if hasattr(value, "toarray"):  # scipy sparse
        value = value.toarray()
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MANOFormatError(f"{path}: field '{key}' is not numeric ({type(value)})") from exc


def read_mano_pkl(path: str | Path) -> dict[str, np.ndarray]:
    """The raw arrays of a MANO pkl (chumpy and sparse values converted to numpy)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = _MANOUnpickler(fh, encoding="latin1").load()
    except FileNotFoundError:
        raise
    except Exception as exc:
        raise MANOFormatError(f"{path}: not a readable MANO model pickle ({exc})") from exc
    if not isinstance(data, dict):
        raise MANOFormatError(
            f"{path}: expected a MANO model (a dict with {', '.join(REQUIRED_KEYS)}), "
            f"got a {type(data).__name__}"
        )
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise MANOFormatError(f"{path}: not a MANO hand model, missing field(s) {missing}")
    out = {}
    for key, value in data.items():
        if isinstance(value, str | bytes):
            continue
        try:
            out[key] = _as_array(value, key, path)
        except MANOFormatError:
            if key in REQUIRED_KEYS:
                raise
    return out


def _check(arrays: dict[str, np.ndarray], path: Path) -> int:
    v = arrays["v_template"]
    if v.ndim != 2 or v.shape[1] != 3:
        raise MANOFormatError(f"{path}: field 'v_template' must be [V, 3], got {v.shape}")
    n = v.shape[0]
    shapes = {
        "shapedirs": (n, 3, None),
        "posedirs": (n, 3, 9 * (NUM_JOINTS - 1)),
        "J_regressor": (NUM_JOINTS, n),
        "weights": (n, NUM_JOINTS),
        "kintree_table": (2, NUM_JOINTS),
    }
    for key, shape in shapes.items():
        got = arrays[key].shape
        wrong = len(got) != len(shape) or any(
            s is not None and s != g for s, g in zip(shape, got, strict=True)
        )
        if wrong:
            raise MANOFormatError(
                f"{path}: field '{key}' has shape {got}, expected "
                f"{tuple('any' if s is None else s for s in shape)} for a {n}-vertex hand"
            )
    f = arrays["f"]
    if f.ndim != 2 or f.shape[1] != 3:
        raise MANOFormatError(f"{path}: field 'f' must be [F, 3] triangles, got {f.shape}")
    return n


def load_mano_pkl(path: str | Path, side: str | None = None) -> HandModel:
    """A `HandModel` from an official MANO pkl (no chumpy needed).

    ``side`` defaults to the file name ("LEFT"/"RIGHT"); when it names the other side than the
    file, the model is mirrored (`mirror_hand`). Fingertips are MANO's vertices
    744, 320, 443, 554, 671 (thumb..pinky, HOLD's convention) on the 778-vertex topology;
    contact zones are `geometric_contact_zones`.
    """
    path = Path(path)
    arrays = read_mano_pkl(path)
    n = _check(arrays, path)
    parents = tuple(int(p) for p in arrays["kintree_table"][0])
    parents = (-1,) + parents[1:]
    if parents != MANO_PARENTS:
        raise MANOFormatError(
            f"{path}: field 'kintree_table' is not MANO's tree {MANO_PARENTS}, got {parents}"
        )
    shapedirs = arrays["shapedirs"]
    if shapedirs.shape[2] < NUM_BETAS:
        shapedirs = np.concatenate(
            [shapedirs, np.zeros((n, 3, NUM_BETAS - shapedirs.shape[2]))], axis=2
        )
    shapedirs = shapedirs[:, :, :NUM_BETAS]
    comps = arrays.get("hands_components", np.eye(NUM_POSE))
    mean = arrays.get("hands_mean", np.zeros(NUM_POSE))
    if comps.shape != (NUM_POSE, NUM_POSE) or mean.shape != (NUM_POSE,):
        raise MANOFormatError(
            f"{path}: fields 'hands_components'/'hands_mean' must be [45, 45]/[45], got "
            f"{comps.shape}/{mean.shape}"
        )
    stem = path.name.upper()
    file_side = "left" if "LEFT" in stem else "right"
    faces = arrays["f"].astype(np.int64)
    if n == 778:
        tips = MANO_FINGERTIP_IDS
    else:
        # Another topology: the vertex farthest along each distal bone.
        from ._gltf import fingertips_from_bones

        joints = arrays["J_regressor"] @ arrays["v_template"]
        tips = fingertips_from_bones(arrays["v_template"], arrays["weights"], joints)
    joints = arrays["J_regressor"] @ arrays["v_template"]
    zones = geometric_contact_zones(
        arrays["v_template"], faces, arrays["weights"], joints, file_side
    )
    model = HandModel(
        v_template=arrays["v_template"],
        shapedirs=shapedirs,
        posedirs=arrays["posedirs"],
        j_regressor=arrays["J_regressor"],
        weights=arrays["weights"],
        hands_components=comps,
        hands_mean=mean,
        faces=faces,
        parents=MANO_PARENTS,
        fingertip_ids=tips,
        contact_ids=contact_ids_from_zones(zones),
        side=file_side,
        name=f"mano-{file_side}",
    )
    if side is None or side == file_side:
        return model
    if side not in ("left", "right"):
        raise ValueError(f"load_mano_pkl: side must be 'left', 'right' or None, got {side!r}")
    return mirror_hand(model, name=f"mano-{side}-mirrored")
