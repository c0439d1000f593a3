"""The measurements behind the reward-curve figures and the offline check (irlbench.protocols.measure)."""

import numpy as np

from irlbench.methods.registry import get_learner
from irlbench.protocols.measure import embedding_spread, example_episodes, kendall_tau_on_demos
from irlbench.tasks.demos import DemoRequest, collect_demos


def test_example_episodes_two_successes_and_one_failure():
    eps = example_episodes("toy/reach")
    assert [e.success for e in eps] == [True, True, False]
    assert "failure" in eps[-1].label and all(len(e.batch) == 25 for e in eps)


def test_an_episodes_record_holds_the_models_reward_along_those_episodes(tmp_path):
    from irlbench.protocols.measure import measure
    from irlbench.protocols.records import MeasureRecord, MeasureSpec

    spec = MeasureSpec("episodes", {"fit_key": "-", "task": "toy/reach:point:standard", "views": [],
                                    "image_size": 84, "rollout_seed": 1000, "slow_factors": [0.2, 0.1, 0.05]},
                       fit={"method": "env_reward", "config": [], "demos": None, "fit_seed": 0, "code_version": 1,
                            "preset": ""}, labels={"task": "toy/reach:point:standard", "method": "env_reward"})
    rec = measure(spec, tmp_path / "cache")
    record = MeasureRecord.load(rec.save(tmp_path))
    eps = example_episodes("toy/reach")
    assert [e["label"] for e in record.values["episodes"]] == [e.label for e in eps]
    for stored, ep in zip(record.values["episodes"], eps):  # env_reward's reward is the env's own
        assert np.allclose(stored["rewards"], ep.batch.env_rewards) and stored["success"] == ep.success
    assert record.id == spec.id and record.spec["params"]["task"] == "toy/reach:point:standard"


def test_kendall_tau_separates_a_trained_reward_from_a_shuffled_one():
    demos = collect_demos(DemoRequest(spec="toy/reach", n=12, seed=0))
    learner = get_learner("graphirl")
    cfg = learner.make_config({"iterations": 150, "learning_rate": 1e-3, "weight_decay": 0.0, "embedding_size": 16,
                               "num_frames": 12, "augment": False})
    model = learner.fit(demos, cfg)
    tau = kendall_tau_on_demos(model, "toy/reach", "scripted", n=6)
    assert tau["tau_mean"] > 0.7 and tau["n"] == 6

    class Reversed:
        def rewards(self, batch):
            return -model.rewards(batch)

    reversed_tau = kendall_tau_on_demos(Reversed(), "toy/reach", "scripted", n=6)
    assert reversed_tau["tau_mean"] < -0.7 and "spread" not in reversed_tau  # no embedding, no spread
    assert np.isfinite(tau["tau_min"]) and tau["spread"] > 0.01  # a trained embedding that moves along the demos


def test_embedding_spread_tells_a_collapsed_embedding_from_a_spread_one():
    rng = np.random.default_rng(0)
    point = np.ones((200, 32)) + 1e-4 * rng.normal(size=(200, 32))  # every frame at (nearly) one point
    spread = rng.normal(size=(200, 32))
    assert embedding_spread(point) < 1e-3 < 0.1 < embedding_spread(spread)
    assert embedding_spread(np.zeros((5, 4))) == 0.0
    assert abs(embedding_spread(10 * spread) - embedding_spread(spread)) < 1e-9  # scale-free
