"""Small file helpers shared by readers and writers: atomic writes, PNG and NPZ I/O."""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np


class FormatError(ValueError):
    """A file that does not hold what the format says; the message names file and field."""


def require_regular_file(path: str | Path) -> Path:
    """``path`` if it is a regular file; else `FormatError` (missing, a folder, a pipe...).

    Opening a named pipe or a device for reading can block for ever or never end, so every
    reader checks first and refuses anything that is not a plain file.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FormatError(f"{path}: file not found") from None
    except OSError as err:
        raise FormatError(f"{path}: cannot read ({err.strerror})") from None
    if stat.S_ISDIR(mode):
        raise FormatError(f"{path}: is a folder, expected a file")
    if not stat.S_ISREG(mode):
        raise FormatError(f"{path}: not a regular file (a named pipe, socket or device?)")
    return path


def json_safe(data: Any) -> Any:
    """``data`` with every non-finite float replaced by None (JSON ``null``).

    JSON has no NaN or infinity; Python's ``json`` writes the non-standard tokens ``NaN`` and
    ``Infinity`` that most readers reject, so outputs store a missing number as ``null``.
    """
    if isinstance(data, float | np.floating):
        return float(data) if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: json_safe(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_safe(v) for v in data]
    if isinstance(data, np.ndarray):
        return json_safe(data.tolist())
    if isinstance(data, np.integer):
        return int(data)
    if isinstance(data, np.bool_):
        return bool(data)
    return data


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` and move it into place only on success.

    A crash or an exception leaves either the old file or no file, never half of a new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_json(path: str | Path, data: Any) -> None:
    """Write valid JSON atomically, indented for people to read (non-finite numbers: null)."""
    text = json.dumps(json_safe(data), indent=2, sort_keys=False, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n")


def read_json(path: str | Path) -> Any:
    """Read JSON with an error that names the file."""
    require_regular_file(path)
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as err:
        raise FormatError(f"{path}: file not found") from err
    except UnicodeDecodeError as err:
        raise FormatError(f"{path}: not UTF-8 text ({err.reason})") from err
    except json.JSONDecodeError as err:
        raise FormatError(f"{path}: not valid JSON ({err})") from err
    except OSError as err:
        raise FormatError(f"{path}: cannot read ({err.strerror})") from err


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write an uncompressed NPZ atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **{k: np.asarray(v) for k, v in arrays.items()})


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Read every array of an NPZ (no pickles) with an error that names the file."""
    require_regular_file(path)
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an .npz archive")
        with data:
            return {key: data[key] for key in data.files}
    except FileNotFoundError as err:
        raise FormatError(f"{path}: file not found") from err
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        raise FormatError(f"{path}: not a readable NPZ archive ({err})") from err


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write an 8-bit PNG atomically; RGB input (H, W, 3) is stored as RGB."""
    import cv2

    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    with atomic_path(path) as tmp:
        ok, encoded = cv2.imencode(Path(path).suffix or ".png", image)
        if not ok:
            raise FormatError(f"{path}: could not encode image")
        tmp.write_bytes(encoded.tobytes())


def read_image(path: str | Path, *, color: bool | None) -> np.ndarray:
    """Read an image as RGB (H, W, 3) (``color=True``), one channel (H, W) (``False``), or
    exactly as stored (``None``: channels and bit depth untouched, colour in RGB order)."""
    import cv2

    require_regular_file(path)
    flag = cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED
    image = cv2.imread(str(path), flag)
    if image is None:
        raise FormatError(f"{path}: missing or not a readable image")
    if image.ndim == 3 and image.shape[2] >= 3 and color is not False:
        return cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB)
    if image.ndim == 3 and color is False:
        image = image[..., 0]
    return image
