"""The ``safe-rmm`` command line: ``render``, ``evaluate``, ``falsify``, ``train``, ``reproduce``,
``demo``.

Every command accepts ``--config FILE`` (TOML) and any number of ``--set section.field=value``
overrides, validated exactly like the defaults. Arguments and paths are checked
(:mod:`safe_rmm.cli_args`) before numpy, numba or torch are imported.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safe_rmm import __version__
from safe_rmm.cli_args import (
    CONTROLLERS,
    LEARNED,
    METHODS,
    NOISES,
    POLICIES,
    SCENARIOS,
    ArgumentError,
    DefaultsFormatter,
    check_paths,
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


def _backend_sets(args) -> list[str]:
    """``args.set`` plus ``env.backend`` from ``--backend`` (when given)."""
    return [*args.set, f"env.backend={args.backend}"] if args.backend else list(args.set)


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
    f = _sub(sub, "falsify", "search the scenario's ranges for collisions (CMA-ES)")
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
    f.add_argument("--noise", choices=NOISES, default="none", help="uncertainty model")
    f.add_argument("--budget", type=positive_int, default=200, help="episodes to spend")
    f.add_argument(
        "--restart-every",
        type=positive_int,
        default=50,
        help="evaluations per CMA-ES run before a new episode seed",
    )
    f.add_argument("--seed", type=seed_int, default=0, help="search seed")
    f.add_argument("--out", required=True, help="output directory (falsify.json, cases/)")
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
        "--episodes", type=positive_int, help="training episodes (default: train.episodes, 200)"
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; it imports nothing heavy (the names come from cli_args)."""
    parser = argparse.ArgumentParser(
        prog="safe-rmm", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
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


def _config(args, scenario: str | None):
    from safe_rmm.settings import load_config

    return load_config(scenario, args.config, args.set)


def cmd_render(args) -> None:
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.render import render_episode

    cfg = _config(args, args.scenario)
    path = render_episode(
        cfg, args.noise, PolicySpec("scripted", args.policy), args.controller, args.seed, args.out
    )
    print(f"wrote {path}")


def _evaluation_target(args, controller: str = "simple"):
    """(config, policy factory, controller, labels) for the evaluate and falsify commands;
    ``controller``: the default under a scripted policy."""
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.methods import get_method

    if args.run:
        return _run_target(args)
    cfg = _config(args, args.scenario)
    if args.method:
        m = get_method(args.method)
        if m.learned:
            raise ArgumentError(f"--method {m.name} is learned: evaluate it with --run RUN_DIR")
        _same("--controller", args.controller, m.controller, f"method {m.name}'s")
        _same("--policy", args.policy, None, f"method {m.name}'s")
        return cfg, PolicySpec("rule"), m.controller, {"policy": "rule", "method": m.name}
    policy = args.policy or "keep_lane_max"
    return cfg, PolicySpec("scripted", policy), args.controller or controller, {"policy": policy}


def _run_target(args):
    """The evaluate target of ``--run``: flags that contradict the run are refused."""
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.training import load_run
    from safe_rmm.methods import get_method
    from safe_rmm.settings import load_config

    method, run_cfg, policy = load_run(args.run, args.checkpoint)
    controller = get_method(method).controller
    _same("--scenario", args.scenario, run_cfg.scenario.name, "the run's")
    _same("--method", args.method, method, "the run's")
    _same("--controller", args.controller, controller, f"the run's (method {method})")
    _same("--policy", args.policy, None, "the run's (its learned policy)")
    cfg = load_config(
        run_cfg.scenario.name, args.config, args.set, base=run_cfg.model_dump(mode="json")
    )
    labels = {
        "policy": "learned",
        "method": method,
        "run": str(args.run),
        "checkpoint": policy.checkpoint,
    }
    spec = PolicySpec("learned", run=str(args.run), checkpoint=args.checkpoint)
    return cfg, spec, controller, labels


def _same(flag: str, given, expected, whose: str) -> None:
    """Refuse a flag that contradicts what the run or method fixes (None: not given)."""
    if given is not None and given != expected:
        what = f"{expected!r}" if expected is not None else "none"
        raise ArgumentError(f"{flag} {given}: contradicts {whose} {what}; drop {flag}")


def cmd_evaluate(args) -> None:
    from safe_rmm.eval.evaluate import NOISE_MODELS, format_table
    from safe_rmm.eval.runner import evaluate, write_results

    args.set = _backend_sets(args)
    cfg, policy_fn, controller, labels = _evaluation_target(args)
    noises = list(NOISE_MODELS) if args.noise == "all" else [args.noise]
    cells = evaluate(
        cfg,
        noises,
        policy_fn,
        controller,
        args.episodes,
        args.seed,
        labels,
        progress=not args.no_progress,
        workers=args.workers,
        export=args.export_trajectories,
    )
    path = write_results(args.out, cells, cfg)
    print(format_table(cells))
    print(EVALUATE_COLUMNS)
    print(f"wrote {path}")


def cmd_falsify(args) -> None:
    from safe_rmm.eval.falsify import Target, falsify, replay

    if args.replay:
        rec, gif, same = replay(args.replay, args.out)
        print(f"collisions {rec.collisions} ({'as recorded' if same else 'NOT as recorded'})")
        print(f"wrote {gif}")
        if not same:
            raise ArgumentError(f"--replay {args.replay}: the case no longer collides the same way")
        return
    cfg, policy, controller, labels = _evaluation_target(args, "robust_mpc")
    target = Target(
        cfg,
        policy,
        controller,
        args.noise,
        labels.get("method") or labels["policy"],
        list(args.set),
    )
    s = falsify(
        target, args.budget, args.out, args.seed, args.restart_every, progress=not args.no_progress
    )
    print(
        f"{s['method']} over {s['controller']} on {s['scenario']} ({s['noise']}): "
        f"{s['evaluations']} evaluations ({s['invalid']} rejected spawns), "
        f"{s['collisions']} collisions ({s['avoidable']} avoidable, "
        f"{s['unavoidable_at_spawn']} unavoidable at spawn), first at "
        f"{s['first_collision_at']}, best objective {s['best_objective']:.3f}"
    )
    for path in s["cases"][:5]:
        print(f"  replay: safe-rmm falsify --replay {path} --out {args.out}/replay")
    print(f"wrote {Path(args.out) / 'falsify.json'}")


def cmd_train(args) -> None:
    from safe_rmm.eval.training import resolve_training, train

    sets = _backend_sets(args)
    if args.episodes is not None:
        sets.append(f"train.episodes={args.episodes}")
    if args.workers is not None:
        sets.append(f"train.workers={args.workers}")
    method, cfg, seed = resolve_training(
        args.out, args.method, args.scenario, args.seed, args.config, sets, resume=args.resume
    )
    out = train(
        method,
        cfg,
        seed,
        args.out,
        resume=args.resume,
        force=args.force,
        progress=not args.no_progress,
    )
    print(f"trained {method} on {cfg.scenario.name}: {out}")


def cmd_reproduce(args) -> None:
    from dataclasses import replace

    from safe_rmm.eval.reproduce import METHOD_ORDER, PAPER, QUICK, Plan, reproduce
    from safe_rmm.settings import PAPER_SCENARIOS, SCENARIO_NAMES

    budget = QUICK if args.quick else PAPER
    for field, value in (
        ("seeds", args.seeds),
        ("train_episodes", args.train_episodes),
        ("eval_episodes", args.episodes),
    ):
        if value is not None:
            budget = replace(budget, **{field: value})
    scenarios = args.scenario or PAPER_SCENARIOS
    methods = args.method or METHOD_ORDER
    plan = Plan(
        Path(args.out),
        budget,
        scenarios=tuple(s for s in SCENARIO_NAMES if s in scenarios),
        methods=tuple(m for m in METHOD_ORDER if m in methods),
        workers=args.workers,
        ray=args.ray,
        eval_seed=args.seed,
        config_file=args.config,
        sets=tuple(_backend_sets(args)),
        progress=not args.no_progress,
        gifs=not args.no_gifs,
    )
    summary = reproduce(plan)
    print((plan.out / "table.md").read_text())
    for path in summary["outputs"]:
        print(f"wrote {path}")
    timer = summary["timing"]
    phases = ", ".join(f"{k} {v:.0f} s" for k, v in timer.wall.items())
    print(f"time: {timer.total:.0f} s ({phases}); details in {timer.path}")


def cmd_demo(args) -> None:
    from safe_rmm.eval.evaluate import format_table
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.render import render_episode
    from safe_rmm.eval.runner import evaluate, write_results

    out = Path(args.out)
    cells = []
    for scenario in ("intersection", "highway"):
        cfg = _config(args, scenario)
        klm = PolicySpec("scripted", "keep_lane_max")
        gif = render_episode(cfg, "rand", klm, "simple", 0, out / f"{scenario}_seed0.gif")
        print(f"wrote {gif}")
        cells += evaluate(
            cfg,
            ["none"],
            klm,
            "simple",
            args.episodes,
            0,
            {"policy": "keep_lane_max"},
            workers=args.workers,
        )
        cells += evaluate(
            cfg,
            ["rand"],
            klm,
            "robust_mpc",
            args.mpc_episodes,
            0,
            {"policy": "keep_lane_max"},
            workers=args.workers,
        )
        write_results(out / scenario, cells[-2:], cfg)
    print("\nFull-throttle CAVs: ignoring everyone (simple controller, no noise), and over the")
    print("robust MPC-CBF with random perception errors of up to 3 m and 3 m/s (rand):")
    print(format_table(cells))
    for c in cells[::2]:
        share = c["collision_episodes"] / c["episodes"]
        print(f"  {c['scenario']}: {share:.0%} of episodes end in a collision")


COMMANDS = {
    "render": cmd_render,
    "evaluate": cmd_evaluate,
    "falsify": cmd_falsify,
    "train": cmd_train,
    "reproduce": cmd_reproduce,
    "demo": cmd_demo,
}


def main(argv: list[str] | None = None) -> int:
    """Run one command; 2 on a bad input, 128 + the signal number when interrupted."""
    args = build_parser().parse_args(argv)
    try:
        check_paths(args)
    except ArgumentError as exc:
        print(f"safe-rmm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    from safe_rmm.config import ConfigError
    from safe_rmm.errors import CheckpointError, Interrupted, SolveInterrupted

    try:
        COMMANDS[args.command](args)
    except (ConfigError, CheckpointError, ArgumentError) as exc:
        print(f"safe-rmm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"safe-rmm {args.command}: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except (KeyboardInterrupt, SolveInterrupted):
        print(f"safe-rmm {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
