"""Typed episodic-RL experiment configs (loaded by `mpil.config.load_config` with `key.sub=value` overrides).

One schema serves TCE, BBRL and TOP-ERL (its own section `top_erl`); a config names its algorithm (`algo`), and
the sections that algorithm does not read keep their defaults. Defaults are TCE's box-pushing settings (the
dissertation's Table B.2 as the TCE reference code sets them): ProDMP with 8 bases per joint, tau 2 s, alpha 10,
alpha_x 3, bandwidth 3, scales 0.3 / 0.3, auto-scaled basis, absolute goal; policy 128x2 leaky_relu, min_std
1e-4, state-independent full covariance; critic 256x2; KL bounds 0.05 / 0.0005; 50 / 50 epochs; lr 3e-4 / 1e-3
with the linear decay to 1 % over 10,000 iterations; float64.

Keys renamed since an earlier release are listed in each section's `RENAMED` (old -> new): an old key is refused
naming the new one, and `upgrade_run_config` renames them in the config a run folder recorded.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Literal, get_args

from mpil.config import load_config
from mpil.models import MPSpec

Algo = Literal["tce", "bbrl", "top_erl"]
ALGOS: tuple[str, ...] = get_args(Algo)
MAX_INIT_STD = 100.0
"""Upper bound of policy.init_std (parameter units): a std of 100 already samples ProDMP weights and goals
(x mp.weights_scale / mp.goal_scale, O(0.1-1)) tens of rad from the mean, and from ~710 on the softplus
parametrisation of the factor overflows (`mpil.rl.policy`)."""


def _at_least(section: str, obj: object, minimum: float, *names: str) -> None:
    for name in names:
        if getattr(obj, name) < minimum:
            raise ValueError(f"{section}.{name} must be >= {minimum}, got {getattr(obj, name)}")


def _positive(section: str, obj: object, *names: str) -> None:
    for name in names:
        if not getattr(obj, name) > 0:
            raise ValueError(f"{section}.{name} must be > 0, got {getattr(obj, name)}")


@dataclass
class EnvConfig:
    """The task and how episodes are collected.

    id: a gymnasium id of `mpil.envs` (e.g. mpil/BoxPushingDense-v0), or "bandit" (the known-answer task of
    `mpil.rl.rollout.BanditCollector`). pd: the joint PD gains of `mpil.rl.rollout.PD_GAINS` (box_pushing,
    hopper_jump, teleop). context: indices
    of the reset observation the policy sees (empty: all of it). episodes: episodes per iteration. workers:
    rollout processes (0: the largest divisor of `episodes` not above the usable cores; the result does not
    depend on it). eval_episodes: deterministic (mean-policy) episodes of an evaluation, on fixed seeds.
    eval_every: iterations between evaluations (the last iteration is always evaluated).
    """

    id: str = "mpil/BoxPushingDense-v0"
    pd: str = "box_pushing"
    context: list[int] = field(default_factory=list)
    episodes: int = 152
    workers: int = 0
    eval_episodes: int = 152
    eval_every: int = 25

    def __post_init__(self) -> None:
        check_env_id(self.id)
        _at_least("env", self, 1, "episodes", "eval_episodes", "eval_every")
        _at_least("env", self, 0, "workers")
        if any(i < 0 for i in self.context):
            raise ValueError(f"env.context must hold observation indices >= 0, got {self.context}")


BOX_PUSHING_MP = MPSpec(kind="prodmp", num_dof=7, num_basis=8, tau=2.0, alpha=10.0, alpha_phase=3.0,
                        basis_width=3.0, init="given", weights_scale=0.3, goal_scale=0.3, auto_scale_basis=True)
"""The RL default `mp`: the joint-space ProDMP of TCE's box pushing (Table B.2). A config's `mp` section
changes it key by key; its duration is the episode's (steps x dt), which tau must not exceed."""


@dataclass
class PolicyConfig:
    """Context -> N(mean, L L^T) over the ProDMP parameters (`mpil.rl.policy.EpisodicPolicy`).

    hidden/activation: the mean MLP. min_std: floor on the Cholesky diagonal (parameter units). init_std: the
    initial diagonal of L. contextual_cov: L from a second MLP of the context (default: one learned factor)."""

    hidden: list[int] = field(default_factory=lambda: [128, 128])
    activation: str = "leaky_relu"
    min_std: float = 1e-4
    init_std: float = 1.0
    contextual_cov: bool = False

    def __post_init__(self) -> None:
        _positive("policy", self, "min_std")
        if not self.min_std < self.init_std <= MAX_INIT_STD:
            raise ValueError(f"policy.init_std must be > policy.min_std ({self.min_std}) and <= {MAX_INIT_STD} "
                             f"(parameter units), got {self.init_std}")


@dataclass
class CriticConfig:
    """V-function MLP (`mpil.rl.critic.ValueNet`) on running-normalised states. lr: Adam; epochs: full-batch
    passes per iteration; minibatches: splits of each pass."""

    hidden: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "leaky_relu"
    lr: float = 1e-3
    weight_decay: float = 0.0
    epochs: int = 50
    minibatches: int = 1

    def __post_init__(self) -> None:
        if not 0.0 < self.lr <= 1.0:  # as train.lr: Adam moves every weight by about lr per step
            raise ValueError(f"critic.lr must be in (0, 1], got {self.lr}")
        _at_least("critic", self, 0, "weight_decay")
        _at_least("critic", self, 1, "epochs", "minibatches")


@dataclass
class ProjectionConfig:
    """Trust-region projection (`mpil.rl.projections`). kind: kl, w2 or frobenius; mean_bound / cov_bound in
    the kind's units (nats for kl); trust_region_coeff: weight of the trust-region loss; entropy: the entropy
    lower-bound schedule after the projection (none, linear or exp) towards entropy_target nats per dimension
    over train.iterations; set_variance: BBRL's overwrite of the learned factor with its projection after the
    policy epochs (the trust-region loss then has no covariance term)."""

    kind: Literal["kl", "w2", "frobenius"] = "kl"
    mean_bound: float = 0.05
    cov_bound: float = 5e-4
    trust_region_coeff: float = 1.0
    entropy: Literal["none", "linear", "exp"] = "linear"
    entropy_target: float = 0.0
    entropy_temperature: float = 0.5
    set_variance: bool = False

    def __post_init__(self) -> None:
        _positive("projection", self, "mean_bound", "cov_bound", "entropy_temperature")
        _at_least("projection", self, 0, "trust_region_coeff")


@dataclass
class TrainConfig:
    """The loop. iterations: collect-update rounds (may grow on resume; 0 evaluates and saves the initial policy only,
    e.g. an --init model as imitation left it). lr / weight_decay / epochs: the policy's Adam and full-batch passes per
    iteration. policy_start (TCE): the first iteration that updates the policy (the earlier ones fit the critic only, a
    warm-up that keeps an --init policy from being moved by an untrained critic). final_lr_fraction / decay_iterations:
    both learning rates (policy and critic) fall linearly from lr to lr x final_lr_fraction over the first
    decay_iterations iterations, then stay (1: no decay; the reference decays to 0.01 over 10,000). num_points: TCE's
    time points per episode (num_points - 1 segments). gae_lambda: TCE's critic targets (gamma = 1). reward_event (TCE
    and TOP-ERL; BBRL learns from the returns, which it does not change): a numeric key of the env's last-step info
    holding the 1-based control step of an event (0: it did not happen; the hopper's take_off_step); each episode's
    rewards from that step on are summed onto it before the advantages and critic targets, or before TOP-ERL stores the
    episode (the reference's make_mdp_reward, which makes a reward decided by the past predictable from the state; the
    returns are unchanged); empty: the rewards as paid. normalize_advantages: over the batch. seed: in [0, 2**32).
    device: auto (CUDA when present), cpu or cuda. dtype: float64 (the reference's box and hopper) or float32. threads:
    torch CPU threads (0: torch's default). keep: the policy `mpil eval rl` evaluates: "last", or "best", the one of the
    best evaluation during training (success, then return; those evaluations run on the validation starts, never on the
    final test starts)."""

    RENAMED: ClassVar[dict[str, str]] = {"lr_final_factor": "final_lr_fraction",
                                         "lr_decay_iterations": "decay_iterations"}

    iterations: int = 7500
    lr: float = 3e-4
    weight_decay: float = 0.0
    epochs: int = 50
    policy_start: int = 0
    decay_iterations: int = 10000
    final_lr_fraction: float = 0.01
    num_points: int = 25
    gae_lambda: float = 0.95
    reward_event: str = ""
    normalize_advantages: bool = True
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    dtype: Literal["float64", "float32"] = "float64"
    threads: int = 0
    progress: bool = True
    keep: Literal["last", "best"] = "last"

    def __post_init__(self) -> None:
        if self.keep not in ("last", "best"):
            raise ValueError(f"train.keep must be 'last' or 'best', got {self.keep!r}")
        _at_least("train", self, 0, "iterations")  # 0: only evaluate the initial policy (an --init model as it is)
        _at_least("train", self, 1, "epochs", "decay_iterations")
        _at_least("train", self, 2, "num_points")
        _at_least("train", self, 0, "weight_decay", "threads", "policy_start")
        if not 0.0 < self.lr <= 1.0:
            raise ValueError(f"train.lr must be in (0, 1], got {self.lr}")
        if not 0 <= self.seed < 2**32:  # what every seed consumer takes (numpy's RandomState the narrowest)
            raise ValueError(f"train.seed must be in [0, 2**32), got {self.seed}")
        if not 0.0 < self.final_lr_fraction <= 1.0:
            raise ValueError(f"train.final_lr_fraction must be in (0, 1], got {self.final_lr_fraction}")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"train.gae_lambda must be in [0, 1], got {self.gae_lambda}")


@dataclass
class TopERLConfig:
    """TOP-ERL's replay, transformer critic and update schedule (`mpil.rl.top_erl`, dissertation Ch. 5). Defaults: the
    reference code's box-dense config (where it differs from Table C.3 the code's values, which produced the published
    curves).

    buffer_size / batch_size: trajectories held (FIFO, at least a batch) / sampled with replacement per gradient step.
    critic_steps / policy_steps: gradient steps per iteration. critic_start / policy_start: the first iteration
    (1-based) with critic / policy updates (warm-up: collect only; critic_start <= policy_start); an update also waits
    until the buffer holds batch_size trajectories, and a run must reach its first policy update
    (`check_top_erl_schedule`). max_segments: segment counts n = 1..max_segments give the candidate lengths T // n
    (`mpil.rl.top_erl.segment_lengths`). n_layer, n_head, n_embd, dropout, layer_norm: the critic transformer.
    target_rate: Polyak rate rho of the target critic, phi_tar <- (1 - rho) phi_tar + rho phi; target_update: "step"
    after every critic gradient step (the code) or "iteration" once per iteration (Algorithm 4). target_policy_rate: the
    same rate for the target policy, the reference the trust region bounds the policy against, once per iteration after
    the policy steps. policy_loss: "sum" of the L prefix Q values per segment, averaged over trajectories and segments
    (the code), or "mean" over segments and steps (Eq. 5.9). gamma: discount of the N-step targets (Eq. 5.8).
    reward_scale: the critic learns the returns of reward_scale x r (1 in the reference, which normalises nothing; short
    CPU runs shrink returns of O(100) so the critic, which starts near 0, reaches their scale in few steps)."""

    RENAMED: ClassVar[dict[str, str]] = {"old_policy_rate": "target_policy_rate"}

    buffer_size: int = 5000
    batch_size: int = 512
    critic_steps: int = 30
    policy_steps: int = 15
    critic_start: int = 300
    policy_start: int = 2000
    max_segments: int = 25
    n_layer: int = 2
    n_head: int = 8
    n_embd: int = 128
    dropout: float = 0.0
    layer_norm: bool = True
    target_rate: float = 0.005
    target_update: Literal["step", "iteration"] = "step"
    target_policy_rate: float = 0.005
    policy_loss: Literal["sum", "mean"] = "sum"
    gamma: float = 1.0
    reward_scale: float = 1.0

    def __post_init__(self) -> None:
        _positive("top_erl", self, "reward_scale")
        _at_least("top_erl", self, 1, "buffer_size", "batch_size", "critic_steps", "policy_steps", "critic_start",
                  "policy_start", "max_segments", "n_layer", "n_head", "n_embd")
        if self.buffer_size < self.batch_size:  # an update waits for a full batch: it would never come
            raise ValueError(f"top_erl.buffer_size ({self.buffer_size}) must be >= top_erl.batch_size "
                             f"({self.batch_size}): the buffer never holds a batch, so nothing is ever trained")
        if self.critic_start > self.policy_start:
            raise ValueError(f"top_erl.critic_start ({self.critic_start}) must be <= top_erl.policy_start "
                             f"({self.policy_start}): the policy would learn from an untrained critic")
        if self.n_embd % self.n_head:
            raise ValueError(f"top_erl.n_embd ({self.n_embd}) must be a multiple of top_erl.n_head ({self.n_head})")
        for name in ("dropout", "target_rate", "target_policy_rate", "gamma"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"top_erl.{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass
class RLConfig:
    """One episodic-RL experiment. algo: the algorithm that trains it (`mpil.rl.tce`, `mpil.rl.bbrl` or
    `mpil.rl.top_erl`); a config that varies another by its algorithm sets its own (algo is inherited)."""

    name: str = "rl"
    algo: Algo = "tce"
    env: EnvConfig = field(default_factory=EnvConfig)
    mp: MPSpec = field(default_factory=lambda: BOX_PUSHING_MP)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    top_erl: TopERLConfig = field(default_factory=TopERLConfig)

    def __post_init__(self) -> None:
        # the policy's parameters drive a closed-form ProDMP from the measured start state of each episode
        if self.mp.kind != "prodmp" or self.mp.init != "given":
            raise ValueError(f"episodic RL drives a ProDMP from the measured start state: mp.kind must be 'prodmp' "
                             f"and mp.init 'given', got {self.mp.kind!r} and {self.mp.init!r}")
        if self.train.policy_start and self.algo != "tce":
            raise ValueError(f"train.policy_start is TCE's critic warm-up; {self.algo} does not read it"
                             + (" (TOP-ERL's is top_erl.policy_start)" if self.algo == "top_erl" else ""))


def check_env_id(env_id: str) -> None:
    """ValueError naming env.id unless it is "bandit" or a registered episodic mpil env (a `MujocoTaskEnv` of
    `mpil.envs` with a fixed episode length: the rollouts track the ProDMP with its joint PD)."""
    if env_id == "bandit":
        return
    import gymnasium as gym

    import mpil.envs  # registers the mpil ids
    from mpil.envs.base import MujocoTaskEnv

    known = ", ".join(sorted(mpil.envs.ENV_IDS)) + " or 'bandit'"
    if env_id not in gym.registry:
        raise ValueError(f"env.id {env_id!r} is not a registered environment; use one of {known}")
    spec = gym.registry[env_id]
    entry = spec.entry_point
    # foreign entry points are not loaded: they may import anything; only an mpil env has the joint PD interface
    creator = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) and entry.startswith("mpil.") \
        else entry
    if not (isinstance(creator, type) and issubclass(creator, MujocoTaskEnv) and spec.max_episode_steps):
        raise ValueError(f"env.id {env_id!r} is not an episodic mpil env (episodic RL needs an mpil.envs env with "
                         f"joint PD tracking and a fixed episode length); use one of {known}")


def check_top_erl_schedule(cfg: RLConfig) -> None:
    """ValueError naming the keys when a TOP-ERL run of `cfg` would end without one policy update: the first
    comes at iteration max(top_erl.policy_start, the one that fills a batch). train.iterations 0 (evaluate the
    initial policy only) is allowed."""
    tc, iterations = cfg.top_erl, cfg.train.iterations
    if iterations == 0:
        return
    hint = "the run would never update its policy; lower it or raise train.iterations"
    if tc.policy_start > iterations:
        raise ValueError(f"top_erl.policy_start ({tc.policy_start}) is after train.iterations ({iterations}): {hint}")
    filled = -(-tc.batch_size // cfg.env.episodes)  # the first iteration whose buffer holds a batch
    if filled > iterations:
        raise ValueError(f"top_erl.batch_size ({tc.batch_size}) needs {filled} iterations of env.episodes "
                         f"({cfg.env.episodes}) to fill, more than train.iterations ({iterations}): {hint}")


def upgrade_run_config(config: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """A run config as a run folder recorded it (config.yaml, a checkpoint's `config`) in today's key names:
    each section's `RENAMED` keys renamed. Returns it and the dotted old keys it held (none for a current run)."""
    out, renamed = dict(config), []
    for f in fields(RLConfig):
        section = out.get(f.name)
        if not isinstance(section, dict):
            continue
        names = getattr(f.default_factory, "RENAMED", {})
        if any(old in section for old in names):
            renamed += [f"{f.name}.{old}" for old in names if old in section]
            out[f.name] = {names.get(k, k): v for k, v in section.items()}
    return out, renamed


def load_rl_config(path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> RLConfig:
    """An `RLConfig` from a YAML file (or the defaults) with "key.sub=value" overrides."""
    return load_config(RLConfig, path, overrides)
