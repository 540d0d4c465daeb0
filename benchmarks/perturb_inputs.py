"""Copies of suite sequences with a camera estimator's and a colour cast's errors added.

    python benchmarks/perturb_inputs.py --suite DIR --out DIR_ERR [--only NAME ...]
        [--white-balance 0.1] [--focal-error 0.05] [--camera-rotation 0.2]
        [--camera-translation 0.002] [--seed 0]

The generator's cameras are exact and its images show the asset's colours (docs/SYNTH.md).
This writes a copy of each sequence of ``--suite`` with, per sequence: every RGB channel
times ``1 + u``, ``u`` uniform in +-``--white-balance``; the focal lengths times ``1 +-
--focal-error`` (the sign drawn per sequence); every frame's world-to-camera rotation and
translation off by ``--camera-rotation`` degrees and ``--camera-translation`` metres (std per
axis, per frame). The ground truth is unchanged (`grag_jax.synth.perturb_inputs`; what each
copy got is in ``DIR_ERR/<name>/input_errors.json``). Then, for instance, ``python
benchmarks/ablation.py --suite DIR_ERR --out RUNS --mode parallel --cpu-devices 2 --only
... --configs full no_sog`` (README, "Inputs the suite does not have").
"""

from __future__ import annotations

import argparse
import sys
import zlib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _suite_copies import copy_parser, suite_entries  # noqa: E402

from grag_jax.synth import InputErrors, perturb_inputs  # noqa: E402


def draw_errors(name: str, args: argparse.Namespace) -> tuple[InputErrors, int]:
    """One sequence's errors, drawn from ``--seed`` and the sequence's name (so a copy does
    not depend on which other sequences are copied), and the seed of its camera jitter."""
    seed = zlib.crc32(name.encode()) ^ args.seed
    rng = np.random.default_rng(seed)
    gains = 1.0 + rng.uniform(-args.white_balance, args.white_balance, size=3)
    sign = rng.choice([-1.0, 1.0])
    errors = InputErrors(
        white_balance=tuple(float(g) for g in gains),
        focal_factor=1.0 + sign * args.focal_error,
        camera_rotation_deg=args.camera_rotation,
        camera_translation_m=args.camera_translation,
    )
    return errors, int(rng.integers(2**31))


def main(argv=None) -> int:
    parser = copy_parser(__doc__.splitlines()[0])
    parser.add_argument("--white-balance", type=float, default=0.0, help="largest gain error")
    parser.add_argument("--focal-error", type=float, default=0.0, help="relative focal error")
    parser.add_argument("--camera-rotation", type=float, default=0.0, help="degrees per axis")
    parser.add_argument("--camera-translation", type=float, default=0.0, help="metres per axis")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not 0.0 <= args.white_balance < 1.0 or not 0.0 <= args.focal_error < 1.0:
        print("--white-balance and --focal-error: expected values in [0, 1)", file=sys.stderr)
        return 2
    if args.camera_rotation < 0 or args.camera_translation < 0:
        print("--camera-rotation and --camera-translation: expected values >= 0", file=sys.stderr)
        return 2
    suite, out = Path(args.suite), Path(args.out)
    names = suite_entries(suite, args.only)
    if names is None:
        return 2
    for name in names:
        errors, seed = draw_errors(name, args)
        try:
            perturb_inputs(suite / name, out / name, errors, seed=seed)
        except (OSError, ValueError) as error:
            # A damaged sequence or a full disk: one line, no traceback.
            print(f"{suite / name}: {error}", file=sys.stderr)
            return 2
        gains = ", ".join(f"{g:.3f}" for g in errors.white_balance)
        print(f"{name}: gains ({gains}), focal x {errors.focal_factor:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
