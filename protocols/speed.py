"""A machine-speed reference measured beside every run and fit, so times from different days compare.

The same 2-core machine can be three times slower on one day than on another (shared hosts), so a
protocol's hours mean little without the speed they were measured at. ``reference_speed`` times the work
that dominates a run on a CPU — a SAC-sized update: a 256x256 MLP on a batch of 256, forward, backward and
an Adam step — on one thread for a fraction of a second, and returns updates per second. Runs
(``timings['speed_ref']``) and fits (``fit_speed_ref`` in the model's meta) record it; reports quote the
median beside their hours.
"""

from __future__ import annotations

import time

REFERENCE_WORK = "a 26-256-256-1 MLP, batch 256: forward, backward, Adam step, on 1 thread"


def reference_speed(seconds: float = 0.3, min_steps: int = 5) -> float:
    """Updates per second of ``REFERENCE_WORK``: the median of three timings of ``seconds / 3`` each.

    Leaves the caller's torch random state and thread count as they were.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            net = torch.nn.Sequential(torch.nn.Linear(26, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                      torch.nn.ReLU(), torch.nn.Linear(256, 1))
            x, y = torch.randn(256, 26), torch.randn(256, 1)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)

        def step() -> None:
            loss = (net(x) - y).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        step()  # warm-up: allocations, kernel selection
        rates = []
        for _ in range(3):
            n, t0 = 0, time.perf_counter()
            while n < min_steps or time.perf_counter() - t0 < seconds / 3:
                step()
                n += 1
            rates.append(n / (time.perf_counter() - t0))
        return sorted(rates)[1]
    finally:
        torch.set_num_threads(threads)
