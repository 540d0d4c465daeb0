"""The synth and eval subcommands end to end on a tiny sequence."""

from __future__ import annotations

import json

from grag_jax.cli._main import main


def test_synth_then_eval_init(tmp_path, capsys):
    seq = tmp_path / "seq"
    rc = main(
        [
            "synth",
            "--object",
            "mug",
            "--frames",
            "4",
            "--width",
            "64",
            "--height",
            "48",
            "--out",
            str(seq),
            "--quiet",
            "--montage",
            str(tmp_path / "m.png"),
        ]
    )
    assert rc == 0
    assert (tmp_path / "m.png").is_file()
    assert "valid" in capsys.readouterr().out
    rc = main(
        [
            "eval",
            "init",
            "--gt",
            str(seq),
            "--out",
            str(tmp_path / "metrics.json"),
            "--icp-starts",
            "0",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "MPJPE[mm]" in out and "CD[cm2]" in out
    data = json.loads((tmp_path / "metrics.json").read_text())
    summary = data["sequences"]["seq (init)"]["summary"]
    assert summary["scale_err_pct"] >= 10.0  # the medium noise level's scale error
