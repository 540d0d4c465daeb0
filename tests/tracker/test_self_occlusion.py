"""The depth residuals without self-occluded points: zero at the truth of a grasp.

In a grasp many of the hand's front-facing vertices inside its mask lie behind other fingers,
and a mug's far inner wall lies behind its near wall; the depth map shows the nearer part
there, so the plain median residual is biased at the truth. ``terms.self_occlusion`` leaves
those points out by geometry (`grag_jax.geometry.occluded_by`: the hand's vertices against a
z-buffer of its surface samples, the object's Gaussians against themselves).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tracker_helpers import task_args

from grag_jax.config import load_config
from grag_jax.geometry import project_points, transform_points, vertex_normals
from grag_jax.objective import TERM_NAMES, hand_covered, stage3_frame_losses
from grag_jax.objective._variables import hand_world
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import SequenceTracker


@pytest.fixture(scope="module")
def exact_grasp(tmp_path_factory):
    cfg = SynthConfig(
        object="mug",
        num_frames=22,
        width=320,
        height=240,
        camera="orbit",
        occlusion="heavy",
        noise="none",
        seed=103,
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("occlusion") / "mug")


def _depth_losses(seq, occlusion: bool) -> np.ndarray:
    config = load_config(overrides=[f"terms.self_occlusion={str(occlusion).lower()}"])
    tracker = SequenceTracker(seq, None, config, mode="parallel")
    values = []
    for k in range(tracker.num_windows):
        task = tracker.task(k, from_init=True)  # exact inputs: the initialisation is the truth
        args = task_args(tracker, task, config)
        only_depth = eqx.tree_at(
            lambda w: tuple(getattr(w, t) for t in TERM_NAMES),
            args.weights,
            tuple(getattr(args.weights, t) * (t == "depth") for t in TERM_NAMES),
        )
        losses = stage3_frame_losses(task.y0, dataclasses.replace(args, weights=only_depth))
        values.append(np.asarray(losses)[np.asarray(task.data.valid)])
    return np.concatenate(values)


def test_self_occlusion_removes_the_depth_bias_at_the_truth(exact_grasp):
    plain = _depth_losses(exact_grasp, occlusion=False)
    seen = _depth_losses(exact_grasp, occlusion=True)
    assert np.all(np.isfinite(seen))
    # The plain medians are biased (measured: weighted frame losses up to 0.57, residuals of
    # centimetres); without the hidden points what is left is the exact depth map's pixel
    # rounding (measured: at most 8e-5).
    assert plain.max() > 0.1
    assert seen.max() < 0.1 * plain.max()


def test_the_hand_test_keeps_the_seen_vertices(exact_grasp):
    # The exact depth map is the nearest surface at each pixel: a front-facing hand vertex in
    # the hand's mask whose depth it matches is seen. The objective's test must keep those
    # (recall) and drop the rest (precision). Measured: recall 0.96, precision 0.98 with the
    # surface samples; against the vertices alone (spacing one edge, which spreads each
    # finger an edge past its outline) recall was 0.85, and on a hand near the camera two
    # thirds of the front-facing vertices were dropped, leaving the median to the outline.
    config = load_config()
    tracker = SequenceTracker(exact_grasp, None, config, mode="parallel")
    hand = tracker.models.hand
    kept = seen_and_kept = truly_seen = 0
    for k in range(tracker.num_windows):
        task = tracker.task(k, from_init=True)
        d = task.data
        verts, _ = hand_world(task.y0, d.hand_orient_ref, hand, task.hand_betas)
        for t in range(verts.shape[0]):
            f = jax.tree_util.tree_map(lambda a, t=t: a[t], d)
            uv, z, front = project_points(f.intrinsics, f.rotation_wc, f.translation_wc, verts[t])
            cam = transform_points(f.rotation_wc, f.translation_wc, verts[t])
            facing = jnp.sum((vertex_normals(verts[t], hand.faces) @ f.rotation_wc.T) * cam, -1) < 0
            px = jnp.clip(jnp.round(uv).astype(int), 0, jnp.asarray(f.hand_sdt.shape[::-1]) - 1)
            in_mask = f.hand_sdt[px[:, 1], px[:, 0]] < 0
            candidates = np.asarray(front & facing & in_mask)
            truth = np.asarray(jnp.abs(z - f.depth_map[px[:, 1], px[:, 0]]) < 0.004)
            hidden = np.asarray(
                hand_covered(
                    verts[t], uv, z, hand, f.intrinsics, f.rotation_wc, f.translation_wc, 0.01
                )
            )
            keep = candidates & ~hidden
            kept += keep.sum()
            seen_and_kept += (keep & truth).sum()
            truly_seen += (candidates & truth).sum()
    assert truly_seen > 1000
    assert seen_and_kept / truly_seen > 0.93
    assert seen_and_kept / kept > 0.95
