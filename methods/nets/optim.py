"""The training step every method shares: one Adam step on a loss, and the loss curve through ``log``."""

from __future__ import annotations

import torch

from irlbench.methods.base import LogFn


def adam_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, step: int, log: LogFn, log_every: int,
              terms: dict[str, torch.Tensor] | None = None) -> None:
    """Backpropagate ``loss``, step ``optimizer``; every ``log_every`` steps log ``fit/loss`` and ``terms``."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    if step % log_every == 0:
        log(step, {"fit/loss": loss.item(), **{f"fit/{k}": v.item() for k, v in (terms or {}).items()}})
