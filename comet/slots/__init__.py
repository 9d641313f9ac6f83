"""Slot extractors (SPEC §3): Slot Attention, SLATE, DINOSAUR, Slot Contrast, oracle slots,
their pretraining and checkpoints."""

from comet.slots.checkpoint import load_extractor, save_extractor
from comet.slots.dinosaur import Dinosaur, DinosaurConfig
from comet.slots.extractor import SlotExtractor
from comet.slots.oracle import OracleConfig, OracleExtractor
from comet.slots.registry import EXTRACTORS, build_extractor
from comet.slots.slate import Slate, SlateConfig
from comet.slots.slot_contrast import SlotContrast, SlotContrastConfig

__all__ = ["EXTRACTORS", "Dinosaur", "DinosaurConfig", "OracleConfig", "OracleExtractor", "Slate",
           "SlateConfig", "SlotContrast", "SlotContrastConfig", "SlotExtractor", "build_extractor",
           "load_extractor", "save_extractor"]
