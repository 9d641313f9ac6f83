"""Extractors by name, each with its config dataclass."""

from __future__ import annotations

from pathlib import Path

from comet.config import load_config
from comet.errors import CometError
from comet.slots.dinosaur import Dinosaur, DinosaurConfig
from comet.slots.extractor import SlotExtractor
from comet.slots.oracle import OracleConfig, OracleExtractor
from comet.slots.slate import Slate, SlateConfig
from comet.slots.slot_contrast import SlotContrast, SlotContrastConfig

EXTRACTORS = {
    "slate": (Slate, SlateConfig),
    "dinosaur": (Dinosaur, DinosaurConfig),
    "slotcontrast": (SlotContrast, SlotContrastConfig),
    "oracle": (OracleExtractor, OracleConfig),
}


def extractor_classes(name: str):
    if name not in EXTRACTORS:
        raise CometError(f"unknown extractor {name!r}: use one of {', '.join(EXTRACTORS)}")
    return EXTRACTORS[name]


def build_extractor(name: str, config_file: str | Path | None = None, overrides: list[str] = (),
                    base: dict | None = None, load_weights: bool = True) -> SlotExtractor:
    """A new extractor: its config from defaults, ``base``, a YAML file and overrides."""
    cls, config_cls = extractor_classes(name)
    config = load_config(config_cls, config_file, overrides, base)
    try:
        return cls(config, load_weights=load_weights)
    except ValueError as e:
        raise CometError(f"bad {name} config: {e}") from e
