"""Each term's share of the gradient of each variable group, at the initialisation and tracked.

    python benchmarks/gradient_share.py SEQ [SEQ ...] [--result RUNS_DIR] [--set key=value ...]

For every window of every sequence the objective's gradient is split by term (the total with
all other weights set to zero: the terms are additive, so the split is exact) and reduced to
the Euclidean norm over each variable group: object rotation, translation and scale; hand
articulation, orientation, translation and scale. A term's share of a group is its norm over
the sum of all terms' norms for that group (a share, not a fraction of the total gradient,
which can cancel). Printed per sequence and as the mean over windows, at the initialisation
and, with ``--result``, at the tracked solution ``RUNS_DIR/<name>/result.npz``. The magnitude
of each term's weighted value is printed beside it. Prints a table and JSON (units: share in
%, value in objective units).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GROUPS = (
    ("obj_rot", "object_rotation"),
    ("obj_trans", "object_translation"),
    ("obj_scale", "object_scale"),
    ("hand_pose", "hand_pose"),
    ("hand_orient", "hand_orient"),
    ("hand_trans", "hand_translation"),
    ("hand_scale", "hand_scale"),
    ("depth_scale", "depth_scale"),
)


def _term_gradient(y, args, mask):
    """Gradient of the total with each term's weight multiplied by ``mask`` (one per term)."""
    import equinox as eqx
    import jax

    from grag_jax.objective import TERM_NAMES, stage3_objective

    w = args.weights
    scaled = eqx.tree_at(
        lambda w: tuple(getattr(w, t) for t in TERM_NAMES),
        w,
        tuple(getattr(w, t) * mask[i] for i, t in enumerate(TERM_NAMES)),
    )
    return jax.grad(stage3_objective)(y, args.replace(weights=scaled))


_JITTED: dict = {}


def _jitted():
    """One compiled gradient and one compiled breakdown for every window (shapes are shared)."""
    if not _JITTED:
        import equinox as eqx

        from grag_jax.objective import stage3_objective_with_terms

        _JITTED["grad"] = eqx.filter_jit(_term_gradient)
        _JITTED["terms"] = eqx.filter_jit(stage3_objective_with_terms)
    return _JITTED["grad"], _JITTED["terms"]


def _window_shares(task, models, weights, objective_config):
    """{term: {group: gradient norm}}, {term: weighted value} of one window task."""
    import jax.numpy as jnp

    from grag_jax.objective import TERM_NAMES, ObjectiveArgs

    args = ObjectiveArgs(
        data=task.data,
        object_sog=task.object_sog,
        object_shape=task.object_shape,
        hand=models.hand,
        hand_betas=task.hand_betas,
        weights=weights,
        config=objective_config,
        other_hand_model=models.other_hand,
        other_hand_betas=task.other_hand_betas,
    )
    grad_of, breakdown = _jitted()
    _, terms = breakdown(task.y0, args)
    norms = {}
    for i, term in enumerate(TERM_NAMES):
        mask = jnp.zeros(len(TERM_NAMES)).at[i].set(1.0)
        g = grad_of(task.y0, args, mask)
        norms[term] = {
            name: float(jnp.linalg.norm(jnp.ravel(getattr(g, field)))) for name, field in GROUPS
        }
    return norms, {t: float(v) for t, v in terms.items()}


def _tasks(seq: Path, config, result_path: Path | None):
    """Window tasks from the initialisation or, with a result, from the tracked estimates."""
    from grag_jax.evaluation import load_result
    from grag_jax.tracker import SequenceTracker

    tracker = SequenceTracker(seq, None, config, mode="parallel")
    if result_path is not None:
        res = load_result(result_path)
        for key in ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl"):
            tracker.init = dataclasses.replace(tracker.init, **{key: np.asarray(getattr(res, key))})
        tracker.init = dataclasses.replace(
            tracker.init, object_scale=float(res.object_scale), hand_scale=float(res.hand_scale)
        )
    tasks = [tracker.task(k, from_init=True) for k in range(tracker.num_windows)]
    summary = None if result_path is None else result_path / "result.json"
    if summary is not None and summary.is_file():
        # The tracked point reads the depth map with the scale the tracker estimated.
        import equinox as eqx
        import jax.numpy as jnp

        scale = float(json.loads(summary.read_text()).get("depth_scale", 1.0))
        tasks = [
            eqx.tree_at(lambda t: t.y0.depth_scale, t, jnp.asarray(scale, t.y0.depth_scale.dtype))
            for t in tasks
        ]
    return tasks, tracker.models


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--result", default=None, help="RUNS_DIR with <name>/result.npz")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", default=None, help="write the figures here too")
    parser.add_argument("--norms", action="store_true", help="also print the gradient norms")
    args = parser.parse_args(argv)

    from grag_jax.config import load_config
    from grag_jax.formats import validate_sequence
    from grag_jax.objective import TERM_NAMES
    from grag_jax.tracker import loss_weights, objective_config

    # Bad input is reported in one line before any compute.
    for seq in args.sequences:
        problems = validate_sequence(seq)
        if problems:
            print(f"{seq}: not a valid sequence: {problems[0]}")
            return 2
        if args.result and not (Path(args.result) / Path(seq).name / "result.npz").is_file():
            print(f"{Path(args.result) / Path(seq).name / 'result.npz'}: no tracked result")
            return 2
    config = load_config(overrides=args.overrides)
    weights, ocfg = loss_weights(config), objective_config(config)
    report = {}
    for point in ("init",) + (("tracked",) if args.result else ()):
        acc = {t: {g: [] for g, _ in GROUPS} for t in TERM_NAMES}
        raw = {t: {g: [] for g, _ in GROUPS} for t in TERM_NAMES}
        values = {t: [] for t in TERM_NAMES}
        for seq in map(Path, args.sequences):
            rpath = Path(args.result) / seq.name if point == "tracked" else None
            tasks, models = _tasks(seq, config, rpath)
            for task in tasks:
                norms, vals = _window_shares(task, models, weights, ocfg)
                for g, _ in GROUPS:
                    total = sum(norms[t][g] for t in TERM_NAMES) or 1.0
                    for t in TERM_NAMES:
                        acc[t][g].append(100.0 * norms[t][g] / total)
                        raw[t][g].append(norms[t][g])
                for t in TERM_NAMES:
                    values[t].append(vals[t])
        share = {t: {g: float(np.mean(v)) for g, v in acc[t].items()} for t in TERM_NAMES}
        report[point] = {
            "share_pct": share,
            "mean_weighted_value": {t: float(np.mean(values[t])) for t in TERM_NAMES},
            "mean_gradient_norm": {
                t: {g: float(np.mean(v)) for g, v in raw[t].items()} for t in TERM_NAMES
            },
        }
        head = f"{point:10s}" + "".join(f"{g:>12s}" for g, _ in GROUPS) + f"{'value':>12s}"
        print(head)
        for t in TERM_NAMES:
            row = "".join(f"{share[t][g]:11.1f}%" for g, _ in GROUPS)
            print(f"{t:10s}{row}{report[point]['mean_weighted_value'][t]:12.3g}")
        if args.norms:
            print("gradient norms (objective units per variable unit)")
            for t in TERM_NAMES:
                row = "".join(
                    f"{report[point]['mean_gradient_norm'][t][g]:12.3g}" for g, _ in GROUPS
                )
                print(f"{t:10s}{row}")
    out = {
        "benchmark": "gradient_share",
        "units": {
            "share_pct": "% of the sum of term gradient norms per group",
            "value": "objective units",
            "gradient_norm": "objective units per metre / radian / unit scale",
        },
        "sequences": [str(s) for s in args.sequences],
        "overrides": args.overrides,
        "report": report,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
