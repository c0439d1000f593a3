"""A scripted SweepToTop controller that needs only the scene's geometry (pure Python + numpy).

It is the scripted expert of ``experts.py`` and, because it imports nothing from irlbench, the agreement
probe loads this file by path and runs the same policy inside the original x-magical.

Strategy: the blocks still outside the goal are grouped into *push jobs* by what the pusher takes at once
(the long stick all three, the medium stick two neighbours, the short stick and the gripper one each), and
the jobs are ordered for the least time spent between them. For a job the robot follows a path by pure
pursuit: down the free column it came up (backwards, already turning for the next leg in the last stretch)
to a lane under the blocks that are not in yet, sideways along the lane, a quarter turn on the spot, then up
the job's column, where the pursuit keeps the blocks on the pusher's face until all are inside the goal band.
The gripper fetches a block that stands next to the free column it is in from the side instead: back down
to the block's level, turn to it, grip it, swing it up and carry it at a slant into the band above its own
column (no lane, so about a third faster). Pushes that stall (a block too big for the band, or jammed
against another) are left for later; a robot wedged against something backs off and plans again.
``SweepParams`` varies speeds, margins, offsets, order and action noise between episodes, so that demos
differ as those of several trained policies would.

The turn command is a rate command in effect: before each substep the control body leads the robot by
``turn``, but Chipmunk's solver sees that lead after the substep's own rotation, so the robot turns at about
40 * turn rad/s, saturating at 2.5 rad/s (``_rate``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

GOAL_BOTTOM = 0.76
"""Bottom of the goal zone (a block is in when its box is above this; the zone reaches past the wall)."""
TOP_WALL = 1.1
FINGER_OPEN = 0.0
"""Grip command that keeps the fingers open (target pi/8)."""
FINGER_CLOSED = 0.5
"""Grip command that closes the fingers (target 0)."""
GRAB_REACH = 0.3
"""The gripper holds a block this far ahead of its centre, between the fingers."""
WIDE = 0.25
"""A block wider than this (its box) may jam in the channel between the gripper's open fingers."""
GRAB_FIT = 0.24
"""The gripper grips only blocks whose box is at most this wide and high."""
GRAB_SIDE = 0.52
"""The gripper turns to a block this far beside it (its open fingers reach 0.39, the block 0.11 more)."""

# Per embodiment: half width of the pushing face, distance from the robot centre to the face, the robot's
# largest half extent (the lane must clear it), and its turning acceleration (the gear joint's torque 1 over
# the moment of inertia, fingers included), which bounds how fast the turn rate can change.
_PUSHER = {
    "gripper": (0.16, 0.2, 0.39, 30.0),
    "shortstick": (0.15, 0.05, 0.16, 110.0),
    "mediumstick": (0.30, 0.05, 0.31, 30.0),
    "longstick": (0.80, 0.05, 0.81, 4.5),
}
_GROUP_SPAN = {"gripper": 0.0, "shortstick": 0.0, "mediumstick": 0.5, "longstick": 1.5}
"""Largest x-span of block centres one push takes."""
MAX_TURN_RATE = 2.5
"""The gear joint's max bias: the fastest the robot turns (rad/s)."""


@dataclass
class Scene:
    """What the controller sees: robot pose (x, y, heading; heading 0 faces +y), finger width, block
    centres and block boxes (left, bottom, right, top)."""

    robot: tuple[float, float, float]
    finger_width: float = 1.0
    debris: list = field(default_factory=list)
    debris_bb: list = field(default_factory=list)


@dataclass
class SweepParams:
    """Per-episode style of the scripted expert (the defaults are its best, deterministic behaviour)."""

    speed: float = 0.8
    """Cruise speed (the env clips at 0.8)."""
    push_speed: float = 0.8
    margin: float = 0.02
    """Push until a block's bottom is this far inside the goal line."""
    standoff: float = 0.02
    """Gap between the pusher face and the block before the push starts."""
    lane_clearance: float = 0.0
    """Extra room under the blocks' row for the sideways lane."""
    aim_offset: float = 0.0
    """Lateral offset of the aim point while pushing (fraction of the pusher's half width)."""
    turn_gain: float = 0.8
    """Fraction of a heading error closed per step when turning on the spot."""
    noise: float = 0.0
    """Std of Gaussian noise added to speed and turn."""
    order: str = "best"
    """Job order: best (least time between jobs), nearest, left (left to right), right, or random."""
    close_fingers: bool = False
    """Gripper: half close the fingers while pushing a block from below."""
    steer_ratio: float = 0.5
    """Steer into a column on the way up when it is at most this much sideways per unit of room ahead."""
    drift: float = 0.25
    """Start turning to face along the lane this high above it, while still backing down."""
    grab: bool = True
    """Gripper: fetch blocks next to a free column from the side (grip, swing, carry) instead of from below."""
    carry_angle: float = 0.5
    """Gripper: the slant (rad from straight up) at which a gripped block is carried to the goal."""
    seed: int = 0
    """Seeds the action noise and the random job order."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _heading_to(dx: float, dy: float) -> float:
    """Heading whose forward vector (-sin h, cos h) points along (dx, dy)."""
    return math.atan2(-dx, dy)


class Sweeper:
    """``act(scene) -> action`` for one embodiment; call ``reset()`` between episodes."""

    def __init__(self, embodiment: str, params: SweepParams | None = None):
        if embodiment not in _PUSHER:
            raise KeyError(f"unknown embodiment {embodiment!r}; known: {', '.join(sorted(_PUSHER))}")
        self.embodiment = embodiment
        self.params = params or SweepParams()
        self.half_face, self.face, self.side, self.alpha = _PUSHER[embodiment]
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.params.seed)
        self.job: list[int] | None = None
        self.phase = "plan"
        self._grip_close = False
        self._last: tuple[float, float] | None = None
        self._speed = 0.0
        self._last_width = 1.0
        self._last_pose: tuple[float, float, float] | None = None
        self._stuck = 0
        self._backoff = 0
        self._release = 0  # steps of twisting left (a block came back with the gripper)
        self._ease = 0  # steps of gentle backing off left (after pushing a wide block)
        self._skip: set[int] = set()
        self._progress: list[float] = []
        self._last_debris: list | None = None
        self._last_bb: list = []

    # --- planning -------------------------------------------------------------------------------------------

    def _done(self, bb) -> bool:
        return bb[1] >= GOAL_BOTTOM + self.params.margin or (bb[3] >= TOP_WALL - 0.01 and bb[1] >= GOAL_BOTTOM)

    def _groups(self, todo: list[int], scene: Scene) -> list[list[int]]:
        span = _GROUP_SPAN[self.embodiment]
        xs = sorted(todo, key=lambda i: scene.debris[i][0])
        groups, cur = [], [xs[0]]
        for i in xs[1:]:
            if scene.debris[i][0] - scene.debris[cur[0]][0] <= span:
                cur.append(i)
            else:
                groups.append(cur)
                cur = [i]
        groups.append(cur)
        return groups

    def _choose(self, scene: Scene) -> list[int] | None:
        todo = [i for i, bb in enumerate(scene.debris_bb) if not self._done(bb)]
        if not todo:
            return None
        if all(i in self._skip for i in todo):
            self._skip.clear()  # everything left stalled once: try again
        todo = [i for i in todo if i not in self._skip] or todo
        groups = self._groups(todo, scene)
        order = self.params.order
        if order == "left":
            return min(groups, key=lambda g: min(scene.debris[i][0] for i in g))
        if order == "right":
            return max(groups, key=lambda g: max(scene.debris[i][0] for i in g))
        if order == "random":
            return groups[int(self.rng.integers(len(groups)))]
        rx = scene.robot[0]
        xs = [self._centre(g, scene)[0] for g in groups]
        if order == "nearest":
            return groups[int(np.argmin([abs(x - rx) for x in xs]))]
        # best: the order that takes the least time sideways (at most 3! orders): a move too wide to steer
        # into costs two quarter turns on the spot (about 1.3 s) plus the crossing at 0.8 units/s
        # (the gripper fetches a neighbour from the side, cheaply, when it comes from the next column)
        grab = self.embodiment == "gripper" and self.params.grab
        # Blocks of different sizes (Diverse): the lane runs under the lowest block still out, so the trips
        # down and up are shorter once the low ones are in.
        bottoms = [min(scene.debris_bb[i][1] for i in g) for g in groups]
        best, best_cost = None, math.inf
        for perm in itertools.permutations(range(len(groups))):
            cost, x = 0.0, rx
            for n, k in enumerate(perm):
                step = abs(xs[k] - x)
                if grab and n > 0 and 0.35 < step < 0.6:
                    cost += 2.0
                else:
                    cost += step / 0.8 + (1.3 if step > 0.2 else 0.0) + (2.0 if grab and n > 0 else 0.0)
                    if n > 0:
                        lane = min(bottoms[j] for j in perm[n:]) - self.side
                        cost += 2.0 * max(0.6 - lane, 0.0) / 0.8
                x = xs[k]
            if cost < best_cost - 1e-9:
                best, best_cost = perm[0], cost
        return groups[best]

    @staticmethod
    def _centre(group: list[int], scene: Scene) -> tuple[float, float]:
        xs = [scene.debris[i][0] for i in group]
        ys = [scene.debris[i][1] for i in group]
        return (min(xs) + max(xs)) / 2, sum(ys) / len(ys)

    def _row_bottom(self, scene: Scene) -> float:
        """Lowest bottom of the blocks outside the goal (the lane passes under them)."""
        bottoms = [bb[1] for bb in scene.debris_bb if not self._done(bb)]
        return min(bottoms) if bottoms else math.inf

    # --- motion primitives ----------------------------------------------------------------------------------

    def _rate(self, w: float) -> float:
        """The turn command for a turn rate ``w`` (rad/s).

        Before each substep the control body leads the robot by ``turn``, but the solver sees that lead after
        the substep's position update, i.e. less the turn of one substep: the gear joint then drives the
        robot at about 40 * turn rad/s on average, saturating at 2.5 rad/s (from a lead of about 0.1).
        """
        if abs(w) >= MAX_TURN_RATE:
            return math.copysign(0.15, w)
        return w / 40.0

    def _turn(self, err: float) -> float:
        """Turn on the spot toward a heading error ``err``, braking in time for the robot's inertia."""
        w = min(8.0 * self.params.turn_gain * abs(err), math.sqrt(self.alpha * abs(err)), MAX_TURN_RATE)
        return self._rate(math.copysign(w, err))

    def _pursue(self, scene: Scene, path: list[tuple[float, float]], speed: float, lookahead: float,
                reverse: bool = False) -> tuple[float, float]:
        """Pure pursuit along a polyline: steer on the arc through the point ``lookahead`` ahead on the path."""
        rx, ry, h = scene.robot
        target = _lookahead_point(path, (rx, ry), lookahead)
        dx, dy = target[0] - rx, target[1] - ry
        if reverse:
            h = _wrap(h + math.pi)
        # angle of the target off the heading (forward is (-sin h, cos h))
        alpha = _wrap(_heading_to(dx, dy) - h)
        if abs(alpha) > 1.2:
            return 0.0, self._turn(alpha) * (1 if not reverse else 1)
        dist = max(math.hypot(dx, dy), 1e-6)
        curvature = 2.0 * math.sin(alpha) / dist
        v = min(speed, MAX_TURN_RATE / max(abs(curvature), 1e-6) * 0.9, 4.0 * _path_left(path, (rx, ry)) + 0.1)
        w = v * curvature
        return (-v if reverse else v), self._rate(w)

    def _follow_up(self, scene: Scene, line_x: float, speed: float, lookahead: float) -> tuple[float, float]:
        """Drive up along the vertical line x = line_x."""
        rx, ry, _ = scene.robot
        return self._pursue(scene, [(line_x, ry - 1.0), (line_x, ry + 10.0)], speed, lookahead)

    # --- the policy -----------------------------------------------------------------------------------------

    def act(self, scene: Scene) -> np.ndarray:
        x, y = scene.robot[0], scene.robot[1]
        self._speed = 0.0 if self._last is None else math.hypot(x - self._last[0], y - self._last[1]) * 8.0
        self._last = (x, y)
        dragged = self.embodiment == "gripper" and self._last_debris is not None and any(
            y0 - y > 0.01 and math.hypot(x - scene.robot[0], y - scene.robot[1]) < 0.45 and self._done(bb0)
            for (x, y), (x0, y0), bb0 in zip(scene.debris, self._last_debris, self._last_bb))
        self._last_debris, self._last_bb = list(scene.debris), list(scene.debris_bb)
        if dragged and self._release == 0:
            self._release = 4  # a block hooked behind the fingertips is coming back with us: twist it free
        moved = self._last_pose is None or abs(_wrap(scene.robot[2] - self._last_pose[2])) > 0.01 or self._speed > 0.02
        self._stuck = 0 if moved else self._stuck + 1
        self._last_pose = scene.robot
        if self._release > 0:
            self._release -= 1
            speed, turn = 0.1, self._rate(MAX_TURN_RATE if self._release % 2 else -MAX_TURN_RATE)
        elif self._backoff > 0:  # wedged against blocks or a wall: back straight off, then plan again
            self._backoff -= 1
            speed, turn = -0.4, 0.0
        elif self._stuck >= 4:
            self._backoff, self._stuck, self.phase, self.job = 3, 0, "plan", None
            speed, turn = -0.4, 0.0
        else:
            speed, turn = self._act(scene)
        self._last_width = scene.finger_width
        if self.params.noise:
            speed += float(self.rng.normal(0.0, self.params.noise))
            turn += float(self.rng.normal(0.0, self.params.noise)) / 40.0  # noise on the turn rate (rad/s)
        action = [speed, turn]
        if self.embodiment == "gripper":
            grip = FINGER_OPEN
            if self.phase in ("g_swing", "g_carry") or (self.phase == "g_approach" and self._grip_close):
                grip = FINGER_CLOSED
            elif self.params.close_fingers and self.phase == "push":
                grip = 0.15
            action.append(grip)
        return np.asarray(action, dtype=np.float32)

    def _turn_room(self) -> float:
        """Room a stick needs under its job's blocks to turn up (its half width; the gripper: its fingers)."""
        return self.side if self.embodiment == "gripper" else max(self.face, 0.5 * self.side)

    def _aim(self, scene: Scene) -> float:
        """The x to push the job's blocks at: as close to the robot as keeps every block on the face."""
        p = self.params
        xs = [scene.debris[i][0] for i in self.job]
        centre = (min(xs) + max(xs)) / 2 + p.aim_offset * self.half_face
        slack = max(self.half_face - 0.1, 0.0) if self.embodiment != "gripper" else 0.0
        lo, hi = max(xs) - slack, min(xs) + slack
        if not slack or lo > hi:
            return centre
        return min(max(scene.robot[0], lo), hi)

    def _act(self, scene: Scene) -> tuple[float, float]:
        p = self.params
        if self.job is not None and all(self._done(scene.debris_bb[i]) for i in self.job):
            if self.embodiment == "gripper" and self.phase == "push" and self._wide(scene):
                self._ease = 3  # a wide block may jam between the fingers: back off gently, watching it
            self.job = None
        if self._ease > 0:
            self._ease -= 1
            return -0.15, 0.0
        if self.job is None:
            self.job = self._choose(scene)
            self.phase = "plan"
            self._progress = []
            if self.job is None:
                self.phase = "idle"
                return 0.0, 0.0
        rx, ry, h = scene.robot
        aim_x = self._aim(scene)
        job_bottom = min(scene.debris_bb[i][1] for i in self.job)
        face_y = ry + self.face * math.cos(h)  # where the pusher's face is
        dx = aim_x - rx
        reach = max(job_bottom - face_y - p.standoff, 0.0)  # room left to steer in before contact
        # Sideways moves happen in a lane under every block that is not in yet. The turn up at the end of it
        # may nudge the job's own blocks (they go up next anyway), so those only need the robot's body clear.
        others = [bb[1] for i, bb in enumerate(scene.debris_bb) if i not in self.job and not self._done(bb)]
        lane_y = min(min(others, default=math.inf) - self.side - p.lane_clearance,
                     job_bottom - self._turn_room() - p.lane_clearance)
        long = self.embodiment == "longstick"
        # Steer into the job's column on the way up if it is near enough: on a pure-pursuit S-curve the
        # robot needs about 1.2 units of room per unit sideways.
        steer_in = abs(dx) <= p.steer_ratio * reach or (long and face_y < job_bottom)

        for _ in range(5):  # phases hand over within one step
            if self.phase == "plan":
                self._grip_close = False
                if self._can_grab(scene):
                    self.phase = "g_down"
                elif steer_in and face_y < job_bottom:
                    self.phase = "up"
                elif ry > lane_y + 0.02:
                    self.phase = "down"
                else:
                    self.phase = "lateral"
                self.reverse = self._lateral_reverse(scene, dx)
            if self.phase == "down":
                left = ry - lane_y
                if left > 0.02:
                    # Back down the free column; in the last stretch start turning to face along the lane
                    # (backing while turning drifts toward the job's column).
                    want = math.copysign(math.pi / 2, dx) * (1 if self.reverse else -1)
                    err = _wrap((want if left < p.drift and abs(dx) > 0.3 else 0.0) - h)
                    if abs(_wrap(-h)) > 0.5 and left >= p.drift:
                        return 0.0, self._turn(_wrap(-h))
                    return -min(p.speed, math.sqrt(8.0 * left) + 0.05), self._turn(err)
                self.phase = "lateral"
            if self.phase == "lateral":
                if abs(dx) > 0.03:
                    lane = min(ry, lane_y + 0.02)
                    sign = 1.0 if dx > 0 else -1.0
                    speed, turn = self._pursue(scene, [(rx - sign, lane), (aim_x, lane)], p.speed, 0.2,
                                               reverse=self.reverse)
                    limit = math.sqrt(8.0 * abs(dx)) + 0.05
                    return max(min(speed, limit), -limit), turn
                self.phase = "corner"
            if self.phase == "corner":
                err = _wrap(-h)
                if abs(err) > 0.15:
                    return 0.0, self._turn(err)
                self.phase = "up"
            if self.phase == "up":
                if face_y > job_bottom - 0.03 and abs(dx) < self.half_face:
                    self.phase = "push"
                elif not long and abs(dx) > 1.2 * p.steer_ratio * reach + 0.08 and face_y < job_bottom - 0.03:
                    self.phase = "plan"
                    continue
                else:
                    return self._follow_up(scene, aim_x, p.speed, min(max(reach / 2.5, 0.2), 0.5))
            if self.phase.startswith("g_"):
                action = self._grab(scene)
                if action is not None:
                    return action
                continue
            if self.phase == "push":
                cy = sum(scene.debris[i][1] for i in self.job) / len(self.job)
                lost = any(abs(scene.debris[i][0] - rx) > self.half_face + 0.06 for i in self.job) or ry > cy
                self._progress.append(cy)
                if len(self._progress) > 5 and self._progress[-1] - self._progress[-6] < 0.01:
                    # stalled against the wall without fitting in the band: leave it for now
                    self._skip.update(self.job)
                    self.job, self.phase, self._progress = None, "plan", []
                    self._backoff = 2
                    return -0.4, 0.0
                if not lost:
                    return self._follow_up(scene, aim_x, p.push_speed, 0.3)
                self.phase = "plan"
                self._progress = []
        return 0.0, 0.0

    # --- the gripper's side grab ---------------------------------------------------------------------------

    def _grab_column(self, scene: Scene) -> float | None:
        """Where the gripper can fetch the job's block from the side, or None.

        It needs a free column beside the block (GRAB_SIDE from it, on the robot's side) that it can back
        down into from where it is, drifting sideways on the way: then it turns to the block at the block's
        level, grips it and carries it up at a slant into the goal band above the block's own column.
        """
        if self.embodiment != "gripper" or not self.params.grab or len(self.job) != 1:
            return None
        rx, ry, _ = scene.robot
        b = self.job[0]
        bx, by = scene.debris[b]
        bb = scene.debris_bb[b]
        if bb[3] - bb[1] > GRAB_FIT or bb[2] - bb[0] > GRAB_FIT:
            return None  # it would not fit between the fingers
        col = bx + math.copysign(GRAB_SIDE + (bb[2] - bb[0]) / 2 - 0.106, rx - bx)
        if abs(col) > 0.78 or ry < by + 2.5 * abs(col - rx) - 0.02:
            return None
        for i, bb in enumerate(scene.debris_bb):
            if i != b and not self._done(bb) and bb[0] - 0.22 < max(col, rx) and bb[2] + 0.22 > min(col, rx) \
                    and bb[3] > by - 0.35:
                return None  # a block in the way down or where we turn
        return col

    def _can_grab(self, scene: Scene) -> bool:
        self._col = self._grab_column(scene)
        return self._col is not None

    def _wide(self, scene: Scene) -> bool:
        """A job block too wide to slide in and out between the open fingers."""
        return any(scene.debris_bb[i][2] - scene.debris_bb[i][0] > WIDE for i in self.job)

    @staticmethod
    def _clear_of_blocks(scene: Scene, radius: float, skip=()) -> bool:
        rx, ry, _ = scene.robot
        return all(math.hypot(x - rx, y - ry) > radius for i, (x, y) in enumerate(scene.debris) if i not in skip)

    def _grab(self, scene: Scene):
        """One step of the side grab; None hands back to planning."""
        p = self.params
        rx, ry, h = scene.robot
        b = self.job[0]
        bx, by = scene.debris[b]
        side = 1.0 if bx > rx else -1.0
        facing = -side * math.pi / 2  # heading that faces the block
        if self.phase == "g_down":
            # back down the free column to the block's level, drifting onto the turning spot
            d = ry - by
            if abs(d) > 0.02 or self._speed > 0.08:
                v = math.copysign(min(p.speed, math.sqrt(2.0 * abs(d)), 5.0 * abs(d)), d)
                speed, turn = self._pursue(scene, [(self._col, ry + 1.0), (self._col, by - 1.0)], p.speed,
                                           max(min(d, 0.3), 0.1), reverse=True)
                return (-v if speed <= 0 else 0.0), turn
            self.phase = "g_face"
        if self.phase == "g_face":
            err = _wrap(facing - h)
            if abs(err) > 0.08:
                return 0.0, self._turn(err)
            self.phase = "g_approach"
        if self.phase == "g_approach":
            gap = math.hypot(bx - rx, by - ry) - GRAB_REACH - 0.01
            self._grip_close = self._grip_close or gap < 0.08
            if abs(by - ry) > 0.12:  # the block is not where we thought: plan again
                self.phase = "plan"
                return None
            if gap > 0.03 and not self._grip_close:
                want = _heading_to(bx - rx, by - ry)
                return min(p.speed, 3.0 * gap + 0.03), self._turn(_wrap(want - h))
            self._grip_until = None
            self.phase = "g_swing"
        target = -side * p.carry_angle  # slanted up, toward the block's own column
        if self.phase == "g_swing":
            if scene.finger_width > 0.8:  # wait for the fingers to close on the block
                return 0.0, 0.0
            err = _wrap(target - h)
            if abs(err) > 0.1:
                return 0.0, self._turn(err)
            self.phase = "g_carry"
        if self.phase == "g_carry":
            held = math.hypot(bx - rx, by - ry) < GRAB_REACH + 0.12
            if not held:
                self.phase = "plan"
                return None
            return p.speed, self._turn(_wrap(target - h))
        return None

    def _lateral_reverse(self, scene: Scene, dx: float) -> bool:
        """Cross the lane backwards (facing away from the job) unless that swings the gripper's fingers
        into a side wall."""
        if self.embodiment != "gripper":
            return True
        rx = scene.robot[0]
        fingers_x = rx - math.copysign(self.side, dx)  # backing toward the job, the fingers point away
        return abs(fingers_x) < 1.08


def _lookahead_point(path: list[tuple[float, float]], pos: tuple[float, float], dist: float) -> tuple[float, float]:
    """The point ``dist`` along the polyline from the point of it nearest to ``pos``."""
    best, best_d, best_seg = None, math.inf, 0
    for k in range(len(path) - 1):
        (x0, y0), (x1, y1) = path[k], path[k + 1]
        sx, sy = x1 - x0, y1 - y0
        L2 = sx * sx + sy * sy
        t = 0.0 if L2 < 1e-12 else max(0.0, min(1.0, ((pos[0] - x0) * sx + (pos[1] - y0) * sy) / L2))
        px, py = x0 + t * sx, y0 + t * sy
        d = math.hypot(pos[0] - px, pos[1] - py)
        if d < best_d - 1e-9:
            best, best_d, best_seg = (px, py), d, k
    left, k, pt = dist, best_seg, best
    while k < len(path) - 1:
        nx, ny = path[k + 1]
        seg = math.hypot(nx - pt[0], ny - pt[1])
        if seg >= left:
            f = left / seg if seg > 0 else 0.0
            return pt[0] + f * (nx - pt[0]), pt[1] + f * (ny - pt[1])
        left -= seg
        pt, k = (nx, ny), k + 1
    return pt


def _path_left(path: list[tuple[float, float]], pos: tuple[float, float]) -> float:
    """Distance from ``pos`` to the path's end (used to slow down at the end; long for open paths)."""
    x, y = path[-1]
    return math.hypot(x - pos[0], y - pos[1])
