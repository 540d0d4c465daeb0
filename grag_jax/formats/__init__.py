"""On-disk formats: the sequence folder (version 1) and 3D Gaussian Splatting PLY files.

See ``docs/FORMAT.md``.
"""

from ._example import example_gaussians, write_example_sequence
from ._gaussian_ply import GaussianCloud, GaussianPlyError, read_gaussian_ply, write_gaussian_ply
from ._io import (
    FormatError,
    atomic_path,
    json_safe,
    read_image,
    read_json,
    read_npz,
    require_regular_file,
    write_json,
    write_npz,
    write_png,
)
from ._layout import (
    FORMAT_NAME,
    FORMAT_VERSION,
    HOLD_LABELS,
    NUM_JOINTS,
    FrameBatch,
    GroundTruth,
    HandObjectState,
    Initialisation,
    SequenceMeta,
    frame_name,
)
from ._sequence import (
    SequenceReader,
    SequenceWriter,
    contact_flags,
    open_sequence,
    read_meta,
    window_starts,
    write_meta,
    write_sequence,
)
from ._validate import (
    MIN_GAUSSIANS,
    Problem,
    SequenceInvalidError,
    SequenceReport,
    check_sequence,
    require_valid,
    validate_sequence,
)

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "HOLD_LABELS",
    "NUM_JOINTS",
    "FormatError",
    "MIN_GAUSSIANS",
    "FrameBatch",
    "GaussianCloud",
    "GaussianPlyError",
    "GroundTruth",
    "HandObjectState",
    "Initialisation",
    "Problem",
    "SequenceInvalidError",
    "SequenceMeta",
    "SequenceReader",
    "SequenceReport",
    "SequenceWriter",
    "atomic_path",
    "check_sequence",
    "contact_flags",
    "frame_name",
    "json_safe",
    "open_sequence",
    "read_gaussian_ply",
    "read_image",
    "read_json",
    "read_meta",
    "read_npz",
    "require_regular_file",
    "require_valid",
    "validate_sequence",
    "window_starts",
    "write_example_sequence",
    "example_gaussians",
    "write_gaussian_ply",
    "write_json",
    "write_meta",
    "write_npz",
    "write_png",
    "write_sequence",
]
