"""Which of the package's source files one robust-MPC environment step executes.

Prints the files, functions and distinct source lines that a few steps execute, from
``env.step`` down (policy -> planner -> controller -> vehicle): what a reader must open to
follow one step. Numba's JIT is disabled (``NUMBA_DISABLE_JIT=1``, set before any import) so that
the kernels run as Python and count too.

    PYTHONPATH=src python tools/step_files.py [--scenario intersection] [--noise err_v]
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ["NUMBA_DISABLE_JIT"] = "1"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="intersection")
    ap.add_argument("--noise", default="err_v")
    ap.add_argument("--steps", type=int, default=5, help="steps traced after two untraced ones")
    args = ap.parse_args(argv)

    import safe_rmm
    from safe_rmm.control.registry import make_controller
    from safe_rmm.env.cav_env import CavEnv
    from safe_rmm.settings import load_config

    root = os.path.dirname(safe_rmm.__file__)
    cfg = load_config(args.scenario)
    env = CavEnv(cfg, noise=args.noise, controller=make_controller("robust_mpc", cfg))
    env.reset(seed=3)
    act = {a: 0 for a in env.agents}
    for _ in range(2):
        env.step({a: 0 for a in env.agents})
    seen: set[str] = set()
    funcs: set[tuple[str, str, int]] = set()
    lines: set[tuple[str, int]] = set()

    def local(frame, event, arg):
        if event == "line":
            lines.add((frame.f_code.co_filename, frame.f_lineno))
        return local

    def tracer(frame, event, arg):
        code = frame.f_code
        if not code.co_filename.startswith(root):
            return None
        seen.add(os.path.relpath(code.co_filename, root))
        funcs.add((code.co_filename, code.co_name, code.co_firstlineno))
        return local

    sys.settrace(tracer)
    try:
        for _ in range(args.steps):
            act = {a: 0 for a in env.agents}
            if not act:
                break
            env.step(act)
    finally:
        sys.settrace(None)
    for f in sorted(seen):
        print(f)
    print(f"{len(seen)} files, {len(funcs)} functions, {len(lines)} distinct lines executed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
