"""Measure the original x-magical 0.0.4 (run by ``xmagical_agreement`` inside the reference venv, never imported).

Usage: ``<ref-venv>/bin/python xmagical_reference_probe.py request.json result.json``. The request names the
checks to run (``resets``, ``open_loop``, ``contact``, ``policy``, ``render``, ``speed``); the result holds plain
numbers (and, for ``render``, the path of an ``.npz`` of frames). It uses only the original's public objects (env,
bodies, and its block factory ``_make_shape``, through which layouts are imposed) and imports from irlbench only
``tasks/xmagical/controller.py``, by the file path the request gives (``policy.controller_path``), for the shared
scripted policy: the reference venv has no irlbench installed.
"""

from __future__ import annotations

import collections
import collections.abc
import importlib.util
import json
import math
import os
import sys
import time
import warnings

collections.Sequence = collections.abc.Sequence  # x-magical 0.0.4 still imports it from collections
warnings.filterwarnings("ignore")

import gym  # noqa: E402
import numpy as np  # noqa: E402
import xmagical  # noqa: E402

xmagical.register_envs()
EMB = {"gripper": "Gripper", "shortstick": "Shortstick", "mediumstick": "Mediumstick", "longstick": "Longstick"}


def make(emb: str, pixels: bool = False):
    mode = "Pixels" if pixels else "State"
    return gym.make(f"SweepToTop-{EMB[emb]}-{mode}-Allo-TestLayout-v0", disable_env_checker=True)


def _debris_bodies(u):
    return [e.shape_body for e in u._entities if type(e).__name__ == "Shape"]


def _reset(env, seed: int, debris=None):
    """Seeded reset; ``debris`` (3 x (x, y, angle)) replaces the blocks' poses as the env builds them.

    The poses go in through the env's own block factory (``_make_shape``), so the blocks enter the space where
    they will start, as in any reset of the original. Moving them after ``reset`` instead would leave
    Chipmunk's broad-phase tree built around the drawn poses: on the first step it reinserts the moved
    leaves, the tree takes another shape, and colliding pairs come out of it with the two shapes the other way
    round, which reverses the order of their contact points and so what the solver does with them.
    """
    u = env.unwrapped
    u.seed(seed)
    if debris is None:
        return env.reset()
    poses = iter(debris)
    make_shape = type(u)._make_shape

    def imposed(self, **kwargs):
        x, y, a = next(poses)
        return make_shape(self, **{**kwargs, "init_pos": (x, y), "init_angle": a})

    u._make_shape = imposed.__get__(u)
    try:
        env.reset()
    finally:
        del u._make_shape
    return u.get_state()


def _pose(u):
    b = u._robot.bodies[0]
    return [b.position.x, b.position.y, b.angle]


def _debris_poses(u):
    return [[b.position.x, b.position.y, b.angle] for b in _debris_bodies(u)]


def _scene(u):
    """The controller's view of the scene (see controller.Scene)."""
    robot = u._robot
    b = robot.bodies[0]
    bbs = []
    for e in u._entities:
        if type(e).__name__ == "Shape":
            boxes = [s.bb for s in e.shapes]
            bbs.append([min(x.left for x in boxes), min(x.bottom for x in boxes),
                        max(x.right for x in boxes), max(x.top for x in boxes)])
    fingers = getattr(robot, "finger_bodies", [])
    width = min(max(math.degrees(fingers[0].angle - fingers[1].angle) / 45.0, 0.0), 1.0) if fingers else 0.0
    return dict(robot=(b.position.x, b.position.y, b.angle), finger_width=width,
                debris=[(p[0], p[1]) for p in _debris_poses(u)], debris_bb=bbs)


def resets(req):
    out = {}
    for emb in req["embodiments"]:
        env = make(emb)
        rows = []
        for seed in range(req["n"]):
            obs = _reset(env, seed)
            rows.append({"state": [float(v) for v in obs], "robot": _pose(env.unwrapped),
                         "debris": _debris_poses(env.unwrapped)})
        out[emb] = rows
    return out


def open_loop(req):
    out = []
    for case in req["cases"]:
        env = make(case["embodiment"])
        u = env.unwrapped
        obs0 = _reset(env, 0, case["debris"])
        poses, states = [_pose(u)], [[float(v) for v in obs0]]
        for a in case["actions"]:
            obs, *_ = env.step(np.asarray(a, dtype=np.float64))
            poses.append(_pose(u))
            states.append([float(v) for v in obs])
        out.append({"poses": poses, "states": states, "debris": _debris_poses(u)})
    return out


def contact(req):
    """The step-by-step contact check's sequences: open loop, as ``open_loop``."""
    return open_loop(req)


def policy(req):
    spec = importlib.util.spec_from_file_location("irl_controller", req["controller_path"])
    ctl = importlib.util.module_from_spec(spec)
    sys.modules["irl_controller"] = ctl
    spec.loader.exec_module(ctl)
    out = []
    for case in req["cases"]:
        env = make(case["embodiment"])
        u = env.unwrapped
        _reset(env, 0, case["debris"])
        sweeper = ctl.Sweeper(case["embodiment"], ctl.SweepParams(**case.get("params", {})))
        info = {"eval_score": 0.0}
        for _ in range(case["horizon"]):
            action = sweeper.act(ctl.Scene(**_scene(u)))
            _, _, done, info = env.step(np.asarray(action, dtype=np.float64))
            if done:
                break
        out.append(float(info["eval_score"]))
    return out


def render(req):
    frames = []
    for case in req["cases"]:
        env = make(case["embodiment"], pixels=True)
        u = env.unwrapped
        obs = _reset(env, 0, case["debris"])
        obs = u.render(mode="rgb_array")
        for a in case["actions"]:
            obs, *_ = env.step(np.asarray(a, dtype=np.float64))
        frames.append(np.asarray(obs, dtype=np.uint8))
    np.savez_compressed(req["frames_path"], frames=np.stack(frames))
    return {"frames_path": req["frames_path"]}


def speed(req):
    out = {}
    rng = np.random.default_rng(0)
    for mode in ("state", "pixels"):
        env = make(req["embodiment"], pixels=mode == "pixels")
        u = env.unwrapped
        _reset(env, 0)
        actions = rng.uniform(-1, 1, (req["steps"], u.action_dim))
        t0 = time.perf_counter()
        steps = 0
        for a in actions:
            _, _, done, _ = env.step(a)
            steps += 1
            if done:
                env.reset()
        out[mode] = steps / (time.perf_counter() - t0)
    return out


def main() -> None:
    req = json.loads(open(sys.argv[1]).read())
    res = {"versions": {"xmagical": getattr(xmagical, "__version__", "0.0.4"),
                        "pymunk": __import__("pymunk").version, "gym": gym.__version__, "python": sys.version}}
    for name in ("resets", "open_loop", "contact", "policy", "render", "speed"):
        if name in req:
            res[name] = globals()[name](req[name])
    tmp = sys.argv[2] + ".tmp"
    with open(tmp, "w") as f:
        json.dump(res, f)
    os.replace(tmp, sys.argv[2])


if __name__ == "__main__":
    main()
