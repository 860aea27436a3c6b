"""Registries of the model's parts: one name -> one spec, next to the classes it builds.

Each kind of part (ViT tower, HRS backbone, projection, LLM kind, detector) keeps a ``Registry``
in its own file whose entries are *specs* (timm's registry + ``feature_info`` in spirit): how to
build the part and what the tools must know about it without building it -- the keys its random
``config`` accepts (the preflight's unknown-key check), whether it takes pretrained weights, its
strides, hook points or loss terms. ``HiLMD`` (``build.py``), the preflight (``hilmd.sweeps.check``),
the profiler's choices and the meta builder (``hilmd.profiling``) and the tests read these specs;
nothing branches on a part's name (``tests/test_no_part_names.py`` greps the package for it).

The settings that pick a part are typed by ``name_type(REGISTRY)``: a ``str`` whose allowed values
are read from the live registry when a value is parsed, so a part registered after import (a
plug-in, a test) is selectable from the CLI, and a wrong value is refused with the allowed list.
Adding a part: its class, one ``REGISTRY.register("name", Spec(...))`` line in its kind's file,
one row in the key table of ``docs/architecture.md``, tests.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Named entries of one kind (``kind`` names the setting in error messages).

    ``spec``: the entry class of this kind; an entry that is not one (a bare factory, as the
    registries took before they held specs) is wrapped as ``spec(build=entry)``."""

    def __init__(self, kind: str, spec: type | None = None):
        self.kind = kind
        self.spec = spec
        self._entries: dict[str, T] = {}

    def register(self, name: str, entry: T | None = None):
        """``REG.register("x", spec)``, or as a decorator ``@REG.register("x")`` over a factory."""

        def add(obj):
            if name in self._entries:
                raise KeyError(f"{self.kind}: {name!r} is registered twice")
            self._entries[name] = obj if self.spec is None or isinstance(obj, self.spec) else self.spec(build=obj)
            return obj

        return add(entry) if entry is not None else add

    def get(self, name: str) -> T:
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ValueError(f"{self.kind} must be one of {self.listing()}, got {name!r}") from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def listing(self, where: Callable[[T], bool] | None = None, sep: str = " | ") -> str:
        """The names (of the entries ``where`` accepts) for a message: ``a | b | c``."""
        return sep.join(n for n, e in self._entries.items() if where is None or where(e))

    def items(self):
        return self._entries.items()

    def __contains__(self, name: object) -> bool:
        return name in self._entries


@dataclass(frozen=True)
class ConfigReader:
    """What reads a part's random ``<group>.config`` dict: a transformers config class (imported
    when asked: ``module``, ``name``) or a fixed set of keys (``keys``)."""

    name: str
    module: str | None = None
    keys: frozenset[str] | None = None

    def load(self) -> type | frozenset[str]:
        if self.keys is not None:
            return self.keys
        import importlib

        return getattr(importlib.import_module(self.module), self.name)


def hf_config(name: str) -> ConfigReader:
    """A ``transformers`` config class by name (e.g. ``ResNetConfig``)."""
    return ConfigReader(name, module="transformers")


def config_keys(name: str, keys: Collection[str]) -> ConfigReader:
    return ConfigReader(name, keys=frozenset(keys))


_NAME_TYPES: dict[str, type] = {}


def name_type(registry: Registry, type_name: str, module: str = __name__) -> type:
    """A ``str`` type for the setting that names an entry of ``registry``: jsonargparse checks a
    parsed value against the registry's names *at parse time* (not at import), so a part registered
    later is accepted and a wrong value is refused with the current list. The parsed value is a
    plain ``str`` (hyperparameters and config dumps stay plain YAML). ``module``: where the type is
    bound to ``type_name`` (its import path, for messages and pickling)."""
    if type_name in _NAME_TYPES:
        return _NAME_TYPES[type_name]

    def check(value) -> str:
        if not isinstance(value, str) or value not in registry:
            raise ValueError(f"{registry.kind} must be one of {registry.listing()}, got {value!r}")
        return str(value)

    cls = type(type_name, (str,), {"__doc__": f"A name of the {registry.kind} registry.", "registry": registry,
                                   "__module__": module})
    from jsonargparse.typing import register_type

    register_type(cls, serializer=str, deserializer=check)
    _NAME_TYPES[type_name] = cls
    return cls
