"""The world model's one configuration dataclass (SPEC §4-§6; defaults are the paper's
discrete-task sizes)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class WorldModelConfig:
    num_slots: int = 6  # K state tokens per block (1 for UniZero's single state token)
    slot_dim: int = 192  # D, the slot width; projected to embed_dim when they differ
    embed_dim: int = 192  # E
    num_layers: int = 2
    num_heads: int = 8  # paper: 8 discrete, 4 continuous
    dropout: float = 0.1
    max_blocks: int = 64  # learned block positions: inference context + search depth
    continuous: bool = False
    num_actions: int = 4  # discrete: number of actions; continuous: action dimension
    value_support_size: int = 601  # 601 discrete, 101 continuous
    reward_support_size: int = 601
    decision_layers: int = 1  # the policy and value transformers
    decision_heads: int = 4
    # Variants. COMET: slot-conditioned action tokens and object-causal decision heads.
    # UniZero: one plain action embedding per block, MLP heads on the state token and
    # the plain causal mask (actions also see earlier actions).
    action_fusion: bool = True
    object_causal: bool = True
    actions_see_past_actions: bool = False
    simnorm_groups: int = 0  # >0: SimNorm over groups of this size on predicted next states
    # the prediction heads' shape: the release's LN, Linear(E, 4E), LN, GELU, Linear; or
    # LightZero's UniZero heads, Linear(E, E), GELU (tanh), Linear
    lightzero_heads: bool = False
    # the next-slot head predicts the change from the slot it reads (s_{t+1} = s_t + head),
    # so a slot that does not change (a static object's features) costs nothing to predict
    residual_slots: bool = False
    min_log_std: float = -5.0  # continuous policy: log-std clamp
    max_log_std: float = 2.0

    def __post_init__(self):
        for name in ("num_slots", "slot_dim", "embed_dim", "num_layers", "num_heads",
                     "max_blocks", "num_actions", "decision_layers", "decision_heads"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout!r}")
        for heads_name in ("num_heads", "decision_heads"):
            if self.embed_dim % getattr(self, heads_name):
                raise ValueError(f"embed_dim {self.embed_dim} is not divisible by "
                                 f"{heads_name}={getattr(self, heads_name)}")
        for name in ("value_support_size", "reward_support_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 3 or value % 2 == 0:
                raise ValueError(f"{name} must be an odd integer >= 3, got {value!r}")
        if self.simnorm_groups < 0 or (self.simnorm_groups and self.slot_dim % self.simnorm_groups):
            raise ValueError(f"slot_dim {self.slot_dim} is not divisible by "
                             f"simnorm_groups={self.simnorm_groups}")
        if self.residual_slots and self.simnorm_groups:
            raise ValueError("residual_slots adds to the current slot; SimNorm'd next states "
                             "(simnorm_groups) are not a change from it")
        if not self.action_fusion and self.num_slots != 1:
            raise ValueError("action_fusion=False (one action token per block) needs num_slots=1")

    @property
    def policy_size(self) -> int:
        """Logits for discrete actions; mean and log-std for continuous ones."""
        return 2 * self.num_actions if self.continuous else self.num_actions

    def to_dict(self) -> dict:
        return asdict(self)
