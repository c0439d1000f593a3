"""The SweepToTop world on pymunk 7 (spec §5.1-§5.3).

One :class:`SweepWorld` is built per episode from a :class:`Layout` (building anew at each reset keeps no
contact cache from the last episode, so a seeded reset gives the same trajectory whatever came before).

The robot is non-holonomic: a kinematic *control body* is pinned to it by a pivot joint (max force 5, no
position correction: a velocity servo) and a gear joint (max force 1, max bias 2.5 rad/s, error bias 0: it
turns the robot toward the control body's heading as fast as 2.5 rad/s allows). Before every substep the control
body takes the robot's heading plus the commanded turn, and the velocity ``speed * (-sin a, cos a)``. Blocks
sit on a pivot and a gear joint to the static body (max forces 1.5 and 0.1), which acts as planar friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pymunk as pm

from irlbench.tasks.xmagical import entities as E


@dataclass
class Layout:
    """Everything a reset decides: robot pose and the three blocks' poses, shapes, colours and sizes."""

    robot: tuple[float, float, float] = E.ROBOT_START
    debris: list[tuple[float, float, float]] = field(default_factory=list)
    """(x, y, angle) per block."""
    shapes: list[str] = field(default_factory=lambda: ["square"] * E.NUM_DEBRIS)
    colors: list[str] = field(default_factory=lambda: ["red"] * E.NUM_DEBRIS)
    sizes: list[float] = field(default_factory=lambda: [1.0] * E.NUM_DEBRIS)
    """Scale factors of the default size 0.12."""

    def to_json(self) -> dict:
        return {"robot": [float(v) for v in self.robot], "debris": [[float(v) for v in p] for p in self.debris],
                "shapes": list(self.shapes), "colors": list(self.colors), "sizes": [float(s) for s in self.sizes]}


# The per-substep calls go straight to Chipmunk through pymunk 7's cffi handles when they are there: pymunk's
# Python wrappers (type checks, space locking, callback queues we do not use) cost more than the physics.
try:
    from pymunk._chipmunk import lib as _cp

    def _get_angle(body: pm.Body) -> float:
        return _cp.cpBodyGetAngle(body._body)

    def _set_angle(body: pm.Body, a: float) -> None:
        _cp.cpBodySetAngle(body._body, a)

    def _set_velocity(body: pm.Body, v: tuple[float, float]) -> None:
        _cp.cpBodySetVelocity(body._body, v)

    def _set_rate(motor: pm.SimpleMotor, rate: float) -> None:
        _cp.cpSimpleMotorSetRate(motor._constraint, rate)

    def _space_step(space: pm.Space, dt: float) -> None:
        _cp.cpSpaceStep(space._space, dt)

    _probe = pm.Body(1.0, 1.0)
    _set_angle(_probe, _get_angle(_probe))
    _ = pm.Space()._space, pm.SimpleMotor(_probe, pm.Body(1.0, 1.0), 0.0)._constraint
    del _probe, _
except (ImportError, AttributeError):  # another pymunk: the public API, slower
    _get_angle, _set_angle = pm.Body.angle.fget, pm.Body.angle.fset
    _set_velocity, _set_rate = pm.Body.velocity.fset, pm.SimpleMotor.rate.fset

    def _space_step(space: pm.Space, dt: float) -> None:
        space.step(dt)


def _finger_rate(error: float) -> float:
    """A finger motor's rate for an angle error: clip(10 error, -1, 1), and 0 below 1e-4 (as the original)."""
    rate = min(max(E.FINGER_GAIN * error, -1.0), 1.0)
    return 0.0 if abs(rate) < E.FINGER_RATE_DEADBAND else rate


class Robot:
    """The robot body, its control body and joints, and (gripper) two motorised fingers."""

    def __init__(self, space: pm.Space, emb: E.Embodiment, pose: tuple[float, float, float]):
        self.emb = emb
        x, y, angle = pose
        if emb.has_fingers:
            moment = pm.moment_for_circle(E.ROBOT_MASS, 0.0, E.ROBOT_RADIUS)
        else:
            moment = pm.moment_for_box(E.ROBOT_MASS, (emb.width, emb.height))
        self.body = pm.Body(E.ROBOT_MASS, moment)
        self.body.position = (x, y)
        self.body.angle = angle
        if emb.has_fingers:
            shape: pm.Shape = pm.Circle(self.body, E.ROBOT_RADIUS)
        else:
            w, h = emb.width / 2, emb.height / 2
            shape = pm.Poly(self.body, [(-w, -h), (w, -h), (w, h), (-w, h)])
        robot_filter = pm.ShapeFilter(group=1)  # the robot's parts never collide with each other
        shape.friction = E.ROBOT_FRICTION
        shape.filter = robot_filter
        self.shapes = [shape]
        self.speed = 0.0
        self.turn = 0.0
        self.finger_target = E.FINGER_LIMIT
        self.fingers: list[pm.Body] = []
        self.motors: list[pm.SimpleMotor] = []
        self.pupils: list[pm.Body] = []
        # The order things enter the space is the order Chipmunk's solver visits them. This one (found by
        # trying the orders against the original) keeps the gripper's contacts in agreement to 1e-6 in most
        # pushes instead of 5e-2 (reports/agreement/xmagical.md, check 2).
        for part in self.ORDER:
            getattr(self, "_add_" + part)(space, robot_filter, shape)

    ORDER = ("body", "pupils", "fingers", "control")

    def _add_body(self, space: pm.Space, robot_filter: pm.ShapeFilter, shape: pm.Shape) -> None:
        space.add(self.body, shape)

    def _add_control(self, space: pm.Space, robot_filter: pm.ShapeFilter, shape: pm.Shape) -> None:
        x, y, angle = self.body.position.x, self.body.position.y, self.body.angle
        self.control = pm.Body(body_type=pm.Body.KINEMATIC)
        self.control.position = (x, y)
        self.control.angle = angle
        pivot = pm.PivotJoint(self.control, self.body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        pivot.max_force = E.PIVOT_MAX_FORCE
        gear = pm.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = E.GEAR_MAX_BIAS
        gear.max_force = E.GEAR_MAX_FORCE
        space.add(self.control, pivot, gear)

    def _add_pupils(self, space: pm.Space, robot_filter: pm.ShapeFilter, shape: pm.Shape) -> None:
        # The eyes' pupils are bodies on weak damped rotary springs: drawn looking where they point, they also
        # drag the robot's turning a little (about 1% of the gear joint's torque), so they are simulated.
        angle = self.body.angle
        for _ in range(2):
            pupil = pm.Body(E.PUPIL_MASS, pm.moment_for_circle(E.PUPIL_MASS, 0.0, E.ROBOT_RADIUS))
            pupil.angle = angle
            spring = pm.DampedRotarySpring(self.body, pupil, 0.0, E.PUPIL_STIFFNESS, E.PUPIL_DAMPING)
            spring.max_force = E.PUPIL_MAX_FORCE
            spring.max_bias = E.PUPIL_MAX_BIAS
            space.add(pupil, spring)
            self.pupils.append(pupil)

    def _add_fingers(self, space: pm.Space, robot_filter: pm.ShapeFilter, shape: pm.Shape) -> None:
        if not self.emb.has_fingers:
            return
        c, s = math.cos(self.body.angle), math.sin(self.body.angle)
        made = {}
        for left in (True, False):
            side = -1.0 if left else 1.0
            upper, lower = E.finger_polygons(left)
            finger = pm.Body(E.FINGER_MASS, pm.moment_for_poly(E.FINGER_MASS, upper + lower))
            px, py = side * E.FINGER_PIVOT[0], E.FINGER_PIVOT[1]
            finger.position = (self.body.position.x + c * px - s * py, self.body.position.y + s * px + c * py)
            finger.angle = self.body.angle + (E.FINGER_LIMIT if left else -E.FINGER_LIMIT)
            parts = [pm.Poly(finger, upper), pm.Poly(finger, lower)]
            for p in parts:
                p.friction = E.FINGER_FRICTION
                p.filter = robot_filter
            pin = pm.PivotJoint(self.body, finger, (px, py), (0.0, 0.0))
            limits = (0.0, E.FINGER_LIMIT) if left else (-E.FINGER_LIMIT, 0.0)
            limit = pm.RotaryLimitJoint(self.body, finger, *limits)
            for j in (pin, limit):
                j.error_bias = 0.0
            motor = pm.SimpleMotor(self.body, finger, 0.0)
            motor.max_force = E.FINGER_MOTOR_MAX_FORCE
            made[left] = {"body": [finger, *parts], "pin": [pin], "limit": [limit], "motor": [motor]}
            self.fingers.append(finger)
            self.motors.append(motor)
            self.shapes.extend(parts)
        for left in self.FINGER_SIDES:
            for group in self.FINGER_ORDER:
                space.add(*made[left][group])

    FINGER_ORDER = ("body", "pin", "limit", "motor")
    """Per finger (left first): body and shapes, pivot, rotary limit, motor."""
    FINGER_SIDES = (True, False)

    def set_action(self, speed: float, turn: float, grip: float = 0.0) -> None:
        """Clip as the original does: speed to +-0.8, turn to +-1.5, finger target to [0, pi/8]."""
        self.speed = min(max(speed, -E.SPEED_LIMIT), E.SPEED_LIMIT)
        self.turn = min(max(turn, -E.TURN_LIMIT), E.TURN_LIMIT)
        self.finger_target = min(max(E.FINGER_LIMIT - grip, 0.0), E.FINGER_LIMIT)

    def pre_substep(self) -> None:
        # Every substep: the control body leads the robot by the commanded turn and moves at the commanded
        # speed along the current heading; finger motors servo toward the target angle. (Property setters are
        # called directly: pymunk's attribute type checks cost more than the physics here.)
        a = _get_angle(self.body)
        control = self.control
        _set_angle(control, a + self.turn)
        _set_velocity(control, (-self.speed * math.sin(a), self.speed * math.cos(a)))
        if self.motors:
            t = self.finger_target
            left, right = self.fingers
            _set_rate(self.motors[0], _finger_rate(_get_angle(left) - a - t))
            _set_rate(self.motors[1], _finger_rate(_get_angle(right) - a + t))

    def finger_width(self) -> float:
        """clip(deg(phi_L - phi_R) / 45, 0, 1): 1 open, 0 closed."""
        if not self.fingers:
            return 0.0
        w = math.degrees(self.fingers[0].angle - self.fingers[1].angle) / 45.0
        return min(max(w, 0.0), 1.0)


class Debris:
    """One block on ground friction."""

    def __init__(self, space: pm.Space, geom: E.DebrisGeometry, pose: tuple[float, float, float]):
        self.geom = geom
        if geom.is_circle:
            moment = pm.moment_for_circle(E.DEBRIS_MASS, 0.0, geom.radius)
        elif geom.shape == "square":
            side = float(geom.outline[:, 0].max() - geom.outline[:, 0].min())
            moment = pm.moment_for_box(E.DEBRIS_MASS, (side, side))
        elif geom.shape == "star":
            # The original gives the star the moment of its convex hull (the pentagon of its tips).
            moment = pm.moment_for_poly(E.DEBRIS_MASS, [tuple(v) for v in geom.outline[::2]])
        else:
            moment = pm.moment_for_poly(E.DEBRIS_MASS, [tuple(v) for v in geom.outline])
        self.body = pm.Body(E.DEBRIS_MASS, moment)
        self.body.position = pose[:2]
        self.body.angle = pose[2]
        if geom.is_circle:
            self.shapes: list[pm.Shape] = [pm.Circle(self.body, geom.radius)]
        elif geom.shape == "square":
            # A box as the original makes it (Chipmunk's box constructor: vertices from the bottom-right corner,
            # counter-clockwise, no hull pass). pm.Poly would start them at the bottom-left corner instead, and
            # the vertex order decides which edge and contact points Chipmunk picks where two vertices tie (a
            # face parallel to the square's: a stick on an upright block) and the contacts' ids, so the solver
            # would visit the points in another order (seen as rare 1e-4 drifts of the long stick's pushes).
            side = float(geom.outline[:, 0].max() - geom.outline[:, 0].min())
            self.shapes = [pm.Poly.create_box(self.body, (side, side), geom.radius)]
        else:
            self.shapes = [pm.Poly(self.body, [tuple(v) for v in p], radius=geom.radius) for p in geom.pieces]
        for s in self.shapes:
            s.friction = E.DEBRIS_FRICTION
        ground = space.static_body
        slide = pm.PivotJoint(ground, self.body, (0.0, 0.0), (0.0, 0.0))
        slide.max_bias = 0.0
        slide.max_force = E.DEBRIS_PIVOT_MAX_FORCE
        spin = pm.GearJoint(ground, self.body, 0.0, 1.0)
        spin.max_bias = 0.0
        spin.max_force = E.DEBRIS_GEAR_MAX_FORCE
        space.add(self.body, *self.shapes, slide, spin)

    def bb(self) -> tuple[float, float, float, float]:
        """(left, bottom, right, top) of the block's shapes."""
        bbs = [s.bb for s in self.shapes]
        if len(bbs) == 1:
            b = bbs[0]
            return b.left, b.bottom, b.right, b.top
        return (min(b.left for b in bbs), min(b.bottom for b in bbs),
                max(b.right for b in bbs), max(b.top for b in bbs))



class SweepWorld:
    """Arena walls, robot and three blocks in one pymunk space, stepped at 8 Hz with 10 substeps."""

    def __init__(self, emb: E.Embodiment, layout: Layout):
        self.space = space = pm.Space()
        space.iterations = E.ITERATIONS
        space.collision_slop = E.COLLISION_SLOP
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        far = E.ARENA_HALF + E.WALL_RADIUS
        corners = [(-far, far), (far, far), (far, -far), (-far, -far)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pm.Segment(space.static_body, a, b, E.WALL_RADIUS)
            wall.friction = E.WALL_FRICTION
            space.add(wall)
        self.debris = [Debris(space, E.debris_geometry(shape, E.DEBRIS_SIZE * size), pose)
                       for shape, size, pose in zip(layout.shapes, layout.sizes, layout.debris)]
        self.robot = Robot(space, emb, layout.robot)
        for s in space.shapes:
            s.cache_bb()
        self._checked = False

    def step(self, substeps: int = E.SUBSTEPS) -> None:
        robot, space = self.robot, self.space
        if not self._checked:
            space.step(0.0)  # pymunk's one-time check of the bodies' masses; a zero step moves nothing
            self._checked = True
        for _ in range(substeps):
            robot.pre_substep()
            _space_step(space, E.DT)

    def agent_bb(self) -> tuple[float, float, float, float]:
        bbs = [s.bb for s in self.robot.shapes]
        return (min(b.left for b in bbs), min(b.bottom for b in bbs),
                max(b.right for b in bbs), max(b.top for b in bbs))

    def debris_in_goal(self) -> int:
        gl, gb, gr, gt = E.GOAL_BB
        n = 0
        for d in self.debris:
            left, bottom, right, top = d.bb()
            n += left >= gl and bottom >= gb and right <= gr and top <= gt
        return n
