"""Hyper-parameters of (robust) MAPPO; defaults follow MAPPO and the paper, not the authors'
code (SPEC 5): clip 0.2, GAE lambda 0.95 (gamma is the env's, 0.99), IBP-reachable
worst-case target, kappa ramped from zero."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from safe_rmm.config import Frozen
from safe_rmm.robustness import PERCEPTION_BOUND

# Fields added after runs were saved: a run's identity (eval.training) leaves each out while it
# has its default, so that the runs saved before it existed keep theirs.
LATER_FIELDS = (
    "kl_init",
    "kl_init_anneal",
    "critic_warmup",
    "imitate",
    "imitate_episodes",
    "imitate_epochs",
)

# Fields removed because nothing read them, each with the value it had when removed. Saved run
# configs carry them and the identities of runs, cells and generic runs hashed them: loading
# drops one at that value (any other is refused, naming it), and every identity puts them back
# (with_retired), so that no saved run or cell changes its key.
RETIRED_FIELDS: dict[str, Any] = {"q_epochs": 4}


def without_retired(train: Mapping[str, Any]) -> dict[str, Any]:
    """A train section (a saved or given dict) without the fields of :data:`RETIRED_FIELDS`
    that hold their retired values; one holding another value stays (for
    :class:`TrainConfig` to refuse)."""
    return {k: v for k, v in train.items() if not (k in RETIRED_FIELDS and v == RETIRED_FIELDS[k])}


def without_later(train: Mapping[str, Any]) -> dict[str, Any]:
    """A train section dump without the fields of :data:`LATER_FIELDS` that hold their defaults
    (the generic trainer's identity, :func:`safe_rmm.marl.generic.fingerprint`, as the driving
    runs' leave them out: a field added later leaves the runs saved before it theirs)."""
    fields = TrainConfig.model_fields
    return {k: v for k, v in train.items() if not (k in LATER_FIELDS and v == fields[k].default)}


def with_retired(train: Mapping[str, Any]) -> dict[str, Any]:
    """A train section dump (``model_dump(mode="json")``) with the retired fields at their
    retired values: the section as run identities hashed it before the fields were removed."""
    return {**train, **RETIRED_FIELDS}


class TrainConfig(Frozen):
    """One training run."""

    episodes: int = Field(
        400,
        ge=1,
        description="training episodes: about 10 minutes of Safe-RMM on the paper's scenarios "
        "on 2 idle cores, validation included (bench/train.py --workers 1: 440 on the "
        "intersection, 560 on the highway; intersection_dense fits about 200); the paper's "
        "200 is --set train.episodes=200, and reproduce's default",
    )
    episodes_per_update: int = Field(2, ge=1, description="episodes collected per PPO update")
    workers: int = Field(2, ge=1, description="parallel rollout processes")
    ray_address: str | None = Field(None, description="run rollouts on Ray: auto, local, host:port")
    hidden: int = Field(64, ge=8, description="width of the two hidden layers")
    lr_actor: float = Field(
        2e-3, ge=0, description="actor learning rate; 0 freezes the actor (docs/history.md)"
    )
    lr_critic: float = Field(1e-3, gt=0)
    lr_q: float = Field(1e-3, gt=0)
    lr_schedule: Literal["constant", "linear"] = Field(
        "constant",
        description="linear: every learning rate falls linearly to 0 at the last "
        "episode (MAPPO's linear decay), so that late updates stop moving a good policy",
    )
    keep_max_bias: float = Field(
        1.5,
        description="initial logit of action 0 (KEEP_LANE_MAX) "
        "above the others' [nats]; 0: a uniform first policy "
        "(docs/history.md)",
    )
    epochs: int = Field(8, ge=1, description="PPO epochs per update")
    minibatches: int = Field(2, ge=1)
    clip: float = Field(0.2, gt=0, lt=1, description="PPO ratio clip (authors' code: 0.1)")
    lam: float = Field(0.95, ge=0, le=1, description="GAE lambda")
    entropy: float = Field(0.003, ge=0, description="entropy bonus")
    advantage_sign: Literal[1, -1] = Field(
        1,
        description="-1 reverses the policy "
        "gradient (the actor learns to do worse): a "
        "negative control of learning checks",
    )
    target_kl: float = Field(
        0.0,
        ge=0,
        description="stop an update's epochs once the mean "
        "approximate KL of an epoch exceeds 1.5 x this (0: never)",
    )
    kl_init: float = Field(
        0.0,
        ge=0,
        description="weight of a penalty on KL(pi || pi_0), the policy's divergence from its "
        "initial policy at the batch's observations [per nat]; it falls linearly to 0 at "
        "kl_init_anneal of the episodes (0: none)",
    )
    kl_init_anneal: float = Field(
        0.5, gt=0, le=1, description="share of the episodes over which kl_init falls to 0"
    )
    critic_warmup: int = Field(
        0,
        ge=0,
        description="episodes at the start whose updates train only the critic (and the "
        "worst-case Q); the actor stays at its initial policy (0: none)",
    )
    imitate: str = Field(
        "",
        description="a teacher policy (a scripted one: first_come, keep_lane_max, ...) that "
        "the actor imitates before the first update; the clone is the initial policy pi_0 "
        "(kl_init's reference, validated first) (marl.imitation; '': none)",
    )
    imitate_episodes: int = Field(32, ge=1, description="episodes the teacher plays for imitate")
    imitate_epochs: int = Field(
        200, ge=1, description="full-batch cross-entropy steps of the imitation"
    )
    max_grad_norm: float = Field(10.0, gt=0)
    value_huber: float = Field(10.0, gt=0)
    # robust parts (Safe-RMM); kappa_max = reg_weight = 0 is plain MAPPO (Safe-MM)
    kappa_max: float = Field(0.0, ge=0, le=1, description="weight of the worst-case Q term")
    kappa_schedule: Literal["linear", "exp", "constant"] = "linear"
    ramp_start: float = Field(0.2, ge=0, lt=1, description="share of episodes before the ramp")
    reg_weight: float = Field(0.0, ge=0, description="lambda_reg of the state regulariser")
    eps_max: float = Field(
        PERCEPTION_BOUND,
        ge=0,
        description="perturbation bound [m, m/s] on others; in a run config: "
        "max(robustness.epsilon) (safe_rmm.robustness)",
    )
    reg_steps: int = Field(5, ge=1, description="signed-gradient steps of the KL maximiser")
    wq_target: Literal["ibp", "all"] = Field("ibp", description="worst-case action set")
    tau: float = Field(0.01, gt=0, le=1, description="soft update of the target worst-case Q")
    checkpoint_every: int = Field(10, ge=1, description="episodes between checkpoints")
    validate_every: int = Field(
        20,
        ge=0,
        description="episodes between greedy validations of "
        "the policy on held-out episodes; the best one is kept as "
        "checkpoints/best and is what evaluation loads (0: none, the "
        "last checkpoint is used)",
    )
    validate_episodes: int = Field(
        20,
        ge=1,
        description="episodes of each validation (the "
        "same seeds every time, a stream of their own)",
    )
    keep_checkpoints: int = Field(3, ge=1)
    torch_threads: int = Field(1, ge=1, description="torch threads of the learner")

    @model_validator(mode="before")
    @classmethod
    def _retired(cls, data: Any) -> Any:
        """Drop a retired field at its retired value (saved runs); refuse any other value."""
        if not isinstance(data, Mapping):
            return data
        kept = without_retired(data)
        refused = sorted(RETIRED_FIELDS.keys() & kept.keys())
        if refused:
            name = refused[0]
            raise PydanticCustomError(
                "retired_field",
                "train.{name} was removed because nothing read it (saved runs carry {old}, "
                "which is dropped); got {got}: remove it",
                {"name": name, "old": repr(RETIRED_FIELDS[name]), "got": repr(kept[name])},
            )
        return kept

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.episodes_per_update > self.episodes:
            raise ValueError("episodes_per_update must not exceed episodes")
        return self

    def kl_init_weight(self, episode: int) -> float:
        """Weight of the KL penalty towards the initial policy in the update at ``episode``."""
        end = self.kl_init_anneal * self.episodes
        return self.kl_init * max(1.0 - episode / end, 0.0)

    @property
    def robust(self) -> bool:
        return self.kappa_max > 0 or self.reg_weight > 0
