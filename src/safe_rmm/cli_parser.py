"""The argument parser of the ``safe-rmm`` command (:mod:`safe_rmm.cli`): its sub-commands and
their flags.

Standard library only, as :mod:`safe_rmm.cli_args` (whose names and argument types it uses), so
that ``--help`` and a mistyped flag answer before numpy, numba or torch are imported.
"""

from __future__ import annotations

import argparse

from safe_rmm import __version__
from safe_rmm.cli_args import (
    CONTROLLERS,
    LEARNED,
    METHODS,
    NOISES,
    PAPER_NOISES,
    POLICIES,
    SCENARIOS,
    DefaultsFormatter,
    positive_int,
    seed_int,
)

EVALUATE_COLUMNS = """columns of the table evaluate prints (one row per noise model):
  eps       episodes of the cell (the same episode seeds in every row)
  coll.eps  episodes with at least one collision;  events: collision onsets in all of them
  eff.ret   mean discounted efficiency return (the paper's Table I)
  success   share of CAVs that reached their destination without a collision
  fallbk    share of control ticks on the fallback (the MPC had no acceptable solution)
  min b     smallest true barrier value seen (< 0: an ellipse was entered; n/a: no MPC)"""


def _sub(sub, name: str, help: str, **kw) -> argparse.ArgumentParser:
    return sub.add_parser(
        name, help=help, description=help, formatter_class=DefaultsFormatter, **kw
    )


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML file with config overrides")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config field, e.g. scenario.hdv_speed_range=[8,11]",
    )


def _scenario(
    p: argparse.ArgumentParser, default: str | None = "intersection", note: str = ""
) -> None:
    p.add_argument("--scenario", choices=SCENARIOS, default=default, help=note or "scenario")


def _backend(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        choices=("builtin", "sumo"),
        help="simulator of the HDVs (sets env.backend; default builtin, or the run's)",
    )


def _render_parser(sub) -> None:
    r = _sub(sub, "render", "write a GIF of one seeded episode")
    _scenario(r, None, "scenario (default: intersection, or scenario.name from --set/--config)")
    r.add_argument("--noise", choices=NOISES, default="none", help="uncertainty model")
    r.add_argument("--seed", type=seed_int, default=0, help="episode seed")
    r.add_argument(
        "--policy", choices=POLICIES, default="keep_lane_max", help="scripted high-level policy"
    )
    r.add_argument(
        "--controller", choices=CONTROLLERS, default="simple", help="low-level controller"
    )
    r.add_argument("--out", required=True, help="output .gif path")
    _common(r)


def _evaluate_parser(sub) -> None:
    e = _sub(
        sub, "evaluate", "closed-loop evaluation, writes DIR/results.json", epilog=EVALUATE_COLUMNS
    )
    _scenario(
        e,
        None,
        "scenario (default: intersection, the run's with --run, or "
        "scenario.name from --set/--config)",
    )
    e.add_argument(
        "--noise", choices=[*NOISES, "all"], default="none", help="uncertainty model, or all four"
    )
    e.add_argument(
        "--policy",
        choices=POLICIES,
        help="scripted high-level policy (default: keep_lane_max; not with --method or --run)",
    )
    e.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help="low-level controller (default: simple, or the method's with --method or --run)",
    )
    e.add_argument("--method", choices=METHODS, help="a method (rule needs no --run)")
    e.add_argument("--run", help="trained run folder (its method, scenario and config)")
    e.add_argument(
        "--checkpoint",
        choices=("best", "last"),
        default="best",
        help="with --run: the best validated policy or the last one",
    )
    e.add_argument("--episodes", type=positive_int, default=50, help="episodes per cell")
    e.add_argument("--seed", type=seed_int, default=0, help="seed of the episode seeds")
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--workers", type=positive_int, default=1, help="evaluation processes")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument(
        "--export-trajectories",
        metavar="DIR",
        help="write every episode's true poses at every substep, one .npz each "
        "(format: safe_rmm.eval.export)",
    )
    _backend(e)
    _common(e)


def _falsify_parser(sub) -> None:
    f = _sub(
        sub,
        "falsify",
        "search the scenario's ranges for collisions (CMA-ES)",
        epilog="falsify.json is saved after every CMA-ES restart; SIGINT/SIGTERM stop after the "
        "evaluation under way with the search saved, and 'safe-rmm falsify --out DIR --resume' "
        "continues it (the result equals an uninterrupted search's).",
    )
    _scenario(f, None, "scenario (default: intersection, or the run's with --run)")
    f.add_argument("--method", choices=METHODS, help="a method (learned: with --run)")
    f.add_argument("--run", help="trained run folder (its method, scenario and config)")
    f.add_argument(
        "--checkpoint",
        choices=("best", "last"),
        default="best",
        help="with --run: the best validated policy or the last one",
    )
    f.add_argument(
        "--policy",
        choices=POLICIES,
        help="scripted high-level policy (default: keep_lane_max; not with --method or --run)",
    )
    f.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help="low-level controller (default: robust_mpc, or the method's with --method or --run)",
    )
    f.add_argument("--noise", choices=NOISES, help="uncertainty model (default: none)")
    f.add_argument(
        "--budget",
        type=positive_int,
        help="episodes to spend (default: 200; with --resume a larger value extends the search)",
    )
    f.add_argument(
        "--restart-every",
        type=positive_int,
        help="evaluations per CMA-ES run before a new episode seed (default: 50)",
    )
    f.add_argument("--seed", type=seed_int, help="search seed (default: 0)")
    f.add_argument("--out", required=True, help="output directory (falsify.json, cases/)")
    f.add_argument(
        "--resume",
        action="store_true",
        help="continue the search saved in --out (what it falsifies, its seed and its "
        "restarts are the saved ones)",
    )
    f.add_argument(
        "--force", action="store_true", help="start anew in --out, deleting its earlier search"
    )
    f.add_argument("--replay", metavar="CASE", help="play a case file again and render it")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    _common(f)


def _train_parser(sub) -> None:
    t = _sub(
        sub,
        "train",
        "train a learned method into a run folder",
        epilog="--resume reads the run's recorded method, scenario, seed and config: "
        "'safe-rmm train --out R --resume' needs nothing else; a flag that differs from "
        "the run's is refused, except --episodes (a larger value extends the run) and "
        "--workers. SIGINT/SIGTERM stop at the next safe point with a checkpoint.",
    )
    _scenario(t, None, "scenario (default: intersection, or the run's with --resume)")
    t.add_argument(
        "--method",
        choices=LEARNED,
        help="learned method (required, unless --resume finds it in the run)",
    )
    t.add_argument(
        "--episodes",
        type=positive_int,
        help="training episodes (default: train.episodes, 400; the paper: 200)",
    )
    t.add_argument(
        "--workers", type=positive_int, help="rollout processes (default: train.workers, 2)"
    )
    t.add_argument("--seed", type=seed_int, help="training seed (default: 0, or the run's)")
    t.add_argument("--out", required=True, help="run folder, e.g. runs/NAME")
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last good checkpoint",
    )
    t.add_argument(
        "--force",
        action="store_true",
        help="start anew in an existing run folder, deleting its logs and checkpoints",
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    _backend(t)
    _common(t)


def _reproduce_parser(sub) -> None:
    p = _sub(sub, "reproduce", "train and evaluate every method: the paper's Table I")
    p.add_argument("--out", required=True, help="output directory (resumed if it exists)")
    p.add_argument("--quick", action="store_true", help="a small budget (minutes)")
    p.add_argument("--seeds", type=positive_int, help="training seeds per method (default 1)")
    p.add_argument(
        "--train-episodes",
        type=positive_int,
        help="episodes per training run (default 200, --quick 16)",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        help="evaluation episodes per cell (default 50, --quick 10)",
    )
    p.add_argument("--workers", type=positive_int, default=2, help="local processes (or Ray CPUs)")
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: auto, local or host:port")
    p.add_argument(
        "--scenario",
        choices=SCENARIOS,
        action="append",
        help="only these scenarios (repeatable; default the paper's two)",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        action="append",
        help="only these methods (repeatable; default all five)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the evaluation episodes")
    p.add_argument(
        "--add-noise",
        choices=[n for n in NOISES if n not in PAPER_NOISES],
        action="append",
        help="a noise column beyond the paper's four (repeatable; adv_policy: learned "
        "methods only, the rule-based policy has no action distribution to attack)",
    )
    p.add_argument("--no-gifs", action="store_true", help="skip the rendered episodes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _backend(p)
    _common(p)


def _demo_parser(sub) -> None:
    d = _sub(sub, "demo", "render a seeded episode per scenario; collision summary")
    d.add_argument("--out", default="results/demo", help="output directory")
    d.add_argument(
        "--episodes",
        type=positive_int,
        default=50,
        help="episodes of full-throttle CAVs over the lane-keeping controller",
    )
    d.add_argument(
        "--mpc-episodes",
        type=positive_int,
        default=10,
        help="episodes of the same policy over the robust MPC-CBF",
    )
    d.add_argument("--workers", type=positive_int, default=2, help="evaluation processes")
    _common(d)


def build_parser(description: str) -> argparse.ArgumentParser:
    """The argument parser, with the command's ``description``; it imports nothing heavy."""
    parser = argparse.ArgumentParser(
        prog="safe-rmm",
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"safe-rmm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (
        _render_parser,
        _evaluate_parser,
        _falsify_parser,
        _train_parser,
        _reproduce_parser,
        _demo_parser,
    ):
        add(sub)
    return parser
