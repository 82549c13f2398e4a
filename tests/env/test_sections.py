"""The environment reads only its own sections of the run config (:class:`EnvSections`)."""

from types import SimpleNamespace

import numpy as np
import pytest

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.control.registry import make_controller
from safe_rmm.env.cav_env import CavEnv
from safe_rmm.env.sections import EnvSections
from safe_rmm.settings import Config, load_config

SECTIONS = sorted(n for n, v in vars(EnvSections).items() if isinstance(v, property))


def _episode(cfg, run_cfg: Config, controller: str, steps: int = 15) -> list:
    env = CavEnv(cfg, noise="err_v", controller=make_controller(controller, run_cfg))
    policy = SCRIPTED["random"](env)
    obs, _ = env.reset(seed=4)
    policy.reset(4)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, rewards, *_ = env.step(policy.act(obs))
        out.append((sorted(rewards.items()), env.world.state.copy()))
    return out


def test_the_sections_are_sections_of_the_run_config():
    assert set(SECTIONS) <= set(Config.model_fields)
    assert "train" not in SECTIONS and "rule" not in SECTIONS and "mpc" not in SECTIONS


@pytest.mark.parametrize(
    "scenario, controller", [("intersection", "robust_mpc"), ("highway", "simple")]
)
def test_an_env_given_only_its_sections_plays_the_same_episode(scenario, controller):
    run_cfg = load_config(scenario)
    only = SimpleNamespace(**{name: getattr(run_cfg, name) for name in SECTIONS})
    a, b = _episode(run_cfg, run_cfg, controller), _episode(only, run_cfg, controller)
    assert len(a) == len(b) > 0
    for (ra, sa), (rb, sb) in zip(a, b, strict=True):
        assert ra == rb
        np.testing.assert_array_equal(sa, sb)


def test_a_missing_section_is_noticed():
    run_cfg = load_config("highway")
    names = [n for n in SECTIONS if n != "planner"]
    with pytest.raises(AttributeError, match="planner"):
        CavEnv(SimpleNamespace(**{n: getattr(run_cfg, n) for n in names}))
