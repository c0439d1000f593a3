"""SweepToTop: push three blocks into the goal band at the top (X-MAGICAL; spec §5, GraphIRL appendix C).

The env :class:`SweepToTopEnv` is registered with gymnasium as
``irlbench/SweepToTop-{Gripper,Shortstick,Mediumstick,Longstick}-{Standard,Diverse}-v0``; the task
:class:`SweepToTopTask` (``xmagical/sweep-to-top``) makes envs from specs, runs the experts and records demos.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from irlbench.tasks.base import Policy, Task, TaskSpec
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.errors import ConfigError, IrlbenchError, ShapeError, UnknownNameError
from irlbench.tasks.xmagical import entities as E
from irlbench.tasks.xmagical.physics import Layout, SweepWorld

VARIANTS = ("standard", "diverse")
VIEWS = ("allocentric",)
OBJECTS = ("agent", "debris1", "debris2", "debris3")
SIZE_STATES = ("mean", "per_block")


class InvalidActionError(IrlbenchError, ValueError):
    """An action with NaN or infinite entries (the env's state is left as it was)."""


def _state_table(emb: str, variant: str, size_state: str) -> list[tuple[str, str, str]]:
    rows = [("0", "robot x", "[-1.1, 1.1]"), ("1", "robot y", "[-1.1, 1.1]")]
    for i in range(E.NUM_DEBRIS):
        rows += [(str(2 + 2 * i), f"debris{i + 1} x", "[-1.1, 1.1]"),
                 (str(3 + 2 * i), f"debris{i + 1} y", "[-1.1, 1.1]")]
    rows += [("8", "cos(robot heading)", "[-1, 1]"), ("9", "sin(robot heading)", "[-1, 1]")]
    rows += [(str(10 + i), f"|robot - debris{i + 1}| / (2 sqrt 2)", "[0, 1.1]") for i in range(3)]
    rows += [(str(13 + i), f"|1 - debris{i + 1} y| / (2 sqrt 2)", "[0, 1]") for i in range(3)]
    if E.EMBODIMENTS[emb].has_fingers:
        rows.append((str(len(rows)), "finger width: clip(deg(phi_L - phi_R) / 45, 0, 1)", "[0, 1]"))
    if variant == "diverse":
        if size_state == "mean":
            rows.append((str(len(rows)), "mean block size factor", "[0.75, 1.25]"))
        else:
            rows += [(str(len(rows) + i), f"debris{i + 1} size factor", "[0.75, 1.25]") for i in range(3)]
    return rows


class SweepToTopEnv(gym.Env):
    """X-MAGICAL SweepToTop: a robot sweeps three blocks into the goal band at the top of the arena.

    ## Description

    A faithful reimplementation of ``SweepToTop`` from X-MAGICAL 0.0.4 on pymunk 7 (spec §5). The arena is
    [-1.1, 1.1]^2 with walls; physics runs at 8 Hz with 10 substeps. The robot starts at (0, -0.6) facing up and
    is non-holonomic: a kinematic control body drives it through a pivot joint (max force 5) and a gear joint
    (max force 1, max bias 2.5 rad/s). Three blocks (mass 0.01, ground friction from joints to the static body)
    must end fully inside the goal zone x in [-1.2, 1.2], y in [0.76, 1.16]. Embodiments: ``gripper`` (a disc of
    radius 0.2 with two motorised fingers), ``shortstick``, ``mediumstick``, ``longstick`` (bars 0.3, 0.6 and
    1.6 wide, 0.1 thick). Variants: ``standard`` (the original's TestLayout) and ``diverse`` (GraphIRL
    appendix C.2: per block one of 4 colours, one of 6 shapes, size x U(0.75, 1.25), angle U(0, 360 deg)).

    ## Action Space

    ``Box(-1, 1, (A,), float32)`` with A = 3 for the gripper, 2 for the sticks. As in the original, values are
    clipped inside the env, not to the box:

    | index | meaning | effect |
    |---|---|---|
    | 0 | forward speed | clip(a, -0.8, 0.8) (units/s along the heading) |
    | 1 | relative turn | clip(a, -1.5, 1.5) rad ahead of the heading; turn rate at most 2.5 rad/s |
    | 2 | grip (gripper only) | finger target angle clip(pi/8 - a, 0, pi/8): a >= pi/8 closes fully |

    An action of another shape raises ``ShapeError``; NaN or infinite entries raise ``InvalidActionError``.
    Neither changes the env's state.

    ## Observation Space

    ``Box(low, high, (S,), float32)``: S = 16 for sticks and 17 for the gripper in ``standard``; ``diverse``
    adds the blocks' size factor (one dim, their mean, by default; ``size_state="per_block"`` adds three).
    Positions are raw world coordinates (the original declares [-1, 1] but does not clip; ours are bounded by
    the arena).

    | index | element | range |
    |---|---|---|
    | 0 | robot x | [-1.1, 1.1] |
    | 1 | robot y | [-1.1, 1.1] |
    | 2-7 | debris1 x, y, debris2 x, y, debris3 x, y | [-1.1, 1.1] |
    | 8 | cos(robot heading) | [-1, 1] |
    | 9 | sin(robot heading) | [-1, 1] |
    | 10-12 | distance robot - debris i, / (2 sqrt 2) | [0, 1.1] |
    | 13-15 | \\|1 - y_i\\| / (2 sqrt 2), distance of debris i to the top line | [0, 1] |
    | 16 | gripper only: finger width clip(deg(phi_L - phi_R) / 45, 0, 1) | [0, 1] |
    | last | diverse only: mean block size factor (per_block: three dims) | [0.75, 1.25] |

    ## Rewards

    Sparse (default, as the original registers it): the fraction of blocks whose bounding box lies fully
    inside the goal zone, at every step. Dense (``dense_reward=True``): -mean_i (1 - y_i), a term counting 0
    once y_i > 0.88. The step's reward is also ``info["env_reward"]``.

    ## Success and Score

    ``info["score"]``: the fraction of blocks fully inside the goal zone now (0, 1/3, 2/3, 1); its value at the
    episode's last step is what the paper plots as success rate (the original's ``eval_score``).
    ``info["success"]`` (and ``is_success``): all three blocks are inside now (not latched: a block pushed out
    counts as out). ``info["boxes"]``: (4, 4) float32 boxes of agent, debris1-3, normalised (x1, y1, x2, y2)
    image coordinates of the allocentric view (y from the top).

    ## Starting State

    The robot at (0, -0.6), heading 0 (up), fingers open. Standard: one common block y ~ U(-0.1, 0.5), three
    distinct x from {-0.8, -0.32, 0.16, 0.64}, angle 0, red squares of size 0.12. Diverse: the same positions,
    plus per block a colour from (red, green, blue, yellow), a shape from (square, pentagon, hexagon, octagon,
    circle, star), size factor U(0.75, 1.25) and angle U(0, 2 pi). All drawn from ``self.np_random``.
    ``reset(options=...)`` may fix any of ``robot_pose`` (x, y, angle), ``debris_poses`` (3 x (x, y, angle)),
    ``debris_shapes``, ``debris_colors``, ``debris_sizes``.

    ## Episode End

    Termination: never (as the original). Truncation: by the TimeLimit wrapper after 100 steps (50 for the
    longstick), which ``gym.make`` and ``SweepToTopTask.make_env`` add.

    ## Arguments

    * ``embodiment``: ``gripper`` | ``shortstick`` | ``mediumstick`` | ``longstick``.
    * ``variant``: ``standard`` | ``diverse``.
    * ``dense_reward``: use the dense reward (default False).
    * ``frame_views``: views to render after every step into ``info["frames"]`` (V, H, W, 3); () renders nothing.
    * ``image_size``: frame and ``render()`` size in pixels (square; default 84; the original draws 384).
    * ``render_mode``: None or ``"rgb_array"``.
    * ``size_state``: diverse only, ``"mean"`` (one dim, as the paper's 17) or ``"per_block"`` (three).

    ## Version History

    * v0: first version, checked against x-magical 0.0.4 (``reports/agreement/xmagical.md``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": E.FPS}

    def __init__(self, embodiment: str = "gripper", variant: str = "standard", *, dense_reward: bool = False,
                 frame_views: tuple[str, ...] = (), image_size: int = 84, render_mode: str | None = None,
                 size_state: str = "mean"):
        if embodiment not in E.EMBODIMENTS:
            raise UnknownNameError("embodiment of xmagical/sweep-to-top", embodiment, E.EMBODIMENTS)
        if variant not in VARIANTS:
            raise UnknownNameError("variant of xmagical/sweep-to-top", variant, VARIANTS)
        if size_state not in SIZE_STATES:
            raise UnknownNameError("size_state of xmagical/sweep-to-top", size_state, SIZE_STATES)
        for view in frame_views:
            if view not in VIEWS:
                raise UnknownNameError("camera view of xmagical/sweep-to-top", view, VIEWS)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'")
        self.emb = E.EMBODIMENTS[embodiment]
        self.embodiment, self.variant = embodiment, variant
        self.dense_reward = bool(dense_reward)
        self.frame_views = tuple(frame_views)
        self.render_mode = render_mode
        self.size_state = size_state
        self.image_size = int(image_size)
        self._renderer = None
        if self.frame_views or render_mode:
            from irlbench.tasks.xmagical.render import Renderer

            self._renderer = Renderer(self.image_size)
        self.horizon = self.emb.horizon
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.emb.action_dim,), np.float32)
        rows = _state_table(embodiment, variant, size_state)
        bounds = [tuple(float(v) for v in r[2].strip("[]").split(",")) for r in rows]
        self.state_names = tuple(r[1] for r in rows)
        self.observation_space = gym.spaces.Box(np.array([b[0] for b in bounds], np.float32),
                                                np.array([b[1] for b in bounds], np.float32), dtype=np.float32)
        self.world: SweepWorld | None = None
        self.layout: Layout | None = None
        self._score_now: float | None = None

    # --- reset ----------------------------------------------------------------------------------------------

    def sample_layout(self) -> Layout:
        """Draw a starting layout from ``self.np_random`` (TestLayout; plus appearance in Diverse)."""
        rng = self.np_random
        y = float(rng.uniform(*E.Y_RANGE))
        xs = rng.choice(len(E.SLOTS_X), size=E.NUM_DEBRIS, replace=False)
        layout = Layout(debris=[(E.SLOTS_X[int(i)], y, 0.0) for i in xs])
        if self.variant == "diverse":
            n = E.NUM_DEBRIS
            layout.colors = [E.COLORS[int(i)] for i in rng.integers(len(E.COLORS), size=n)]
            layout.shapes = [E.SHAPES[int(i)] for i in rng.integers(len(E.SHAPES), size=n)]
            layout.sizes = [float(s) for s in rng.uniform(*E.DIVERSE_SIZE_RANGE, size=n)]
            angles = rng.uniform(0.0, 2 * math.pi, size=n)
            layout.debris = [(x, y, float(a)) for (x, y, _), a in zip(layout.debris, angles)]
        return layout

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        layout = self.sample_layout()
        if options:
            layout = self._apply_options(layout, options)
        self.layout = layout
        self.world = SweepWorld(self.emb, layout)
        self._colors = list(layout.colors)
        self._sizes = np.asarray(layout.sizes, np.float32)
        self._steps = 0
        self._score_now = None
        return self._obs(), self._info(self._reward())

    def _apply_options(self, layout: Layout, options: dict) -> Layout:
        known = ("robot_pose", "debris_poses", "debris_shapes", "debris_colors", "debris_sizes")
        for key in options:
            if key not in known:
                raise UnknownNameError("reset option of xmagical/sweep-to-top", key, known)
        if "robot_pose" in options:
            pose = tuple(float(v) for v in options["robot_pose"])
            if len(pose) != 3:
                raise ShapeError(f"robot_pose must be (x, y, angle), got {options['robot_pose']!r}")
            layout.robot = pose  # type: ignore[assignment]
        if "debris_poses" in options:
            poses = np.asarray(options["debris_poses"], dtype=np.float64)
            if poses.shape != (E.NUM_DEBRIS, 3) or not np.isfinite(poses).all():
                raise ShapeError(f"debris_poses must be 3 finite (x, y, angle) rows, got shape {poses.shape}")
            layout.debris = [tuple(float(v) for v in p) for p in poses]  # type: ignore[misc]
        for key, attr, names in (("debris_shapes", "shapes", E.SHAPES), ("debris_colors", "colors", E.COLORS)):
            if key in options:
                values = list(options[key])
                if len(values) != E.NUM_DEBRIS:
                    raise ShapeError(f"{key} must name 3 blocks, got {values!r}")
                for v in values:
                    if v not in names:
                        raise UnknownNameError(f"block {attr[:-1]}", v, names)
                setattr(layout, attr, values)
        if "debris_sizes" in options:
            sizes = [float(s) for s in options["debris_sizes"]]
            if len(sizes) != E.NUM_DEBRIS or not all(0.1 <= s <= 3.0 for s in sizes):
                raise ShapeError(f"debris_sizes must be 3 factors in [0.1, 3], got {options['debris_sizes']!r}")
            layout.sizes = sizes
        return layout

    # --- step -----------------------------------------------------------------------------------------------

    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ShapeError(f"action must be a numeric array of shape ({self.emb.action_dim},), got {action!r}") from e
        if a.shape != (self.emb.action_dim,):
            raise ShapeError(
                f"action for {self.embodiment} must have shape ({self.emb.action_dim},) "
                f"(speed, turn{', grip' if self.emb.has_fingers else ''}), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise InvalidActionError(f"action {a.tolist()} has NaN or infinite entries; the env was not stepped")
        return a

    def step(self, action):
        if self.world is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = self._check_action(action)
        robot = self.world.robot
        robot.set_action(float(a[0]), float(a[1]), float(a[2]) if len(a) == 3 else 0.0)
        self.world.step()
        self._steps += 1
        self._score_now = None
        reward = self._reward()
        return self._obs(), reward, False, False, self._info(reward)

    # --- observations ---------------------------------------------------------------------------------------

    def _obs(self) -> np.ndarray:
        world = self.world
        rp = world.robot.body.position
        rx, ry = rp.x, rp.y
        a = world.robot.body.angle
        pos = [d.body.position for d in world.debris]
        state = [rx, ry]
        for p in pos:
            state += [p.x, p.y]
        state += [math.cos(a), math.sin(a)]
        state += [math.hypot(rx - p.x, ry - p.y) / E.D_MAX for p in pos]
        state += [abs(1.0 - p.y) / E.D_MAX for p in pos]
        if self.emb.has_fingers:
            state.append(world.robot.finger_width())
        if self.variant == "diverse":
            if self.size_state == "mean":
                state.append(float(np.mean(self.layout.sizes)))
            else:
                state += list(self.layout.sizes)
        return np.array(state, dtype=np.float32)

    def _score(self) -> float:
        if self._score_now is None:  # once per step: reward and info both need it
            self._score_now = self.world.debris_in_goal() / E.NUM_DEBRIS
        return self._score_now

    def _reward(self) -> float:
        if not self.dense_reward:
            return self._score()
        ys = [d.body.position.y for d in self.world.debris]
        return -sum(0.0 if y > E.DENSE_CLEAR_Y else 1.0 - y for y in ys) / len(ys)

    def boxes(self) -> np.ndarray:
        """(4, 4) float32 boxes of agent and debris, normalised (x1, y1, x2, y2), y from the image top."""
        world = self.world
        raw = [world.agent_bb()] + [d.bb() for d in world.debris]
        v, k, s = E.VIEW_HALF, 1.0 / (2 * E.VIEW_HALF), E.CAMERA_SHIFT
        return np.array([((l + v) * k + s, (v - t) * k + s, (r + v) * k + s, (v - b) * k + s)
                         for l, b, r, t in raw], dtype=np.float32)

    def _info(self, reward: float) -> dict:
        score = self._score()
        success = score >= 1.0
        info = {"success": success, "is_success": success, "score": score, "env_reward": float(reward),
                "boxes": self.boxes()}
        if self.frame_views:
            info["frames"] = self.render_frame()[None]
        return info

    def render_frame(self) -> np.ndarray:
        """The allocentric view now, (image_size, image_size, 3) uint8."""
        if self.world is None:
            raise gym.error.ResetNeeded("call reset() before rendering")
        if self._renderer is None:
            from irlbench.tasks.xmagical.render import Renderer

            self._renderer = Renderer(self.image_size)
        return self._renderer.render(self.world, self._colors)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_frame()

    # --- helpers for experts and tests ----------------------------------------------------------------------

    def scene(self):
        """The scripted controller's view of the current state (see ``controller.Scene``)."""
        from irlbench.tasks.xmagical.controller import Scene

        world = self.world
        b = world.robot.body
        return Scene(robot=(b.position.x, b.position.y, b.angle), finger_width=world.robot.finger_width(),
                     debris=[(d.body.position.x, d.body.position.y) for d in world.debris],
                     debris_bb=[d.bb() for d in world.debris])

    def close(self) -> None:
        self.world = None


_GYM_NAMES = {"gripper": "Gripper", "shortstick": "Shortstick", "mediumstick": "Mediumstick", "longstick": "Longstick"}


def gym_id(embodiment: str, variant: str) -> str:
    """``irlbench/SweepToTop-<Embodiment>-<Variant>-v0``."""
    return f"irlbench/SweepToTop-{_GYM_NAMES[embodiment]}-{variant.capitalize()}-v0"


class SweepToTopTask(Task):
    """``xmagical/sweep-to-top``: the task contract over :class:`SweepToTopEnv`.

    Demos (``record_demo``) run the demonstrator from ``reset(seed=seed)`` until all three blocks are in
    (the demo's last frame is a goal state) or the horizon ends; states-only demos draw nothing.
    """

    name = "xmagical/sweep-to-top"
    embodiments = tuple(E.EMBODIMENTS)
    variants = VARIANTS
    demonstrators = ("scripted", "sac")
    views = VIEWS
    objects = OBJECTS
    inputs = frozenset({"frames", "boxes", "states"})
    full_demo_count = 1000
    episode_steps = 100
    """The horizon of gripper, short and medium stick; the long stick's is 50 (see :meth:`horizon`)."""

    def horizon(self, spec: TaskSpec | str) -> int:
        """RL episode length of the spec's embodiment (100; 50 for the long stick)."""
        return E.EMBODIMENTS[self.resolve(spec).embodiment].horizon

    def gym_id(self, spec: TaskSpec) -> str:
        spec = self.resolve(spec)
        return gym_id(spec.embodiment, spec.variant)

    def make_env(self, spec: TaskSpec, *, frame_views: tuple[str, ...] = (), image_size: int = 84,
                 **kwargs: object) -> gym.Env:
        spec = self.resolve(spec)
        self.check_views(tuple(frame_views))
        env = SweepToTopEnv(spec.embodiment, spec.variant, frame_views=tuple(frame_views), image_size=image_size,
                            **kwargs)  # type: ignore[arg-type]
        return TimeLimit(env, max_episode_steps=env.horizon)

    def expert(self, spec: TaskSpec) -> Policy:
        from irlbench.tasks.xmagical.experts import ScriptedExpert

        return ScriptedExpert(self.resolve(spec).embodiment)

    def record_demo(self, spec: TaskSpec, demonstrator: str, seed: int, *, views: tuple[str, ...] = (),
                    image_size: int = 84) -> Trajectory:
        from dataclasses import asdict

        from irlbench.tasks.xmagical.experts import ScriptedExpert, load_sac_expert, sample_params

        spec = self.resolve(spec)
        demonstrator = self.check_demonstrator(demonstrator)
        views = self.check_views(tuple(views))
        env = self.make_env(spec, frame_views=views, image_size=image_size)
        meta: dict[str, Any] = {}
        if demonstrator == "scripted":
            params = sample_params(spec.embodiment, seed)
            policy: Policy = ScriptedExpert(spec.embodiment, params)
            meta["params"] = asdict(params)
        else:
            policy = load_sac_expert(spec.embodiment, spec.variant, seed)
            meta["sac_policy"] = {k: v for k, v in policy.meta.items() if isinstance(v, (int, float, str))}
        obs, info = env.reset(seed=seed)
        policy.reset(env)
        frames = [info["frames"]] if views else []
        boxes, states, scores = [info["boxes"]], [obs], [info["score"]]
        actions, rewards = [], []
        for _ in range(env.unwrapped.horizon):
            action = np.asarray(policy.act(obs), np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            actions.append(action)
            rewards.append(reward)
            boxes.append(info["boxes"])
            states.append(obs)
            scores.append(info["score"])
            if views:
                frames.append(info["frames"])
            if info["success"] or terminated or truncated:
                break
        T = len(boxes)
        layout = env.unwrapped.layout
        meta.update(layout=layout.to_json(), horizon=env.unwrapped.horizon, length_s=(T - 1) / E.FPS,
                    final_score=float(scores[-1]))
        return Trajectory(
            frames=np.stack(frames) if views else np.zeros((T, 0, image_size, image_size, 3), np.uint8),
            boxes=np.stack(boxes).astype(np.float32), states=np.stack(states).astype(np.float32),
            actions=np.stack(actions).astype(np.float32), env_rewards=np.asarray(rewards, np.float32),
            scores=np.asarray(scores, np.float32), success=bool(info["success"]), spec=str(spec),
            demonstrator=demonstrator, seed=int(seed), meta=meta)
