"""Typed configs: dataclasses, filled from YAML files and ``key=value`` overrides with
OmegaConf, which checks names and types; each dataclass checks its own values."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import TypeVar

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from comet.errors import CometError

T = TypeVar("T")


def load_config(cls: type[T], path: str | Path | Sequence[str | Path] | None = None,
                overrides: list[str] = (), base: dict | None = None) -> T:
    """``cls`` defaults, then ``base``, then the YAML file (or files, each over the one
    before: a task's config, then a recipe's few changes), then the overrides."""
    paths = [] if path is None else [path] if isinstance(path, (str, Path)) else list(path)
    try:
        cfg = OmegaConf.structured(cls)
        if base:
            cfg = OmegaConf.merge(cfg, base)
        for p in paths:
            if not Path(p).is_file():
                raise CometError(f"config file {p} does not exist")
            cfg = OmegaConf.merge(cfg, OmegaConf.load(p))
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise CometError(f"overrides must look like key=value, got {bad}")
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides)))
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:
        raise CometError(f"bad {cls.__name__} value: {e}") from e
    except ValueError as e:  # raised by the dataclass's own checks
        raise CometError(f"bad {cls.__name__} value: {e}") from e


def to_dict(config) -> dict:
    if not is_dataclass(config):
        raise TypeError(f"{config!r} is not a dataclass")
    return asdict(config)


def check_positive(config, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")


def check_fraction(config, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not 0 < value <= 1:
            raise ValueError(f"{name} must be in (0, 1], got {value!r}")
