"""What the agent stores and plans from, per algorithm: COMET turns observations into
slots with a frozen extractor (batched over environments, seeded per environment with
its previous slots); UniZero keeps the raw observations (its encoder is trained)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from comet.envs import make_env
from comet.errors import CometError
from comet.slots import OracleExtractor, load_extractor
from comet.slots.appearance import APPEARANCE_DIMS, fit_geometry_scale, slot_appearance, standardise
from comet.slots.codebook import kmeans, one_hot_codes
from comet.slots.extractor import to_images
from comet.slots.oracle import OracleConfig


class SlotStates:
    """Observations -> slots (N, K, D) with per-environment temporal seeding.

    A stored state is [vector * vector_scale, code * vector_scale, appearance, position]:
    the extractor's slot, with its position (the last two dims, slot_positions
    extractors) kept last; with ``num_codes`` > 0 a one-hot k-means code of the vector,
    scaled as the vector is (at 1 the codes swamped the position and the agent kept away
    from objects, as unscaled vectors did; RESULTS.md); with ``appearance`` the colour,
    size and moments of the slot's mask (comet/slots/appearance.py), each in [-1, 1];
    ``sticky_appearance`` keeps each slot's appearance from its episode's first frame
    (a rigid object's colour and shape do not change, but its mask does where another
    object comes close: exactly before a contact). Codebook and the moments' scales are
    fitted on random-policy episodes (``fit``)."""

    def __init__(self, extractor, device, vector_scale: float = 1.0, num_codes: int = 0,
                 appearance: bool = False, sticky_appearance: bool = False):
        self.extractor = extractor
        self.device = device
        self.vector_scale = vector_scale  # on all but the last two dims (slot positions)
        self.has_positions = getattr(extractor.config, "slot_positions", False)
        if vector_scale != 1.0 and not self.has_positions:
            raise CometError("slot_vector_scale needs an extractor with slot_positions")
        if num_codes and extractor.input_kind == "objects":
            raise CometError("slot_codes are for a pretrained extractor's slots; oracle slots "
                             "already carry one-hot colour and shape")
        if appearance and extractor.input_kind == "objects":
            raise CometError("slot_appearance reads a pretrained extractor's masks; oracle "
                             "slots already carry one-hot colour and shape")
        self.num_codes = num_codes
        self.codebook: torch.Tensor | None = None  # (num_codes, vector dims)
        if sticky_appearance and not appearance:
            raise CometError("sticky_appearance keeps slot_appearance's features: turn that on")
        self.appearance_dims = APPEARANCE_DIMS if appearance else 0
        self.sticky_appearance = sticky_appearance
        self.geometry_scale: torch.Tensor | None = None  # (2, GEOMETRY_DIMS)
        self.vector_dims = extractor.slot_dim - (2 if self.has_positions else 0)
        self.num_slots = extractor.num_slots
        self.slot_dim = extractor.slot_dim + num_codes + self.appearance_dims
        self.shape = (self.num_slots, self.slot_dim)
        self.dtype = np.float32

    def _input(self, obs, info_objects):
        if self.extractor.input_kind == "objects":
            if info_objects is None:
                raise CometError("the oracle extractor needs info['objects'] from the env")
            return torch.as_tensor(np.asarray(info_objects, np.float32))
        return torch.as_tensor(np.asarray(obs)).to(self.device)

    @torch.no_grad()
    def __call__(self, obs, info_objects=None, prev: np.ndarray | None = None,
                 first: np.ndarray | None = None) -> np.ndarray:
        """States of N observations. ``prev`` (N, K, D) seeds rows where ``first`` is False;
        rows where it is True (episode starts) run from the extractor's prior."""
        if self.num_codes and self.codebook is None:
            raise CometError("slot_codes: the codebook has not been fitted (fit)")
        if self.appearance_dims and self.geometry_scale is None:
            raise CometError("slot_appearance: its moments' scales have not been fitted (fit)")
        x = self._input(obs, info_objects)
        n = len(x)
        first = np.ones(n, bool) if first is None or prev is None else first
        out = np.zeros((n, *self.shape), np.float32)
        for rows, seeded in ((np.flatnonzero(first), False), (np.flatnonzero(~first), True)):
            if len(rows) == 0:
                continue
            seed = torch.as_tensor(self.slots_of(prev[rows])).to(self.device) \
                if seeded else None
            slots, masks = self.extractor.encode(x[rows], seed)
            appearance = None
            if self.appearance_dims and seeded and self.sticky_appearance:
                start = self.vector_dims + self.num_codes
                appearance = prev[rows][..., start:start + self.appearance_dims]
            elif self.appearance_dims:
                appearance = self.appearance_of(x[rows], slots, masks)
            out[rows] = self.state_of(slots.float().cpu().numpy(), appearance)
        return out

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
        """The extractor's slots (..., K, D) and, with slot_appearance, their standardised
        appearance (..., K, APPEARANCE_DIMS) -> stored states."""
        v = self.vector_dims
        parts = [slots[..., :v] * self.vector_scale]
        if self.num_codes:
            codes = one_hot_codes(torch.as_tensor(slots[..., :v]), self.codebook).numpy()
            parts.append(codes * self.vector_scale)
        if self.appearance_dims:
            if appearance is None or appearance.shape != (*slots.shape[:-1], APPEARANCE_DIMS):
                raise CometError("slot_appearance: state_of needs the slots' appearance")
            parts.append(appearance)
        return np.concatenate(parts + [slots[..., v:]], -1).astype(np.float32)

    def slots_of(self, states: np.ndarray) -> np.ndarray:
        """Stored states -> the extractor's slots (the seeds of the next encode)."""
        v = self.vector_dims
        extra = self.num_codes + self.appearance_dims
        return np.concatenate([states[..., :v] / self.vector_scale,
                               states[..., v + extra:]], -1).astype(np.float32)

    def fit(self, task: str, env_kwargs: dict | None = None, episodes: int = 100,
            steps: int = 20, seed: int = 0) -> None:
        """Fits what ``slot_codes`` and ``slot_appearance`` need on every slot of every
        step of ``episodes`` random-policy episodes of ``task`` (at most ``steps`` steps
        each, encoded with temporal seeding), objects, agent and background alike: the
        k-means codebook of the slot vectors and the robust scales of the appearance's
        moments. Deterministic given the seed."""
        env = make_env(task, **(env_kwargs or {}))
        env.action_space.seed(seed)
        vectors, appearance = [], []
        try:
            for e in range(episodes):
                obs, _ = env.reset(seed=seed + e)
                slots = None
                for _ in range(steps):
                    x = self._input(obs[None], None)
                    with torch.no_grad():
                        slots, masks = self.extractor.encode(x, slots)
                        if self.appearance_dims:
                            appearance.append(self.appearance_of(x, slots, masks, False)[0])
                    vectors.append(slots[0, :, :self.vector_dims].float().cpu())
                    obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                    if terminated or truncated:
                        break
        finally:
            env.close()
        if self.num_codes:
            self.codebook = kmeans(torch.cat(vectors), self.num_codes, seed=seed)
        if self.appearance_dims:
            self.geometry_scale = fit_geometry_scale(torch.as_tensor(np.concatenate(appearance)))


class RawStates:
    """UniZero: the observation itself is the stored state."""

    def __init__(self, observation_space):
        self.shape = observation_space.shape
        self.dtype = observation_space.dtype
        self.num_slots, self.slot_dim = 1, None
        self.has_positions = False

    def __call__(self, obs, info_objects=None, prev=None, first=None) -> np.ndarray:
        return np.asarray(obs, dtype=self.dtype)


def build_states(algo: str, extractor: str, observation_space, device, oracle_slots: int = 6,
                 oracle_slot_dim: int = 16, vector_scale: float = 1.0, num_codes: int = 0,
                 appearance: bool = False, sticky_appearance: bool = False,
                 extractor_overrides: list[str] = ()):
    if algo == "unizero":
        return RawStates(observation_space)
    options = (vector_scale, num_codes, appearance, sticky_appearance)
    if extractor == "oracle":
        return SlotStates(OracleExtractor(OracleConfig(oracle_slots, oracle_slot_dim)), "cpu",
                          *options)
    return SlotStates(load_extractor(extractor, device, overrides=extractor_overrides), device,
                      *options)
