"""Run directories written before the config tree (one flat TrainConfig) still resume and
evaluate: their config.yaml is read as the tree, and their checkpoints' slot-state
entries as SlotStates' own. Options that were measured, not adopted and removed
(docs/decisions.md) are accepted at their old defaults, where they did nothing, and
refused otherwise: such a run cannot be reproduced by this code."""

from __future__ import annotations

from comet.errors import CometError

# old flat key -> its place in the tree
FLAT = {
    "task": "env.task", "env_kwargs": "env.kwargs", "num_envs": "env.num_envs",
    "total_env_steps": "run.total_env_steps", "replay_ratio": "run.replay_ratio",
    "learning_starts": "run.learning_starts", "checkpoint_every": "run.checkpoint_every",
    "keep_weights": "run.keep_weights", "log_every": "run.log_every",
    "max_minutes": "run.max_minutes",
    "eval_every": "eval.every", "eval_episodes": "eval.episodes", "eval_envs": "eval.envs",
    "eval_simulations": "eval.simulations",
    "extractor": "slots.extractor", "extractor_overrides": "slots.overrides",
    "oracle_slots": "slots.oracle_slots", "oracle_slot_dim": "slots.oracle_slot_dim",
    "slot_vector_scale": "slots.vector_scale", "slot_appearance": "slots.appearance",
    "slot_fit_episodes": "slots.fit_episodes",
    "num_simulations": "search.num_simulations", "c1": "search.c1", "c2": "search.c2",
    "dirichlet_alpha": "search.dirichlet_alpha", "dirichlet_weight": "search.dirichlet_weight",
    "num_sampled_actions": "search.num_sampled_actions", "discount": "search.discount",
    "context_length": "acting.context_length", "temperature": "acting.temperature",
    "policy_target_temperature": "acting.policy_target_temperature",
    "buffer_capacity": "replay.capacity", "segment_length": "replay.segment_length",
    "unroll_steps": "replay.unroll_steps", "td_steps": "replay.td_steps",
    "td_age_steps": "replay.td_age_steps", "random_block_offset": "replay.random_block_offset",
    "reanalyze_every": "replay.reanalyze_every",
    "reanalyze_segments": "replay.reanalyze_segments",
    "batch_size": "optim.batch_size", "lr": "optim.lr", "weight_decay": "optim.weight_decay",
    "grad_clip": "optim.grad_clip", "lr_schedule": "optim.lr_schedule",
    "target_momentum": "optim.target_momentum",
    "target_hard_update": "optim.target_hard_update",
    "obs_coef": "loss.obs_coef", "reward_coef": "loss.reward_coef",
    "policy_coef": "loss.policy_coef", "value_coef": "loss.value_coef",
    "entropy_coef": "loss.entropy_coef", "obs_loss_sum_over_slots": "loss.obs_sum_over_slots",
    "position_loss_weight": "loss.position_weight", "label_smoothing": "loss.label_smoothing",
    "absorbing_terminal": "loss.absorbing_terminal",
}
# removed options -> the value at which they did nothing (None: any value did nothing)
REMOVED = {"slot_codes": 0, "sticky_appearance": False, "termination_coef": None}
REMOVED_MODEL = {"position_octaves": 0, "slot_encoder_hidden": 0, "termination_head": False,
                 "support_scale": 1.0}
# old defaults that differ from today's, for configs that left them out
OLD_MODEL_DEFAULTS = {"max_blocks": 32}


def is_flat(data: dict) -> bool:
    return any(key in FLAT or key in REMOVED for key in data)


def upgrade_config(data: dict) -> dict:
    """A config mapping of the flat form -> the tree's; a tree's is returned as it is."""
    if not is_flat(data):
        return data
    tree: dict = {}
    for key, value in data.items():
        if key in REMOVED:
            _check_removed(key, value, REMOVED[key])
        elif key == "model":
            tree["model"] = _upgrade_model(dict(value or {}))
        elif key in FLAT:
            section, name = FLAT[key].split(".")
            tree.setdefault(section, {})[name] = value
        else:  # algo, seed, device, threads; an unknown key is refused by the tree
            tree[key] = value
    return tree


def _upgrade_model(model: dict) -> dict:
    for key, neutral in REMOVED_MODEL.items():
        if key in model:
            _check_removed(f"model.{key}", model.pop(key), neutral)
    return {**OLD_MODEL_DEFAULTS, **model}


def _check_removed(key: str, value, neutral) -> None:
    if neutral is not None and value != neutral:
        raise CometError(f"{key}={value!r} was removed (measured and not adopted, see "
                         f"docs/decisions.md); this code cannot reproduce that run")


def upgrade_state(state: dict) -> dict:
    """A checkpoint's state of the flat era -> today's: the fitted appearance scales move
    into SlotStates' own state_dict."""
    if "slot_codebook" in state:
        raise CometError("the checkpoint carries slot codes (slot_codes), which were removed")
    if "slots" in state:
        return state
    state = dict(state)
    scale = state.pop("slot_geometry_scale", None)
    state["slots"] = {} if scale is None else {"geometry_scale": scale}
    return state
