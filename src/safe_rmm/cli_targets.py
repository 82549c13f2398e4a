"""What the ``evaluate`` and ``falsify`` commands evaluate (:mod:`safe_rmm.cli`): the config, the
policy, the controller and the labels a target's flags (``--run``, ``--method``, ``--policy``,
``--controller``) name, with the flags that contradict a run or a method refused. Heavy modules
are imported inside the functions, as in :mod:`safe_rmm.cli`, so that bad arguments are
refused before numpy, numba or torch load.
"""

from __future__ import annotations

from safe_rmm.cli_args import ArgumentError


def config_of(args, scenario: str | None):
    """The run config of a command: ``scenario``'s defaults < ``--config`` < ``--set``."""
    from safe_rmm.settings import load_config

    return load_config(scenario, args.config, args.set)


def evaluation_target(args, controller: str = "simple"):
    """(config, policy factory, controller, labels) for the evaluate and falsify commands;
    ``controller``: the default under a scripted policy."""
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.methods import get_method

    if args.run:
        return run_target(args)
    cfg = config_of(args, args.scenario)
    if args.method:
        m = get_method(args.method)
        if m.learned:
            raise ArgumentError(f"--method {m.name} is learned: evaluate it with --run RUN_DIR")
        same("--controller", args.controller, m.controller, f"method {m.name}'s")
        same("--policy", args.policy, None, f"method {m.name}'s")
        return (
            cfg,
            PolicySpec("rule", rule=cfg.rule),
            m.controller,
            {"policy": "rule", "method": m.name},
        )
    policy = args.policy or "keep_lane_max"
    return cfg, PolicySpec("scripted", policy), args.controller or controller, {"policy": policy}


def run_target(args):
    """The evaluate target of ``--run``: flags that contradict the run are refused."""
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.training import load_run
    from safe_rmm.methods import get_method
    from safe_rmm.settings import load_config

    method, run_cfg, policy = load_run(args.run, args.checkpoint)
    controller = get_method(method).controller
    same("--scenario", args.scenario, run_cfg.scenario.name, "the run's")
    same("--method", args.method, method, "the run's")
    same("--controller", args.controller, controller, f"the run's (method {method})")
    same("--policy", args.policy, None, "the run's (its learned policy)")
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


FALSIFY_TARGET_FLAGS = ("run", "method", "policy", "controller", "scenario", "noise", "config")


def falsify_target(args):
    """(target, search) of ``falsify``: from the flags, or with ``--resume`` the search saved in
    ``--out``, whose target holds (a flag naming what is falsified is refused), with a larger
    ``--budget`` if given."""
    from pathlib import Path

    from safe_rmm.eval.falsify import Target, saved_target
    from safe_rmm.eval.falsify_state import Search, load, resumed_search

    if args.resume:
        given = [f"--{n}" for n in FALSIFY_TARGET_FLAGS if getattr(args, n) is not None]
        given += ["--set"] if args.set else []
        given += ["--force"] if args.force else []
        if given:
            raise ArgumentError(
                f"{given[0]}: --resume continues the search saved in {args.out}, whose target "
                f"and settings hold; drop {given[0]}"
            )
        state = load(Path(args.out))
        search = resumed_search(state, Path(args.out), args.budget, args.seed, args.restart_every)
        return saved_target(state["target"]), search
    cfg, policy, controller, labels = evaluation_target(args, "robust_mpc")
    label = labels.get("method") or labels["policy"]
    target = Target(cfg, policy, controller, args.noise or "none", label, list(args.set))
    given = {"budget": args.budget, "seed": args.seed, "restart_every": args.restart_every}
    return target, Search(**{k: v for k, v in given.items() if v is not None})


def same(flag: str, given, expected, whose: str) -> None:
    """Refuse a flag that contradicts what the run or method fixes (None: not given)."""
    if given is not None and given != expected:
        what = f"{expected!r}" if expected is not None else "none"
        raise ArgumentError(f"{flag} {given}: contradicts {whose} {what}; drop {flag}")
