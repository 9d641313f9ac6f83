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

FEATURES = len(COLOURS) + len(SHAPES) + 4  # the benchmark's: one-hots, size, x, y, presence


@dataclass
class OracleConfig:
    num_slots: int = 6
    slot_dim: int = 16
    image_size: int = 64  # unused; kept so every extractor config has it
    # how many colour and shape ids the table's categorical columns hold: the
    # benchmark's, or what an env declares in metadata["object_categories"]
    colours: int = len(COLOURS)
    shapes: int = len(SHAPES)
    # the table's columns: colour, shape, then continuous ones (the 2D tasks' size, x,
    # y; a 3D scene adds z): what an env declares in metadata["object_columns"]
    columns: int = 5

    def __post_init__(self):
        check_positive(self, "num_slots", "slot_dim", "colours", "shapes")
        if self.columns < 3:
            raise CometError(f"an object table has colour, shape and at least one "
                             f"continuous column, got {self.columns} columns")

    @property
    def features(self) -> int:
        """One-hot colour and shape, the continuous columns, presence."""
        return self.colours + self.shapes + self.columns - 2 + 1

    @classmethod
    def for_env(cls, metadata: dict | None, num_slots: int, slot_dim: int) -> OracleConfig:
        """The config for an env whose ``metadata`` may declare
        ``object_categories = {"colour": N, "shape": M}`` and ``object_columns``."""
        categories = dict((metadata or {}).get("object_categories") or {})
        columns = (metadata or {}).get("object_columns", 5)
        unknown = set(categories) - {"colour", "shape"}
        if unknown:
            raise CometError(f"metadata['object_categories'] names columns {sorted(unknown)}; "
                             "the oracle table's categorical columns are colour and shape")
        try:
            return cls(num_slots, slot_dim, colours=int(categories.get("colour", len(COLOURS))),
                       shapes=int(categories.get("shape", len(SHAPES))), columns=int(columns))
        except (TypeError, ValueError) as e:
            raise CometError(f"metadata['object_categories'] {categories}: {e}") from e


class OracleExtractor(SlotExtractor):
    name = "oracle"
    input_kind = "objects"

    def __init__(self, config: OracleConfig | None = None, load_weights: bool = True):
        super().__init__()
        self.config = c = config or OracleConfig()
        if c.slot_dim < c.features:
            raise CometError(f"oracle slots of {c.colours} colours and {c.shapes} shapes need "
                             f"slots.oracle_slot_dim >= {c.features}, got {c.slot_dim}")

    def encode(self, objects: torch.Tensor, prev_slots: torch.Tensor | None = None):
        """objects (B, N, C) float -> (slots (B, K, D), None); a row whose colour id is
        -1 is empty (a zero slot). ``prev_slots`` is not needed (order is the table's)
        and ignored."""
        objects = torch.as_tensor(objects, dtype=torch.float32)
        columns = self.config.columns
        if objects.dim() != 3 or objects.shape[-1] != columns:
            raise ValueError(f"objects must be (B, N, {columns}), got {tuple(objects.shape)}")
        b, n, _ = objects.shape
        k = self.num_slots
        if n > k:
            raise ValueError(f"{n} objects do not fit {k} oracle slots")
        c = self.config
        present = objects[..., 0] != -1  # a colour id of -1 marks an empty row
        for column, name, count, names in ((0, "colour", c.colours, COLOURS),
                                           (1, "shape", c.shapes, SHAPES)):
            ids = objects[..., column][present]
            if len(ids) and (ids.min() < 0 or ids.max() >= count or (ids != ids.round()).any()):
                known = f" ({', '.join(names)})" if count == len(names) else ""
                raise CometError(f"oracle slots: object {name} ids must be integers in "
                                 f"[0, {count}){known}, got {sorted(set(ids.flatten().tolist()))}"
                                 "; an env with other ids declares them in "
                                 "metadata['object_categories']")
        colour = torch.nn.functional.one_hot(objects[..., 0].long().clamp(min=0), c.colours)
        shape = torch.nn.functional.one_hot(objects[..., 1].long(), c.shapes)
        rows = torch.cat([colour, shape, objects[..., 2:], torch.ones(b, n, 1)], dim=-1)
        rows = rows * present.unsqueeze(-1)
        slots = torch.zeros(b, k, self.slot_dim)
        slots[:, :n, :c.features] = rows
        return slots, None

    def features(self, images):
        raise TypeError("the oracle extractor reads object tables, not images")

    def slots_from_features(self, features, init_slots):
        raise TypeError("the oracle extractor reads object tables, not images")

    def loss(self, batch, step):
        raise TypeError("the oracle extractor has nothing to train")
