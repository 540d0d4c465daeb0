"""Small sequences shared by the reliability tests (written once per session, copied per test)."""

import shutil

import pytest

from grag_jax.formats import write_example_sequence


@pytest.fixture(scope="session")
def example_sequence(tmp_path_factory):
    """A valid 64x48, 9-frame example sequence (do not modify: use ``sequence_copy``)."""
    return write_example_sequence(
        tmp_path_factory.mktemp("rel") / "seq", num_frames=9, width=64, height=48
    )


@pytest.fixture
def sequence_copy(example_sequence, tmp_path):
    """A private copy of the example sequence, free to break."""
    return shutil.copytree(example_sequence, tmp_path / "seq")


@pytest.fixture
def cli(capsys):
    """``cli(*argv)`` runs ``grag-jax ARGV`` in-process: (exit code, stdout + stderr)."""
    from grag_jax.cli import main

    def run(*argv):
        code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        return code, captured.out + captured.err

    return run
