"""The GPU check: what a GPU machine must show before a protocol's fits and runs are sent to its GPUs.

    python -m irlbench.tools.device_check [--protocol fig14 --profile paper] [--out results] [--json FILE]

In a few minutes it runs:

1. ``environment``: torch and its CUDA device, JAX's backend (the SBX engine), the GPUs Ray sees;
2. ``fit on the device``: a GraphIRL fit of 200 iterations on stand-in demos, on the CPU and on the device from
   the same seed: the device's model comes back on the CPU and ranks the demo frames as the CPU's does (Kendall's
   τ of their rewards ≥ 0.9: the same computation up to float rounding);
3. ``fit through Ray`` and ``run through Ray``: on a local Ray that sees the GPU, one GraphIRL fit (xArm Reach,
   64 hand demos, 100 iterations) asks for ``gpus_per_fit`` and trains on the device (its model's meta says
   ``fit_device``), and one RL run on it (sb3 engine, 1,500 env steps) holds ``gpus_per_run`` and trains there
   (its record's ``worker``: ``device`` and the GPU ids Ray gave it);
4. with ``--protocol``: the protocol's rates on the device (seconds per fit iteration for each of its fits'
   settings, per SAC update and loop step for each engine and task), stored in ``<out>/cache/plan-speeds.json``
   under ``gpu:<bench>``, so that ``irlbench plan`` prints the GPU-hours beside the core-hours.

Each check prints one ``PASS``/``FAIL`` line; the last line is ``device check: PASS`` (exit 0) or
``device check: FAIL (k of n)`` (exit 1). On a machine where torch sees no CUDA device it says so and exits 2,
unless ``--device cpu``, which runs every check with the CPU as "the device" (and a GPU that Ray only
declares): how the script itself is tested on a machine without one. Its rates are then not stored.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np


@dataclasses.dataclass
class Check:
    name: str
    ok: bool
    detail: str
    seconds: float


def _run(name: str, fn: Callable[[], tuple[bool, str]], checks: list[Check]) -> None:
    t0 = time.perf_counter()
    try:
        ok, detail = fn()
    except Exception as e:  # noqa: BLE001 - a failed check is a FAIL line, and the others still run
        ok, detail = False, f"{type(e).__name__}: {e}"
    checks.append(Check(name, ok, detail, time.perf_counter() - t0))
    print(f"{'PASS' if ok else 'FAIL'} {name} ({checks[-1].seconds:.0f} s): {detail}", flush=True)


def environment(device: str) -> tuple[bool, str]:
    import torch

    parts = [f"torch {torch.__version__}"]
    if torch.cuda.is_available():
        parts.append(f"CUDA {torch.version.cuda}, {torch.cuda.device_count()} device(s): "
                     + ", ".join(torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())))
    else:
        parts.append("no CUDA device")
    try:
        import jax

        parts.append(f"JAX {jax.__version__} backend {jax.default_backend()} ({len(jax.devices())} device(s))")
    except Exception as e:  # noqa: BLE001 - SBX is optional
        parts.append(f"no JAX ({type(e).__name__})")
    return (device == "cpu" or torch.cuda.is_available()), "; ".join(parts)


def fit_on_device(device: str) -> tuple[bool, str]:
    from scipy.stats import kendalltau

    from irlbench.methods.base import ObsBatch
    from irlbench.methods.registry import get_learner
    from irlbench.protocols.plan import _stand_in_demos

    learner = get_learner("graphirl")
    demos = _stand_in_demos(views=1, image_size=16, objects=3, n=4)
    config = learner.make_config({"iterations": 200})
    times, models = {}, {}
    for where in ("cpu", device):
        t0 = time.perf_counter()
        models[where] = learner.fit(demos, config, seed=0, device=where)
        times[where] = time.perf_counter() - t0
    batch = ObsBatch.from_trajectory(demos[0])
    a, b = models["cpu"].rewards(batch), models[device].rewards(batch)
    tau = float(kendalltau(a, b).statistic)
    on_cpu = all(p.device.type == "cpu" for p in models[device].net.parameters())
    ok = tau >= 0.9 and on_cpu and bool(np.isfinite(b).all())
    return ok, (f"200 iterations: {times['cpu']:.1f} s on the CPU, {times[device]:.1f} s on {device}; τ of their "
                f"rewards {tau:.3f}; the {device} model returned on the CPU: {on_cpu}")


def through_ray(device: str, work: Path) -> tuple[tuple[bool, str], tuple[bool, str]]:
    """The fit and the run checks, on one local Ray."""
    from irlbench.methods.fitting import model_folder
    from irlbench.methods.registry import load_model
    from irlbench.protocols.protocol import load_protocol
    from irlbench.protocols.runner import RayExecutor

    proto = load_protocol("quickstart")
    spec = next(r for r in proto.expand("smoke") if r.method == "graphirl" and r.seed == 0)
    rl = dataclasses.replace(spec.rl, total_steps=1500, eval_every=1500, eval_episodes=2, learning_starts=500,
                             initial_updates=0, backend="sb3")
    run = dataclasses.replace(spec, rl=rl, method_config=tuple((k, 100 if k == "iterations" else v)
                                                               for k, v in spec.method_config))
    fit = run.fit
    assert dict(fit.config)["iterations"] == 100
    cache = work / "cache"
    ex = RayExecutor(num_cpus=2, num_gpus=1 if device == "cpu" else None)  # cpu: a GPU Ray only declares
    try:
        shares = dict(ex.gpus)
        errors = [e for kind, items in (("demos", fit.demos.requests()), ("fit", [fit]))
                  for _, _, e in ex.map(kind, items, cache) if e]
        if errors:
            failed = (False, f"the fit failed: {errors[0].splitlines()[0]}")
            return failed, (False, "no run: its fit failed")
        meta = load_model(model_folder(fit, cache), method="graphirl").meta
        fit_device = meta.get("fit_device", "cpu")
        fit_check = (fit_device == device and shares["fit"] > 0,
                     f"asked for {shares['fit']:g} GPU, trained on {fit_device} in {meta['fit_seconds']:.1f} s")
        [(_, result, error)] = list(ex.map("run", [run], cache))
    finally:
        ex.close()
    if error:
        return fit_check, (False, f"the run failed: {error.splitlines()[0]}")
    w = result.worker
    run_check = (w.get("device") == device and bool(w.get("gpus")) and shares["run"] > 0,
                 f"asked for {shares['run']:g} GPU, got GPU(s) {w.get('gpus')}, trained on {w.get('device')}: "
                 f"{rl.total_steps} env steps in {result.timings['rl_s']:.1f} s "
                 f"({result.timings['env_steps_per_s']:.0f} env steps/s)")
    return fit_check, run_check


def protocol_rates(device: str, protocol: str, profile: str, out: Path, store: bool) -> tuple[bool, str]:
    import torch

    from irlbench.protocols import plan as planning
    from irlbench.protocols.protocol import load_protocol
    from irlbench.protocols.speed import reference_speed

    p = planning.plan(load_protocol(protocol), profile)
    pricing = planning.needed_benches(p)
    benches = [b for b in pricing.benches.values() if b.kind in ("fit", "sac")]
    if any(b.kind == "sac" and dict(b.params)["backend"] == "sbx" for b in benches):
        from irlbench.protocols.rl import _sbx_sac

        _sbx_sac()
    gpu = torch.cuda.get_device_name(0) if device == "cuda" else "the CPU (a test of this script)"
    stamp = {"gpu": gpu, "speed_ref": reference_speed(), "host": platform.node(),
             "date": datetime.now(UTC).isoformat(timespec="seconds")}
    rates = {}
    for b in benches:
        timer = planning._time_fit if b.kind == "fit" else planning._time_sac
        rates[planning.GPU_PREFIX + b.key] = {"kind": b.kind, "about": b.about, **timer(b, device), **stamp,
                                              "params": json.loads(json.dumps(b.params, default=str))}
        print(f"  {b.about} on {device}: " + ", ".join(f"{k} {v * 1e3:.3g} ms" for k, v in rates[
            planning.GPU_PREFIX + b.key].items() if k.endswith("_s") and k != "speed_ref"), flush=True)
    if store:
        path = planning.speeds_path(out)
        planning.write_speeds(path, {**planning.read_speeds(path), **rates})
    where = f"stored in {planning.speeds_path(out)}" if store else "not stored (--device cpu)"
    return True, f"{len(rates)} rates of {protocol} at {profile} on {gpu}, {where}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m irlbench.tools.device_check", description=__doc__.split("\n")[0])
    ap.add_argument("--device", choices=["cuda", "cpu"], default="cuda",
                    help="the device checked (cpu: test this script on a machine without a GPU)")
    ap.add_argument("--protocol", help="also time this protocol's fits and SAC on the device, for irlbench plan")
    ap.add_argument("--profile", default="paper", choices=["smoke", "small", "paper"])
    ap.add_argument("--out", type=Path, default=Path("results"), help="results folder whose speeds file gets the rates")
    ap.add_argument("--json", type=Path, metavar="FILE", help="also write the checks as JSON")
    args = ap.parse_args(argv)
    import torch

    if args.device == "cuda" and not torch.cuda.is_available():
        print("device check: torch sees no CUDA device here (a CPU build of torch, or no driver): nothing to "
              "check; run it on the GPU machine, or with --device cpu to test the script", file=sys.stderr)
        return 2
    checks: list[Check] = []
    _run("environment", lambda: environment(args.device), checks)
    _run("fit on the device", lambda: fit_on_device(args.device), checks)
    with tempfile.TemporaryDirectory(prefix="device-check-") as work:
        results: list[tuple[bool, str]] = []

        def ray_checks() -> tuple[bool, str]:
            results.extend(through_ray(args.device, Path(work)))
            return results[0]

        _run("fit through Ray", ray_checks, checks)
        _run("run through Ray", lambda: results[1] if len(results) > 1 else (False, "no run: Ray did not start"),
             checks)
    if args.protocol:
        _run(f"rates of {args.protocol} at {args.profile}",
             lambda: protocol_rates(args.device, args.protocol, args.profile, args.out, args.device == "cuda"), checks)
    failed = [c for c in checks if not c.ok]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"device": args.device, "host": platform.node(),
                                         "checks": [dataclasses.asdict(c) for c in checks]}, indent=1) + "\n")
    print(f"device check: {'PASS' if not failed else f'FAIL ({len(failed)} of {len(checks)})'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
