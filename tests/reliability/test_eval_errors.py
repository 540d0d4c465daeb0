"""eval: every error is one line, one bad sequence does not abort the others, any mesh."""

import json
import shutil

import numpy as np
import pytest


@pytest.fixture(scope="module")
def gt_sequence(tmp_path_factory):
    from grag_jax.cli import main

    seq = tmp_path_factory.mktemp("evalseq") / "mug"
    args = ["synth", "--object", "mug", "--frames", "4", "--width", "64", "--height", "48"]
    assert main([*args, "--out", str(seq), "--quiet"]) == 0
    return seq


def _strict(path):
    def refuse(token):
        raise ValueError(token)

    return json.loads(path.read_text(), parse_constant=refuse)


def test_init_writes_into_the_sequence_only_when_asked(gt_sequence, tmp_path, cli):
    before = sorted(p.name for p in gt_sequence.iterdir())
    code, text = cli("eval", "init", "--gt", gt_sequence)
    assert code == 0 and "MPJPE" in text and "report:" not in text
    assert sorted(p.name for p in gt_sequence.iterdir()) == before
    code, _ = cli("eval", "init", "--gt", gt_sequence, "--out", tmp_path / "m.json")
    assert code == 0
    _strict(tmp_path / "m.json")  # valid JSON: no NaN tokens


def test_untextured_ply_ground_truth_mesh(gt_sequence, tmp_path, cli):
    import trimesh

    seq = shutil.copytree(gt_sequence, tmp_path / "ply")
    meta = json.loads((seq / "meta.json").read_text())
    mesh = trimesh.load(seq / meta["gt_object_mesh"], force="mesh", process=False)
    plain = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    plain.export(seq / "gt" / "plain.ply")
    meta["gt_object_mesh"] = "gt/plain.ply"
    (seq / "meta.json").write_text(json.dumps(meta))
    code, ply_text = cli("eval", "init", "--gt", seq)
    assert code == 0
    code, obj_text = cli("eval", "init", "--gt", gt_sequence)
    # Same geometry, same scores, whatever the file type.
    assert ply_text.splitlines()[2].split()[1:] == obj_text.splitlines()[2].split()[1:]


def test_bad_results_are_reported_and_skipped(gt_sequence, tmp_path, cli):
    from grag_jax.evaluation import result_from_initialisation, save_result

    good = save_result(tmp_path / "good", result_from_initialisation(gt_sequence))
    arrays = dict(np.load(good))
    nan = tmp_path / "nan" / "result.npz"
    nan.parent.mkdir()
    arrays_nan = {**arrays, "object_t": arrays["object_t"] * np.nan}
    np.savez(nan, **arrays_nan)
    short = tmp_path / "short" / "result.npz"
    short.parent.mkdir()
    np.savez(short, **{k: (v[:2] if v.ndim and v.shape[0] == 4 else v) for k, v in arrays.items()})
    trunc = tmp_path / "trunc" / "result.npz"
    trunc.parent.mkdir()
    trunc.write_bytes(good.read_bytes()[:300])
    nogt = shutil.copytree(gt_sequence, tmp_path / "nogt")
    shutil.rmtree(nogt / "gt")
    meta = json.loads((nogt / "meta.json").read_text())
    meta.pop("gt_object_mesh", None)
    (nogt / "meta.json").write_text(json.dumps(meta))
    results = [good.parent, nan, short, trunc, tmp_path / "missing", good.parent]
    seqs = [gt_sequence] * 5 + [nogt]
    code, text = cli("eval", *results, "--gt", *seqs, "--out", tmp_path / "metrics.json")
    assert code == 1, text
    assert "Traceback" not in text
    assert "non-finite" in text and "has 4" in text and "not a readable NPZ" in text
    assert "no such folder or file" in text and "no ground truth" in text
    report = _strict(tmp_path / "metrics.json")
    assert len(report["sequences"]) == 1 and len(report["errors"]) == 5
    assert report["mean"]["num_sequences"] == 1
