"""Which device a worker's fit or RL run uses: a GPU when the worker was given one, the CPU otherwise.

On Ray, a fit asks for ``gpus_per_fit`` and a run for ``gpus_per_run`` of a GPU (``RayExecutor``; both 0
on a cluster without GPUs, so a CPU machine runs as before). A task Ray gave a GPU share trains on CUDA; any
other task on the CPU, even on a GPU node. Outside Ray (``--serial``, ``irlbench fit``) the CPU, unless
``IRLBENCH_DEVICE=cuda``.

Before JAX starts in a worker (the SBX SAC backend), its platform and memory are set from the same decision:
a CPU task keeps JAX on the CPU (``JAX_PLATFORMS=cpu``); a GPU task takes at most its share of the GPU's memory
(``XLA_PYTHON_CLIENT_MEM_FRACTION``), since JAX would otherwise take 75 % of it in the first process and
starve the runs sharing the GPU.
"""

from __future__ import annotations

import os
import warnings

DEFAULT_GPUS_PER_FIT = 1.0
"""The GPU share of a fit on a cluster with GPUs: a whole one (a vision fit uses it fully)."""
DEFAULT_GPUS_PER_RUN = 0.25
"""The GPU share of an RL run on a cluster with GPUs: four runs share one (their nets are small; the env
steps, on the CPU, are most of a run's time)."""
DEVICE_ENV = "IRLBENCH_DEVICE"
"""``cuda`` or ``cpu``: the device outside Ray (default cpu)."""


def gpu_share() -> float:
    """The GPUs Ray gave this task (0 outside Ray or without GPUs)."""
    try:
        import ray

        if not ray.is_initialized():
            return 0.0
        return float(ray.get_runtime_context().get_assigned_resources().get("GPU", 0.0))
    except Exception:  # noqa: BLE001 - not a Ray worker
        return 0.0


def worker_device(share: float | None = None) -> str:
    """``cuda`` or ``cpu`` for this worker's next item (``share``: its GPU share; default what Ray gave it).

    A task given a GPU share that torch cannot use (no CUDA build, no driver) warns and runs on the CPU.
    """
    share = gpu_share() if share is None else share
    wanted = "cuda" if share > 0 else os.environ.get(DEVICE_ENV, "cpu").strip().lower()
    if wanted not in ("cpu", "cuda"):
        warnings.warn(f"{DEVICE_ENV}={wanted!r} is neither cpu nor cuda: using the CPU", RuntimeWarning,
                      stacklevel=2)
        return "cpu"
    if wanted == "cuda":
        import torch

        if not torch.cuda.is_available():
            warnings.warn("this worker was given a GPU but torch sees no CUDA device (a CPU build of torch, or no "
                          "driver): it runs on the CPU", RuntimeWarning, stacklevel=2)
            return "cpu"
    return wanted


def prepare_jax(device: str, share: float) -> None:
    """Set JAX's platform and GPU memory for ``device`` (before JAX starts; no effect once it has)."""
    if device == "cpu":
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
    elif 0 < share < 1:
        os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{max(0.05, 0.9 * share):.2f}")
