"""Typed configs: dataclasses, filled from YAML files and ``key=value`` overrides with
OmegaConf, which checks names and types; each dataclass checks its own values.

A YAML file may start from another: ``_base_: base.yaml`` (a path relative to the file)
loads that one first, so task configs are a shared base plus their own few lines. A
config class may define ``upgrade(dict) -> dict`` (old layouts read as the current one)
and ``renamed: dict[str, str]`` (old key -> new key, named in the error for an old key)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import TypeVar

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from comet.errors import CometError

T = TypeVar("T")
BASE_KEY = "_base_"


def read_yaml(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict:
    """A YAML file's mapping, on top of its ``_base_`` chain (deep-merged)."""
    path = Path(path)
    if not path.is_file():
        raise CometError(f"config file {path} does not exist")
    if path.resolve() in _seen:
        raise CometError(f"config file {path} names itself as a {BASE_KEY} (a cycle)")
    try:  # safe_load: a python tag in a config is refused, never run
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise CometError(f"config file {path} is not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise CometError(f"config file {path} must hold a mapping of keys to values")
    base = data.pop(BASE_KEY, None)
    if base is None:
        return data
    parent = read_yaml(path.parent / base, _seen + (path.resolve(),))
    return OmegaConf.to_container(OmegaConf.merge(parent, data))


@functools.cache
def _schema(cls: type):
    """The structured config of ``cls``'s defaults, built once (merges copy it)."""
    return OmegaConf.structured(cls)


def load_config(cls: type[T], path: str | Path | Sequence[str | Path] | None = None,
                overrides: Sequence[str] = (), base: dict | None = None) -> T:
    """``cls`` defaults, then ``base``, then the YAML file (or files, each over the one
    before: a task's config, then a recipe's few changes), then the overrides."""
    paths = [] if path is None else [path] if isinstance(path, (str, Path)) else list(path)
    upgrade = getattr(cls, "upgrade", None)
    try:
        layers = ([base] if base else []) + [read_yaml(p) for p in paths]
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise CometError(f"overrides must look like key=value, got {bad}")
        _check_renamed(cls, overrides)
        # one merge (it copies the schema once): a sweep loads a config per run
        cfg = OmegaConf.merge(_schema(cls), *(upgrade(x) if upgrade else x for x in layers),
                              OmegaConf.from_dotlist(list(overrides)))
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:
        raise CometError(f"bad {cls.__name__} value: {e}") from e
    except ValueError as e:  # raised by the dataclass's own checks
        raise CometError(f"bad {cls.__name__} value: {e}") from e


def _check_renamed(cls, overrides: Sequence[str]) -> None:
    renamed = getattr(cls, "renamed", {})
    for o in overrides:
        key = o.split("=", 1)[0]
        if key in renamed:
            raise CometError(f"{key} is now {renamed[key]} (got {o!r})")


def to_dict(config) -> dict:
    if not is_dataclass(config):
        raise TypeError(f"{config!r} is not a dataclass")
    return asdict(config)


def check_positive(config, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")


def check_non_negative(config, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not value >= 0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")


def check_fraction(config, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not 0 < value <= 1:
            raise ValueError(f"{name} must be in (0, 1], got {value!r}")
