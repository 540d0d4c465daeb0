"""Under the defaults every term has a say in the variables it is there to drive.

The paper calls the SoG energy the main signal for the object; with E_t normalised by its
own area it had 0.1 % of the object-rotation gradient. Each term's gradient is that of the
objective with every other weight set to 0 (the terms are additive), reduced to the norm
over one variable group; its share is that norm over the sum of all terms' norms. (The 2D
joint term, in normalised image units, has about 0.1 % of the hand's gradients: open,
docs/OBJECTIVE.md.)
"""

import dataclasses

import equinox as eqx
import jax
import numpy as np
import pytest
from tracker_helpers import task_args

from grag_jax.config import load_config
from grag_jax.geometry import so3_exp
from grag_jax.objective import TERM_NAMES, stage3_objective
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import SequenceTracker

GROUPS = ("object_rotation", "object_translation", "object_scale", "hand_pose", "hand_translation")


@eqx.filter_jit
def _term_gradient(y, args, mask):
    only = eqx.tree_at(
        lambda w: tuple(getattr(w, t) for t in TERM_NAMES),
        args.weights,
        tuple(getattr(args.weights, t) * mask[i] for i, t in enumerate(TERM_NAMES)),
    )
    return jax.grad(stage3_objective)(y, args.replace(weights=only))


def _shares(tracker, config):
    norms = {t: {g: 0.0 for g in GROUPS} for t in TERM_NAMES}
    for k in range(tracker.num_windows):
        task = tracker.task(k, from_init=True)
        args = task_args(tracker, task, config)
        for i, t in enumerate(TERM_NAMES):
            g = _term_gradient(task.y0, args, np.eye(len(TERM_NAMES))[i])
            for group in GROUPS:
                norms[t][group] += float(np.linalg.norm(np.asarray(getattr(g, group))))
    out = {}
    for group in GROUPS:
        total = sum(norms[t][group] for t in TERM_NAMES)
        out[group] = {t: norms[t][group] / total for t in TERM_NAMES}
    print(out)
    return out


@pytest.fixture(scope="module")
def near_truth(tmp_path_factory):
    seq = generate_sequence(
        SynthConfig(
            object="printed_box", num_frames=9, width=320, height=240, noise="medium", seed=0
        ),
        tmp_path_factory.mktemp("share") / "box",
    )
    config = load_config()
    tracker = SequenceTracker(seq, None, config, mode="parallel")
    # Near convergence: the true pose with the object turned 5 degrees (the inputs keep
    # their medium noise). At the initialisation the translation errors (about 9 cm) make
    # the depth term the largest share of every object gradient (gradient_share.py).
    gt = np.load(seq / "gt" / "gt.npz", allow_pickle=True)
    turn = np.asarray(so3_exp(np.radians(5.0) * np.array([0.6, 0.0, 0.8])), np.float64)
    tracker.init = dataclasses.replace(
        tracker.init,
        object_R=turn @ gt["object_R"],
        object_t=gt["object_t"],
        object_scale=float(gt["object_scale"]),
        hand_pose=gt["hand_pose"],
        hand_global_orient=gt["hand_global_orient"],
        hand_transl=gt["hand_transl"],
    )
    return tracker, config, gt


@pytest.fixture(scope="module")
def shares(near_truth):
    tracker, config, _ = near_truth
    return _shares(tracker, config)


@pytest.fixture(scope="module")
def shares_hand_apart(near_truth):
    """The same with the hand 3 cm further from the object than the truth, in every frame."""
    tracker, config, gt = near_truth
    away = gt["hand_transl"] - gt["object_t"]
    away /= np.linalg.norm(away, axis=-1, keepdims=True)
    near = tracker.init
    tracker.init = dataclasses.replace(near, hand_transl=gt["hand_transl"] + 0.03 * away)
    try:
        return _shares(tracker, config)
    finally:
        tracker.init = near  # the other fixtures' state, whatever the order they run in


def test_sog_has_a_say_in_the_object(shares):
    # Measured here: 21.0 % of the object rotation (the depth term holds the rotation; with
    # its rotation gradient 12.8 %), 9.2 % of the translation, 3.3 % of the scale with the
    # colour kernel on chromaticity (on RGB, with depth's rotation gradient: 4.3 %, 5.2 %,
    # 13.8 %); with the previous "self" normalisation 0.1 % (docs/OBJECTIVE.md).
    assert shares["object_rotation"]["sog"] > 0.12
    assert shares["object_translation"]["sog"] > 0.04
    assert shares["object_scale"]["sog"] > 0.015


def test_every_term_has_a_say_where_it_should(shares):
    # Measured: silhouette 73 % of the object rotation (45 % beside depth's 39 % with the
    # depth term's rotation gradient), depth 40 % of its translation, smoothness 7 % of the
    # hand translation (RGB kernel: 48 / 43 %, 58 %, 8 %).
    assert shares["object_rotation"]["silhouette"] > 0.1
    assert shares["object_translation"]["depth"] > 0.1
    assert shares["hand_translation"]["depth"] > 0.1
    assert shares["hand_translation"]["smoothness"] > 0.02


def test_contact_pulls_a_hand_apart_and_not_one_that_touches(shares, shares_hand_apart):
    """Contact pulls the zone's closest vertex beyond 1 cm of the surface (the default): at the
    true grasp it has no say in the hand (a pull there is a bias), with the hand 3 cm apart
    it does (measured: 0 and 2.2 % of the hand translation, beside the 2D joints' 49 %; the
    previous closest-tenth form had 6 % at the truth)."""
    assert shares["hand_translation"]["contact"] == 0.0
    assert shares_hand_apart["hand_translation"]["contact"] > 0.01
