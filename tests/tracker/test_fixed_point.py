"""With exact inputs the truth is (nearly) a fixed point of the tracker; the unbiased depth
term and the silhouette's outline offset are what make it so."""

import sys
from pathlib import Path

import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.evaluation import evaluate_sequence
from grag_jax.formats import open_sequence
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import track_sequence

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def exact_sequence(tmp_path_factory):
    cfg = SynthConfig(
        object="printed_box", num_frames=9, width=320, height=240, noise="none", seed=0
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("exact") / "box")


def _drift(seq, overrides, mode="parallel"):
    config = load_config(overrides=["window.steps=60", *overrides])
    result = track_sequence(seq, None, config, mode=mode)
    s = evaluate_sequence(result.state, seq, icp_random_starts=0)
    return s["summary"], result


@pytest.mark.parametrize("mode", ["sequential", "parallel"])
def test_exact_inputs_stay_at_the_truth(exact_sequence, mode):
    summary, result = _drift(exact_sequence, [], mode)
    assert np.all(np.isfinite(result.state.object_t))
    # Measured on this sequence (float32), sequential / parallel: CD_h 0.12 / 0.13 cm^2,
    # translation 1.4 / 1.6 mm, rotation 0.78 / 1.14 deg, MPJPE 0.92 / 0.92 mm, scale 0.25 /
    # 0.19 %, with the depth map's scale estimated (it ends at 0.999 / 1.000; read as
    # metric, translation was 0.8 / 1.0 mm). Sequential mode (the paper's rates but for the
    # scales', x 3: rotation 1.03 against 1.05 deg, translation 3.3 mm either way, float32,
    # measured with the silhouette's earlier 3x3 outline normal) is
    # held to the method issue's bounds, MPJPE with 10 % margin for float64 (docs/OBJECTIVE.md).
    # Parallel mode's object rates are three times the paper's (README, "Modes"); AdamW's
    # steps near an optimum scale with the rate,
    # not with the gradient, so the object wanders further along the objective's flat
    # directions and the hand follows it through contact: rotation within 1.5 deg, MPJPE
    # within 1.25 mm. Without the silhouette's outline offset the object grew by 3.3 % and
    # moved 2.3 mm. With the colour kernel on chromaticity (the default since; RGB above) this
    # small printed box ends at rotation 0.98 / 1.61 deg (float32; float64 parallel 1.68),
    # while on the 640x480 exact suite parallel rotation went 1.94 -> 1.39 deg and the noisy
    # suite improved too (docs/OBJECTIVE.md, "The colour kernel compares chromaticity"). So
    # parallel mode is held to 2 deg here.
    # Since contact pulls only a hand clearly apart from the object (its closest vertex beyond
    # 1 cm, the default), the 640x480 exact suite's translation went 2.6 -> 1.8 mm and MPJPE
    # 1.43 -> 0.95 mm, sequential, while this 320x240 box went 1.0 -> 3.0 / 1.4 -> 3.5 mm
    # (float64, sequential / parallel): the old pull of its closest tenth onto the surface
    # held the depth map's scale at 1.000, and without it the scale settles at 0.995, where
    # a small bias of the hand's image size puts it (docs/OBJECTIVE.md, "The truth as a
    # fixed point"). So this sequence is held to 4 mm.
    # With the silhouette's contour on 64 cells (default since; its outline estimate is then
    # unbiased on this box, the next test) the 640x480 exact suite's rotation went 1.17 ->
    # 0.98 deg sequential, within the method issue's 1 deg, while this box went 0.84 -> 1.00
    # / 1.70 -> 1.63 deg (float64; 0.96 -> 1.05 sequential in float32; 56 cells: 1.01 / 1.99):
    # on 9 frames the rotation scatters by about 0.15 deg with the contour's cells, and what
    # pulls it is not the outline (without SoG too: 0.95). So sequential mode is held to
    # 1.1 deg here and the suite figure to the bound (docs/OBJECTIVE.md).
    # The hand pose smoothness (default since; the generator's grasps close within about five
    # frames, so at the truth the articulation prior pulls) took this box from 3.6 / 2.7 to
    # 4.3 / 3.7 mm (float64, sequential / parallel) while the 640x480 exact suite stayed
    # within the 2 mm (1.0 / 1.3 mm; docs/OBJECTIVE.md, "Smoothness"): 4.5 mm here.
    # The hand silhouette's vertices on the outline of the whole projected hand
    # (`terms.hand_outline = "exposed"`, default since; the next test but one) took this box
    # from 4.1 / 2.6 to 1.6 / 1.7 mm (float32, sequential / parallel, the sequence as
    # `grag-jax synth` writes it; generated under this suite's float64 its pixels differ
    # slightly: 1.7 / 1.3 mm): the grid test's vertices inside the silhouette had pulled
    # the hand, and the depth map's scale after it, nearer the camera (docs/OBJECTIVE.md,
    # "The truth as a fixed point"). So the 2 mm holds here again in sequential mode.
    # Parallel windows' hand articulation and translation rates three times the paper's
    # (default since; README, "Modes") took this box from 1.7 to 2.5 mm (MPJPE 0.90 mm),
    # the same wander along flat directions as the object's rates above, while the 640x480
    # exact suite stayed at 0.8 mm (parallel; MPJPE 0.39 -> 0.41 mm, rotation 0.97 -> 0.78
    # deg). So parallel mode is held to 3 mm here and the suite figure to the 2 mm.
    assert summary["cd_h_sq_cm2"] < 0.5, summary
    assert summary["trans_err_mm"] < (2.0 if mode == "sequential" else 3.0), summary
    assert summary["rot_err_deg"] < (1.1 if mode == "sequential" else 2.0)
    # With the depth term's self-occlusion test (default since) sequential MPJPE on this small
    # sequence measured 1.18 mm (0.97 without it), while the 640x480 exact suite's went 2.05
    # -> 1.67 mm (docs/OBJECTIVE.md, "The truth as a fixed point"): both modes within 1.25.
    assert summary["mpjpe_mm"] < 1.25
    assert summary["scale_err_pct"] < 1.0


def test_the_silhouette_outline_lies_on_the_mask_boundary_at_the_truth(exact_sequence):
    # The L1 silhouette term drives the median of Phi + d over the contour to 0, so an
    # unbiased outline estimate has that median at 0 at the truth. Measured on this sequence
    # (float32; `benchmarks/contour_offsets.py`): 0.14 px outside at 48 cells (the previous
    # default), -0.01 px at 64; finer grids begin to leave holes in the footprint, interior
    # Gaussians counted as contour (docs/OBJECTIVE.md, "Silhouette").
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import contour_offsets
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    config = load_config()
    default = config.terms.contour_grid
    found = contour_offsets.offsets(exact_sequence, config, [48, default])
    assert found[48]["median_px"] > 0.1
    assert abs(found[default]["median_px"]) < 0.5 * found[48]["median_px"]
    assert found[default]["deeper_than_3px"] <= 0.01 * found[default]["points"]


def test_the_hand_outline_lies_on_the_mask_boundary_at_the_truth(exact_sequence):
    # The hand's silhouette vertices on the footprint grid's outline include some inside the
    # silhouette: a fan folded over (a finger's side seen edge-on), or a vertex another part
    # of the hand covers. Their median read -0.09 px at the truth on this box (float32), and
    # the L1 term pulled the hand, whose scale is held, nearer the camera. Dropping the
    # folded fans ("fan") reads -0.06 px, keeping only the vertices on the outline of the
    # whole projected hand ("exposed", the default) -0.02 px with 80 % of the points, none
    # of them 3 px inside (35 before; docs/OBJECTIVE.md, "Silhouette").
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import contour_offsets
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    found = contour_offsets.hand_offsets(exact_sequence, load_config())
    grid, fan, exposed = found["grid"], found["fan"], found["exposed"]
    assert grid["median_px"] < -0.07
    assert abs(fan["median_px"]) < 0.8 * abs(grid["median_px"])
    assert fan["deeper_than_3px"] < grid["deeper_than_3px"]
    assert abs(exposed["median_px"]) < 0.6 * abs(grid["median_px"])
    assert exposed["deeper_than_3px"] < 0.1 * grid["deeper_than_3px"]
    assert exposed["points"] > 0.75 * grid["points"]


def test_the_outline_normal_looks_past_its_neighbours_on_a_curved_outline(tmp_path):
    # A contour cell's normal from its 3x3 neighbours alone takes a few directions; tilted
    # against a curved outline it lets a neighbour along the outline lead the cell's point,
    # and the estimate overshoots the mask at the truth (this bottle: 0.23 px with reach 1,
    # 0.15 px with the default 2, float32; the 640x480 exact suite's bottle 0.29 / 0.17 and
    # banana 0.44 / 0.25 px), which pulls the object's scale down (docs/OBJECTIVE.md,
    # "Silhouette").
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import contour_offsets
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    cfg = SynthConfig(object="bottle", num_frames=9, width=320, height=240, noise="none", seed=0)
    seq = generate_sequence(cfg, tmp_path / "bottle")
    config = load_config()
    grid = config.terms.contour_grid
    narrow = contour_offsets.offsets(seq, config, [grid], normal_reach=1)[grid]
    default = contour_offsets.offsets(seq, config, [grid])[grid]
    assert narrow["median_px"] > 0.15
    assert 0.0 < default["median_px"] < 0.75 * narrow["median_px"]
    assert default["deeper_than_3px"] <= 0.01 * default["points"]


@pytest.mark.slow  # a second compile of the window solver (another static switch)
def test_without_the_outline_offset_the_object_grows(exact_sequence):
    summary, result = _drift(exact_sequence, ["terms.contour_offset=false"])
    truth = open_sequence(exact_sequence).ground_truth()
    # The contour Gaussians sit up to a cell inside the outline: the L1 term inflates the object.
    assert result.state.object_scale > 1.02 * truth.object_scale
    assert summary["scale_err_pct"] > 2.0
