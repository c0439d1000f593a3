"""The offline check on the robot: decoy goals, goal pairs, goal specificity, the centred spread."""

from __future__ import annotations

import numpy as np
import pytest

from irlbench.protocols.measure import (
    RedirectedPolicy,
    centred_spread,
    decoy_goal,
    goal_pairs,
    goal_specificity,
    robot_measures,
    rollouts,
    wilson_interval,
)
from irlbench.tasks import get_task
from irlbench.tasks.base import GoalDecoy

DECOY = GoalDecoy(goal=slice(4, 6), anchor=slice(0, 2), low=(0.0, 0.0), high=(1.0, 1.0), reached=0.05,
                  min_separation=0.1)


class GoalAware:
    """-distance of the anchor to the observed goal (Reach's state layout)."""

    def __init__(self, anchor: slice = slice(0, 2)):
        self.anchor = anchor

    def rewards(self, batch):
        return -np.linalg.norm(batch.states[:, self.anchor] - batch.states[:, 4:6], axis=1)


class Constant:
    def rewards(self, batch):
        return np.zeros(len(batch.states))


def test_a_decoy_is_as_far_from_the_start_inside_the_region_and_away_from_the_goal():
    anchor, goal = np.array([0.2, 0.5]), np.array([0.6, 0.5])
    p = decoy_goal(goal, anchor, DECOY)
    assert p is not None
    assert np.linalg.norm(p - anchor) == pytest.approx(0.4)
    assert np.linalg.norm(p - goal) >= 0.1 and np.all(p >= 0) and np.all(p <= 1)
    # the smallest turn that separates it: 15 degrees gives 2 * 0.4 * sin(7.5 deg) = 0.104 >= 0.1; 10 would not
    assert np.degrees(np.arctan2(*(p - anchor)[::-1])) == pytest.approx(15.0, abs=1e-6) or \
        np.degrees(np.arctan2(*(p - anchor)[::-1])) == pytest.approx(-15.0, abs=1e-6)
    boxed_in = GoalDecoy(goal=slice(4, 6), anchor=slice(0, 2), low=(0.55, 0.45), high=(0.65, 0.55), reached=0.05)
    assert decoy_goal(goal, anchor, boxed_in) is None  # no turn stays in so small a region


def test_a_redirected_policy_sees_the_decoy_and_nothing_else_changes():
    seen = []

    class Echo:
        def reset(self, env):
            pass

        def act(self, obs):
            seen.append(obs.copy())
            return np.zeros(2)

    obs = np.arange(8, dtype=np.float32)
    RedirectedPolicy(Echo(), np.array([9.0, 9.5]), slice(4, 6)).act(obs)
    np.testing.assert_array_equal(seen[0], [0, 1, 2, 3, 9.0, 9.5, 6, 7])
    assert obs[4] == 4  # the env's observation itself is untouched


@pytest.mark.parametrize("spec, anchor", [("xarm/reach", slice(0, 2)), ("xarm/push", slice(6, 8))])
def test_goal_pairs_end_at_the_goal_and_at_a_decoy_in_the_same_scene(spec, anchor):
    pairs = goal_pairs(spec, 4, (), 84)
    d = get_task(spec).goal_decoy
    assert len(pairs) == 4
    for true, other in pairs:
        goal = true.batch.states[-1][4:6]
        np.testing.assert_array_equal(goal, other.batch.states[-1][4:6])  # the env kept the true goal
        np.testing.assert_array_equal(true.batch.boxes[0][1:], other.batch.boxes[0][1:])  # same scene at step 1
        assert true.success
        end = other.batch.states[-1][anchor]
        assert np.linalg.norm(end - goal) > d.reached  # the decoy episode ends away from the goal
    assert goal_specificity(GoalAware(anchor), pairs)["goal_specificity"] == 1.0
    blind = goal_specificity(Constant(), pairs)
    assert blind["goal_specificity"] == 0.5 and blind["goal_specificity_lo"] < 0.5 < blind["goal_specificity_hi"]


def test_tasks_without_a_decoy_have_no_goal_pairs():
    assert get_task("xarm/peg-in-box").goal_decoy is None
    assert goal_pairs("xarm/peg-in-box", 4, (), 84) == []
    assert goal_specificity(Constant(), []) == {"goal_pairs": 0}


def test_robot_measures_of_a_goal_aware_reward():
    successes, failures = rollouts("xarm/reach", 3, (), 84)
    pairs = goal_pairs("xarm/reach", 3, (), 84)
    out = robot_measures(GoalAware(), successes, failures, pairs)
    assert out["tau_robot"] > 0.6 and out["separation_robot"] == 1.0 and out["gap_robot"] > 0
    assert out["goal_specificity"] == 1.0 and out["robot_successes"] == 3 and out["robot_failures"] == 3


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(8, 16)
    assert lo == pytest.approx(0.2800, abs=1e-3) and hi == pytest.approx(0.7200, abs=1e-3)
    lo, hi = wilson_interval(16, 16)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.8064, abs=1e-3)


def test_centred_spread_is_the_within_episode_share_of_the_variance():
    rng = np.random.default_rng(0)
    progress = [np.linspace(0, 1, 50)[:, None] * np.ones((1, 4)) for _ in range(6)]
    assert centred_spread(progress) == pytest.approx(1.0)  # every episode moves alike: all variance is within
    identity = [np.full((50, 4), float(i)) + 1e-9 * rng.normal(size=(50, 4)) for i in range(6)]
    assert centred_spread(identity) < 1e-6  # constant per episode: all variance is between episodes
    offset = [e + 100.0 for e in progress]
    assert centred_spread(offset) == pytest.approx(centred_spread(progress))  # a common offset changes nothing
    assert np.isnan(centred_spread([np.zeros((5, 3)), np.zeros((5, 3))]))


@pytest.mark.parametrize("spec, views", [("xarm/reach", ("third_person",)), ("xmagical/sweep-to-top:gripper", ())])
def test_one_env_serves_many_episodes_as_fresh_envs_would(spec, views):
    """``rollouts`` and ``goal_pairs`` reuse one env: a reset on a seed must start the same episode as a fresh env."""
    from irlbench.protocols.measure import SlowedPolicy, rollout

    task = get_task(spec)
    tspec = task.resolve(spec)
    env = task.make_env(tspec, frame_views=views, image_size=32)
    try:
        for seed, policy in [(3, task.expert(tspec)), (1, SlowedPolicy(task.expert(tspec), 0.5)),
                             (3, task.expert(tspec))]:
            shared = rollout(spec, policy, seed, views, 32, env=env)
            fresh = rollout(spec, policy, seed, views, 32)
            for name in ("states", "boxes", "env_rewards", "frames"):
                a, b = getattr(shared.batch, name), getattr(fresh.batch, name)
                assert (a is None) == (b is None)
                if a is not None:
                    np.testing.assert_array_equal(a, b, err_msg=f"{spec} seed {seed}: {name}")
            assert shared.success == fresh.success
    finally:
        env.close()


def test_the_last_rollouts_are_kept_and_only_those():
    rollouts.cache_clear()
    first = rollouts("xarm/reach", 1, (), 32)
    from irlbench.protocols.measure import ROLLOUT_SEED

    assert rollouts("xarm/reach", 1, [], 32, seed=ROLLOUT_SEED + 1) is not first  # another seed
    again = rollouts("xarm/reach", 1, (), 32)  # the last call was another: made anew, equal
    assert again is not first and np.array_equal(again[0][0].batch.states, first[0][0].batch.states)
    assert rollouts("xarm/reach", n=1, views=[], image_size=32) is again  # the same call spelled otherwise
    rollouts.cache_clear()
    assert rollouts("xarm/reach", 1, (), 32) is not again
