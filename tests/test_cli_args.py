"""The command line refuses bad arguments and paths at once, before the heavy imports, and
documents itself (``--version``, defaults and the evaluate columns in ``--help``)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from safe_rmm import __version__, cli_args
from safe_rmm.cli import main


def test_names_match_the_registries():
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.registry import CONTROLLERS
    from safe_rmm.env.noise import NOISES
    from safe_rmm.eval.evaluate import NOISE_MODELS
    from safe_rmm.methods import LEARNED, METHODS
    from safe_rmm.settings import SCENARIO_NAMES

    assert cli_args.NOISES == tuple(sorted(NOISES))
    assert cli_args.PAPER_NOISES == NOISE_MODELS  # reproduce's default columns
    assert cli_args.CONTROLLERS == tuple(sorted(CONTROLLERS))
    assert cli_args.POLICIES == tuple(sorted(SCRIPTED))
    assert cli_args.METHODS == tuple(sorted(METHODS))
    assert cli_args.LEARNED == LEARNED
    assert cli_args.SCENARIOS == SCENARIO_NAMES


BAD_COUNTS = [
    (["evaluate", "--episodes", "-3"], "--episodes: must be >= 1, got -3"),
    (["evaluate", "--episodes", "0"], "--episodes: must be >= 1, got 0"),
    (["evaluate", "--workers", "0"], "--workers: must be >= 1, got 0"),
    (["evaluate", "--workers", "-2"], "--workers: must be >= 1, got -2"),
    (["evaluate", "--seed", "-1"], "--seed: must be >= 0"),
    (["evaluate", "--episodes", "x"], "expected an integer, got 'x'"),
    (["train", "--method", "mp", "--workers", "0"], "--workers: must be >= 1"),
    (["train", "--method", "mp", "--episodes", "0"], "--episodes: must be >= 1"),
    (["reproduce", "--seeds", "0"], "--seeds: must be >= 1"),
    (["demo", "--mpc-episodes", "0"], "--mpc-episodes: must be >= 1"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_COUNTS)
def test_bad_counts_are_refused(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_bad_paths_are_refused_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = [
        (["evaluate", "--out", str(a_file)], "exists and is not a directory"),
        (["train", "--method", "mp", "--out", str(a_file)], "exists and is not a directory"),
        (["reproduce", "--out", str(a_file)], "exists and is not a directory"),
        (["evaluate", "--out", str(a_file / "sub")], "is a file, not a directory"),
        (["render", "--out", str(tmp_path)], "is a directory (expected a .gif file path)"),
        (["render", "--out", str(tmp_path / "ep.png")], "expected a .gif file path"),
        (
            ["evaluate", "--out", str(tmp_path / "e"), "--config", str(tmp_path)],
            "--config " + str(tmp_path) + ": is a directory",
        ),
        (
            ["evaluate", "--out", str(tmp_path / "e"), "--config", str(tmp_path / "no.toml")],
            "does not exist",
        ),
        (
            ["evaluate", "--out", str(tmp_path / "e"), "--run", str(tmp_path / "none")],
            "--run " + str(tmp_path / "none") + ": not a directory",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_argument_errors_come_before_the_heavy_imports(tmp_path):
    code = (
        "import sys; from safe_rmm.cli import main; "
        f"rc = main(['evaluate', '--out', {str(tmp_path)!r}, '--config', {str(tmp_path)!r}]);"
        " heavy = [m for m in ('numpy', 'torch', 'numba', 'pydantic') if m in sys.modules];"
        " print(rc, heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "2 []"


def test_version_and_defaults_in_help(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"safe-rmm {__version__}"
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 50)" in text and "(default: none)" in text
    assert "coll.eps episodes with at least one collision" in text  # the columns explained
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "default: intersection, or the run's with --resume" in text
    assert "--force" in text
