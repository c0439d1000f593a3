"""The exploration check behind fig15's "not testable": random actions never earn the state Pusher's sparse
reward, while on xArm Reach they sometimes succeed."""

from __future__ import annotations

import pytest

from irlbench.tasks.errors import ConfigError
from irlbench.tools.random_exploration import explore, main


def test_random_actions_never_earn_the_pushers_sparse_reward_and_stay_far_from_the_goal():
    e = explore("mujoco/state-pusher", 30)
    assert e.success == 0.0 and e.rewarded == 0.0
    assert e.closest_median > 0.15  # L1, m: the puck barely moves off its start (about 0.26 from the goal)
    assert "95% upper bound 0.1000" in e.line()


def test_on_reach_random_actions_get_closer_than_standing_still():
    random, zero = explore("xarm/reach", 30), explore("xarm/reach", 30, "zero")
    assert zero.success == 0.0
    assert random.closest_median < zero.closest_median


def test_bad_arguments_are_named(capsys):
    with pytest.raises(ConfigError, match="unknown exploration policy 'greedy'"):
        explore("xarm/reach", 3, "greedy")
    with pytest.raises(ConfigError, match="--episodes must be at least 1"):
        explore("xarm/reach", 0)
    assert main(["xarm/reach", "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "random actions, 2 episodes" in out and "zero actions, 2 episodes" in out
