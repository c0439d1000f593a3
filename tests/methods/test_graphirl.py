"""GraphIRL on synthetic box demos: it learns progress, scores batches consistently, saves and loads."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import kendalltau

from irlbench.methods import ObsBatch, get_learner, load_model
from irlbench.methods.graphirl import (
    GraphIRLConfig,
    GraphIRLLearner,
    GraphIRLModel,
    NumpyEncoder,
    SpatialInteractionEncoder,
    augment_boxes,
    box_features,
    box_features_np,
)
from irlbench.methods.nets.goal_reward import EmbeddingRewardModel
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError


def tiny_fit(demos: DemoSet, base: dict, seed: int, **overrides) -> GraphIRLModel:
    """A 15-step fit: enough to tell seeds apart, not to learn."""
    learner = GraphIRLLearner()
    return learner.fit(demos, learner.make_config({**base, "iterations": 15, **overrides}), seed=seed)


def all_boxes(demos: DemoSet) -> ObsBatch:
    return ObsBatch(boxes=np.concatenate([t.boxes for t in demos]))


# --- config and registry --------------------------------------------------------------------------


def test_defaults_are_the_papers_table_3() -> None:
    c = GraphIRLConfig()
    assert (c.num_frames, c.batch_size, c.learning_rate, c.weight_decay, c.iterations, c.embedding_size,
            c.temperature) == (90, 2, 1e-5, 1e-5, 12000, 128, 0.1)
    assert (c.loss, c.similarity, c.normalize_embeddings, c.centroid_distances, c.augment, c.goal_augment) == (
        "regression_mse", "l2", False, True, True, False)


def test_registered_and_consumes_boxes() -> None:
    learner = get_learner("graphirl")
    assert isinstance(learner, GraphIRLLearner) and learner.consumes == frozenset({"boxes"})


def test_unknown_config_field_lists_the_fields() -> None:
    with pytest.raises(ConfigError, match=re.escape("graphirl config has no field 'lr'; fields: augment, batch_size,")):
        GraphIRLLearner.make_config({"lr": 1e-3})


@pytest.mark.parametrize("field, value, message", [
    ("batch_size", 1, "batch_size must be >= 2, got 1"),
    ("loss", "mse", "unknown graphirl loss 'mse'; known: regression_mse,"),
    ("frame_sampler", "all", "unknown graphirl frame_sampler 'all'; known: uniform, variable_strided, window"),
    ("temperature", 0.0, "temperature must be > 0"),
])
def test_bad_config_values_are_config_errors(field: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        GraphIRLLearner.make_config({field: value})


# --- inputs ---------------------------------------------------------------------------------------


def test_box_features_append_centroid_distances() -> None:
    boxes = torch.tensor([[0.0, 0.0, 0.2, 0.2], [0.3, 0.4, 0.5, 0.6]])  # centroids (0.1, 0.1), (0.4, 0.5)
    f = box_features(boxes)
    assert f.shape == (2, 6)
    assert torch.equal(f[:, :4], boxes)
    assert torch.allclose(f[:, 4:], torch.tensor([[0.0, 0.5], [0.5, 0.0]]))
    assert torch.equal(box_features(boxes, centroid_distances=False), boxes)
    with pytest.raises(ShapeError, match=re.escape("(..., N, 4), got (2, 3)")):
        box_features(boxes[:, :3])


def test_augmentation_is_one_flip_or_shift_per_video_and_keeps_box_order(reach_trajectory) -> None:
    rng = np.random.default_rng(0)
    boxes = reach_trajectory(3).boxes  # (T, 2, 4), asymmetric in y
    flips = shifts = 0
    n = 2000
    for _ in range(n):
        out = augment_boxes(boxes, rng)
        assert out.shape == boxes.shape and out.dtype == np.float32
        assert (out[..., 0] <= out[..., 2]).all() and (out[..., 1] <= out[..., 3]).all()
        c = out[0, 0, 0] - boxes[0, 0, 0]  # the shift, read off x1 (x is never flipped)
        assert np.allclose(out[..., [0, 2]] - boxes[..., [0, 2]], c, atol=1e-6)  # same offset on every frame
        y = out[..., [1, 3]] - c
        flipped = np.allclose(y, 1.0 - boxes[..., [3, 1]], atol=1e-6)
        assert flipped or np.allclose(y, boxes[..., [1, 3]], atol=1e-6)
        assert -0.4 <= c < 0.2
        flips += flipped
        shifts += abs(c) > 1e-7
    assert flips / n == pytest.approx(0.3, abs=0.04) and shifts / n == pytest.approx(0.7, abs=0.04)


def test_encoder_sums_relations_on_the_sender_side() -> None:
    torch.manual_seed(0)
    net = SpatialInteractionEncoder(num_objects=3, feature_dim=5, embedding_size=8)
    x = torch.randn(4, 3, 5)
    with torch.no_grad():
        nodes = []
        for i in range(3):
            e = net.self_blocks[i](x[:, i])
            for j in range(3):
                if j != i:
                    e = e + net.relation(torch.cat([x[:, i], x[:, j]], dim=-1))
            nodes.append(net.affector(e))
        want = torch.stack(nodes, dim=1).mean(dim=1)
        assert torch.allclose(net(x), want, atol=1e-6)
        # The object order matters: each object has its own self block.
        assert not torch.allclose(net(x), net(x[:, [1, 0, 2]]), atol=1e-4)


def test_wrong_box_shape_is_a_shape_error_naming_expected_and_got(fitted_graphirl: GraphIRLModel) -> None:
    expected_and_got = re.escape("expects boxes of shape (B, 2, 4)") + ".*" + re.escape("got (5, 3, 4)")
    with pytest.raises(ShapeError, match=expected_and_got):
        fitted_graphirl.rewards(ObsBatch(boxes=np.zeros((5, 3, 4), np.float32)))
    with pytest.raises(ShapeError, match=re.escape("got (5, 2, 5)")):
        fitted_graphirl.rewards(ObsBatch(boxes=np.zeros((5, 2, 5), np.float32)))
    with pytest.raises(ShapeError, match="needs 'boxes'"):
        fitted_graphirl.rewards(ObsBatch(states=np.zeros((5, 4), np.float32)))


def test_demos_with_different_object_counts_are_refused(train_demos: DemoSet, graphirl_overrides: dict) -> None:
    t = train_demos[0]
    odd = dataclasses.replace(t, boxes=np.concatenate([t.boxes, t.boxes[:, :1]], axis=1))
    with pytest.raises(ShapeError, match=re.escape("these demos have [2, 3] objects")):
        GraphIRLLearner().fit(DemoSet([t, odd]), GraphIRLLearner.make_config(graphirl_overrides))


# --- what it learns -------------------------------------------------------------------------------


def test_reward_increases_with_time_on_heldout_demos(fitted_graphirl: GraphIRLModel, heldout_demos: DemoSet) -> None:
    for traj in heldout_demos:
        r = fitted_graphirl.rewards(ObsBatch.from_trajectory(traj))
        tau = kendalltau(np.arange(len(r)), r).statistic
        assert tau >= 0.8, f"held-out demo seed {traj.seed}: Kendall tau {tau:.3f}"


def test_rewards_near_minus_one_at_starts_and_zero_at_ends(fitted_graphirl: GraphIRLModel,
                                                           train_demos: DemoSet) -> None:
    starts = np.array([fitted_graphirl.rewards(ObsBatch.from_trajectory(t))[0] for t in train_demos])
    ends = np.array([fitted_graphirl.rewards(ObsBatch.from_trajectory(t))[-1] for t in train_demos])
    # scale = 1 / mean start distance, so the mean start reward is -1 by construction (§1.4).
    assert starts.mean() == pytest.approx(-1.0, abs=1e-5)
    assert (starts > -1.5).all() and (starts < -0.5).all()
    assert ends.mean() > -0.1 and (ends > -0.25).all() and (ends <= 0).all()


def test_shapes_and_dtypes(fitted_graphirl: GraphIRLModel, heldout_demos: DemoSet) -> None:
    batch = all_boxes(heldout_demos)
    r, e = fitted_graphirl.rewards(batch), fitted_graphirl.embed(batch)
    assert r.shape == (len(batch),) and r.dtype == np.float32
    assert e.shape == (len(batch), 32) and e.dtype == np.float32
    empty = ObsBatch(boxes=np.zeros((0, 2, 4), np.float32))
    assert fitted_graphirl.rewards(empty).shape == (0,) and fitted_graphirl.embed(empty).shape == (0, 32)


def test_scores_do_not_depend_on_batching(fitted_graphirl: GraphIRLModel, heldout_demos: DemoSet) -> None:
    batch = all_boxes(heldout_demos)
    together = fitted_graphirl.rewards(batch)
    one_by_one = np.concatenate([fitted_graphirl.rewards(ObsBatch(boxes=batch.boxes[i:i + 1]))
                                 for i in range(len(batch))])
    np.testing.assert_allclose(one_by_one, together, atol=1e-5)
    model = fitted_graphirl
    try:
        model.chunk_size = 37  # chunked inference inside one call
        np.testing.assert_allclose(model.rewards(batch), together, atol=1e-5)
        np.testing.assert_allclose(model.embed(batch), fitted_graphirl.embed(ObsBatch(boxes=batch.boxes)), atol=1e-5)
    finally:
        del model.chunk_size


def test_fit_logs_the_loss_every_log_every_steps(train_demos: DemoSet, graphirl_overrides: dict) -> None:
    logged: list[tuple[int, dict]] = []
    learner = GraphIRLLearner()
    learner.fit(train_demos, learner.make_config({**graphirl_overrides, "iterations": 10, "log_every": 3}), seed=0,
                log=lambda step, values: logged.append((step, dict(values))))
    assert [s for s, _ in logged] == [3, 6, 9]
    assert all(set(v) == {"fit/loss"} and np.isfinite(v["fit/loss"]) for _, v in logged)


def test_same_seed_same_model_different_seed_different(train_demos: DemoSet, graphirl_overrides: dict) -> None:
    a, b, c = (tiny_fit(train_demos, graphirl_overrides, seed) for seed in (0, 0, 1))
    ta, tb, tc = a.tensors(), b.tensors(), c.tensors()
    assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)
    assert not torch.equal(ta["goal"], tc["goal"])
    assert any(not torch.equal(ta[k], tc[k]) for k in ta if k.startswith("net."))


def test_goal_augment_changes_the_goal(train_demos: DemoSet, graphirl_overrides: dict) -> None:
    plain = tiny_fit(train_demos, graphirl_overrides, 0, iterations=0)
    augmented = tiny_fit(train_demos, graphirl_overrides, 0, iterations=0, goal_augment=True)
    assert torch.equal(plain.tensors()["net.affector.l1.weight"], augmented.tensors()["net.affector.l1.weight"])
    assert not torch.allclose(plain.goal, augmented.goal)


# --- persistence ----------------------------------------------------------------------------------


def test_save_load_round_trip_gives_identical_rewards(fitted_graphirl: GraphIRLModel, heldout_demos: DemoSet,
                                                      tmp_path: Path) -> None:
    fitted_graphirl.save(tmp_path / "m")
    for loaded in (load_model(tmp_path / "m", method="graphirl"), load_model(tmp_path / "m")):
        assert isinstance(loaded, GraphIRLModel)
        assert loaded.config == fitted_graphirl.config and loaded.meta == fitted_graphirl.meta
        assert loaded.meta["num_objects"] == 2 and loaded.meta["feature_dim"] == 6
        assert loaded.scale == fitted_graphirl.scale
        batch = all_boxes(heldout_demos)
        np.testing.assert_array_equal(loaded.rewards(batch), fitted_graphirl.rewards(batch))


def test_loading_as_another_method_names_both(fitted_graphirl: GraphIRLModel, tmp_path: Path) -> None:
    fitted_graphirl.save(tmp_path / "m")
    with pytest.raises(CorruptFileError, match="holds a 'graphirl' model, not 'env_reward'"):
        load_model(tmp_path / "m", method="env_reward")


def test_truncated_weights_are_a_corrupt_file_error(fitted_graphirl: GraphIRLModel, tmp_path: Path) -> None:
    weights = fitted_graphirl.save(tmp_path / "m") / "weights.pt"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CorruptFileError, match=re.escape(f"{weights} cannot be loaded")):
        load_model(tmp_path / "m", method="graphirl")


def test_missing_meta_is_a_corrupt_file_error() -> None:
    with pytest.raises(CorruptFileError, match="needs meta num_objects and feature_dim"):
        GraphIRLModel(GraphIRLConfig(), meta={})


def test_embedding_is_the_eval_mode_net_and_keeps_the_nets_mode(fitted_graphirl: GraphIRLModel) -> None:
    """A model is in eval mode unless a fit trains it (RL scores one observation per step, so embed must not
    toggle modes each call); embedding a net left in train mode gives the eval-mode result and restores it."""
    import copy

    model = copy.deepcopy(fitted_graphirl)
    boxes = np.array([[[0.1, 0.1, 0.3, 0.3], [0.5, 0.5, 0.7, 0.8]]], np.float32)[:, :model.num_objects]
    assert not model.net.training
    in_eval = model.embed(ObsBatch(boxes=boxes))
    model.net.train()
    np.testing.assert_array_equal(model.embed(ObsBatch(boxes=boxes)), in_eval)
    assert model.net.training
    fresh = type(model)(model.config, model.meta)
    assert not fresh.net.training


# --- the numpy path of an RL step -----------------------------------------------------------------


def torch_rewards(model: GraphIRLModel, batch: ObsBatch) -> np.ndarray:
    return EmbeddingRewardModel.rewards(model, batch)


@pytest.mark.parametrize("num_objects,normalize", [(2, False), (3, False), (4, True)])
def test_numpy_path_matches_the_torch_net(num_objects: int, normalize: bool) -> None:
    """An RL step's few observations go through NumpyEncoder; it agrees with the torch forward."""
    config = dataclasses.replace(GraphIRLConfig(embedding_size=32), normalize_embeddings=normalize)
    model = GraphIRLModel(config, meta={"num_objects": num_objects, "feature_dim": 4 + num_objects})
    model.goal, model.scale = torch.randn(32) * 0.1, 0.7
    rng = np.random.default_rng(num_objects)
    corners = rng.uniform(0, 1, (200, num_objects, 2, 2)).astype(np.float32)
    boxes = np.concatenate([corners.min(2), corners.max(2)], axis=-1)  # (B, N, 4): x1, y1 <= x2, y2
    for size in (1, 2, 7, GraphIRLModel.NUMPY_MAX_BATCH):
        batch = ObsBatch(boxes=boxes[:size])
        fast, reference = model.rewards(batch), torch_rewards(model, batch)
        assert fast.dtype == np.float32 and fast.shape == (size,)
        np.testing.assert_allclose(fast, reference, rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        net_out = model.net(box_features(torch.from_numpy(boxes))).numpy()
    np.testing.assert_allclose(NumpyEncoder(model.net)(box_features_np(boxes)), net_out, rtol=1e-5, atol=1e-6)


def test_numpy_path_follows_the_weights_after_a_step_or_a_load(fitted_graphirl: GraphIRLModel, heldout_demos: DemoSet,
                                                               tmp_path: Path) -> None:
    fitted_graphirl.save(tmp_path / "m")
    model = load_model(tmp_path / "m", method="graphirl")
    batch = ObsBatch(boxes=all_boxes(heldout_demos).boxes[:5])
    before = model.rewards(batch)
    with torch.no_grad():  # an in-place change, as an optimizer step makes
        model.net.affector.l2.bias.add_(0.5)
    after = model.rewards(batch)
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, torch_rewards(model, batch), rtol=1e-5, atol=1e-6)
    model.load_tensors(fitted_graphirl.tensors())  # a load copies into the same tensors
    np.testing.assert_allclose(model.rewards(batch), before, rtol=1e-6)
    model.net.train()  # a net left training (a fit in progress) is scored by the torch path
    np.testing.assert_array_equal(model.rewards(batch), torch_rewards(model, batch))
    model.net.eval()
    with pytest.raises(ShapeError, match=r"expects boxes of shape \(B, 2, 4\)"):
        model.rewards(ObsBatch(boxes=np.zeros((1, 3, 4), np.float32)))
