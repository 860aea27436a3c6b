"""Registries of the model's parts: one name -> one factory, next to the classes it builds.

Each kind of part (ViT tower, HRS backbone, projection, LLM kind, detector) keeps a ``Registry``
in its own file; ``HiLMD`` asks the registry for the part a setting names and never branches on
the string itself. The settings' ``Literal`` types are read from the same registries
(``settings.py``), so a name the registry does not hold is refused by the CLI with the allowed
list, and adding a part is: its class, one ``@REGISTRY.register("name")`` line, one row in the
key table of ``docs/architecture.md``, tests.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Named entries of one kind (``kind`` names the setting in error messages)."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T] = {}

    def register(self, name: str, entry: T | None = None):
        """``REG.register("x", obj)``, or as a decorator ``@REG.register("x")``."""

        def add(obj: T) -> T:
            if name in self._entries:
                raise KeyError(f"{self.kind}: {name!r} is registered twice")
            self._entries[name] = obj
            return obj

        return add(entry) if entry is not None else add

    def get(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            raise ValueError(f"{self.kind} must be one of {' | '.join(self._entries)}, got {name!r}") from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries


Factory = Callable[..., object]
