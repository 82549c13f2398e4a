"""safe-rmm: safe, robust coordination of connected and automated vehicles in mixed traffic.

Entry point::

    import safe_rmm
    env = safe_rmm.make_env("intersection", noise="rand", controller="robust_mpc", seed=0)

Also here: ``CONTROLLERS``, ``NOISES``, ``METHODS`` (the registries) and the action names
(``action_names(levels)``, ``KEEP_LANE_MAX``, ``CHANGE_LANE_LEFT``, ``CHANGE_LANE_RIGHT``,
``FIRST_LEVEL``; ``env.action_names`` lists one environment's).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__version__ = "0.1.0"


def _numba_cache_dir() -> str:
    """A numba cache folder keyed by a hash of the package sources.

    numba re-compiles a cached function only when its own file changes, not when a jitted
    function it calls (in another file) does; keying the whole cache by the sources avoids
    running stale kernels after an edit. Only modules that use numba are hashed.
    """
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"numba" in text:  # only modules with jitted code matter
            h.update(path.name.encode() + text)
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "safe-rmm" / "numba"
    return str(base / h.hexdigest()[:16])


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())


def make_env(
    scenario: str,
    /,
    *,
    noise="none",
    controller=None,
    seed: int | None = None,
    backend: str | None = None,
    config=None,
    config_file: str | None = None,
    sets=(),
    fused: bool = False,
    **overrides,
):
    """Build the PettingZoo ``ParallelEnv`` of ``scenario`` (SPEC 3).

    Args:
        scenario: ``"intersection"`` or ``"highway"``.
        noise: uncertainty model: ``none``, ``rand``, ``err_t`` or ``err_v``; or a dict of
            ``noise`` section fields, with the model name under ``"model"`` (default none).
        controller: a controller name from :data:`CONTROLLERS` (``"robust_mpc"``, ``"pid"``,
            ...; built for this config), a :class:`safe_rmm.control.base.Controller`, or
            None for lane keeping (``"simple"``); anything else is refused at once.
        seed: seed of the first episode.
        backend: ``"builtin"`` (default) or ``"sumo"``: HDVs driven by Eclipse SUMO
            (:mod:`safe_rmm.sumo`; needs the ``sumo`` extra); overrides ``env.backend``.
        config: a ready :class:`safe_rmm.settings.Config` (then no other overrides apply).
        config_file, sets: a TOML file and ``"section.field=value"`` overrides.
        fused: opt in to the fused fast path of lane keeping (:class:`CavEnv`; same numbers).
        **overrides: a section name with a dict (``scenario={"n_lanes": 4}``) or a bare field
            name owned by exactly one section (``n_lanes=4``, ``decision_period=0.1``).
    """
    from safe_rmm.env.cav_env import CavEnv
    from safe_rmm.settings import flat_overrides, load_config

    if isinstance(noise, dict):
        noise = dict(noise)
        model = noise.pop("model", "none")
        overrides["noise"], noise = noise, model
    if backend is not None:
        overrides["env"] = {**overrides.get("env", {}), "backend": backend}
    if config is None:
        config = load_config(scenario, config_file, sets, flat_overrides(overrides))
    elif config.scenario.name != scenario:
        raise ValueError(f"config is for {config.scenario.name!r}, not {scenario!r}")
    elif backend is not None:
        config = load_config(
            scenario, overrides={"env": {"backend": backend}}, base=config.model_dump(mode="json")
        )
    return CavEnv(
        config, noise=noise, controller=_controller(controller, config), seed=seed, fused=fused
    )


def _controller(controller, config):
    """A controller instance from a registry name, an instance or None."""
    from safe_rmm.control.base import Controller
    from safe_rmm.control.registry import make_controller

    if controller is None or isinstance(controller, Controller):
        return controller
    if isinstance(controller, str):
        return make_controller(controller, config)
    raise TypeError(
        f"controller: expected a name from safe_rmm.CONTROLLERS or a Controller, "
        f"got {type(controller).__name__}"
    )


_LAZY = {
    "CONTROLLERS": "safe_rmm.control.registry",
    "NOISES": "safe_rmm.env.noise",
    "METHODS": "safe_rmm.methods",
    "action_names": "safe_rmm.control.actions",
    "KEEP_LANE_MAX": "safe_rmm.control.actions",
    "CHANGE_LANE_LEFT": "safe_rmm.control.actions",
    "CHANGE_LANE_RIGHT": "safe_rmm.control.actions",
    "FIRST_LEVEL": "safe_rmm.control.actions",
}


def __getattr__(name: str):
    """The registries and action names (``safe_rmm.CONTROLLERS``, ``safe_rmm.action_names``),
    imported on first use so that ``import safe_rmm`` stays light."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'safe_rmm' has no attribute {name!r}")
