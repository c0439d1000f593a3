"""Scripted SweepToTop controllers that need only the scene's geometry (pure Python + numpy).

They are the scripted experts of ``experts.py`` and, because this file imports nothing from irlbench, the
agreement probe loads it by path and runs the same policies inside the original x-magical.
``Sweeper(embodiment, params)`` makes the one for an embodiment.

The sticks (``Sweeper``): the blocks still outside the goal are grouped into *push jobs* by what the pusher
takes at once (the long stick all three, the medium stick two neighbours, the short stick one each), and
the jobs are ordered for the least time spent between them. For a job the robot follows a path by pure
pursuit: down the free column it came up (backwards, already turning for the next leg in the last stretch)
to a lane under the blocks that are not in yet, sideways along the lane, a quarter turn on the spot, then up
the job's column, where the pursuit keeps the blocks on the pusher's face until all are inside the goal band.

The gripper (``GripperSweeper``) is too slow for that within its 100 steps: its fingers need a lane half a
unit under the row and a quarter turn at each end of it. It plans each block's way instead: back down the
way it came, on to a point below the block, straight at it, and up into the band in a curve at its turn
limit with the block riding in its half-closed fingers; each path checked against the blocks and walls, the
blocks taken in the quickest order.

For both, pushes that stall (a block too big for the band, or jammed against another) are left for later,
and a robot wedged against something backs off and plans again. ``SweepParams`` varies speeds, margins,
offsets, order and action noise between episodes, so that demos differ as those of several trained policies
would.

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

# Per embodiment: half width of the pushing face, distance from the robot centre to the face, the robot's
# largest half extent (the lane must clear it), and its turning acceleration (the gear joint's torque 1 over
# the moment of inertia, fingers included), which bounds how fast the turn rate can change. (The gripper
# uses only the last.)
_PUSHER = {
    "gripper": (0.16, 0.2, 0.39, 30.0),
    "shortstick": (0.15, 0.05, 0.16, 110.0),
    "mediumstick": (0.30, 0.05, 0.31, 30.0),
    "longstick": (0.80, 0.05, 0.81, 4.5),
}
_GROUP_SPAN = {"shortstick": 0.0, "mediumstick": 0.5, "longstick": 1.5}
"""Largest x-span of block centres one stick push takes."""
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
    """Gap between the pusher face (the gripper: its fingertips) and the block before the push starts."""
    lane_clearance: float = 0.0
    """Extra room under the blocks' row for the sideways lane."""
    aim_offset: float = 0.0
    """Lateral offset of the aim point while pushing (fraction of the pusher's half width)."""
    turn_gain: float = 0.8
    """Fraction of a heading error closed per step when turning on the spot."""
    noise: float = 0.0
    """Std of Gaussian noise added to speed and turn."""
    order: str = "best"
    """Job order: best (least time between jobs; the gripper: in all), nearest (the gripper: the quickest
    job first), left (left to right), right, or random."""
    steer_ratio: float = 0.5
    """Steer into a column on the way up when it is at most this much sideways per unit of room ahead."""
    drift: float = 0.25
    """Start turning to face along the lane this high above it, while still backing down."""
    clearance: float = 0.04
    """Gripper: the gap its planned paths keep from blocks (and its fingertips from the walls)."""
    cradle: float = 0.25
    """Gripper: the grip command while it pushes (half closed: the block rides at the fingertips)."""
    slant_cost: float = 0.0
    """Gripper: extra planning cost (s per degree) of taking a block at a slant rather than from below."""
    seed: int = 0
    """Seeds the action noise and the random job order."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _heading_to(dx: float, dy: float) -> float:
    """Heading whose forward vector (-sin h, cos h) points along (dx, dy)."""
    return math.atan2(-dx, dy)


class Sweeper:
    """``act(scene) -> action`` for one embodiment; call ``reset()`` between episodes.

    ``Sweeper("gripper", ...)`` is a :class:`GripperSweeper`.
    """

    def __new__(cls, embodiment: str = "", params: SweepParams | None = None):
        # the gripper has a planner of its own; choosing it here keeps the callers (experts, agreement probe)
        # to one name (the defaults let pickle and copy make instances)
        if cls is Sweeper and embodiment == "gripper":
            cls = GripperSweeper
        return super().__new__(cls)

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
        self._last: tuple[float, float] | None = None
        self._speed = 0.0
        self._last_pose: tuple[float, float, float] | None = None
        self._stuck = 0
        self._backoff = 0
        self._skip: set[int] = set()
        self._progress: list[float] = []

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
        # Blocks of different sizes (Diverse): the lane runs under the lowest block still out, so the trips
        # down and up are shorter once the low ones are in.
        bottoms = [min(scene.debris_bb[i][1] for i in g) for g in groups]
        best, best_cost = None, math.inf
        for perm in itertools.permutations(range(len(groups))):
            cost, x = 0.0, rx
            for n, k in enumerate(perm):
                step = abs(xs[k] - x)
                cost += step / 0.8 + (1.3 if step > 0.2 else 0.0)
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
        moved = self._last_pose is None or abs(_wrap(scene.robot[2] - self._last_pose[2])) > 0.01 or self._speed > 0.02
        self._stuck = 0 if moved else self._stuck + 1
        self._last_pose = scene.robot
        if self._backoff > 0:  # wedged against blocks or a wall: back straight off, then plan again
            self._backoff -= 1
            speed, turn = -0.4, 0.0
        elif self._stuck >= 4:
            self._backoff, self._stuck, self.phase, self.job = 3, 0, "plan", None
            speed, turn = -0.4, 0.0
        else:
            speed, turn = self._act(scene)
        if self.params.noise:
            speed += float(self.rng.normal(0.0, self.params.noise))
            turn += float(self.rng.normal(0.0, self.params.noise)) / 40.0  # noise on the turn rate (rad/s)
        return np.asarray([speed, turn], dtype=np.float32)

    def _turn_room(self) -> float:
        """Room a stick needs under its job's blocks to turn up (its half width)."""
        return max(self.face, 0.5 * self.side)

    def _aim(self, scene: Scene) -> float:
        """The x to push the job's blocks at: as close to the robot as keeps every block on the face."""
        p = self.params
        xs = [scene.debris[i][0] for i in self.job]
        centre = (min(xs) + max(xs)) / 2 + p.aim_offset * self.half_face
        slack = max(self.half_face - 0.1, 0.0)
        lo, hi = max(xs) - slack, min(xs) + slack
        if not slack or lo > hi:
            return centre
        return min(max(scene.robot[0], lo), hi)

    def _act(self, scene: Scene) -> tuple[float, float]:
        p = self.params
        if self.job is not None and all(self._done(scene.debris_bb[i]) for i in self.job):
            self.job = None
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
                if steer_in and face_y < job_bottom:
                    self.phase = "up"
                elif ry > lane_y + 0.02:
                    self.phase = "down"
                else:
                    self.phase = "lateral"
                self.reverse = True  # cross the lane backwards, facing away from the job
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


# --- the gripper -----------------------------------------------------------------------------------------------

TIP_AHEAD, TIP_SIDE = 0.37, 0.17
"""The open fingertips, this far ahead of the gripper's centre and to either side."""
TIP_SWEEP = 0.41
"""Turning on the spot, the fingertips sweep a circle this big: a little more than they reach ahead."""
TIP_WALL = 0.06
"""Planned paths keep the fingertips this far from the walls: overshooting a stop, or turning, they would
rub on a wall, and that nearly stops a turn."""
BODY = 0.2
"""The gripper's body radius."""
ARENA = 1.1
"""Inner half width of the walls."""
ACCEL = 3.4
"""Acceleration of the gripper (the pivot joint's force 5 over its mass 1.45 with fingers and pupils)."""
APPROACHES = (0, 15, -15, 30, -30, 45, -45, 60, -60)
"""Approach angles the planner tries, degrees from straight up (positive: driving up and to the right)."""
MAX_APPROACH = 65
"""A steeper approach pushes the block too far sideways before the curve turns it up."""
OPEN_WIDTH = 0.9
"""Finger width (state units) at which the fingers count as open again after a push."""
STALL_STEPS = 4
"""A pushed block that rose less than 0.01 in this many steps is stuck (too big for the band, or jammed)."""
FALLBACK_COST = 30.0
"""Planning cost (s) of a block with no clear way to it: after those with one."""


def _fwd(h: float) -> tuple[float, float]:
    """Unit forward vector at heading ``h``."""
    return -math.sin(h), math.cos(h)


def _box_dist(x: float, y: float, bb) -> float:
    """Distance from a point to a box (left, bottom, right, top); 0 inside."""
    dx = max(bb[0] - x, 0.0, x - bb[2])
    dy = max(bb[1] - y, 0.0, y - bb[3])
    return math.hypot(dx, dy)


def _half(bb) -> tuple[float, float]:
    return 0.5 * (bb[2] - bb[0]), 0.5 * (bb[3] - bb[1])


def _hold(bb) -> float:
    """Distance from the gripper's centre to the centre of a block riding in its half-closed fingers
    (measured: 0.36 for the smallest blocks to 0.45 for the largest)."""
    return 0.22 + 1.5 * max(_half(bb))


@dataclass
class _Maneuver:
    """How the gripper takes one block: a leg to ``pp`` (a list of straight ``(from, to, backwards)`` pieces,
    empty to start from where it is), a turn to face the block, a drive at it along ``alpha`` (degrees from
    straight up) and the curve up into the goal band, which ends with the gripper at ``end`` (x, y, heading)."""

    cost: float
    segs: list
    pp: tuple[float, float]
    alpha: float
    end: tuple[float, float, float]


class GripperSweeper(Sweeper):
    """The gripper's scripted expert: it plans every block's path and takes the blocks one at a time.

    Per block a *maneuver* (:class:`_Maneuver`): from a point ``pp`` below the block the gripper faces it,
    drives straight at it with the fingers open, half closes them as the block comes in (the block then rides
    at the fingertips, held well enough to be swung), turns up at its turn limit while driving on and pushes
    the block into the band. Once the block is in, the gripper stops, opens its fingers and backs straight out
    before it turns. (Held, the block would come back with it; pushed on while the fingers open, it would go
    in between them, where a big one wedges and comes back too; turning with the fingertips still round it
    swings it out of the band.) The leg to ``pp`` is one straight piece, or two when the gripper first backs
    down the way it came up (the only way past the row of blocks that is sure to be free); each piece is
    driven forwards or backwards.

    The planner tries the approach angles ``APPROACHES`` from every leg and keeps, per block, the quickest
    whose paths are clear: the gripper's body and fingertips along the legs and the turns on the spot, and
    the block and the gripper along the curve up, which a kinematic model of the gripper turning at its
    limit predicts, against the other blocks (those in the band too) and the walls. It times every order of
    the blocks left (at most 3! = 6) and starts with the first block of the quickest; it plans again after
    each block, and when a block is lost, a push stalls or the block does not stay in (it is then left for
    last, and goes up its last stretch between the open fingers, which square a big block to the band) or the
    gripper is stuck. ``SweepParams`` varies speeds, margins, clearance, grip, approach preference, order and
    action noise between episodes.
    """

    def reset(self) -> None:
        super().reset()
        self.man: _Maneuver | None = None
        self.segs: list = []
        self.came: list[tuple[float, float]] = []  # the gripper's last way up (free of blocks), as points
        self._after = "plan"  # what follows the release of the fingers: "retreat" or "plan"
        self._release_steps = 0
        self._retreat_steps = 0
        self._block0 = (0.0, 0.0)
        self._push_x = 0.0
        self._backoff_speed = -0.4
        self._tries: dict[int, int] = {}  # failed deliveries per block
        self._margin = self.params.clearance
        self._clear_cache: dict = {}

    # --- clearance --------------------------------------------------------------------------------------------

    def _pose_clear(self, x: float, y: float, h: float, boxes, margin: float, tips: bool = True) -> bool:
        """The body (and the open fingertips) at pose (x, y, h) keep ``margin`` from the boxes and walls."""
        if abs(x) > ARENA - BODY - 0.01 or abs(y) > ARENA - BODY - 0.01:
            return False
        reach = BODY + margin
        for bb in boxes:
            if bb[0] - reach < x < bb[2] + reach and bb[1] - reach < y < bb[3] + reach \
                    and _box_dist(x, y, bb) < reach:
                return False
        if tips:
            fx, fy = _fwd(h)
            for s in (-TIP_SIDE, TIP_SIDE):
                tx, ty = x + TIP_AHEAD * fx + s * fy, y + TIP_AHEAD * fy - s * fx
                if abs(tx) > ARENA - TIP_WALL or abs(ty) > ARENA - TIP_WALL:
                    return False
                for bb in boxes:
                    if _box_dist(tx, ty, bb) < margin:
                        return False
        return True

    def _seg_clear(self, p, q, h: float, boxes, skip: float = 0.0) -> bool:
        """Clear along p-q at heading h; the first ``skip`` of it is not checked (the gripper is there now,
        possibly closer to a block than the margin)."""
        key = (p, q, round(h, 3), skip, self._margin)
        if key not in self._clear_cache:
            L = math.hypot(q[0] - p[0], q[1] - p[1])
            n = max(int(L / 0.04), 1)
            m = self._margin
            self._clear_cache[key] = all(
                self._pose_clear(p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n, h, boxes, m)
                for k in range(n + 1) if k * L / n >= skip)
        return self._clear_cache[key]

    def _turn_clear(self, x: float, y: float, h0: float, h1: float, boxes) -> bool:
        """The fingers sweep clear turning on the spot from h0 to h1 (with half the margin: they only brush)."""
        d = _wrap(h1 - h0)
        n = max(int(abs(d) / 0.2), 1)
        m = 0.5 * self._margin
        return all(self._pose_clear(x, y, h0 + d * k / n, boxes, m) for k in range(n + 1))

    # --- the push: a kinematic model of the curve up ------------------------------------------------------

    def _turn_speed(self, err: float) -> float:
        """The turn rate (rad/s) ``_turn`` asks for at a heading error ``err``."""
        return math.copysign(min(8.0 * self.params.turn_gain * abs(err), math.sqrt(self.alpha * abs(err)),
                                 MAX_TURN_RATE), err)

    def _simulate_push(self, bb, centre, alpha: float):
        """Poses of the gripper and of the block in its fingers from first contact along ``alpha`` through
        the turn up (at the rate ``_turn`` asks for) until the block is in; and the time it takes."""
        hold = _hold(bb)
        goal = GOAL_BOTTOM + self.params.margin + _half(bb)[1]
        a = math.radians(alpha)
        x, y, h = centre[0] - hold * math.sin(a), centre[1] - hold * math.cos(a), -a
        v, dt = self.params.push_speed, 1.0 / 16
        robot, block = [], []
        for _ in range(80):
            fx, fy = _fwd(h)
            robot.append((x, y, h))
            block.append((x + hold * fx, y + hold * fy))
            if block[-1][1] >= goal:
                break
            h += self._turn_speed(-h) * dt
            x, y = x + v * fx * dt, y + v * fy * dt
        return (len(robot) - 1) * dt, robot, block

    def _push_clear(self, scene: Scene, b: int, robot, block) -> bool:
        """The block and the gripper stay clear of the other blocks (those in the band too) on the way up,
        and the block is not pushed into a side wall it is not against already."""
        bb = scene.debris_bb[b]
        hw, hh = _half(bb)
        c = self._margin
        others = [o for i, o in enumerate(scene.debris_bb) if i != b]
        x0 = scene.debris[b][0]
        for (x, y), (rx, ry, h) in zip(block[::2], robot[::2]):
            if abs(x) + hw > ARENA - 0.005 and abs(x) > abs(x0) + 0.01:
                return False
            for o in others:
                if x - hw - c < o[2] and x + hw + c > o[0] and y - hh - c < o[3] and y + hh + c > o[1]:
                    return False
            if not self._pose_clear(rx, ry, h, others, 0.5 * c, tips=False):  # the body only brushes by
                return False
        return True

    # --- planning ---------------------------------------------------------------------------------------------

    def _vias(self, came) -> list[tuple[float, float]]:
        """Points every 0.1 along the path the gripper came up by, from its top down."""
        pts = []
        for k in range(len(came) - 1, 0, -1):
            (x0, y0), (x1, y1) = came[k - 1], came[k]
            n = max(int(math.hypot(x1 - x0, y1 - y0) / 0.1), 1)
            pts += [(x0 + (x1 - x0) * j / n, y0 + (y1 - y0) * j / n) for j in range(n, -1, -1)]
        return pts

    def _leg_time(self, segs, h: float, h_face: float, boxes=None) -> float | None:
        """Time for the leg ``segs`` from heading h, with the turns on the spot and the last one, to face the
        block at ``h_face``; with ``boxes``, None if the leg is not clear of them."""
        t = 0.0
        for k, (p, q, back) in enumerate(segs):
            dx, dy = q[0] - p[0], q[1] - p[1]
            hs = _heading_to(-dx, -dy) if back else _heading_to(dx, dy)
            if boxes is not None and not ((k == 0 or self._turn_clear(p[0], p[1], h, hs, boxes))
                                          and self._seg_clear(p, q, hs, boxes, skip=0.08 if k == 0 else 0.0)):
                return None
            # a cusp (a stop and a start) costs about 0.3 s
            t += math.hypot(dx, dy) / self.params.speed + abs(_wrap(hs - h)) / MAX_TURN_RATE \
                + (0.3 if k > 0 or back else 0.0)
            h = hs
        end = segs[-1][1]
        if boxes is not None and not self._turn_clear(end[0], end[1], h, h_face, boxes):
            return None
        return t + abs(_wrap(h_face - h)) / MAX_TURN_RATE

    def _maneuvers(self, scene: Scene, b: int, pose, came) -> list[_Maneuver]:
        """The clear maneuvers for block ``b`` from ``pose``, the quickest leg for each approach angle."""
        rx, ry, h = pose
        bx, by = scene.debris[b]
        bb = scene.debris_bb[b]
        p = self.params
        others = [o for i, o in enumerate(scene.debris_bb) if i != b and not self._done(o)]
        todo = others + [bb]
        hold = _hold(bb)
        # pp is this far from the block's centre: the fingertips, swept round to face the block, stop short
        run = TIP_SWEEP + _half(bb)[1] + p.standoff
        cands = [(None, math.degrees(math.atan2(bx - rx, by - ry)))] if by > ry else []  # from here
        cands += [("leg", a) for a in APPROACHES]
        vias = self._vias(came)
        out = []
        for kind, a in cands:
            if abs(a) > MAX_APPROACH:
                continue
            ux, uy = math.sin(math.radians(a)), math.cos(math.radians(a))
            h_face = _heading_to(ux, uy)
            pp = (rx, ry) if kind is None else (bx - run * ux, by - run * uy)
            if kind is None and math.hypot(bx - rx, by - ry) < hold + 0.02:
                continue
            contact = (bx - hold * ux, by - hold * uy)
            if not self._seg_clear(pp, contact, h_face, others):
                continue
            t_push, robot, block = self._simulate_push(bb, (bx, by), a)
            if not self._push_clear(scene, b, robot, block):
                continue
            t_drive = math.hypot(contact[0] - pp[0], contact[1] - pp[1]) / p.speed + 0.25  # 0.25: starting
            if kind is None:
                if not self._turn_clear(rx, ry, h, h_face, others):
                    continue
                best = (abs(_wrap(h_face - h)) / MAX_TURN_RATE, [])
            else:
                # straight to pp, or first back down the way we came up, then on to pp either way round
                legs = [[((rx, ry), pp, pp[1] < ry)]]
                for v in vias:
                    first = ((rx, ry), v, v[1] < ry)
                    legs += [[first, (v, pp, True)], [first, (v, pp, False)]]
                # the quickest clear one: try them quickest first, checking the way only then
                legs = sorted((self._leg_time(s, h, h_face), k, s) for k, s in enumerate(legs))
                best = None
                for t, _, segs in legs:
                    if self._leg_time(segs, h, h_face, todo) is not None:
                        best = (t, segs)
                        break
                if best is None:
                    continue
            cost = best[0] + t_drive + t_push + p.slant_cost * abs(a)
            out.append(_Maneuver(cost, best[1], pp, a, robot[-1]))
        return out

    def _fallback(self, scene: Scene, b: int, pose) -> _Maneuver:
        """Nothing clear: back straight down below the block, face it and push (whatever is in the way)."""
        rx, ry, h = pose
        bb = scene.debris_bb[b]
        y = min(ry, bb[1] - TIP_AHEAD - 0.1)
        segs = [((rx, ry), (rx, y), True)] if y < ry - 0.05 else []
        _, robot, _ = self._simulate_push(bb, scene.debris[b], 0.0)
        return _Maneuver(FALLBACK_COST, segs, (rx, y), 0.0, robot[-1])

    def _best(self, scene: Scene, b: int, pose, came, first: bool) -> _Maneuver | None:
        mans = self._maneuvers(scene, b, pose, came)
        if not mans and first:  # nothing clear: without the margins, or else anyway
            self._margin = 0.0
            mans = self._maneuvers(scene, b, pose, came) or [self._fallback(scene, b, pose)]
            self._margin = self.params.clearance
        return min(mans, key=lambda m: m.cost) if mans else None

    def _plan(self, scene: Scene) -> tuple[int, _Maneuver] | None:
        """The block to take next and how, from the quickest order of the blocks left (``order``)."""
        todo = [i for i, bb in enumerate(scene.debris_bb) if not self._done(bb)]
        if not todo:
            return None
        if all(i in self._skip for i in todo):
            self._skip.clear()  # everything left failed once: try again
        todo = [i for i in todo if i not in self._skip]
        self._clear_cache = {}
        order = self.params.order
        if order in ("left", "right", "random"):
            xs = [scene.debris[i][0] for i in todo]
            k = {"left": int(np.argmin(xs)), "right": int(np.argmax(xs))}.get(order)
            b = todo[int(self.rng.integers(len(todo)))] if k is None else todo[k]
            return b, self._best(scene, b, scene.robot, self.came, True)
        firsts = {b: self._best(scene, b, scene.robot, self.came, True) for b in todo}
        if order == "nearest":
            b = min(todo, key=lambda i: firsts[i].cost)
            return b, firsts[b]
        best, best_cost = None, math.inf
        for perm in itertools.permutations(todo):
            m = firsts[perm[0]]
            cost = m.cost
            for b in perm[1:]:
                # after a push the gripper backs out below the block; it came up from pp
                ex, ey, eh = m.end
                m = self._best(scene, b, (ex, ey - 0.1, eh), [m.pp, (ex, ey - 0.1)], False)
                if m is None:
                    cost += FALLBACK_COST  # no clear way: better take the others first
                    break
                cost += m.cost
            if cost < best_cost - 1e-9:
                best, best_cost = (perm[0], firsts[perm[0]]), cost
        return best

    # --- acting -----------------------------------------------------------------------------------------------

    def act(self, scene: Scene) -> np.ndarray:
        x, y, h = scene.robot
        self._speed = 0.0 if self._last is None else math.hypot(x - self._last[0], y - self._last[1]) * 8.0
        self._last = (x, y)
        moved = self._last_pose is None or abs(_wrap(h - self._last_pose[2])) > 0.01 or self._speed > 0.02
        self._stuck = 0 if moved else self._stuck + 1
        self._last_pose = scene.robot
        if not self.came:
            self.came = [(x, y)]
        speed, turn, grip = self._act(scene)
        if self.params.noise:
            speed += float(self.rng.normal(0.0, self.params.noise))
            turn += float(self.rng.normal(0.0, self.params.noise)) / 40.0  # noise on the turn rate (rad/s)
        return np.asarray([speed, turn, grip], dtype=np.float32)

    def _new_job(self, scene: Scene) -> None:
        plan = self._plan(scene)
        self.job, self.man = (None, None) if plan is None else ([plan[0]], plan[1])
        self.phase = "idle" if plan is None else ("leg" if plan[1].segs else "face")
        self.segs = [] if plan is None else list(plan[1].segs)
        self._progress = []

    def _failed(self, b: int) -> None:
        """Block b did not go in: take the others first, and the next time push it differently."""
        self._skip.add(b)
        self._tries[b] = self._tries.get(b, 0) + 1

    def _ahead(self, scene: Scene, i: int) -> tuple[float, float]:
        """Block i's centre in the gripper's frame: (ahead, to the right)."""
        rx, ry, h = scene.robot
        dx, dy = scene.debris[i][0] - rx, scene.debris[i][1] - ry
        fx, fy = _fwd(h)
        return dx * fx + dy * fy, dx * fy - dy * fx

    def _act(self, scene: Scene) -> tuple[float, float, float]:
        p = self.params
        rx, ry, h = scene.robot
        if self._backoff > 0:
            self._backoff -= 1
            return self._backoff_speed, 0.0, FINGER_OPEN
        if self._stuck >= 4 and self.phase not in ("release", "idle"):
            # wedged against a block or a wall: back off the way we were not going, then plan again
            going_back = self.phase == "leg" and self.segs and self.segs[0][2]
            self._backoff, self._backoff_speed = 3, (0.4 if going_back else -0.4)
            self._stuck, self.job, self.phase, self.came = 0, None, "plan", [(rx, ry)]
            return self._backoff_speed, 0.0, FINGER_OPEN
        if self.job is None or self.phase in ("plan", "idle"):
            self._new_job(scene)
            if self.job is None:
                return 0.0, 0.0, FINGER_OPEN
        for _ in range(8):  # phases hand over within one step
            b = self.job[0]
            bx, by = scene.debris[b]
            bb = scene.debris_bb[b]
            if self.phase == "leg":
                p0, (tx, ty), back = self.segs[0]
                dx, dy = tx - p0[0], ty - p0[1]
                L = max(math.hypot(dx, dy), 1e-6)
                left = ((tx - rx) * dx + (ty - ry) * dy) / L  # still to go along this piece
                if left > 0.03:
                    hs = _heading_to(-dx, -dy) if back else _heading_to(dx, dy)
                    if self._speed < 0.1 and abs(_wrap(hs - h)) > 0.5:
                        return 0.0, self._turn(_wrap(hs - h)), FINGER_OPEN  # at a cusp: turn first
                    # pursue the piece and its continuation, so that the heading settles along it
                    path = [p0, (tx, ty), (tx + dx / L, ty + dy / L)]
                    speed, turn = self._pursue(scene, path, p.speed, 0.2, reverse=back)
                    vmax = 0.9 * math.sqrt(2.0 * ACCEL * left) + 0.05  # brake in time for the end
                    return max(min(speed, vmax), -vmax), turn, FINGER_OPEN
                self.segs.pop(0)
                if not self.segs:
                    self.phase = "face"
                continue
            if self.phase == "face":
                err = _wrap(_heading_to(bx - rx, by - ry) - h)
                if abs(err) > 0.08:
                    return 0.0, self._turn(err), FINGER_OPEN
                # the way up starts here, or, driving at the block from where we were, goes on from before
                self.came = [(rx, ry)] if self.man.segs else self.came + [(rx, ry)]
                self.phase, self._block0 = "drive", (bx, by)
            if self.phase == "drive":
                ahead, right = self._ahead(scene, b)
                if abs(right) > 0.25 or ahead < 0.05:  # it is not where we are going
                    self.phase = "plan"
                    return -0.3, 0.0, FINGER_OPEN
                hold = _hold(bb)
                if ahead > hold + 0.06 and math.hypot(bx - self._block0[0], by - self._block0[1]) < 0.02:
                    # not touched yet: keep at it, and half close the fingers as it comes in
                    grip = p.cradle if ahead < hold + 0.12 else FINGER_OPEN
                    return p.speed, self._turn(_wrap(_heading_to(bx - rx, by - ry) - h)), grip
                self.phase = "curve"
            if self.phase in ("curve", "push"):
                ahead, right = self._ahead(scene, b)
                if self._done(bb):
                    self.phase, self._after, self._release_steps = "release", "retreat", 0
                    continue
                if not (0.1 < ahead < _hold(bb) + 0.15 and abs(right) < 0.2):
                    self.phase, self._after, self._release_steps = "release", "plan", 0  # lost it
                    continue
                self._progress.append(by)
                if len(self._progress) > STALL_STEPS and by - self._progress[-1 - STALL_STEPS] < 0.01:
                    self._failed(b)  # it does not go in (too big, or jammed)
                    self.phase, self._after, self._release_steps = "release", "retreat", 0
                    continue
                if self.phase == "curve" and abs(_wrap(h)) > 0.08:
                    return p.push_speed, self._turn(_wrap(-h)), p.cradle
                if self.phase == "curve":
                    self.phase, self._push_x = "push", rx
                    self.came.append((rx, ry))
                speed, turn = self._follow_up(scene, self._push_x, p.push_speed, 0.3)
                # A block that did not stay in the band the first time (a big square or pentagon, askew) goes
                # up the last stretch between the open fingers, which turn it square to the band.
                return speed, turn, (p.cradle if not self._tries.get(b) else FINGER_OPEN)
            if self.phase == "release":
                # stand still while the fingers open: pushing on, they would let the block in between them
                self._release_steps += 1
                if scene.finger_width < OPEN_WIDTH and self._release_steps <= 4:
                    return 0.0, 0.0, FINGER_OPEN
                self.phase, self._retreat_steps = self._after, 0
                if self.phase == "plan":
                    self.came.append((rx, ry))
                    self._new_job(scene)
                    if self.job is None:
                        return 0.0, 0.0, FINGER_OPEN
                continue
            if self.phase == "retreat":
                # straight back until the fingertips are off the block: turning sooner swings it out
                ahead, _ = self._ahead(scene, b)
                self._retreat_steps += 1
                if ahead < TIP_AHEAD + max(_half(bb)) + 0.03 and self._retreat_steps <= 6:
                    return -p.speed, 0.0, FINGER_OPEN
                if not self._done(bb) and b not in self._skip:
                    self._failed(b)  # it was in only while we pressed it against the wall
                self.came.append((rx, ry))
                self._new_job(scene)
                if self.job is None:
                    return 0.0, 0.0, FINGER_OPEN
                continue
        return 0.0, 0.0, FINGER_OPEN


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
