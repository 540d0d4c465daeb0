"""The hand model a sequence's parameters refer to, from ``meta.json: hand_model``.

Tracking, evaluation, the viewer and online tracking all resolve the name here, so a sequence
that tracks also evaluates and shows with the same model.
"""

from __future__ import annotations

from pathlib import Path

from ._model import HandModel

__all__ = ["load_hand_model"]


def _model_path(name: str, root: str | Path | None) -> Path:
    path = Path(name).expanduser()
    if not path.is_absolute() and root is not None and (Path(root) / path).is_file():
        return Path(root) / path
    return path


def load_hand_model(name: str, side: str, *, root: str | Path | None = None) -> HandModel:
    """The `HandModel` named by ``name`` (a sequence's ``meta.hand_model``), a ``side`` hand.

    ``"procedural"`` (or ``"procedural-..."``) is grag_jax's built-in hand (`default_hand`);
    a path ending in ``.pkl`` is an official MANO file (mirrored when it is the other side), one
    ending in ``.glb``/``.gltf`` a rigged glTF hand (which must be a ``side`` hand). A relative
    path is looked up in ``root`` (the sequence folder) first, then in the working directory.
    Raises ValueError for any other name and for a glTF hand of the other side.
    """
    from ._gltf import GLTFFormatError, _infer_side, load_gltf_hand, read_gltf_skin
    from ._mano_pkl import load_mano_pkl
    from ._procedural import default_hand

    if name == "procedural" or name.startswith("procedural-"):
        return default_hand(side)
    lower = name.lower()
    if lower.endswith(".pkl"):
        return load_mano_pkl(_model_path(name, root), side=side)
    if lower.endswith((".glb", ".gltf")):
        path = _model_path(name, root)
        skin = read_gltf_skin(path)
        try:
            file_side = _infer_side(path, skin)
        except GLTFFormatError:
            file_side = side  # the names do not say: take the sequence's word for it
        if file_side != side:
            raise ValueError(
                f"meta.json: field 'hand_model' is a {file_side} glTF hand ({name}); the "
                f"sequence's hand_side is {side!r}"
            )
        return load_gltf_hand(path, side=side)
    raise ValueError(
        f"meta.json: field 'hand_model' is {name!r}; expected 'procedural' or a path to a "
        "MANO .pkl or a glTF .glb/.gltf hand"
    )
