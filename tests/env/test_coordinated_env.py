"""The environment under ``planner.action_set = coordinated``: the action space (every base
action at every intent level), the tiled masks, the conflict block of the observation and its
IBP bound, and a never-yielding policy driving exactly as under ``paper``."""

from __future__ import annotations

import numpy as np

import safe_rmm
from safe_rmm.control.actions import coordinated_names, split
from safe_rmm.env.conflicts import conflict_block
from safe_rmm.env.observation import PER_CONFLICT, n_features, n_lane_end, noise_scale
from safe_rmm.env.perception import lane_reports
from safe_rmm.settings import load_config

COORD = ["planner.action_set=coordinated", "planner.intent_levels=3"]


def test_the_coordinated_set_turns_the_conflict_block_on():
    cfg = load_config("intersection", sets=COORD)
    assert cfg.observation.conflict_features and cfg.planner.n_actions == 24
    off = load_config("intersection", sets=[*COORD, "observation.conflict_features=false"])
    assert not off.observation.conflict_features
    assert not load_config("intersection").observation.conflict_features  # paper: unchanged
    names = coordinated_names(5, 3)
    assert names[0] == "KEEP_LANE_MAX/go" and names[8] == "KEEP_LANE_MAX/q1"
    assert names[-1] == "KL_4/yield" and split(17, 8) == (1, 2)


def test_masks_repeat_the_base_mask_at_every_level():
    env = safe_rmm.make_env("highway", seed=3, config=load_config("highway", sets=COORD))
    obs, _ = env.reset(seed=3)
    for ob in obs.values():
        m = ob["action_mask"]
        assert m.shape == (24,) and (m[:8] == m[8:16]).all() and (m[:8] == m[16:]).all()
        assert ob["observation"].shape == (n_features(env.cfg.observation),)


def _play(cfg, actions_of, seed=5):
    env = safe_rmm.make_env(cfg.scenario.name, seed=seed, config=cfg)
    obs, _ = env.reset(seed=seed)
    out = []
    while env.agents:
        obs, rew, *_ = env.step({a: actions_of(a) for a in env.agents})
        out.append((sorted(rew.items()), env.world.state.copy()))
    return out


def test_never_yielding_drives_as_the_paper():
    paper, coord = load_config("intersection"), load_config("intersection", sets=COORD)
    a = _play(paper, lambda a: 0)
    b = _play(coord, lambda a: 0)
    assert len(a) == len(b)
    for (ra, sa), (rb, sb) in zip(a, b, strict=True):
        assert ra == rb
        np.testing.assert_array_equal(sa, sb)


def test_an_intent_above_the_levels_is_refused():
    cfg = load_config("intersection", sets=COORD)
    env = safe_rmm.make_env("intersection", seed=1, config=cfg)
    env.reset(seed=1)
    try:
        env.step({a: 24 for a in env.agents})
    except ValueError as e:
        assert "outside" in str(e)
    else:
        raise AssertionError("action 24 accepted")


def test_conflict_block_is_exact_but_for_the_distance_and_within_its_ibp_bound():
    cfg = load_config("intersection_dense", sets=COORD)
    env = safe_rmm.make_env("intersection_dense", seed=2, config=cfg)
    env.reset(seed=2)
    for _ in range(10):
        env.step({a: 0 for a in env.agents})
    w, ocfg = env.world, cfg.observation
    truth = env.truth
    k = ocfg.n_neighbours
    dist = np.hypot(
        truth[None, :, 0] - truth[w.cav_idx, None, 0], truth[None, :, 1] - truth[w.cav_idx, None, 1]
    )
    dist[np.arange(len(w.cav_idx)), w.cav_idx] = np.inf
    slots = np.argsort(dist, axis=1, kind="stable")[:, :k]
    on = lane_reports(w) > 0.0
    intent = np.zeros(len(w.cav_idx), dtype=np.int64)
    args = (on, intent, 3, ocfg.pos_scale, 4.15, cfg.barrier.cross_range)
    exact = conflict_block(w, slots, np.repeat(truth[None], len(w.cav_idx), 0), *args)
    assert exact[:, 0::PER_CONFLICT].sum() > 0  # some shared conflicts ahead
    scale = noise_scale(ocfg)[n_lane_end(ocfg) :]
    rng = np.random.default_rng(0)
    e = 1.3
    for _ in range(20):
        err = rng.choice([-e, e], size=(len(w.cav_idx), w.n, 4))
        noisy = conflict_block(w, slots, truth[None] + err, *args)
        assert (np.abs(noisy - exact) <= scale * e + 1e-6).all()


def test_conflict_block_matches_the_environment_observation():
    cfg = load_config("intersection", sets=COORD)
    env = safe_rmm.make_env("intersection", seed=4, config=cfg)
    obs, _ = env.reset(seed=4)
    start = n_lane_end(cfg.observation)
    for ob in obs.values():
        block = ob["observation"][start:]
        assert block.shape == (PER_CONFLICT * cfg.observation.n_neighbours,)
        assert set(np.unique(block[0::PER_CONFLICT])) <= {0.0, 1.0}
        intents = block[3::PER_CONFLICT][block[0::PER_CONFLICT] > 0]
        assert (intents == 1.0).all()  # everyone on go at the start
