"""Every hyperparameter of a training run in one dataclass (defaults: the paper's
discrete-task values, SPEC §6-§7). YAML files under ``configs/`` and ``key=value``
overrides fill it through ``comet.config.load_config``."""

from __future__ import annotations

from dataclasses import dataclass, field

from comet.config import check_fraction, check_positive

ALGOS = ("comet", "unizero")


@dataclass
class ModelSizes:
    embed_dim: int = 192
    num_layers: int = 2
    num_heads: int = 8
    dropout: float = 0.1
    decision_layers: int = 1
    decision_heads: int = 4
    support_size: int = 601  # value and reward bins (101 for continuous tasks)
    support_scale: float = 1.0  # values and rewards x this before their two-hot encoding
    max_blocks: int = 32  # learned block positions: context + search depth
    position_octaves: int = 0  # >0: a place code of slots' (x, y) (slot_positions extractors)
    residual_slots: bool = False  # the next-slot head predicts s_{t+1} - s_t (COMET only)
    slot_encoder_hidden: int = 0  # >0: slots enter through an MLP of this width (COMET only)
    # predict episode ends; the search discounts past an edge by P(the episode goes on)
    termination_head: bool = False


@dataclass
class TrainConfig:
    task: str = "ObjectGoal"
    algo: str = "comet"
    extractor: str = "oracle"  # "oracle" or a pretrained extractor checkpoint
    # how the extractor infers, as key=value: num_slots (Slot Attention takes any number
    # of slots drawn from its prior), eval_iterations, restarts
    extractor_overrides: list[str] = field(default_factory=list)
    env_kwargs: dict = field(default_factory=dict)
    seed: int = 0
    device: str = "cpu"
    threads: int = 1  # torch threads; more makes small-batch inference slower when cores are shared
    # budget and loop
    total_env_steps: int = 500_000
    num_envs: int = 8
    replay_ratio: float = 0.25  # gradient steps per environment step
    learning_starts: int = 0  # env steps before the first gradient step
    eval_every: int = 20_000  # env steps
    eval_episodes: int = 30
    eval_envs: int = 10
    checkpoint_every: int = 10_000  # env steps
    # keep every checkpoint's networks (not its replay buffer) after the last two, so
    # that `comet eval --step` can score any of them
    keep_weights: bool = False
    log_every: int = 1_000  # env steps
    max_minutes: float | None = None  # stop early (checkpoint and evaluation) after this
    # model
    oracle_slots: int = 6  # oracle extractor: slots (objects + agent, zero-padded)
    oracle_slot_dim: int = 16
    # slot_positions extractors: their slot vectors (all but the last two dims) times
    # this, as stored and planned from; their norm (about 6) otherwise swamps the
    # position (std about 0.4), and the agent did not learn (benchmarks/RESULTS.md)
    slot_vector_scale: float = 1.0
    # >0: a pretrained extractor's slots also carry a one-hot code, the nearest of this
    # many k-means centroids of its slot vectors, fitted at the start of a run on
    # slot_fit_episodes random-policy episodes of the task and kept in its checkpoints;
    # scaled by slot_vector_scale as the vectors are
    slot_codes: int = 0
    # a pretrained extractor's slots also carry the mean colour, size and shape moments of
    # their masks (comet/slots/appearance.py), each in [-1, 1]
    slot_appearance: bool = False
    sticky_appearance: bool = False  # each slot keeps its appearance from its episode's start
    slot_fit_episodes: int = 100  # random-policy episodes the codebook and moments fit on
    model: ModelSizes = field(default_factory=ModelSizes)
    # search
    num_simulations: int = 50
    eval_simulations: int = 50
    context_length: int = 10  # real history blocks a root sees
    num_sampled_actions: int = 20  # continuous actions (Sampled MuZero K)
    c1: float = 1.25
    c2: float = 19652.0
    dirichlet_alpha: float = 0.3
    dirichlet_weight: float = 0.25
    temperature: float = 0.25  # acting: actions sampled from visits^(1/T)
    # Policy targets: visits^(1/T). SPEC §6 reads the paper's 0.25 as the target's
    # temperature too; with it our Object Goal runs collapsed the policy's entropy early
    # (about 0.18 nats of log 4 = 1.39 after 20k steps) and did not learn, so the default
    # is LightZero's plain visit distribution (T = 1) and 0.25 stays one override away.
    policy_target_temperature: float = 1.0
    # replay and targets
    buffer_capacity: int = 1_000_000  # transitions
    segment_length: int = 400  # 100 for continuous tasks
    unroll_steps: int = 10  # H
    td_steps: int = 5
    # >0: older data gets a shorter n-step horizon, one step less per this many transitions
    # added to the buffer since, down to 1 (EfficientZero's off-policy correction); 0: off
    td_age_steps: int = 0
    discount: float = 0.997
    random_block_offset: bool = True  # train every position the search can reach
    reanalyze_every: int = 0  # env steps between reanalyse passes; 0 = off (paper, discrete)
    reanalyze_segments: int = 8
    # optimisation
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    lr_schedule: str = "constant"  # or "cosine" (to 0 over the run's gradient steps)
    target_momentum: float = 0.05  # soft update: target += momentum * (online - target)
    target_hard_update: int = 0  # >0: copy the online net every this many steps instead
    # loss coefficients (paper, discrete); the release's variants as options
    obs_coef: float = 10.0
    reward_coef: float = 1.0
    policy_coef: float = 1.0
    value_coef: float = 0.5
    termination_coef: float = 1.0  # binary cross-entropy of the termination head, if any
    entropy_coef: float = 1e-4
    obs_loss_sum_over_slots: bool = False  # the release sums over slots (with obs_coef 2)
    # the weight of the slots' last two dims, an extractor's (x, y) (slot_positions), in
    # the next-slot loss: there all of the motion is in 2 of D dims, so at weight 1 the
    # model can ignore it for a loss of about step^2 / D
    position_loss_weight: float = 1.0
    label_smoothing: float = 0.0  # the release: 0.1 on value and reward targets
    # MuZero's absorbing terminal state (obs, reward 0, value 0 trained past an episode's
    # end); off: those steps are masked. On Object Goal, at discount 0.997 masking learned
    # faster; absorbing at 0.95 did best (configs/cpu/object_goal.yaml; RESULTS.md)
    absorbing_terminal: bool = False

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        check_positive(self, "total_env_steps", "num_envs", "eval_every", "eval_episodes",
                       "eval_envs", "checkpoint_every", "log_every", "num_simulations",
                       "eval_simulations", "context_length", "num_sampled_actions",
                       "buffer_capacity", "segment_length", "unroll_steps", "td_steps",
                       "batch_size", "lr", "grad_clip", "temperature", "policy_target_temperature",
                       "threads", "position_loss_weight", "slot_vector_scale", "slot_fit_episodes",
                       "oracle_slots", "oracle_slot_dim")
        check_fraction(self, "discount")
        for name in ("obs_coef", "reward_coef", "policy_coef", "value_coef", "entropy_coef",
                     "termination_coef"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.target_momentum <= 1:
            raise ValueError(f"target_momentum must be in [0, 1], got {self.target_momentum}")
        if min(self.replay_ratio, self.learning_starts, self.reanalyze_every,
               self.td_age_steps) < 0:
            raise ValueError("replay_ratio, learning_starts, reanalyze_every and td_age_steps "
                             "must be >= 0")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', "
                             f"got {self.lr_schedule!r}")
        if self.unroll_steps + self.td_steps > self.model.max_blocks:
            raise ValueError("unroll_steps + td_steps must fit in model.max_blocks")
        if self.context_length > self.model.max_blocks:
            raise ValueError("context_length must fit in model.max_blocks")
        if self.algo == "unizero" and (self.model.position_octaves
                                       or self.position_loss_weight != 1.0
                                       or self.slot_vector_scale != 1.0):
            raise ValueError("model.position_octaves, position_loss_weight and "
                             "slot_vector_scale are for COMET's slots with positions, not "
                             "UniZero's latent state")
        if self.slot_codes < 0:
            raise ValueError(f"slot_codes must be >= 0, got {self.slot_codes}")
        if self.algo == "unizero" and (self.slot_codes or self.slot_appearance):
            raise ValueError("slot_codes and slot_appearance are for COMET's slots, not "
                             "UniZero's latent state")
        if self.extractor_overrides and (self.extractor == "oracle" or self.algo == "unizero"):
            raise ValueError("extractor_overrides are for a pretrained extractor's inference")
        if self.sticky_appearance and not self.slot_appearance:
            raise ValueError("sticky_appearance keeps slot_appearance's features: turn that on")
        if self.algo == "unizero" and self.model.slot_encoder_hidden:
            raise ValueError("model.slot_encoder_hidden is for COMET's slots; UniZero's "
                             "observations enter through its own encoder")
        if self.algo == "unizero" and self.model.residual_slots:
            raise ValueError("model.residual_slots is for COMET's slots; UniZero's next "
                             "latent is SimNorm'd, not a change from the last")
