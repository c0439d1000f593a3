"""Fingerprints of demos, seeded rollouts and seeded reward fits, to prove a refactor changed no bytes.

``python -m irlbench.tools.fingerprints OUT.json`` writes, for every task spec and demonstrator, the
content key of a few recorded demos (frames included), a hash of a seeded random-action rollout
(observations, rewards, infos' success/score/boxes, rendered frames), and for every built-in method a
hash of the weights and loss curve of a tiny seeded fit on xArm Reach hand demos. Run it before and
after a change and compare the two files (``--compare BEFORE.json``): any difference names the piece.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

try:  # the installed namespace; the old top-level layout is kept so a baseline checkout can be fingerprinted
    from irlbench.tasks import get_task
    from irlbench.tasks.demos import DemoRequest, collect_demos
except ImportError:  # pragma: no cover - only on checkouts from before the namespace
    from irlbench.tasks import get_task  # type: ignore[no-redef]
    from irlbench.tasks.demos import DemoRequest, collect_demos  # type: ignore[no-redef]

SPECS = ("xarm/reach", "xarm/push", "xarm/peg-in-box", "mujoco/state-pusher",
         "xmagical/sweep-to-top:gripper:standard", "xmagical/sweep-to-top:longstick:diverse")


def _digest(*arrays: object) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    return h.hexdigest()[:16]


def rollout_hash(spec: str, seed: int = 7, steps: int = 30, image_size: int = 32) -> str:
    task = get_task(spec)
    tspec = task.resolve(spec)
    env = task.make_env(tspec, frame_views=task.views[:1], image_size=image_size)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    parts = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        parts += [obs, np.float64(r), np.float64(info["score"]), np.bool_(info["success"]), info["boxes"],
                  info["frames"]]
        if term or trunc:
            obs, _ = env.reset()
            parts.append(obs)
    env.close()
    return _digest(*parts)


TINY_FITS = {
    "graphirl": {"iterations": 30, "num_frames": 8, "embedding_size": 8, "log_every": 10},
    "xirl": {"encoder": "small_cnn", "image_size": 16, "iterations": 4, "num_frames": 6, "batch_size": 2,
             "log_every": 2},
    "tcn": {"encoder": "small_cnn", "image_size": 16, "iterations": 4, "num_frames": 10, "batch_size": 2,
            "log_every": 2},
    "lifs": {"encoder": "small_cnn", "image_size": 16, "iterations": 4, "num_frames": 6, "batch_size": 2,
             "log_every": 2},
}
"""Fits of a few steps: enough to cover every line of each method's training loop, in seconds."""


def fit_hashes() -> dict[str, str]:
    import torch

    from irlbench.methods.registry import get_learner

    torch.set_num_threads(1)
    demos = collect_demos(DemoRequest(spec="xarm/reach", n=4, seed=0, demonstrator="hand", views=("third_person",),
                                      image_size=16))
    out = {}
    for method, config in TINY_FITS.items():
        learner, curve = get_learner(method), []
        model = learner.fit(demos, learner.make_config(config), seed=3,
                            log=lambda step, values, curve=curve: curve.append((step, sorted(values.items()))))
        tensors = sorted(model.tensors().items())
        out[f"fit {method}"] = _digest(*(v.detach().cpu().numpy() for _, v in tensors),
                                       np.frombuffer(repr(curve).encode(), np.uint8))
    return out


def fingerprints(specs: tuple[str, ...] = SPECS, n: int = 2, image_size: int = 32) -> dict[str, str]:
    out: dict[str, str] = {}
    for spec in specs:
        task = get_task(spec)
        out[f"rollout {spec}"] = rollout_hash(spec)
        for dem in task.demonstrators:
            try:
                demos = collect_demos(DemoRequest(spec=spec, n=n, seed=0, demonstrator=dem, views=task.views[:1],
                                                  image_size=image_size, successful_only=False))
                out[f"demos {spec} {dem}"] = demos.key
            except Exception as e:  # noqa: BLE001 - a demonstrator that needs trained experts: record why
                out[f"demos {spec} {dem}"] = f"error: {type(e).__name__}"
        print(f"{spec}: done", file=sys.stderr, flush=True)
    out.update(fit_hashes())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="where to write the fingerprints (JSON)")
    ap.add_argument("--compare", type=Path, help="an earlier fingerprints file: exit 1 naming what differs")
    args = ap.parse_args(argv)
    fp = fingerprints()
    args.out.write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
    if args.compare:
        before = json.loads(args.compare.read_text())
        diff = sorted(k for k in set(fp) | set(before) if fp.get(k) != before.get(k))
        for k in diff:
            print(f"differs: {k}: {before.get(k)} -> {fp.get(k)}")
        print(f"{len(fp) - len(diff)} of {len(set(fp) | set(before))} fingerprints equal")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
