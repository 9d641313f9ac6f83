"""What the agent stores and plans from, per algorithm: COMET turns observations into
slots with a frozen extractor (batched over environments, seeded per environment with
its previous slots); UniZero keeps the raw observations (its encoder is trained)."""

from __future__ import annotations

import numpy as np
import torch

from comet.errors import CometError
from comet.slots import OracleExtractor, load_extractor
from comet.slots.oracle import OracleConfig


class SlotStates:
    """Observations -> slots (N, K, D) with per-environment temporal seeding."""

    def __init__(self, extractor, device, vector_scale: float = 1.0):
        self.extractor = extractor
        self.device = device
        self.vector_scale = vector_scale  # on all but the last two dims (slot positions)
        self.has_positions = getattr(extractor.config, "slot_positions", False)
        if vector_scale != 1.0 and not self.has_positions:
            raise CometError("slot_vector_scale needs an extractor with slot_positions")
        self.num_slots, self.slot_dim = extractor.num_slots, extractor.slot_dim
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
        x = self._input(obs, info_objects)
        n = len(x)
        first = np.ones(n, bool) if first is None or prev is None else first
        out = np.zeros((n, *self.shape), np.float32)
        for rows, seeded in ((np.flatnonzero(first), False), (np.flatnonzero(~first), True)):
            if len(rows) == 0:
                continue
            seed = torch.as_tensor(self._scaled(prev[rows], 1 / self.vector_scale)).to(
                self.device) if seeded else None
            slots, _ = self.extractor.encode(x[rows], seed)
            out[rows] = self._scaled(slots.float().cpu().numpy(), self.vector_scale)
        return out

    @staticmethod
    def _scaled(slots: np.ndarray, scale: float) -> np.ndarray:
        if scale == 1.0:
            return slots
        slots = slots.copy()
        slots[..., :-2] *= scale
        return slots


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
                 oracle_slot_dim: int = 16, vector_scale: float = 1.0):
    if algo == "unizero":
        return RawStates(observation_space)
    if extractor == "oracle":
        return SlotStates(OracleExtractor(OracleConfig(oracle_slots, oracle_slot_dim)), "cpu",
                          vector_scale)
    return SlotStates(load_extractor(extractor, device), device, vector_scale)
