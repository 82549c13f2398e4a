"""Forward invariance of the robust CBF in the real simulator (truth model, lag, substeps).

Random initial states with true barrier b >= delta, a leader that behaves within the modelled
bounds (IDM, or a hard stop-and-go brake), and perception noise with ||w||_inf <= epsilon (fresh
random draws each tick, or held at a vertex of the box): the true barrier must stay >= 0 under
``RobustMpcCbf``, or else the fallback was flagged and the CAV stopped without a collision. The
negative control runs the same search on the non-robust MPC and must find a violation.

At high closing speeds the safe set is the intersection of ``b >= 0`` and the stopping barrier
``h >= 0`` (:mod:`safe_rmm.control.barrier`): the ellipse alone cannot be kept under the braking
limit. There the start needs both, and the negative control is the controller without the
stopping barrier.
"""

import numpy as np
import pytest
from conftest import ClosedLoop, highway_road
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.eval.metrics import true_min_barrier

BARRIER = BarrierConfig()
EPS = np.array(BARRIER.epsilon)
DELTA = 0.05
ROAD = highway_road(3)

case = st.fixed_dictionaries(
    {
        "v_ego": st.floats(4.0, 16.0),
        "v_lead": st.floats(0.0, 12.0),
        "gap": st.floats(15.0, 60.0),
        "behaviour": st.sampled_from(["idm", "stop_go"]),
        "t_brake": st.floats(0.3, 3.0),
        "lead_lane": st.sampled_from([1, 1, 0, 2]),
        "noise": st.sampled_from(["random", "vertex"]),
        "noise_seed": st.integers(0, 2**31),
        "signs": st.lists(st.sampled_from([-1.0, 1.0]), min_size=4, max_size=4),
    }
)


fast = st.fixed_dictionaries(
    {
        "v_ego": st.floats(16.0, 24.0),
        "v_lead": st.floats(0.0, 10.0),
        "gap": st.floats(20.0, 90.0),
        "behaviour": st.just("stop_go"),
        "t_brake": st.floats(0.0, 2.0),
        "lead_lane": st.just(1),
        "noise": st.sampled_from(["random", "vertex"]),
        "noise_seed": st.integers(0, 2**31),
        "signs": st.lists(st.sampled_from([-1.0, 1.0]), min_size=4, max_size=4),
    }
)


# The negative controls search for one violating case; shrinking it (each step a 6 s closed
# loop) would only make the counterexample smaller, so the search stops at the first one found.
SEARCH = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    phases=[Phase.generate],
)


def _true_stop_h(c) -> float:
    """The stopping barrier of the start, from the truth (ego and leader in lane 1)."""
    d0 = BARRIER.stop_margin + 4.5
    beta = min(BARRIER.stop_decel, 5.886)
    wall = c["gap"] + c["v_lead"] ** 2 / (2 * 5.886) - d0
    return (wall - BARRIER.stop_lag * c["v_ego"] - c["v_ego"] ** 2 / (2 * beta)) / d0


def _error(c):
    rng = np.random.default_rng(c["noise_seed"])
    signs = np.array(c["signs"])

    def err(t, truth):
        if c["noise"] == "vertex":
            return np.tile(signs * EPS, (len(truth), 1))
        return rng.uniform(-1.0, 1.0, truth.shape) * EPS

    return err


def _loop(c) -> ClosedLoop:
    ego = (1, 60.0, c["v_ego"])
    lead = (c["lead_lane"], 60.0 + c["gap"], c["v_lead"], c["behaviour"])
    return ClosedLoop(
        ROAD, ego, [lead], stop_go=(c["t_brake"], 6.0, 0.5, 1.5, 2.0), error=_error(c)
    )


def _outcome(
    c, robust: bool, barrier: BarrierConfig = BARRIER, stop_h: bool = False, solver: str = "daqp"
) -> tuple[dict, float] | None:
    loop = _loop(c)
    b0 = true_min_barrier(loop.world, BARRIER)
    if not b0 >= DELTA or (stop_h and not _true_stop_h(c) >= DELTA):
        return None  # start outside the safe set (or no constrained neighbour)
    ctrl = RobustMpcCbf(loop.vehicle, MpcConfig(robust=robust, solver=solver), barrier)
    out = loop.run(ctrl, 6.0, BARRIER)
    return out, float(loop.world.state[0, 3])


def _violated(res) -> bool:
    out, v_end = res
    if out["collisions"]:
        return True
    if out["min_true_b"] >= 0.0:
        return False
    return not (out["fallbacks"] > 0 and v_end < 0.5)


def _assert_safe(c, res) -> None:
    """No collision, and the true barrier kept (or a flagged fallback that stopped)."""
    out, v_end = res
    assert not out["collisions"], (c, out["collisions"])
    assert not _violated(res), (c, out["min_true_b"], out["fallbacks"], v_end)


def _checked_starts(strategy, examples: int, stop_h: bool = False, solver: str = "daqp") -> int:
    """Run the safety property on ``examples`` drawn cases; returns how many of them started
    inside the safe set and were really checked (the others return early, unchecked)."""
    checked = set()

    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
    )
    @given(strategy)
    def prop(c):
        res = _outcome(c, robust=True, stop_h=stop_h, solver=solver)
        if res is not None:  # else the start is outside the safe set
            _assert_safe(c, res)
            checked.add(repr(sorted(c.items())))

    prop()
    return len(checked)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_robust_mpc_keeps_the_true_barrier_nonnegative(solver):
    # 15 of the 20 derandomized cases start inside both barriers (hypothesis 6.173.2): a start
    # inside the ellipse's set but not the stopping barrier's (14 m/s, 21 m behind a standing
    # leader) cannot stop in time with either solver, so it is no start to check
    assert _checked_starts(case, 20, stop_h=True, solver=solver) >= 15


def test_negative_control_nonrobust_mpc_is_violated_under_the_same_noise():
    def violated(c):
        res = _outcome(c, robust=False)
        return res is not None and _violated(res)

    found = find(
        case,
        violated,
        settings=SEARCH,
    )
    assert violated(found)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_robust_mpc_stops_behind_a_hard_braking_leader_from_high_speed(solver):
    # 15 of the 40 derandomized cases start inside both barriers (hypothesis 6.173.2)
    assert _checked_starts(fast, 40, stop_h=True, solver=solver) >= 12


def test_negative_control_without_the_stopping_barrier_is_violated_from_high_speed():
    """Without the stopping barrier the ellipse is lost (only the fallback avoids contact)."""
    off = BARRIER.model_copy(update={"stopping": False})

    def violated(c):
        res = _outcome(c, robust=True, barrier=off, stop_h=True)
        return res is not None and _violated(res)

    found = find(
        fast,
        violated,
        settings=SEARCH,
    )
    assert violated(found)
