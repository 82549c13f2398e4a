"""The ``safe-rmm`` command line: ``render``, ``evaluate``, ``demo``.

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


def _scenario(p: argparse.ArgumentParser, default: str | None = "intersection") -> None:
    p.add_argument("--scenario", choices=("intersection", "highway"), default=default)


def build_parser() -> argparse.ArgumentParser:
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.registry import CONTROLLERS
    from safe_rmm.env.noise import NOISES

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
    e.add_argument("--policy", choices=sorted(SCRIPTED), default="keep_lane_max")
    e.add_argument("--controller", choices=sorted(CONTROLLERS), default="simple")
    e.add_argument("--episodes", type=int, default=50)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--no-progress", action="store_true")
    _common(e)

    d = sub.add_parser("demo", help="render a seeded episode per scenario; collision summary")
    d.add_argument("--out", default="results/demo")
    d.add_argument("--episodes", type=int, default=50)
    _common(d)
    return parser


def _config(args, scenario: str):
    from safe_rmm.settings import load_config

    return load_config(scenario, args.config, args.set)


def cmd_render(args) -> None:
    from safe_rmm.eval.render import render_episode

    cfg = _config(args, args.scenario)
    path = render_episode(cfg, args.noise, args.policy, args.controller, args.seed, args.out)
    print(f"wrote {path}")


def cmd_evaluate(args) -> None:
    from safe_rmm.eval.evaluate import NOISE_MODELS, format_table
    from safe_rmm.eval.runner import evaluate_scripted, write_results

    cfg = _config(args, args.scenario)
    noises = list(NOISE_MODELS) if args.noise == "all" else [args.noise]
    cells = evaluate_scripted(cfg, noises, args.policy, args.controller, args.episodes,
                              args.seed, progress=not args.no_progress)
    path = write_results(args.out, cells, cfg)
    print(format_table(cells))
    print(f"wrote {path}")


def cmd_demo(args) -> None:
    from safe_rmm.eval.evaluate import format_table
    from safe_rmm.eval.render import render_episode
    from safe_rmm.eval.runner import evaluate_scripted, write_results

    out = Path(args.out)
    cells = []
    for scenario in ("intersection", "highway"):
        cfg = _config(args, scenario)
        gif = render_episode(cfg, "rand", "keep_lane_max", "simple", 0,
                             out / f"{scenario}_seed0.gif")
        print(f"wrote {gif}")
        cells += evaluate_scripted(cfg, ["none"], "keep_lane_max", "simple", args.episodes, 0)
        write_results(out / scenario, cells[-1:], cfg)
    print("\nFull-throttle CAVs that ignore everyone (simple controller, noise none):")
    print(format_table(cells))
    for c in cells:
        share = c["collision_episodes"] / c["episodes"]
        print(f"  {c['scenario']}: {share:.0%} of episodes end in a collision")


COMMANDS = {"render": cmd_render, "evaluate": cmd_evaluate, "demo": cmd_demo}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except ConfigError as exc:
        print(f"safe-rmm: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

