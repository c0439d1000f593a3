"""A small name -> object registry with lazy ``"module:attr"`` values.

Used for tasks (here) and methods (``irlbench.methods.registry``).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Generic, TypeVar

from irlbench.tasks.errors import ConfigError, UnknownNameError

T = TypeVar("T")


def import_object(path: str) -> object:
    """Import ``"package.module:attr"`` and return the attribute."""
    module, _, attr = path.partition(":")
    if not attr:
        raise ConfigError(f"entry point {path!r} must look like 'package.module:attr'")
    return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    """Names to objects; a value may be given as ``"module:attr"`` and is imported at first ``get``.

    The whole API: ``register``, ``remove``, ``override`` (a scoped registration), ``get``, ``entry`` (what is
    registered, unimported), ``names``, ``in`` and iteration.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, T | str] = {}

    def register(self, name: str, value: T | str, *, replace: bool = False) -> None:
        """Register ``value`` (an object or ``"module:attr"``) under ``name``; a taken name needs ``replace``."""
        if name in self._items and not replace:
            raise ConfigError(f"{self.kind} {name!r} is already registered; pass replace=True to override")
        self._items[name] = value

    def remove(self, name: str) -> None:
        """Forget ``name``; an unknown name is an error listing the known ones."""
        if name not in self._items:
            raise UnknownNameError(self.kind, name, self._items)
        del self._items[name]

    @contextmanager
    def override(self, name: str, value: T | str) -> Iterator[None]:
        """Register ``value`` under ``name`` inside a ``with`` block, then restore what was there (or nothing)."""
        missing = object()
        old = self._items.get(name, missing)
        self._items[name] = value
        try:
            yield
        finally:
            if old is missing:
                self._items.pop(name, None)
            else:
                self._items[name] = old  # type: ignore[assignment]

    def entry(self, name: str) -> T | str:
        """What is registered under ``name``, without importing it (a ``"module:attr"`` string or the object)."""
        if name not in self._items:
            raise UnknownNameError(self.kind, name, self._items)
        return self._items[name]

    def get(self, name: str) -> T:
        if name not in self._items:
            raise UnknownNameError(self.kind, name, self._items)
        value = self._items[name]
        if isinstance(value, str):
            value = import_object(value)  # type: ignore[assignment]
            self._items[name] = value
        return value  # type: ignore[return-value]

    def names(self) -> list[str]:
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())
