"""Number formatting for the MJCF strings our scene builders write (the xArm tabletop, the Pusher, the hand).

Scenes are written as strings so that visual variants are plain parameters; these two helpers keep every builder
printing numbers the same way (6 significant digits), so the same style always compiles to the same model.
"""

from __future__ import annotations

from collections.abc import Sequence


def numbers(values: Sequence[float]) -> str:
    """``values`` as an MJCF attribute: space-separated, 6 significant digits (``"1.3 0.3 0.66"``)."""
    return " ".join(f"{float(v):.6g}" for v in values)


def rgba(rgb: Sequence[float], alpha: float = 1.0) -> str:
    """An MJCF ``rgba`` attribute from an RGB colour (components in [0, 1])."""
    return numbers((*rgb[:3], alpha))
