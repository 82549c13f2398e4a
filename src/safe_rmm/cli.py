"""The ``safe-rmm`` command line: ``render``, ``evaluate``, ``falsify``, ``train``, ``reproduce``,
``demo``.

Every command accepts ``--config FILE`` (TOML) and any number of ``--set section.field=value``
overrides, validated exactly like the defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safe_rmm.config import ConfigError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML file with config overrides")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config field, e.g. scenario.hdv_speed_range=[8,11]")


def _scenario(p: argparse.ArgumentParser) -> None:
    from safe_rmm.settings import SCENARIO_NAMES

    p.add_argument("--scenario", choices=SCENARIO_NAMES, default="intersection")


def _backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("builtin", "sumo"),
                   help="simulator of the HDVs (sets env.backend; default builtin, or the run's)")


def _backend_sets(args) -> list[str]:
    """``args.set`` plus ``env.backend`` from ``--backend`` (when given)."""
    return [*args.set, f"env.backend={args.backend}"] if args.backend else list(args.set)


def build_parser() -> argparse.ArgumentParser:
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.registry import CONTROLLERS
    from safe_rmm.env.noise import NOISES
    from safe_rmm.methods import LEARNED, METHODS
    from safe_rmm.settings import SCENARIO_NAMES

    parser = argparse.ArgumentParser(prog="safe-rmm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="write a GIF of one seeded episode")
    _scenario(r)
    r.add_argument("--noise", choices=sorted(NOISES), default="none")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--policy", choices=sorted(SCRIPTED), default="keep_lane_max")
    r.add_argument("--controller", choices=sorted(CONTROLLERS), default="simple")
    r.add_argument("--out", required=True, help="output .gif path")
    _common(r)

    e = sub.add_parser("evaluate", help="closed-loop evaluation, writes DIR/results.json")
    _scenario(e)
    e.add_argument("--noise", choices=sorted(NOISES) + ["all"], default="none")
    e.add_argument("--policy", choices=sorted(SCRIPTED), default="keep_lane_max",
                   help="scripted high-level policy (ignored with --method or --run)")
    e.add_argument("--controller", choices=sorted(CONTROLLERS), default="simple")
    e.add_argument("--method", choices=sorted(METHODS), help="a method (rule needs no --run)")
    e.add_argument("--run", help="trained run folder (its method, scenario and config)")
    e.add_argument("--checkpoint", choices=("best", "last"), default="best",
                   help="with --run: the best validated policy (default) or the last one")
    e.add_argument("--episodes", type=int, default=50)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--workers", type=int, default=1, help="evaluation processes")
    e.add_argument("--no-progress", action="store_true")
    e.add_argument("--export-trajectories", metavar="DIR",
                   help="write every episode's true poses at every substep, one .npz each "
                   "(format: safe_rmm.eval.export)")
    _backend(e)
    _common(e)

    f = sub.add_parser("falsify", help="search the scenario's ranges for collisions (CMA-ES)")
    _scenario(f)
    f.add_argument("--method", choices=sorted(METHODS), help="a method (learned: with --run)")
    f.add_argument("--run", help="trained run folder (its method, scenario and config)")
    f.add_argument("--checkpoint", choices=("best", "last"), default="best")
    f.add_argument("--policy", choices=sorted(SCRIPTED), default="keep_lane_max",
                   help="scripted high-level policy (without --method or --run)")
    f.add_argument("--controller", choices=sorted(CONTROLLERS), default="robust_mpc")
    f.add_argument("--noise", choices=sorted(NOISES), default="none")
    f.add_argument("--budget", type=int, default=200, help="episodes to spend")
    f.add_argument("--restart-every", type=int, default=50,
                   help="evaluations per CMA-ES run before a new episode seed")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--out", required=True, help="output directory (falsify.json, cases/)")
    f.add_argument("--replay", metavar="CASE", help="play a case file again and render it")
    f.add_argument("--no-progress", action="store_true")
    _common(f)

    t = sub.add_parser("train", help="train a learned method into a run folder")
    _scenario(t)
    t.add_argument("--method", choices=LEARNED, required=True)
    t.add_argument("--episodes", type=int, help="training episodes (default: train.episodes)")
    t.add_argument("--workers", type=int, help="rollout processes (default: train.workers)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="run folder, e.g. runs/NAME")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--no-progress", action="store_true")
    _backend(t)
    _common(t)

    p = sub.add_parser("reproduce", help="train and evaluate every method: the paper's Table I")
    p.add_argument("--out", required=True, help="output directory (resumed if it exists)")
    p.add_argument("--quick", action="store_true", help="a small budget (minutes)")
    p.add_argument("--seeds", type=int, help="training seeds per method (default 1)")
    p.add_argument("--train-episodes", type=int, help="episodes per training run "
                   "(default 200, --quick 16)")
    p.add_argument("--episodes", type=int, help="evaluation episodes per cell "
                   "(default 50, --quick 10)")
    p.add_argument("--workers", type=int, default=2, help="local processes (or Ray CPUs)")
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: auto, local or host:port")
    p.add_argument("--scenario", choices=SCENARIO_NAMES, action="append",
                   help="only these scenarios (repeatable; default the paper's two)")
    p.add_argument("--method", choices=sorted(METHODS), action="append",
                   help="only these methods (repeatable; default all five)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    p.add_argument("--no-gifs", action="store_true", help="skip the rendered episodes")
    p.add_argument("--no-progress", action="store_true")
    _backend(p)
    _common(p)

    d = sub.add_parser("demo", help="render a seeded episode per scenario; collision summary")
    d.add_argument("--out", default="results/demo")
    d.add_argument("--episodes", type=int, default=50)
    d.add_argument("--mpc-episodes", type=int, default=10,
                   help="episodes of the same policy over the robust MPC-CBF")
    d.add_argument("--workers", type=int, default=2)
    _common(d)
    return parser


def _config(args, scenario: str):
    from safe_rmm.settings import load_config

    return load_config(scenario, args.config, args.set)


def cmd_render(args) -> None:
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.render import render_episode

    cfg = _config(args, args.scenario)
    path = render_episode(cfg, args.noise, PolicySpec("scripted", args.policy), args.controller,
                          args.seed, args.out)
    print(f"wrote {path}")


def _evaluation_target(args):
    """(config, policy factory, controller, labels) for the evaluate command."""
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.methods import get_method

    if args.run:
        from safe_rmm.eval.training import load_run
        from safe_rmm.settings import load_config

        method, run_cfg, policy = load_run(args.run, args.checkpoint)
        cfg = load_config(run_cfg.scenario.name, args.config, args.set,
                          base=run_cfg.model_dump(mode="json"))
        labels = {"policy": "learned", "method": method, "run": str(args.run),
                  "checkpoint": policy.checkpoint}
        spec = PolicySpec("learned", run=str(args.run), checkpoint=args.checkpoint)
        return cfg, spec, get_method(method).controller, labels
    cfg = _config(args, args.scenario)
    if args.method:
        m = get_method(args.method)
        if m.learned:
            raise ConfigError(f"--method {m.name} is learned: evaluate it with --run RUN_DIR")
        return cfg, PolicySpec("rule"), m.controller, {"policy": "rule", "method": m.name}
    return cfg, PolicySpec("scripted", args.policy), args.controller, {"policy": args.policy}


def cmd_evaluate(args) -> None:
    from safe_rmm.eval.evaluate import NOISE_MODELS, format_table
    from safe_rmm.eval.runner import evaluate, write_results

    args.set = _backend_sets(args)
    cfg, policy_fn, controller, labels = _evaluation_target(args)
    noises = list(NOISE_MODELS) if args.noise == "all" else [args.noise]
    cells = evaluate(cfg, noises, policy_fn, controller, args.episodes, args.seed, labels,
                     progress=not args.no_progress, workers=args.workers,
                     export=args.export_trajectories)
    path = write_results(args.out, cells, cfg)
    print(format_table(cells))
    print(f"wrote {path}")


def cmd_falsify(args) -> None:
    from safe_rmm.eval.falsify import Target, falsify, replay

    if args.replay:
        rec, gif, same = replay(args.replay, args.out)
        print(f"collisions {rec.collisions} ({'as recorded' if same else 'NOT as recorded'})")
        print(f"wrote {gif}")
        if not same:
            raise ConfigError(f"--replay {args.replay}: the case no longer collides the same way")
        return
    if args.budget < 1:
        raise ConfigError(f"--budget: must be >= 1, got {args.budget}")
    cfg, policy, controller, labels = _evaluation_target(args)
    target = Target(cfg, policy, controller, args.noise,
                    labels.get("method") or labels["policy"], list(args.set))
    s = falsify(target, args.budget, args.out, args.seed, args.restart_every,
                progress=not args.no_progress)
    print(f"{s['method']} over {s['controller']} on {s['scenario']} ({s['noise']}): "
          f"{s['evaluations']} evaluations ({s['invalid']} rejected spawns), "
          f"{s['collisions']} collisions ({s['avoidable']} avoidable, "
          f"{s['unavoidable_at_spawn']} unavoidable at spawn), first at "
          f"{s['first_collision_at']}, best objective {s['best_objective']:.3f}")
    for path in s["cases"][:5]:
        print(f"  replay: safe-rmm falsify --replay {path} --out {args.out}/replay")
    print(f"wrote {Path(args.out) / 'falsify.json'}")


def cmd_train(args) -> None:
    from safe_rmm.eval.training import method_config, train

    sets = _backend_sets(args)
    if args.episodes is not None:
        sets.append(f"train.episodes={args.episodes}")
    if args.workers is not None:
        sets.append(f"train.workers={args.workers}")
    cfg = method_config(args.method, args.scenario, args.config, sets)
    out = train(args.method, cfg, args.seed, args.out, resume=args.resume,
                progress=not args.no_progress)
    print(f"trained {args.method} on {args.scenario}: {out}")


def cmd_reproduce(args) -> None:
    from dataclasses import replace

    from safe_rmm.eval.reproduce import METHOD_ORDER, PAPER, QUICK, Plan, reproduce
    from safe_rmm.settings import PAPER_SCENARIOS, SCENARIO_NAMES

    budget = QUICK if args.quick else PAPER
    for field, value in (("seeds", args.seeds), ("train_episodes", args.train_episodes),
                         ("eval_episodes", args.episodes)):
        if value is not None:
            if value < 1:
                raise ConfigError(f"--{field.replace('_', '-')}: must be >= 1, got {value}")
            budget = replace(budget, **{field: value})
    scenarios = args.scenario or PAPER_SCENARIOS
    methods = args.method or METHOD_ORDER
    plan = Plan(Path(args.out), budget,
                scenarios=tuple(s for s in SCENARIO_NAMES if s in scenarios),
                methods=tuple(m for m in METHOD_ORDER if m in methods),
                workers=args.workers, ray=args.ray, eval_seed=args.seed,
                config_file=args.config, sets=tuple(_backend_sets(args)),
                progress=not args.no_progress,
                gifs=not args.no_gifs)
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
        gif = render_episode(cfg, "rand", klm, "simple", 0,
                             out / f"{scenario}_seed0.gif")
        print(f"wrote {gif}")
        cells += evaluate(cfg, ["none"], klm, "simple", args.episodes, 0,
                          {"policy": "keep_lane_max"}, workers=args.workers)
        cells += evaluate(cfg, ["rand"], klm, "robust_mpc", args.mpc_episodes, 0,
                          {"policy": "keep_lane_max"}, workers=args.workers)
        write_results(out / scenario, cells[-2:], cfg)
    print("\nFull-throttle CAVs: ignoring everyone (simple controller, no noise), and over the")
    print("robust MPC-CBF with random perception errors of up to 3 m and 3 m/s (rand):")
    print(format_table(cells))
    for c in cells[::2]:
        share = c["collision_episodes"] / c["episodes"]
        print(f"  {c['scenario']}: {share:.0%} of episodes end in a collision")


COMMANDS = {"render": cmd_render, "evaluate": cmd_evaluate, "falsify": cmd_falsify,
            "train": cmd_train,
            "reproduce": cmd_reproduce, "demo": cmd_demo}


def main(argv: list[str] | None = None) -> int:
    from safe_rmm.errors import CheckpointError

    args = build_parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except (ConfigError, CheckpointError) as exc:
        print(f"safe-rmm: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
