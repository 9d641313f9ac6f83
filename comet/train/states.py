"""What the agent stores and plans from, per algorithm: COMET turns observations into
slots with a frozen extractor (batched over environments, seeded per environment with
its previous slots); UniZero keeps the raw observations (its encoder is trained); the
random policy keeps nothing.

Both answer ``encode(obs, objects, prev, first) -> (states, raw)``: ``states`` are what
the replay buffer stores and the world model reads; ``raw`` is what seeds the next
step's encoding (the extractor's own slots), kept beside them so that nothing stored is
ever inverted back into a seed."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from comet.envs import make_env
from comet.errors import CometError
from comet.slots import OracleExtractor, load_extractor
from comet.slots.appearance import (
    APPEARANCE_DIMS,
    GEOMETRY_DIMS,
    fit_geometry_scale,
    slot_appearance,
    standardise,
)
from comet.slots.extractor import to_images
from comet.slots.oracle import OracleConfig
from comet.train.config import SlotConfig

POSITION_DIMS = 2  # a slot_positions extractor's slots end in (x, y)


@dataclass(frozen=True)
class SlotLayout:
    """Which dims of a stored slot are what: [vector * vector_scale | appearance |
    position]. The vector is the extractor's slot (without its position), scaled down
    beside the position (docs/decisions.md#vector_scale); the appearance is the colour,
    size and moments of the slot's mask; the position is the extractor's (x, y), with
    slot_positions."""

    vector_dims: int
    appearance_dims: int = 0
    position_dims: int = 0
    vector_scale: float = 1.0

    @property
    def slot_dim(self) -> int:
        return self.vector_dims + self.appearance_dims + self.position_dims

    @property
    def vector(self) -> slice:
        return slice(0, self.vector_dims)

    @property
    def appearance(self) -> slice:
        return slice(self.vector_dims, self.vector_dims + self.appearance_dims)

    @property
    def position(self) -> slice:
        return slice(self.slot_dim - self.position_dims, self.slot_dim)

    def loss_weights(self, position_weight: float) -> torch.Tensor | None:
        """(D,) per-dim weights of the next-slot loss, or None where all are 1."""
        if position_weight == 1.0:
            return None
        if not self.position_dims:
            raise CometError("loss.position_weight weighs the slots' (x, y): it needs an "
                             "extractor with slot_positions")
        weights = torch.ones(self.slot_dim)
        weights[self.position] = position_weight
        return weights

    def state_dict(self) -> dict:
        return asdict(self)


class SlotStates:
    """Observations -> stored slots (N, K, layout.slot_dim) with per-environment temporal
    seeding. With ``appearance``, the moments' robust scales are fitted on random-policy
    episodes (``fit``) and kept in checkpoints (``state_dict``)."""

    def __init__(self, extractor, device, vector_scale: float = 1.0, appearance: bool = False):
        self.extractor = extractor
        self.device = device
        positions = POSITION_DIMS if getattr(extractor.config, "slot_positions", False) else 0
        if vector_scale != 1.0 and not positions:
            raise CometError("slots.vector_scale scales a vector beside a position: it needs an "
                             "extractor with slot_positions")
        if appearance and extractor.input_kind == "objects":
            raise CometError("slots.appearance reads a pretrained extractor's masks; oracle "
                             "slots already carry one-hot colour and shape")
        self.layout = SlotLayout(extractor.slot_dim - positions,
                                 APPEARANCE_DIMS if appearance else 0, positions, vector_scale)
        self.geometry_scale: torch.Tensor | None = None  # (2, GEOMETRY_DIMS), by fit()
        self.num_slots = extractor.num_slots
        self.slot_dim = self.layout.slot_dim
        self.shape = (self.num_slots, self.slot_dim)
        self.dtype = np.float32

    @property
    def needs_fit(self) -> bool:
        return self.layout.appearance_dims > 0

    def _input(self, obs, info_objects):
        if self.extractor.input_kind == "objects":
            if info_objects is None:
                raise CometError("the oracle extractor needs info['objects'] from the env")
            return torch.as_tensor(np.asarray(info_objects, np.float32))
        return torch.as_tensor(np.asarray(obs)).to(self.device)

    @torch.no_grad()
    def encode(self, obs, info_objects=None, prev: torch.Tensor | None = None,
               first: np.ndarray | None = None) -> tuple[np.ndarray, torch.Tensor]:
        """(stored states (N, K, D), the extractor's slots) of N observations. ``prev``, an
        earlier call's extractor slots (N, K, D_extractor), seeds the rows where ``first``
        is False; rows where it is True (episode starts) run from the extractor's prior."""
        if self.needs_fit and self.geometry_scale is None:
            raise CometError("slots.appearance: its moments' scales have not been fitted (fit)")
        x = self._input(obs, info_objects)
        n = len(x)
        first = np.ones(n, bool) if first is None or prev is None else first
        states = np.zeros((n, *self.shape), np.float32)
        raw = None
        for rows, seeded in ((np.flatnonzero(first), False), (np.flatnonzero(~first), True)):
            if len(rows) == 0:
                continue
            seed = prev[torch.as_tensor(rows, device=prev.device)] if seeded else None
            slots, masks = self.extractor.encode(x[rows], seed)
            if raw is None:
                raw = slots.new_zeros((n, *slots.shape[1:]))
            raw[torch.as_tensor(rows, device=raw.device)] = slots
            appearance = self.appearance_of(x[rows], slots, masks) if self.needs_fit else None
            states[rows] = self.state_of(slots.float().cpu().numpy(), appearance)
        return states, raw

    def appearance_of(self, x: torch.Tensor, slots: torch.Tensor, masks: torch.Tensor,
                      standardised: bool = True) -> np.ndarray:
        """(N, K, APPEARANCE_DIMS) of frames ``x`` and their encode() result, from the
        extractor's masks at image resolution (its decoder's, where it has one)."""
        images = to_images(x, self.extractor.config.image_size)
        masks = self.extractor.slot_masks(slots, masks)
        if masks.shape[-2:] != images.shape[-2:]:
            masks = F.interpolate(masks, size=images.shape[-2:], mode="nearest")
        features = slot_appearance(images.float(), masks.float())
        if standardised:
            features = standardise(features, self.geometry_scale)
        return features.cpu().numpy()

    def state_of(self, slots: np.ndarray, appearance: np.ndarray | None = None) -> np.ndarray:
        """The extractor's slots (..., K, D_extractor) and, with appearance, their
        standardised appearance (..., K, APPEARANCE_DIMS) -> stored states."""
        layout = self.layout
        v = layout.vector_dims
        parts = [slots[..., :v] * layout.vector_scale]
        if layout.appearance_dims:
            if appearance is None or appearance.shape != (*slots.shape[:-1], APPEARANCE_DIMS):
                raise CometError("slots.appearance: state_of needs the slots' appearance")
            parts.append(appearance)
        return np.concatenate(parts + [slots[..., v:]], -1).astype(np.float32)

    def fit(self, task: str, env_kwargs: dict | None = None, episodes: int = 100,
            steps: int = 20, seed: int = 0) -> None:
        """Fits the robust scales of the appearance's moments on every slot of every step
        of ``episodes`` random-policy episodes of ``task`` (at most ``steps`` steps each,
        encoded with temporal seeding), objects, agent and background alike.
        Deterministic given the seed."""
        env = make_env(task, **(env_kwargs or {}))
        env.action_space.seed(seed)
        appearance = []
        try:
            for e in range(episodes):
                obs, _ = env.reset(seed=seed + e)
                slots = None
                for _ in range(steps):
                    x = self._input(obs[None], None)
                    with torch.no_grad():
                        slots, masks = self.extractor.encode(x, slots)
                        appearance.append(self.appearance_of(x, slots, masks, False)[0])
                    obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                    if terminated or truncated:
                        break
        finally:
            env.close()
        self.geometry_scale = fit_geometry_scale(torch.as_tensor(np.concatenate(appearance)))

    def state_dict(self) -> dict:
        state = {"layout": self.layout.state_dict()}
        if self.geometry_scale is not None:
            state["geometry_scale"] = self.geometry_scale
        return state

    def load_state_dict(self, state: dict) -> None:
        """What ``fit`` fitted; the checkpoint's layout (where it records one) must be
        this config's."""
        layout = state.get("layout")
        if layout is not None and layout != self.layout.state_dict():
            raise ValueError(f"slot layout {layout} is not this config's "
                             f"{self.layout.state_dict()}")
        if self.needs_fit:
            scale = state["geometry_scale"].cpu()
            if scale.shape != (2, GEOMETRY_DIMS):
                raise ValueError(f"slot geometry scale of shape {tuple(scale.shape)}")
            self.geometry_scale = scale


class NoStates:
    """The random policy: it reads nothing, so nothing is extracted (a run given a
    pretrained extractor neither loads nor runs it) and nothing is stored."""

    needs_fit = False
    shape, dtype = (0,), np.float32
    num_slots, slot_dim, layout = 0, None, None

    def encode(self, obs, info_objects=None, prev=None, first=None) -> tuple[np.ndarray, None]:
        return np.zeros((len(obs), 0), self.dtype), None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass  # a checkpoint from before NoStates holds the oracle slots' layout: nothing to restore


class RawStates:
    """UniZero: the observation itself is the stored state (and nothing seeds the next)."""

    needs_fit = False

    def __init__(self, observation_space):
        self.shape = observation_space.shape
        self.dtype = observation_space.dtype
        self.num_slots, self.slot_dim = 1, None
        self.layout = None

    def encode(self, obs, info_objects=None, prev=None, first=None) -> tuple[np.ndarray, None]:
        return np.asarray(obs, dtype=self.dtype), None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


def build_states(algo: str, slots: SlotConfig, observation_space, device,
                 env_metadata: dict | None = None):
    """What ``algo`` stores; oracle slots size their one-hots by the env's
    ``metadata["object_categories"]`` (the benchmark's by default)."""
    if algo == "unizero":
        return RawStates(observation_space)
    if algo == "random":
        return NoStates()
    if slots.extractor == "oracle":
        extractor = OracleExtractor(OracleConfig.for_env(env_metadata, slots.oracle_slots,
                                                         slots.oracle_slot_dim))
        return SlotStates(extractor, "cpu", slots.vector_scale, slots.appearance)
    extractor = load_extractor(slots.extractor, device, overrides=slots.overrides)
    return SlotStates(extractor, device, slots.vector_scale, slots.appearance)
