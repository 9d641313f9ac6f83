"""Every hyperparameter of a training run, as one tree of small dataclasses (defaults:
the paper's discrete-task values, SPEC §6-§7). YAML files under ``configs/`` and dotted
``key=value`` overrides (``optim.lr=3e-4``) fill it through ``comet.config.load_config``;
each section checks its own values, ``TrainConfig`` the ones that span sections. A
config of the old flat form (run directories written before the tree) is mapped by
``comet.train.legacy``. Why each default is what it is: docs/decisions.md."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from comet.config import check_non_negative, check_positive
from comet.mcts import SearchConfig, SearchResult
from comet.train import legacy

ALGOS = ("comet", "unizero", "ocrl_ppo", "ocdreamer", "sold", "random")


@dataclass
class EnvConfig:
    task: str = "ObjectGoal"  # a COMET task name or a gymnasium id
    kwargs: dict = field(default_factory=dict)  # passed to gymnasium.make
    num_envs: int = 8  # collection environments, one batched search for all
    # the collection environments' rewards times this, what every algorithm learns from
    # (Object Reaching pays CausalWorld's 0.04); evaluations report the task's own
    reward_scale: float = 1.0

    def __post_init__(self):
        check_positive(self, "num_envs", "reward_scale")


@dataclass
class RunConfig:
    """The budget and the loop's schedule, in env steps."""

    total_env_steps: int = 500_000
    replay_ratio: float = 0.25  # gradient steps per environment step
    learning_starts: int = 0  # env steps before the first gradient step
    checkpoint_every: int = 10_000
    # keep every checkpoint's networks (not its replay buffer) after the last two, so
    # that `comet eval --step` can score any of them
    keep_weights: bool = False
    log_every: int = 1_000
    max_minutes: float | None = None  # stop early (checkpoint and evaluation) after this

    def __post_init__(self):
        check_positive(self, "total_env_steps", "checkpoint_every", "log_every")
        check_non_negative(self, "replay_ratio", "learning_starts")


@dataclass
class EvalConfig:
    """Greedy evaluation on its own environments (no root noise, argmax of visits)."""

    every: int = 20_000  # env steps
    episodes: int = 30
    envs: int = 10
    simulations: int = 50
    # the last evaluation also plays a uniform random policy on the same episodes
    # (eval/random_success_rate, eval/random_return): the baseline a score is read against
    beside_random: bool = False

    def __post_init__(self):
        check_positive(self, "every", "episodes", "envs", "simulations")


@dataclass
class SlotConfig:
    """What COMET stores and plans from: the frozen extractor's slots (comet.train.states)."""

    extractor: str = "oracle"  # "oracle" or a pretrained extractor checkpoint
    # how the extractor infers, as key=value: num_slots (Slot Attention takes any number
    # of slots drawn from its prior), eval_iterations, restarts
    overrides: list[str] = field(default_factory=list)
    oracle_slots: int = 6  # oracle extractor: slots (objects + agent, zero-padded)
    oracle_slot_dim: int = 16
    # slot_positions extractors: their slot vectors times this, as stored and planned
    # from; at 1 their norm (about 6) swamps the position (std about 0.4)
    # (docs/decisions.md#vector_scale)
    vector_scale: float = 1.0
    # a pretrained extractor's slots also carry the mean colour, size and shape moments of
    # their masks (comet/slots/appearance.py), each in [-1, 1]
    appearance: bool = False
    fit_episodes: int = 100  # random-policy episodes the appearance's scales fit on

    def __post_init__(self):
        check_positive(self, "oracle_slots", "oracle_slot_dim", "vector_scale", "fit_episodes")
        if self.extractor == "oracle" and (self.overrides or self.appearance
                                           or self.vector_scale != 1.0):
            raise ValueError("slots.overrides, slots.appearance and slots.vector_scale are for "
                             "a pretrained extractor's slots, not oracle slots")


@dataclass
class ModelConfig:
    """The world model's sizes; the rest of WorldModelConfig follows from the task and the
    slots (comet.train.networks)."""

    embed_dim: int = 192
    num_layers: int = 2
    num_heads: int = 8
    dropout: float = 0.1
    decision_layers: int = 1
    decision_heads: int = 4
    support_size: int = 601  # value and reward bins (101 for continuous tasks)
    # learned block positions: they must cover the context plus the deepest search path
    # (context_length + simulations), which TrainConfig checks
    # (docs/decisions.md#max_blocks)
    max_blocks: int = 64
    residual_slots: bool = False  # the next-slot head predicts s_{t+1} - s_t (COMET only)
    # UniZero's image encoder: one stride-2 convolution per entry (GroupNorm of 8 groups,
    # so multiples of 8), then a linear layer to embed_dim; the default is LightZero's
    # width, the CPU configs' is smaller (docs/decisions.md#encoder_channels)
    encoder_channels: list[int] = field(default_factory=lambda: [32, 64, 128, 128])

    def __post_init__(self):
        check_positive(self, "embed_dim", "num_layers", "num_heads", "decision_layers",
                       "decision_heads", "max_blocks")
        for heads in ("num_heads", "decision_heads"):
            if self.embed_dim % getattr(self, heads):
                raise ValueError(f"model.embed_dim={self.embed_dim} is not divisible by "
                                 f"model.{heads}={getattr(self, heads)}")
        if self.support_size < 3 or self.support_size % 2 == 0:
            raise ValueError(f"model.support_size must be odd and >= 3, got {self.support_size}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"model.dropout must be in [0, 1), got {self.dropout}")
        if not self.encoder_channels or any(int(c) < 8 or int(c) % 8
                                            for c in self.encoder_channels):
            raise ValueError(f"model.encoder_channels must be multiples of 8, got "
                             f"{list(self.encoder_channels)}")


@dataclass
class ActingConfig:
    """How the collector acts on and records its searches."""

    context_length: int = 10  # real history blocks a root sees
    temperature: float = 0.25  # acting: actions sampled from visits^(1/T)
    # Policy targets: visits^(1/T). SPEC §6 reads the paper's 0.25 as the target's
    # temperature too; with it the policy's entropy collapsed early on Object Goal and the
    # agent did not learn, so the default is the plain visit distribution
    # (docs/decisions.md#policy_target_temperature)
    policy_target_temperature: float = 1.0
    # "visits": the visit distribution above (SPEC §6); "completed_q": Gumbel MuZero's
    # improved policy from the root's prior and searched Q values, for searches of few
    # simulations, whose visits mostly repeat the prior (docs/decisions.md#demo)
    policy_target: str = "visits"

    def __post_init__(self):
        check_positive(self, "context_length", "temperature", "policy_target_temperature")
        if self.policy_target not in ("visits", "completed_q"):
            raise ValueError(f"acting.policy_target must be 'visits' or 'completed_q', got "
                             f"{self.policy_target!r}")

    def policy_targets(self, result: SearchResult) -> np.ndarray:
        """(B, C) the policy targets a search's roots are recorded with."""
        if self.policy_target == "completed_q":
            return result.completed_q_policy()
        return result.policy(self.policy_target_temperature)


@dataclass
class ReplayConfig:
    capacity: int = 1_000_000  # transitions
    segment_length: int = 400  # 100 for continuous tasks
    unroll_steps: int = 10  # H
    td_steps: int = 5
    # >0: older data gets a shorter n-step horizon, one step less per this many transitions
    # added to the buffer since, down to 1 (EfficientZero's off-policy correction); 0: off
    # (docs/decisions.md#td_age_steps)
    td_age_steps: int = 0
    random_block_offset: bool = True  # train every block position the search can reach
    reanalyze_every: int = 0  # env steps between reanalyse passes; 0 = off (paper, discrete)
    reanalyze_segments: int = 8

    def __post_init__(self):
        check_positive(self, "capacity", "segment_length", "unroll_steps", "td_steps",
                       "reanalyze_segments")
        check_non_negative(self, "td_age_steps", "reanalyze_every")


@dataclass
class OptimConfig:
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    lr_schedule: str = "constant"  # or "cosine" (to 0 over the run's gradient steps)
    target_momentum: float = 0.05  # soft update: target += momentum * (online - target)
    target_hard_update: int = 0  # >0: copy the online net every this many steps instead

    def __post_init__(self):
        check_positive(self, "batch_size", "lr", "grad_clip")
        check_non_negative(self, "weight_decay", "target_hard_update")
        if not 0 <= self.target_momentum <= 1:
            raise ValueError(f"target_momentum must be in [0, 1], got {self.target_momentum}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', "
                             f"got {self.lr_schedule!r}")


@dataclass
class LossConfig:
    """Coefficients (paper, discrete) and the release's variants as options (SPEC §7)."""

    obs_coef: float = 10.0
    reward_coef: float = 1.0
    policy_coef: float = 1.0
    value_coef: float = 0.5
    entropy_coef: float = 1e-4
    # the release's learned entropy weight instead of entropy_coef (discrete actions;
    # comet/train/entropy.py), its target decaying over this many gradient steps
    adaptive_entropy: bool = False
    entropy_decay_steps: int = 500_000
    obs_sum_over_slots: bool = False  # the release sums over slots (with obs_coef 2)
    # the weight of the slots' (x, y) (slot_positions extractors) in the next-slot loss:
    # all of the motion is in 2 of D dims, so at weight 1 the model can ignore it
    position_weight: float = 1.0
    label_smoothing: float = 0.0  # the release: 0.1 on value and reward targets
    # MuZero's absorbing terminal state (obs, reward 0, value 0 trained past an episode's
    # end); off: those steps are masked (docs/decisions.md#absorbing_terminal)
    absorbing_terminal: bool = False
    # the context of the target network's bootstrap values V(s_{t+n}): "sequence", the
    # whole sampled sequence from its first block; "bootstrap", LightZero's (and so the
    # release's): a pass that starts at each row's first bootstrap block, so the values
    # see only the bootstrap sequence (half the target pass at H = td_steps)
    bootstrap_context: str = "sequence"

    def __post_init__(self):
        check_non_negative(self, "obs_coef", "reward_coef", "policy_coef", "value_coef",
                           "entropy_coef")
        check_positive(self, "position_weight", "entropy_decay_steps")
        if not 0 <= self.label_smoothing < 1:
            raise ValueError(f"label_smoothing must be in [0, 1), got {self.label_smoothing}")
        if self.bootstrap_context not in ("sequence", "bootstrap"):
            raise ValueError("bootstrap_context must be 'sequence' or 'bootstrap', got "
                             f"{self.bootstrap_context!r}")


@dataclass
class PPOConfig:
    """OCRL-PPO (SPEC §9, comet/baselines/ocrl_ppo.py): Stable-Baselines3's PPO over the
    slots pooled by a one-layer transformer with a CLS token. Defaults: OCRL's 2D runs
    (2048 steps per update as 512 per env over 4 envs, SB3's defaults otherwise)."""

    n_steps: int = 512  # per environment, per update
    batch_size: int = 32
    n_epochs: int = 10
    lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    # the pooling: slot_dim -> embed_dim, a CLS token, one post-LN encoder layer with
    # torch's default feed-forward width and dropout, no positional encoding
    embed_dim: int = 128
    num_heads: int = 8
    ff_dim: int = 2048
    dropout: float = 0.1
    shared: list[int] = field(default_factory=lambda: [64, 64])  # ReLU, on the CLS output
    head: list[int] = field(default_factory=lambda: [64])  # tanh, one each for pi and v

    def __post_init__(self):
        check_positive(self, "n_steps", "batch_size", "n_epochs", "lr", "clip_range",
                       "max_grad_norm", "embed_dim", "num_heads", "ff_dim")
        check_non_negative(self, "ent_coef", "vf_coef")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"ppo.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.embed_dim % self.num_heads:
            raise ValueError(f"ppo.embed_dim={self.embed_dim} is not divisible by "
                             f"ppo.num_heads={self.num_heads}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"ppo.dropout must be in [0, 1), got {self.dropout}")
        if any(int(n) < 1 for n in self.shared + self.head):
            raise ValueError("ppo.shared and ppo.head are layer widths, each >= 1")


@dataclass
class DreamerConfig:
    """OCDreamer (SPEC §9, comet/baselines/ocdreamer.py): DreamerV3 with one RSSM state per
    slot, graph-network GRU gates and a graph-network actor and critic. Sizes: a CPU scale
    (OCDreamer's dev branch: deter 4096, hidden 1024, graph 512); learning: its dev-branch
    values (batch 16 x 64, model lr 1e-4, actor and critic 3e-5, discount 0.997).
    Gradient steps per env step: run.replay_ratio."""

    deter: int = 128  # per slot
    stoch: int = 8  # categoricals per slot
    classes: int = 8
    hidden: int = 128  # MLP and graph-network width
    unimix: float = 0.01  # uniform mixed into every categorical (latents, discrete actor)
    batch_size: int = 16
    batch_length: int = 64
    imag_horizon: int = 15
    # imagination starts from this many of the B x L posterior states, drawn at random;
    # 0: from all of them (DreamerV3); the behaviour update's cost is proportional
    imag_starts: int = 0
    discount: float = 0.997
    return_lambda: float = 0.95  # TD(lambda) of the imagined returns
    model_lr: float = 1e-4
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    model_grad_clip: float = 1000.0
    actor_grad_clip: float = 100.0
    critic_grad_clip: float = 100.0
    entropy: float = 3e-4
    kl_dynamics: float = 0.5  # KL(sg(posterior) || prior)
    kl_representation: float = 0.1  # KL(posterior || sg(prior))
    free_nats: float = 1.0  # per slot
    slow_critic_decay: float = 0.98
    return_scale_decay: float = 0.99
    bins: int = 255  # two-hot reward and value bins (symlog space, [-20, 20])

    def __post_init__(self):
        check_positive(self, "deter", "stoch", "classes", "hidden", "batch_size",
                       "batch_length", "imag_horizon", "model_lr", "actor_lr", "critic_lr",
                       "model_grad_clip", "actor_grad_clip", "critic_grad_clip")
        check_non_negative(self, "entropy", "kl_dynamics", "kl_representation", "free_nats",
                           "imag_starts")
        for name in ("unimix", "discount", "return_lambda", "slow_critic_decay",
                     "return_scale_decay"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"dreamer.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.bins < 2:
            raise ValueError(f"dreamer.bins must be >= 2, got {self.bins}")


@dataclass
class SOLDConfig:
    """SOLD (SPEC §9, comet/baselines/sold.py): an OCVP-Seq transformer over the frozen
    slots for dynamics, slot-aggregation transformers (ALiBi over time) for actor, critic
    and reward, Dreamer-style learning in imagination; continuous actions only. Defaults:
    the reference values (token 256, feed-forward 512, 8 heads, dynamics 4 layers, heads
    3; batch 8, discount 0.96, world model lr 1e-4, actor and critic 3e-5).
    Gradient steps per env step: run.replay_ratio."""

    dim: int = 256
    heads: int = 8
    ff: int = 512
    dynamics_layers: int = 4
    head_layers: int = 3
    context: int = 5  # frames the dynamics and the actor see (the newest ones)
    start_frames: int = 3  # real frames an imagined rollout starts from
    batch_size: int = 8
    batch_length: int = 16  # chunk frames: start_frames given, the rest predicted
    imag_horizon: int = 15
    discount: float = 0.96
    return_lambda: float = 0.95
    model_lr: float = 1e-4  # dynamics, reward and continue
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    grad_clip: float = 100.0
    entropy: float = 3e-4
    slow_critic_decay: float = 0.98
    return_scale_decay: float = 0.99
    bins: int = 255

    def __post_init__(self):
        check_positive(self, "dim", "heads", "ff", "dynamics_layers", "head_layers", "context",
                       "start_frames", "batch_size", "batch_length", "imag_horizon",
                       "model_lr", "actor_lr", "critic_lr", "grad_clip")
        check_non_negative(self, "entropy")
        if self.dim % self.heads:
            raise ValueError(f"sold.dim={self.dim} is not divisible by sold.heads={self.heads}")
        if self.batch_length <= self.start_frames:
            raise ValueError(f"sold.batch_length={self.batch_length} must exceed "
                             f"sold.start_frames={self.start_frames}: the frames after them "
                             "train the dynamics")
        for name in ("discount", "return_lambda", "slow_critic_decay", "return_scale_decay"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"sold.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.bins < 2:
            raise ValueError(f"sold.bins must be >= 2, got {self.bins}")


# the sections one algorithm alone reads (the others ignore them)
OWN_SECTIONS = {"ppo": "ocrl_ppo", "dreamer": "ocdreamer", "sold": "sold"}


@dataclass
class TrainConfig:
    algo: str = "comet"
    seed: int = 0
    device: str = "cpu"
    threads: int = 1  # torch threads; more makes small-batch inference slower when cores are shared
    # torch.compile the search's network step (COMET, UniZero): 1.2-1.5x the search's
    # speed on CPU (docs/decisions.md, "Speed") after a first search that compiles it
    # (11 s to minutes on a CPU core); UniZero's learner compiles its image encoders too
    compile: bool = False
    env: EnvConfig = field(default_factory=EnvConfig)
    run: RunConfig = field(default_factory=RunConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    slots: SlotConfig = field(default_factory=SlotConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    search: SearchConfig = field(default_factory=SearchConfig)  # collection's search
    acting: ActingConfig = field(default_factory=ActingConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)  # algo=ocrl_ppo only
    dreamer: DreamerConfig = field(default_factory=DreamerConfig)  # algo=ocdreamer only
    sold: SOLDConfig = field(default_factory=SOLDConfig)  # algo=sold only

    upgrade = staticmethod(legacy.upgrade_config)  # config.yaml of the flat era
    renamed = legacy.FLAT  # an old key on the command line is told its new name

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        check_positive(self, "threads")
        if self.compile and self.algo not in ("comet", "unizero"):
            raise ValueError(f"compile speeds up the search of comet and unizero; {self.algo} "
                             "has none (set it to false)")
        blocks = self.model.max_blocks
        if self.replay.unroll_steps + self.replay.td_steps > blocks:
            raise ValueError(f"replay.unroll_steps + replay.td_steps must fit in "
                             f"model.max_blocks={blocks}")
        deepest = self.acting.context_length + max(self.search.num_simulations,
                                                   self.eval.simulations)
        if deepest > blocks:
            raise ValueError(f"model.max_blocks={blocks} is too small: a root's context "
                             f"(acting.context_length={self.acting.context_length}) plus a "
                             f"search path as deep as its simulations needs {deepest}")
        if self.algo == "ocrl_ppo":
            rollout = self.ppo.n_steps * self.env.num_envs
            if rollout < 2 or self.ppo.batch_size > rollout:
                raise ValueError(f"ppo.batch_size={self.ppo.batch_size} needs a rollout "
                                 f"(ppo.n_steps x env.num_envs = {rollout}) at least as large, "
                                 "and a rollout of at least 2 steps")
        if self.algo in ("ocdreamer", "sold", "random") and self.replay.reanalyze_every:
            raise ValueError("replay.reanalyze_every is MuZero's reanalysis of search "
                             f"policies; {self.algo} has none (set it to 0)")
        if self.algo == "unizero":
            s = self.slots
            if (s.extractor != "oracle" or s.appearance or s.vector_scale != 1.0
                    or self.loss.position_weight != 1.0 or self.model.residual_slots):
                raise ValueError("slots.*, loss.position_weight and model.residual_slots are "
                                 "for COMET's slots; UniZero encodes the raw observations")
