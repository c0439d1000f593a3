"""Contact in the X-MAGICAL port behaves as in the original x-magical 0.0.4 (issue 21).

No reference venv is needed: the expected poses below were recorded from the original (pymunk 5.6) with
``irlbench/tools/xmagical_reference_probe.py``, layouts imposed through its block factory. The port reproduces them
to round-off; before the fixes of issue 21 (the square block's vertex order, the finger motors' dead band) it was
off by 0.09 and 0.34 within these 24 steps. The full comparison is check 2b of ``irlbench agreement xmagical``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlbench.tasks.xmagical import entities as E
from irlbench.tasks.xmagical import physics
from irlbench.tasks.xmagical.sweep_to_top import SweepToTopEnv

# (debris row, actions, {step: original's robot (x, y, angle)}); gripper open, driving straight into a row.
RECORDED = [
    ([[-0.8, 0.3, 0.0], [-0.32, 0.3, 0.0], [0.16, 0.3, 0.0]], [[0.8, 0.0, 0.0]] * 24,
     {8: (-2.6403104459142817e-19, 0.11500000000000057, -3.9389056316543654e-19),
      16: (-0.0024337654307295693, 0.6510828012810308, -0.5147657435783841),
      24: (0.08370301632209136, 0.6965331898845826, -0.5571669071491271)}),
    ([[-0.8, -0.1, 0.0], [-0.32, -0.1, 0.0], [0.16, -0.1, 0.0]], [[0.8, 0.0, 0.0]] * 24,
     {8: (4.61546739849632e-05, 0.11114871806292614, -5.1676386727103887e-20),
      16: (-0.019048676385996385, 0.6187883166535699, -0.33443193451974673),
      24: (-0.018605296642374935, 0.6183601514082231, -0.33443193451974673)}),
]


@pytest.mark.parametrize("debris, actions, expected", RECORDED)
def test_gripper_pushes_as_the_original(debris, actions, expected):
    env = SweepToTopEnv("gripper", "standard")
    env.reset(seed=0, options={"debris_poses": debris})
    for t, a in enumerate(actions, 1):
        env.step(np.asarray(a, np.float32))
        if t in expected:
            b = env.world.robot.body
            x, y, angle = expected[t]
            assert b.position.x == pytest.approx(x, abs=1e-6) and b.position.y == pytest.approx(y, abs=1e-6)
            assert math.cos(b.angle) == pytest.approx(math.cos(angle), abs=1e-6)
            assert math.sin(b.angle) == pytest.approx(math.sin(angle), abs=1e-6)


def test_square_block_vertices_are_the_originals_box():
    """Chipmunk's box order (bottom-right first, counter-clockwise), not the hull's (bottom-left first): the order
    decides which contact points Chipmunk makes against a parallel face, and in which order the solver takes them."""
    layout = physics.Layout(debris=[(-0.8, 0.2, 0.0), (-0.32, 0.2, 0.0), (0.16, 0.2, 0.0)])
    world = physics.SweepWorld(E.EMBODIMENTS["longstick"], layout)
    half = math.sqrt(math.pi) * E.DEBRIS_SIZE / 2
    for d in world.debris:
        (shape,) = d.shapes
        verts = np.array([(v.x, v.y) for v in shape.get_vertices()])
        np.testing.assert_allclose(verts, [(half, -half), (half, half), (-half, half), (-half, -half)], atol=1e-12)
        assert shape.radius == pytest.approx(0.01 * 2 * half)
        assert d.body.moment == pytest.approx(E.DEBRIS_MASS * (2 * half) ** 2 / 6, rel=1e-12)


def test_finger_motor_rate_has_the_originals_dead_band():
    rate = physics._finger_rate
    assert rate(0.05) == pytest.approx(0.5) and rate(-0.05) == pytest.approx(-0.5)
    assert rate(1.0) == 1.0 and rate(-1.0) == -1.0
    assert rate(0.99e-5) == 0.0 and rate(-0.99e-5) == 0.0  # |10 e| < 1e-4: stopped, not creeping
    assert rate(1.01e-5) == pytest.approx(1.01e-4)


def test_finger_at_its_limit_holds_still():
    """Open fingers rest on their limit with a zero motor rate (with a creeping rate the solver's warm start moved)."""
    env = SweepToTopEnv("gripper", "standard")
    env.reset(seed=0)
    for _ in range(4):
        env.step(np.array([0.0, 0.0, 0.0], np.float32))
    assert [m.rate for m in env.world.robot.motors] == [0.0, 0.0]
