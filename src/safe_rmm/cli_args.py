"""Argument types and checks of the ``safe-rmm`` command, run before any heavy import.

Everything here uses the standard library only, so that a mistyped count or path fails in a
fraction of a second instead of after numpy, numba and torch have loaded. The registry names are
spelled out here for the same reason; ``tests/test_cli_args.py`` keeps them equal to the
registries (``NOISES``, ``PAPER_NOISES``, ``CONTROLLERS``, ``SCRIPTED``, ``METHODS``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

SCENARIOS = ("intersection", "highway", "intersection_dense")
NOISES = ("adv_ctrl", "adv_policy", "err_t", "err_v", "none", "rand")
PAPER_NOISES = ("none", "rand", "err_v", "err_t")  # Table I's columns (eval.evaluate.NOISE_MODELS)
CONTROLLERS = ("mpc", "nonlinear_mpc", "pid", "pid_shield", "robust_mpc", "simple")
POLICIES = ("first_come", "free_lane", "keep_lane_max", "order_oracle", "random")
METHODS = ("mcp", "mp", "rule", "safe_mm", "safe_rmm")
LEARNED = ("safe_rmm", "safe_mm", "mcp", "mp")


class ArgumentError(ValueError):
    """A command-line argument that cannot work (reported before any work starts)."""


def positive_int(text: str) -> int:
    """An integer >= 1 (episodes, workers, seeds)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def seed_int(text: str) -> int:
    """A seed: an integer >= 0 (numpy's SeedSequence takes no negative entropy)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


class DefaultsFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` with each option's default appended (options without one left alone);
    descriptions and epilogs keep their line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default in (None, False, [], argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


def check_paths(args: argparse.Namespace) -> None:
    """Refuse paths that cannot work before any work: ``--config`` must be a file, ``--out`` a
    directory (or absent) for every command but ``render``, whose ``--out`` is a ``.gif`` file
    that must not be a directory; ``--run`` must be a directory."""
    config = getattr(args, "config", None)
    if config is not None and not Path(config).is_file():
        what = "is a directory" if Path(config).is_dir() else "does not exist"
        raise ArgumentError(f"--config {config}: {what} (expected a TOML file)")
    out = getattr(args, "out", None)
    if out is not None:
        _check_out(args.command, Path(out))
    run = getattr(args, "run", None)
    if run is not None and not Path(run).is_dir():
        raise ArgumentError(f"--run {run}: not a directory (expected a training run folder)")
    export = getattr(args, "export_trajectories", None)
    if export is not None and Path(export).exists() and not Path(export).is_dir():
        raise ArgumentError(f"--export-trajectories {export}: exists and is not a directory")
    replay = getattr(args, "replay", None)
    if replay is not None and not Path(replay).is_file():
        raise ArgumentError(f"--replay {replay}: not a file (expected a case file)")


def _check_out(command: str, out: Path) -> None:
    if command == "render":
        if out.is_dir():
            raise ArgumentError(f"--out {out}: is a directory (expected a .gif file path)")
        if out.suffix.lower() != ".gif":
            raise ArgumentError(f"--out {out}: expected a .gif file path")
        _check_parents(out.parent, "--out")
        return
    if out.exists() and not out.is_dir():
        raise ArgumentError(f"--out {out}: exists and is not a directory")
    _check_parents(out, "--out")


def _check_parents(path: Path, flag: str) -> None:
    """A path below an existing non-directory can never be created."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ArgumentError(f"{flag} {path}: {parent} is a file, not a directory")
            return
