"""Constants, geometry and colours of SweepToTop (spec §5.1-§5.3), shared by physics, rendering and experts.

Pure numpy: the agreement probe imports nothing from here, and the renderer needs no pymunk. Values come from
spec §5 and, where the spec is silent (finger shape, eye placement, colours, star proportions), from measuring
the original x-magical 0.0.4 at run time (body and shape parameters, rendered pixels); none is copied source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# --- arena, camera, physics (spec §5.1) ---------------------------------------------------------------------

ARENA_HALF = 1.1
"""The arena is [-1.1, 1.1]^2; walls are segments of radius 1 just outside it."""
WALL_RADIUS = 1.0
WALL_FRICTION = 0.8
VIEW_HALF = ARENA_HALF * 1.02
"""The allocentric camera shows [-1.122, 1.122]^2 (1.02x zoom-out)."""
FPS = 8
SUBSTEPS = 10
DT = 1.0 / (FPS * SUBSTEPS)
"""Physics step: 1/80 s, 10 substeps per env step."""
ITERATIONS = 10
COLLISION_SLOP = 0.01

# --- robot (spec §5.2) ----------------------------------------------------------------------------------------

ROBOT_RADIUS = 0.2
ROBOT_MASS = 1.0
ROBOT_START = (0.0, -0.6, 0.0)
"""(x, y, heading) at every reset; heading 0 faces +y (the goal)."""
ROBOT_FRICTION = 0.5
SPEED_LIMIT = 4 * ROBOT_RADIUS
"""a[0] is the forward speed, clipped to +-0.8."""
TURN_LIMIT = 1.5
"""a[1] is the relative turn angle, clipped to +-1.5 rad."""
PIVOT_MAX_FORCE = 5.0
GEAR_MAX_FORCE = 1.0
GEAR_MAX_BIAS = 2.5
"""The gear joint turns the robot toward its target heading at most at 2.5 rad/s."""

PUPIL_MASS = 0.1
PUPIL_STIFFNESS = 0.1
PUPIL_DAMPING = 0.003
PUPIL_MAX_FORCE = math.inf
"""The original sets 0.001, which its chipmunk ignores for springs and pymunk 7 honours: unlimited matches it."""
PUPIL_MAX_BIAS = 3.0
"""Each pupil is a shapeless body on a damped rotary spring to the robot (measured on the original)."""

FINGER_LIMIT = math.pi / 8
"""Fingers splay between 0 (closed) and pi/8 (open) from the heading."""
FINGER_UPPER = 0.22
FINGER_LOWER = 0.14
FINGER_THICKNESS = 0.05
FINGER_MASS = 0.125
FINGER_FRICTION = 5.0
FINGER_MOTOR_MAX_FORCE = 4.0
FINGER_GAIN = 10.0
FINGER_RATE_DEADBAND = 1e-4
"""Finger motor rate = clip(10 * (angle - target), -1, 1) rad/s, set every substep, and 0 where its size is below
FINGER_RATE_DEADBAND (as in the original: without the dead band a finger at rest against its limit keeps a tiny
rate, which moves the solver's warm start and, through the gripper's contacts, its pushes)."""
FINGER_PIVOT = (0.09, 0.02)
"""Where the left finger (mirrored for the right) is pinned, in the robot frame (x = -0.09 for the left)."""


@dataclass(frozen=True)
class Embodiment:
    """One robot: its body, action size and RL horizon."""

    name: str
    action_dim: int
    horizon: int
    width: float = 0.0
    """Stick width (across the heading); 0 for the gripper's circle."""
    height: float = 0.0
    eyes: tuple[float, float] = (0.06, 0.0)
    """Eye centres at (+-ex, ey) in the robot frame (drawing only)."""

    @property
    def has_fingers(self) -> bool:
        return self.action_dim == 3


EMBODIMENTS: dict[str, Embodiment] = {
    "gripper": Embodiment("gripper", 3, 100, eyes=(0.08, 0.06)),
    "shortstick": Embodiment("shortstick", 2, 100, 1.5 * ROBOT_RADIUS, 0.5 * ROBOT_RADIUS),
    "mediumstick": Embodiment("mediumstick", 2, 100, 3.0 * ROBOT_RADIUS, 0.5 * ROBOT_RADIUS),
    "longstick": Embodiment("longstick", 2, 50, 8.0 * ROBOT_RADIUS, 0.5 * ROBOT_RADIUS),
}


def finger_polygons(left: bool) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """The upper arm and forearm of one finger, in the finger's frame (pinned at its origin, pointing +y).

    The forearm is a 0.14 x 0.05 bar bent pi/8 inward at the upper arm's outer tip. Vertex orders follow the
    original (they decide its moment of inertia, see :func:`finger_moment`).
    """
    t, up, lo = FINGER_THICKNESS, FINGER_UPPER, FINGER_LOWER
    s = 1.0 if left else -1.0  # the left finger's outer side is -x; the right finger is its mirror image
    upper = [(t / 2, up), (-t / 2, up), (-t / 2, 0.0), (t / 2, 0.0)]
    c0 = (-s * t / 2, up)
    u = (s * math.cos(FINGER_LIMIT), -math.sin(FINGER_LIMIT))  # across the forearm, inward
    v = (s * math.sin(FINGER_LIMIT), math.cos(FINGER_LIMIT))  # along the forearm
    p1 = (c0[0] + t * u[0], c0[1] + t * u[1])
    p2 = (p1[0] + lo * v[0], p1[1] + lo * v[1])
    p3 = (c0[0] + lo * v[0], c0[1] + lo * v[1])
    lower = [p2, p3, c0, p1] if left else [p3, p2, p1, c0]
    return upper, lower


# --- debris and goal (spec §5.3; appendix C.2) ---------------------------------------------------------------

DEBRIS_SIZE = 0.6 * ROBOT_RADIUS
"""The default block "size" 0.12: a circle's radius; other shapes have the same area (the star less)."""
DEBRIS_MASS = 0.01
DEBRIS_FRICTION = 0.5
DEBRIS_PIVOT_MAX_FORCE = 1.5
DEBRIS_GEAR_MAX_FORCE = 0.1
NUM_DEBRIS = 3
SLOTS_X = (-0.8, -0.32, 0.16, 0.64)
"""TestLayout: the three blocks take distinct x values from these four."""
Y_RANGE = (-0.1, 0.5)
"""TestLayout: one common y ~ U(-0.1, 0.5) for all blocks."""
DIVERSE_SIZE_RANGE = (0.75, 1.25)
GOAL_BB = (-1.2, 0.76, 1.2, 1.16)
"""The goal zone (left, bottom, right, top); inside the arena it is the band y in [0.76, 1.1]."""
DENSE_CLEAR_Y = 0.88
"""Dense reward: a block above this y costs nothing."""
D_MAX = 2.0 * math.sqrt(2.0)
"""Distances in the state are divided by 2 sqrt 2."""

SHAPES = ("square", "pentagon", "hexagon", "octagon", "circle", "star")
"""Diverse block shapes (6; appendix C.2). Square is the Standard shape. The triangle of the original's shape
list is left out: at sizes above 1.21 x no orientation of it fits the 0.34-high goal band."""
COLORS = ("red", "green", "blue", "yellow")
"""Diverse block colours (4; appendix C.2). Red is the Standard colour."""
_POLY_SIDES = {"triangle": 3, "square": 4, "pentagon": 5, "hexagon": 6, "octagon": 8}
STAR_OUTER = 1.3
"""Star tips at 1.3 x size, inner corners at half that (measured on the original)."""
SQUARE_ROUNDING = 0.01
"""The square's corners are rounded by 1% of its side (as in the original)."""


@dataclass(frozen=True)
class DebrisGeometry:
    """A block's shape in its own frame: convex pieces (for physics and filling) and the outline polygon.

    ``radius`` is the circle radius for circles (``pieces`` empty), else the polygon rounding radius.
    """

    shape: str
    size: float
    pieces: tuple[np.ndarray, ...]
    outline: np.ndarray | None
    radius: float

    @property
    def is_circle(self) -> bool:
        return self.shape == "circle"

    def half_extent(self, angle: float) -> tuple[float, float]:
        """Half width and half height of the axis-aligned box of the block at ``angle``."""
        if self.is_circle:
            return self.radius, self.radius
        c, s = math.cos(angle), math.sin(angle)
        v = self.outline
        xs = v[:, 0] * c - v[:, 1] * s
        ys = v[:, 0] * s + v[:, 1] * c
        return float(max(xs.max(), -xs.min())) + self.radius, float(max(ys.max(), -ys.min())) + self.radius


def _regular_polygon(n: int, circumradius: float) -> np.ndarray:
    # A flat bottom edge for every n (the original's square and pentagon sit this way).
    a0 = -math.pi / 2 + math.pi / n
    return np.array([(circumradius * math.cos(a0 + 2 * math.pi * k / n),
                      circumradius * math.sin(a0 + 2 * math.pi * k / n)) for k in range(n)])


def debris_geometry(shape: str, size: float = DEBRIS_SIZE) -> DebrisGeometry:
    """The geometry of a block of ``shape`` and ``size`` (0.12 by default), counter-clockwise vertices."""
    if shape == "circle":
        return DebrisGeometry(shape, size, (), None, size)
    if shape == "star":
        outer, inner = STAR_OUTER * size, STAR_OUTER * size / 2
        pts = []
        for k in range(10):
            r = outer if k % 2 == 0 else inner
            a = math.pi / 2 + math.pi * k / 5
            pts.append((r * math.cos(a), r * math.sin(a)))
        outline = np.array(pts)
        # Convex pieces: the inner pentagon and the five tips.
        pentagon = outline[1::2]
        tips = tuple(np.array([outline[(2 * k - 1) % 10], outline[2 * k], outline[2 * k + 1]]) for k in range(5))
        return DebrisGeometry(shape, size, (pentagon, *tips), outline, 0.0)
    if shape not in _POLY_SIDES:
        from irlbench.tasks.errors import UnknownNameError

        raise UnknownNameError("debris shape", shape, (*_POLY_SIDES, "circle", "star"))
    n = _POLY_SIDES[shape]
    area = math.pi * size * size
    circumradius = math.sqrt(2 * area / (n * math.sin(2 * math.pi / n)))
    verts = _regular_polygon(n, circumradius)
    rounding = SQUARE_ROUNDING * circumradius * math.sqrt(2) if shape == "square" else 0.0
    return DebrisGeometry(shape, size, (verts,), verts, rounding)


# --- colours (measured on the original's 384 x 384 frames) ----------------------------------------------------

BACKGROUND = (255, 255, 255)
OUTSIDE = (231, 231, 234)
ARENA_LINE = (162, 163, 175)
ROBOT_FILL = (162, 163, 175)
ROBOT_LINE = (144, 145, 159)
FINGER_FILL = (231, 231, 234)
FINGER_LINE = (162, 163, 175)
EYE_WHITE = (255, 255, 255)
PUPIL = (26, 26, 26)
EYE_RADIUS = 0.044
PUPIL_RADIUS = 0.026
PUPIL_OFFSET = 0.016
"""Pupils look forward by this much (the original's pupils drift on weak springs; ours stay put)."""
DEBRIS_COLORS = {
    # name: (fill, outline)
    "red": ((245, 129, 165), (243, 94, 141)),
    "green": ((195, 208, 130), (183, 198, 105)),
    "blue": ((135, 185, 211), (110, 170, 202)),
    "yellow": ((254, 213, 123), (254, 201, 86)),
}
GOAL_FILL = (250, 190, 209)
GOAL_LINE = (245, 129, 165)
PIXEL = 2 * VIEW_HALF / 384
"""One pixel of the original's 384 x 384 frame, in world units (0.00584)."""
CAMERA_SHIFT = 1.0 / 384
"""The original's frames show the scene shifted by one pixel right and down (fitted on its frames); ours too,
as a fraction of the image, and the boxes use the same camera."""
LINE_HALF = PIXEL
"""Static lines (arena edge, goal edge) are 2 px wide at 384, centred on the edge."""
SHAPE_GROW = 0.63 * PIXEL
SHAPE_INSET = 0.01
"""Shapes: the outline colour covers the shape grown by 0.63 px at 384, the fill the shape inset by 0.01
(fitted on the original's frames: its outline is the band between a shape and its 0.01 inset)."""
