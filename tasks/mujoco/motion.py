"""Scripted human-like motion for the hand demonstrators: demo lengths, minimum-jerk segments, a pushing stroke.

Shared by the hand demos of xArm Push, Peg in Box and the state Pusher (Reach's reach is its own, in
``irlbench.tasks.xarm.reach``). Everything is drawn from the caller's generator, so a demo's seed fixes its motion.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def demo_steps(rng: np.random.Generator, min_s: float, mean_s: float, max_s: float, dt: float) -> int:
    """A demo length in observations: seconds from a Beta on [min_s, max_s] with mean ``mean_s``, at ``1/dt`` Hz.

    Beta(1.1, b) with b set by the mean: a long right tail, as human demo lengths have.
    """
    m = (mean_s - min_s) / (max_s - min_s)
    seconds = min_s + (max_s - min_s) * rng.beta(1.1, 1.1 * (1 - m) / m)
    return int(np.clip(round(seconds / dt), round(min_s / dt), round(max_s / dt)))


def per_step_motion(path: np.ndarray) -> np.ndarray:
    """(T, D) motion of a (T, D) path over each step: row t is ``path[t] - path[t - 1]``, row 0 is zero.

    A hand demo's velocity x dt, where the env observes its effector's and objects' velocities times dt.
    """
    motion = np.zeros_like(path)
    motion[1:] = np.diff(path, axis=0)
    return motion


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 0 -> 1 over ``tau`` in [0, 1] (zero speed and acceleration at both ends)."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A point drawn uniformly from a disc of ``radius`` around the origin."""
    r = radius * math.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2 * np.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def tremor(rng: np.random.Generator, s: np.ndarray, amount: float) -> np.ndarray:
    """(len(s), 3) smooth hand tremor of up to ``amount`` per axis that vanishes at both ends of a segment (progress
    ``s`` in [0, 1]): two slow sinusoids per axis."""
    out = np.zeros((len(s), 3))
    envelope = np.sin(np.pi * s)[:, None]
    for _ in range(2):
        freq = rng.uniform(0.5, 2.0)
        phase = rng.uniform(0.0, 2 * np.pi, 3)
        out += envelope * rng.uniform(0.0, amount, 3) * np.sin(2 * np.pi * freq * s[:, None] + phase)
    return out


def segment(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, n: int, lift: float = 0.0,
            bow: float = 0.0, wobble: float = 0.003) -> np.ndarray:
    """(n, 3) points from ``a`` (excluded) to ``b`` (included): min-jerk, time-warped, with a lift and a bow."""
    if n <= 0:
        return np.zeros((0, 3))
    tau = np.linspace(0.0, 1.0, n + 1)[1:] ** rng.uniform(0.8, 1.25)
    s = min_jerk(tau)
    pts = a[None, :] + s[:, None] * (b - a)[None, :]
    d = (b - a)[:2]
    normal = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
    pts[:, :2] += (bow * np.sin(np.pi * s))[:, None] * normal[None, :]
    pts[:, 2] += lift * np.sin(np.pi * s)
    return pts + tremor(rng, s, wobble)


HAND_EDGES: dict[str, tuple[float, float]] = {"tips": (0.0, 0.115), "pinky": (-math.pi / 2, 0.045),
                                              "index": (math.pi / 2, 0.075)}
"""Edges a hand pushes with: (direction in the hand's frame, reach from the palm centre in m).

Fingertips (+x), little-finger edge (-y) and index-finger side with the thumb (+y); see ``hand_body_xml``.
"""


def push_edge(direction: float) -> tuple[str, float, float]:
    """The hand edge and yaw for a push in world direction ``direction`` (rad): (edge, yaw, reach).

    The forearm comes from the robot's side (-x), so the yaw is kept near 0: the edge with the
    smallest turn wins, fingertips only for pushes nearly straight ahead (they cost 0.6 rad more).
    """
    best = None
    for edge, (angle, reach) in HAND_EDGES.items():
        yaw = math.remainder(direction - angle, 2 * math.pi)
        cost = abs(yaw) + (0.6 if edge == "tips" else 0.0)
        if best is None or cost < best[0]:
            best = (cost, edge, yaw, reach)
    assert best is not None
    return best[1], best[2], best[3]


def push_path(rng: np.random.Generator, start: np.ndarray, obj_xy: np.ndarray, goal_xy: np.ndarray, steps: int,
              *, object_half: float, palm_z: float, clear_z: float, settle: float) -> dict[str, Any]:
    """A scripted human push: the hand reaches behind the object, pushes it to near the goal, and holds there.

    The palm (the effector point) approaches over the object to a point behind it on the line to
    the goal, turned so that a hand edge (:func:`push_edge`) faces the push direction; it then
    pushes the object in one straight min-jerk stroke to within ``settle`` of the goal (the object
    keeps its offset from the palm and turns a little, as a pushed box does) and holds behind it: the demo ends
    when the push is done, as the Reach demos end over the goal. It does not withdraw: a hand drawn back off the
    object in the last frames made every learned reward's goal (the demos' last frames) a hand far from the object,
    a pose the robot's pushes never reach; GraphIRL's reward on Push then ranked the robot's progress backwards
    (issue 23: τ along the expert -0.25, goal specificity 0.06; +0.13 and 1.00 with the withdrawal cut).
    ``clear_z`` is the height the palm passes over the object at; ``steps`` the observations.

    Returns ``palm`` (T, 3), ``hand_yaw`` (T,), ``obj_xy`` (T, 2), ``obj_yaw`` (T,) and ``edge``.
    """
    delay = int(rng.integers(0, 5))
    hold = int(rng.integers(3, 7))
    travel = max(steps - 1 - delay - hold, 10)
    u = goal_xy - obj_xy
    u = u / max(float(np.linalg.norm(u)), 1e-9)
    edge, yaw_push, reach = push_edge(math.atan2(u[1], u[0]))
    standoff = reach + object_half
    end_obj = goal_xy + disc(rng, settle)
    end_obj = obj_xy + u * max(float((end_obj - obj_xy) @ u), 0.0)  # along the push line
    contact = np.array([*(obj_xy - u * standoff), palm_z])
    finish = np.array([*(end_obj - u * standoff), palm_z])
    pre = contact + np.array([*(-u * rng.uniform(0.02, 0.05)), 0.0])
    d_approach = float(np.linalg.norm(pre - start)) + 0.05
    d_push = float(np.linalg.norm(finish - contact)) + 0.03
    n_pre = int(rng.integers(2, 4))
    n_approach = max(int(round((travel - n_pre) * d_approach / (d_approach + 1.6 * d_push))), 4)
    n_push = max(travel - n_approach - n_pre, 4)
    lift = max(clear_z - 0.5 * (start[2] + pre[2]), 0.0) + rng.uniform(0.0, 0.03)
    approach = segment(rng, start, pre, n_approach, lift=lift, bow=rng.uniform(-0.05, 0.05))
    press = segment(rng, pre, contact, n_pre, wobble=0.0)
    stroke = segment(rng, contact, finish, n_push, wobble=0.0)
    stroke[:, :2] += tremor(rng, np.linspace(0, 1, n_push), 0.002)[:, :2] * 0.5
    palm = np.concatenate([np.repeat(start[None], delay + 1, axis=0), approach, press, stroke,
                           np.repeat(finish[None], hold, axis=0)])
    T = len(palm)
    yaw0 = rng.uniform(-0.4, 0.4)
    k0, k1 = delay + 1, delay + 1 + n_approach
    hand_yaw = np.full(T, yaw_push)
    hand_yaw[:k0] = yaw0
    hand_yaw[k0:k1] = yaw0 + (yaw_push - yaw0) * min_jerk(np.linspace(0, 1, n_approach + 1)[1:])
    p0 = k1 + n_pre
    obj = np.repeat(obj_xy[None], T, axis=0)
    obj[p0:p0 + n_push] = stroke[:, :2] + u * standoff
    obj[p0 + n_push:] = obj[p0 + n_push - 1]
    drift = rng.uniform(-0.25, 0.25)
    obj_yaw = np.zeros(T)
    obj_yaw[p0:p0 + n_push] = drift * min_jerk(np.linspace(0, 1, n_push + 1)[1:])
    obj_yaw[p0 + n_push:] = drift
    return {"palm": palm, "hand_yaw": hand_yaw, "obj_xy": obj, "obj_yaw": obj_yaw, "edge": edge}
