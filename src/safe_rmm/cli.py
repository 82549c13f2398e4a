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

from safe_rmm import cli_parser
from safe_rmm.cli_args import ArgumentError, check_paths
from safe_rmm.cli_targets import config_of, evaluation_target, falsify_target


def _backend_sets(args) -> list[str]:
    """``args.set`` plus ``env.backend`` from ``--backend`` (when given)."""
    return [*args.set, f"env.backend={args.backend}"] if args.backend else list(args.set)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (:mod:`safe_rmm.cli_parser`); it imports nothing heavy."""
    return cli_parser.build_parser(__doc__ or "")


def cmd_render(args) -> None:
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.render import render_episode

    cfg = config_of(args, args.scenario)
    path = render_episode(
        cfg, args.noise, PolicySpec("scripted", args.policy), args.controller, args.seed, args.out
    )
    print(f"wrote {path}")


def cmd_evaluate(args) -> None:
    from safe_rmm.eval.evaluate import NOISE_MODELS, format_table
    from safe_rmm.eval.runner import evaluate, write_results

    args.set = _backend_sets(args)
    cfg, policy_fn, controller, labels = evaluation_target(args)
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
    print(cli_parser.EVALUATE_COLUMNS)
    print(f"wrote {path}")


def cmd_falsify(args) -> None:
    from safe_rmm.eval.falsify import falsify, replay

    if args.replay:
        rec, gif, same = replay(args.replay, args.out)
        print(f"collisions {rec.collisions} ({'as recorded' if same else 'NOT as recorded'})")
        print(f"wrote {gif}")
        if not same:
            raise ArgumentError(f"--replay {args.replay}: the case no longer collides the same way")
        return
    target, search = falsify_target(args)
    s = falsify(
        target,
        search,
        args.out,
        progress=not args.no_progress,
        resume=args.resume,
        force=args.force,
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

    from safe_rmm.eval.evaluate import NOISE_MODELS
    from safe_rmm.eval.reproduce import reproduce
    from safe_rmm.eval.reproduce_plan import METHOD_ORDER, PAPER, QUICK, Plan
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
        noises=tuple(dict.fromkeys([*NOISE_MODELS, *(args.add_noise or ())])),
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
        cfg = config_of(args, scenario)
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
