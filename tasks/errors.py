"""Exceptions shared by every stage. Each names what was wrong and how to fix it."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class IrlbenchError(Exception):
    """Base of every error irlbench raises on purpose (bad input, corrupt files)."""


class UnknownNameError(IrlbenchError, KeyError):
    """A task, method, protocol, profile, embodiment ... that is not registered."""

    def __init__(self, kind: str, name: str, known: Iterable[str]):
        known = sorted(known)
        msg = f"unknown {kind} {name!r}; known: {', '.join(known) if known else '(none)'}"
        close = difflib.get_close_matches(name, known, n=1)
        if close:
            msg += f" (did you mean {close[0]!r}?)"
        super().__init__(msg)
        self.kind, self.name, self.known = kind, name, known

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class ConfigError(IrlbenchError, ValueError):
    """A malformed protocol file, config value or request."""


class CorruptFileError(IrlbenchError):
    """A demo, checkpoint or result file that cannot be read back."""


class ShapeError(IrlbenchError, ValueError):
    """An array of the wrong shape, dtype or layout."""
