"""Detector boxes: the hand's whole-geometry box, the noise model and its calibration, and how demos request it."""

from __future__ import annotations

import numpy as np
import pytest

from irlbench.tasks import get_task
from irlbench.tasks.demos import DemoSelection, DemoSet, Trajectory
from irlbench.tasks.detector import DetectorNoise, box_kinds, detect, detected, episode_rng
from irlbench.tasks.errors import ConfigError, UnknownNameError

HAND_TASKS = ["xarm/reach", "xarm/push", "xarm/peg-in-box", "mujoco/state-pusher"]


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lo, hi = np.maximum(a[..., :2], b[..., :2]), np.minimum(a[..., 2:], b[..., 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    area = lambda z: np.prod(z[..., 2:] - z[..., :2], axis=-1)  # noqa: E731
    return inter / (area(a) + area(b) - inter)


@pytest.fixture(scope="module")
def hand_demos() -> dict[str, Trajectory]:
    out = {}
    for name in HAND_TASKS:
        task = get_task(name)
        out[name] = task.record_demo(task.resolve(name), "hand", 5)
    return out


@pytest.mark.parametrize("name", HAND_TASKS)
def test_hand_demos_record_the_whole_hand_where_the_effector_box_was(name, hand_demos):
    traj, objects = hand_demos[name], get_task(name).objects
    assert traj.detector_boxes is not None and traj.detector_boxes.shape == traj.boxes.shape
    for n, kind in enumerate(box_kinds(objects)):
        clean, oracle = traj.detector_boxes[:, n], traj.boxes[:, n]
        if kind == "object":
            np.testing.assert_array_equal(clean, oracle)
            continue
        # The whole hand is several times the 2.5 cm effector cube's box, and holds its centre inside.
        area = lambda z: (z[:, 2] - z[:, 0]) * (z[:, 3] - z[:, 1])  # noqa: E731
        assert np.all(area(clean) > 3 * area(oracle))
        centre = (oracle[:, :2] + oracle[:, 2:]) / 2
        assert np.all((clean[:, :2] <= centre) & (centre <= clean[:, 2:]))


def test_robot_demos_have_no_detector_boxes_and_keep_their_bytes():
    task = get_task("xarm/reach")
    traj = task.record_demo(task.resolve("xarm/reach"), "xarm", 2)
    assert traj.detector_boxes is None
    assert "detector_boxes" not in traj.arrays()  # a robot demo's content hash is as before the field existed
    with pytest.raises(ConfigError, match="robot demonstrator's boxes come from the simulator"):
        detected(traj, DetectorNoise())


def test_detector_boxes_round_trip_through_the_demo_format(tmp_path, hand_demos):
    traj = hand_demos["xarm/push"]
    traj.save(tmp_path / "ep.npz")
    back = Trajectory.load(tmp_path / "ep.npz")
    np.testing.assert_array_equal(back.detector_boxes, traj.detector_boxes)
    assert back.content_hash() == traj.content_hash()


@pytest.mark.parametrize("task", ["push", "peg"])
def test_the_egocentric_camera_of_push_and_peg_in_box_hand_scenes_follows_the_hand(task):
    from irlbench.tasks.mujoco.hand import HandScene
    from irlbench.tasks.xarm.scene import SceneOptions, build_scene_xml

    scene = HandScene(build_scene_xml(SceneOptions(agent="hand", task=task)))
    cam = scene.model.camera("first_person").id
    positions = []
    for x in (1.45, 1.60):
        scene.set_body("hand", np.array([x, 0.30, 0.70]))
        scene.forward()
        positions.append(scene.data.cam_xpos[cam].copy())
    # the camera moved with the hand (it stayed where the scene's first pose put it before DEMO_CODE_VERSION 3)
    np.testing.assert_allclose(positions[1] - positions[0], [0.15, 0.0, 0.0], atol=1e-9)


def test_noise_defaults_are_calibrated_as_documented():
    rng = np.random.default_rng(0)
    T = 20000
    clean = np.tile(np.array([0.40, 0.40, 0.60, 0.52]), (T, 2, 1))
    out, counts = detect(clean, ("hand", "object"), DetectorNoise(), rng)
    noise = DetectorNoise()
    for n, kind in enumerate(("hand", "object")):
        miss, spurious = noise.rates(kind)
        # 1 - AP50 of the cited detector (hands 0.096, objects 0.337), split 2 : 1 between misses and spurious boxes
        assert miss + spurious == pytest.approx({"hand": 0.096, "object": 0.337}[kind], abs=1e-3)
        assert miss == pytest.approx(2 * spurious, rel=0.02)
        # A box that does not move: a miss holds the previous detection, which is as often wrong as any frame,
        # so the wrong fraction q solves q = spurious + miss * q (jitter alone almost never drops IoU below 0.5).
        wrong = (_iou(out[:, n], clean[:, n]) < 0.5).mean()
        assert wrong == pytest.approx(spurious / (1 - miss), abs=0.01)
    ok = _iou(out[:, 0], clean[:, 0])
    ok = ok[ok >= 0.5]
    assert (ok >= 0.75).mean() == pytest.approx(0.70, abs=0.05)  # RetinaNet's AP75 / AP50 on COCO
    assert counts["frames"] == 2 * T
    assert counts["missed"] / T == pytest.approx(noise.hand_miss + noise.object_miss, abs=0.02)


def test_a_missed_box_holds_the_last_detection():
    T = 200
    clean = np.tile(np.array([0.1, 0.1, 0.2, 0.2]), (T, 1, 1)) + np.linspace(0, 0.5, T)[:, None, None]
    noise = DetectorNoise(centre_jitter=0, scale_jitter=0, hand_miss=0.5, hand_spurious=0)
    out, counts = detect(clean, ("hand",), noise, np.random.default_rng(1))
    assert 60 < counts["missed"] < 140
    exact = np.all(np.isclose(out[:, 0], clean[:, 0], atol=1e-6), axis=1)
    # every frame is a true detection of itself or of an earlier frame (the first ones: of a later one)
    first = int(np.argmax(exact))
    for t in range(first, T):
        if not exact[t]:
            np.testing.assert_array_equal(out[t], out[t - 1])
    assert np.all(out[:first] == out[first])


def test_noise_is_seeded_per_episode_and_the_seed_field_changes_it(hand_demos):
    traj = hand_demos["xarm/reach"]
    a, b = detected(traj, DetectorNoise()), detected(traj, DetectorNoise())
    np.testing.assert_array_equal(a.boxes, b.boxes)
    c = detected(traj, DetectorNoise(seed=1))
    assert not np.array_equal(a.boxes, c.boxes)
    assert a.meta["boxes"] == "detector" and a.meta["detector_counts"]["frames"] == traj.boxes.size // 4
    assert not np.array_equal(episode_rng(1, DetectorNoise()).random(3), episode_rng(2, DetectorNoise()).random(3))


def test_zero_noise_gives_the_clean_detector_boxes(hand_demos):
    traj = hand_demos["mujoco/state-pusher"]
    quiet = DetectorNoise(centre_jitter=0, scale_jitter=0, hand_miss=0, hand_spurious=0, object_miss=0,
                          object_spurious=0)
    np.testing.assert_allclose(detected(traj, quiet).boxes, traj.detector_boxes, atol=1e-6)


@pytest.mark.parametrize("field,value", [("hand_miss", 1.5), ("centre_jitter", -0.1), ("object_spurious", float("nan")),
                                         ("scale_jitter", "big"), ("seed", -1), ("hand_miss", True)])
def test_out_of_range_noise_names_the_field_and_range(field, value):
    with pytest.raises(ConfigError, match=field):
        DetectorNoise(**{field: value})


def test_rates_that_leave_too_few_detections_are_refused():
    with pytest.raises(ConfigError, match="hand_miss \\+ hand_spurious"):
        DetectorNoise(hand_miss=0.6, hand_spurious=0.4)
    with pytest.raises(ConfigError, match="unknown detector noise field.*'jitter'"):
        DetectorNoise.of({"jitter": 0.1})


def test_selection_ids_keep_oracle_as_before_and_hash_detector_settings():
    base = dict(specs=("xarm/reach:xarm:standard",), demonstrator="hand", n=4)
    oracle = DemoSelection(**base)
    assert "boxes" not in oracle.content() and "detector" not in oracle.content()
    det = DemoSelection(**base, boxes="detector")
    other = DemoSelection(**base, boxes="detector", detector=(("hand_miss", 0.2),))
    assert len({str(oracle.content()), str(det.content()), str(other.content())}) == 3
    # defaults given explicitly are the defaults
    assert DemoSelection(**base, boxes="detector", detector=(("hand_miss", 0.064),)).content() == det.content()
    back = DemoSelection.from_json(__import__("dataclasses").asdict(other))
    assert back == other
    with pytest.raises(UnknownNameError, match="oracle, detector|detector, oracle"):
        DemoSelection(**base, boxes="yolo")
    with pytest.raises(ConfigError, match="are for boxes = 'detector'"):
        DemoSelection(**base, detector=(("hand_miss", 0.2),))


def test_selection_loads_detector_boxes_for_hand_demos_only(tmp_path):
    sel = DemoSelection(specs=("xarm/reach:xarm:standard",), demonstrator="hand", n=2, boxes="detector")
    demos = sel.load(tmp_path)
    oracle = DemoSelection(specs=sel.specs, demonstrator="hand", n=2).load(tmp_path)
    assert isinstance(demos, DemoSet) and len(demos) == 2
    for d, o in zip(demos, oracle):
        assert not np.array_equal(d.boxes, o.boxes)
        np.testing.assert_array_equal(d.frames, o.frames)
    assert demos.key != oracle.key  # a fit on detector boxes is another fit
    robot = DemoSelection(specs=("xarm/reach:xarm:standard",), demonstrator="xarm", n=1, boxes="detector")
    with pytest.raises(ConfigError, match="robot demonstrator"):
        robot.load(tmp_path)


def test_task_check_boxes():
    assert get_task("xarm/reach").check_boxes("detector", "hand") == "detector"
    with pytest.raises(ConfigError, match="'xarm' is a robot demonstrator"):
        get_task("xarm/reach").check_boxes("detector", "xarm")
    with pytest.raises(ConfigError, match="none of its demonstrators"):
        get_task("xmagical/sweep-to-top").check_boxes("detector", "scripted")
    with pytest.raises(UnknownNameError):
        get_task("xarm/reach").check_boxes("gt", "hand")


def test_with_boxes_gives_each_source_and_refuses_an_unknown_one(hand_demos):
    from irlbench.tasks.detector import with_boxes

    demos = DemoSet([hand_demos["xarm/reach"], hand_demos["xarm/push"]])
    assert with_boxes(demos, "oracle") is demos
    out = with_boxes(demos, "detector", (("seed", 1),))
    for t, d in zip(demos, out, strict=True):
        np.testing.assert_array_equal(d.boxes, detected(t, DetectorNoise(seed=1)).boxes)
    with pytest.raises(ConfigError, match="unknown box source 'gt'; known: oracle, detector"):
        with_boxes(demos, "gt")
