"""Oracle slots: the environment's object table as K slot vectors, to tell the quality of
planning apart from the quality of perception.

Each row of ``info["objects"]`` (colour idx, shape idx, scale, x, y; the agent last)
becomes one slot: [one-hot colour (4), one-hot shape (4), scale, x, y, 1], zero-padded
to ``slot_dim``; slots beyond the table are all zero. Row order is the table's, so
slot k follows object k through an episode by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from comet.config import check_positive
from comet.envs.sprites import COLOURS, SHAPES
from comet.errors import CometError
from comet.slots.extractor import SlotExtractor

FEATURES = len(COLOURS) + len(SHAPES) + 4


@dataclass
class OracleConfig:
    num_slots: int = 6
    slot_dim: int = 16
    image_size: int = 64  # unused; kept so every extractor config has it

    def __post_init__(self):
        check_positive(self, "num_slots", "slot_dim")


class OracleExtractor(SlotExtractor):
    name = "oracle"
    input_kind = "objects"

    def __init__(self, config: OracleConfig | None = None, load_weights: bool = True):
        super().__init__()
        self.config = config or OracleConfig()
        if self.config.slot_dim < FEATURES:
            raise ValueError(f"oracle slots need slot_dim >= {FEATURES}")

    def encode(self, objects: torch.Tensor, prev_slots: torch.Tensor | None = None):
        """objects (B, N, 5) float -> (slots (B, K, D), None); ``prev_slots`` is not
        needed (order is the table's) and ignored."""
        objects = torch.as_tensor(objects, dtype=torch.float32)
        if objects.dim() != 3 or objects.shape[-1] != 5:
            raise ValueError(f"objects must be (B, N, 5), got {tuple(objects.shape)}")
        b, n, _ = objects.shape
        k = self.num_slots
        if n > k:
            raise ValueError(f"{n} objects do not fit {k} oracle slots")
        for column, name, values in ((0, "colour", COLOURS), (1, "shape", SHAPES)):
            ids = objects[..., column]
            if n and (ids.min() < 0 or ids.max() >= len(values) or (ids != ids.round()).any()):
                raise CometError(f"oracle slots: object {name} ids must be integers in "
                                 f"[0, {len(values)}) ({', '.join(values)}), got "
                                 f"{sorted(set(ids.flatten().tolist()))}")
        colour = torch.nn.functional.one_hot(objects[..., 0].long(), len(COLOURS))
        shape = torch.nn.functional.one_hot(objects[..., 1].long(), len(SHAPES))
        rows = torch.cat([colour, shape, objects[..., 2:], torch.ones(b, n, 1)], dim=-1)
        slots = torch.zeros(b, k, self.slot_dim)
        slots[:, :n, :FEATURES] = rows
        return slots, None

    def slots_from_images(self, images, init_slots):
        raise TypeError("the oracle extractor reads object tables, not images")

    def loss(self, batch, step):
        raise TypeError("the oracle extractor has nothing to train")
