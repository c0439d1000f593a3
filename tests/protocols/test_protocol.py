"""Protocol files: validation with errors that name the file and field; expansion into RunSpecs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from irlbench.protocols.protocol import available, load_protocol
from irlbench.protocols.spec import RunSpec
from irlbench.tasks.errors import ConfigError, UnknownNameError
from tests.toy_task import toy_protocol

TOY = toy_protocol("toy", ["env_reward", "graphirl"], seeds=2, total_steps=300, eval_every=150, tail="""
[method_config.graphirl]
embedding_size = 8
num_frames = 8
[profiles.smoke.fit.graphirl]
iterations = 30
""")


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "toy.toml"
    p.write_text(text)
    return p


def test_builtin_protocols_load_and_expand():
    assert "quickstart" in available()
    for name in available():
        proto = load_protocol(name)
        for profile in proto.profiles:
            runs = proto.expand(profile)
            assert runs and len({r.run_id for r in runs}) == len(runs)


def test_expand_grid(tmp_path):
    proto = load_protocol(write(tmp_path, TOY))
    runs = proto.expand("smoke")
    assert [(r.method, r.seed) for r in runs] == [("env_reward", 0), ("env_reward", 1),
                                                  ("graphirl", 0), ("graphirl", 1)]
    env_runs, g_runs = runs[:2], runs[2:]
    assert all(r.demos is None for r in env_runs)
    assert g_runs[0].demos.n == 6 and g_runs[0].demos.demonstrator == "scripted"
    assert g_runs[0].fit.key == g_runs[1].fit.key  # reward_seeds = "shared": RL seeds share one model
    assert dict(g_runs[0].method_config) == {"iterations": 30, "embedding_size": 8, "num_frames": 8}


def test_presets_resolve_into_the_config_and_label_the_run(tmp_path):
    """A preset's values land in the run's config (and so in its id); its name is a label, like the profile."""
    text = TOY.replace("[profiles.smoke.fit.graphirl]", "[profiles.smoke.presets]\ngraphirl = 'short'\n"
                       "[profiles.smoke.fit.graphirl]").replace("num_frames = 8\n", "")
    proto = load_protocol(write(tmp_path, text))
    g = proto.expand("smoke")[2]
    assert g.preset == "short" and proto.preset_of("graphirl", "smoke") == "short"
    assert dict(g.method_config)["num_frames"] == 30  # GraphIRL's `short` preset
    assert g.fit.preset == "short" and g.fit.key == g.fit.key
    plain = load_protocol(write(tmp_path, TOY.replace("num_frames = 8", "num_frames = 30"))).expand("smoke")[2]
    assert plain.preset == "paper" and plain.run_id == g.run_id  # same resolved config: the same run
    # The protocol's own method_config overrides the preset's value.
    over = load_protocol(write(tmp_path, text.replace("embedding_size = 8", "embedding_size = 8\nnum_frames = 12")))
    assert dict(over.expand("smoke")[2].method_config)["num_frames"] == 12


def test_builtin_vision_presets_give_the_cpu_settings():
    """fig14 at small names the CPU preset; its runs hold exactly the CPU settings and the profile's budgets."""
    proto = load_protocol("fig14")
    xirl = next(r for r in proto.expand("small") if r.method == "xirl")
    assert xirl.preset == "cpu" and proto.preset_of("xirl", "paper") == "paper"
    assert dict(xirl.method_config) == {"encoder": "small_cnn", "learning_rate": 1e-4, "weight_decay": 0.0,
                                        "image_size": 64, "iterations": 1000}
    tcn = next(r for r in proto.expand("small") if r.method == "tcn")  # each method has its own cpu preset
    assert (dict(tcn.method_config)["learning_rate"], dict(tcn.method_config)["weight_decay"]) == (1e-5, 1e-4)


def test_run_id_is_content_hash_and_json_round_trips(tmp_path):
    proto = load_protocol(write(tmp_path, TOY))
    a, b = proto.expand("smoke"), load_protocol(write(tmp_path, TOY)).expand("smoke")
    assert [r.run_id for r in a] == [r.run_id for r in b]
    back = RunSpec.from_json(a[2].to_json())
    assert back == a[2] and back.run_id == a[2].run_id
    longer = load_protocol(write(tmp_path, TOY.replace("total_steps = 300", "total_steps = 400"))).expand("smoke")
    assert longer[0].run_id != a[0].run_id


@pytest.mark.parametrize("edit, message", [
    (("seeds = 2", "seeds = 'two'"), "field 'profiles.smoke.seeds' must be int, got 'two'"),
    (("seeds = 2", "seeds = 0"), "field 'profiles.smoke.seeds' must be positive"),
    (("total_steps = 300", "total_stepz = 300"), "field 'profiles.smoke.rl.total_steps' is required"),
    (("batch_size = 32", "batch_size = 32\nbatchsize = 1"), "unknown field 'profiles.smoke.rl.batchsize'"),
    (('"graphirl"]', '"graphirll"]'), "field 'methods': unknown method 'graphirll'; known: env_reward, graphirl"),
    (('["toy/reach"]', '["toy/reech"]'), "field 'tasks': unknown task 'toy/reech'"),
    (("[profiles.smoke]", "[profiles.smok]"), "unknown profile 'profiles.smok'"),
    (("iterations = 30", "iterationz = 30"), "profiles.smoke.fit.graphirl sets iterationz, which is not a budget"),
    (("iterations = 30", "iterations = 30\nnum_frames = 4"),
     "profiles.smoke.fit.graphirl sets num_frames, which is not a budget of graphirl (budgets: iterations, "
     "log_every); a profile scales budgets only: choose a preset (paper, short) in [profiles.smoke.presets]"),
    (("num_frames = 8", "num_framez = 8"), "method_config.graphirl / profiles.smoke.fit.graphirl: graphirl config "
                                           "has no field 'num_framez'"),
    (("[profiles.smoke.fit.graphirl]", "[profiles.smoke.presets]\ngraphirl = 'huge'\n[profiles.smoke.fit.graphirl]"),
     "presets.graphirl (profile smoke): unknown preset of method 'graphirl' 'huge'; known: paper, short"),
    (("[profiles.smoke.fit.graphirl]", "[presets]\nxirl = 'cpu'\n[profiles.smoke.fit.graphirl]"),
     "names method 'xirl', which is not one of this protocol's methods"),
    (("name = \"toy\"", "name = toy"), "not valid TOML"),
    (("demos = 6", "demos = 'many'"), "field 'profiles.smoke.demos' must be a positive integer or 'full'"),
])
def test_malformed_files_name_file_and_field(tmp_path, edit, message):
    path = write(tmp_path, TOY.replace(*edit))
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        load_protocol(path).expand("smoke")
    assert str(path) in str(info.value)


def test_unknown_protocol_and_profile():
    with pytest.raises(UnknownNameError, match=r"unknown protocol 'quikstart'.*did you mean 'quickstart'"):
        load_protocol("quikstart")
    with pytest.raises(UnknownNameError, match=r"profile of protocol 'quickstart' 'huge'"):
        load_protocol("quickstart").expand("huge")


def test_demo_fractions_share_one_pool_and_take_nested_prefixes(tmp_path):
    text = TOY.replace('demonstrator = "scripted"', 'demonstrator = "scripted"\nfractions = [0.5, 1.0]')
    runs = [r for r in load_protocol(write(tmp_path, text)).expand("smoke") if r.method == "graphirl"]
    assert sorted({r.demos.n for r in runs}) == [3, 6] and {r.demos.pool for r in runs} == {6}
    
    assert len({q.recipe() for r in runs for q in r.demos.requests()}) == 1  # one generated set
    half, full = (r.demos.load(tmp_path / "cache" / "demos") for r in (runs[0], runs[-1]))
    assert half.hashes() == full.hashes()[:3]


def test_cross_embodiment_demos_come_from_the_other_embodiments(tmp_path):
    text = TOY.replace('tasks = ["toy/reach"]', 'tasks = ["toy/reach:point", "toy/reach:slow"]').replace(
        'demonstrator = "scripted"', 'demonstrator = "scripted"\nsource = "other-embodiments"')
    runs = [r for r in load_protocol(write(tmp_path, text)).expand("smoke") if r.method == "graphirl"]
    by_task = {r.task: r.demos.specs for r in runs}
    assert by_task == {"toy/reach:point:standard": ("toy/reach:slow:standard",),
                       "toy/reach:slow:standard": ("toy/reach:point:standard",)}


def test_per_task_rl_budgets_and_protocol_method_config(tmp_path):
    text = TOY.replace('tasks = ["toy/reach"]', 'tasks = ["toy/reach:point", "toy/reach:slow"]').replace(
        "[method_config.graphirl]", "[method_config.graphirl]\naugment = false") + """
[profiles.smoke.task_rl."toy/reach:slow"]
total_steps = 450
"""
    runs = load_protocol(write(tmp_path, text)).expand("smoke")
    steps = {(r.task, r.method): r.rl.total_steps for r in runs}
    assert steps[("toy/reach:point:standard", "env_reward")] == 300
    assert steps[("toy/reach:slow:standard", "graphirl")] == 450
    g = next(r for r in runs if r.method == "graphirl")
    assert dict(g.method_config)["augment"] is False and dict(g.method_config)["iterations"] == 30
    assert next(r for r in runs if r.task.endswith("slow:standard")).rl.batch_size == 32  # inherited


@pytest.mark.parametrize("edit, message", [
    (('demonstrator = "scripted"', 'demonstrator = "scripted"\nfractions = [0.5, 1.5]'),
     "demo fraction 1.5 is outside (0, 1]"),
    (('demonstrator = "scripted"', 'demonstrator = "scripted"\nfractions = [0]'), "demo fraction 0 is outside"),
    (('demonstrator = "scripted"', 'demonstrator = "scripted"\nsource = "elsewhere"'),
     "field 'demos.source' is 'elsewhere'; expected one of same, other-embodiments"),
])
def test_bad_demo_fields(tmp_path, edit, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_protocol(write(tmp_path, TOY.replace(*edit)))


def test_task_rl_for_unknown_task(tmp_path):
    text = TOY + '\n[profiles.smoke.task_rl."toy/other"]\ntotal_steps = 10\neval_every = 5\n'
    with pytest.raises(ConfigError, match=re.escape("task_rl.toy/other': not one of the protocol's tasks")):
        load_protocol(write(tmp_path, text))


def test_profile_image_size_overrides_the_demo_render_size(tmp_path):
    text = TOY.replace('demonstrator = "scripted"', 'demonstrator = "scripted"\nviews = ["top"]\nimage_size = 64')
    text = text.replace("demos = 6", "demos = 6\nimage_size = 16")
    g = next(r for r in load_protocol(write(tmp_path, text)).expand("smoke") if r.method == "graphirl")
    assert g.demos.image_size == 16 and g.demos.views == ("top",)


@pytest.mark.parametrize("name", available())
def test_builtin_protocol_smoke_demos_pass_every_methods_demo_checks(name, tmp_path):
    """Each fit's own pre-training checks pass on the demos its protocol gives it.

    fig13 version 1 asked TCN for 40-frame windows on scripted long-stick demos of 16 to 22 frames, so 6 of
    its 8 TCN fits failed at smoke; no test ran fig13, and the first fig13 smoke run found it.
    """
    from irlbench.methods.registry import get_learner
    
    checked = set()
    proto = load_protocol(name)
    for r in proto.expand("smoke"):
        if r.demos is None or r.fit.key in checked:
            continue
        checked.add(r.fit.key)
        learner = get_learner(r.method)
        demos = r.demos.load(tmp_path / "cache" / "demos")
        learner.check_demos(demos, learner.make_config(dict(r.method_config)))
    assert checked or set(proto.methods) == {"env_reward"}  # the env reward only: no demos to check


def test_rl_fields_added_later_keep_stored_run_ids(tmp_path):
    runs = load_protocol(write(tmp_path, TOY)).expand("smoke")
    old = runs[0].to_json()
    old["rl"].pop("adam_fused")  # a run stored before the field existed
    assert RunSpec.from_json(old).run_id == runs[0].run_id
    fused = load_protocol(write(tmp_path, TOY.replace("batch_size = 32", "batch_size = 32\nadam_fused = true\n"
                                                                         "backend = 'sb3'")))
    run = fused.expand("smoke")[0]
    assert run.rl.adam_fused is True and run.run_id != runs[0].run_id


def test_rl_flag_must_be_a_boolean(tmp_path):
    with pytest.raises(ConfigError, match=re.escape("adam_fused' must be bool, got 1")):
        load_protocol(write(tmp_path, TOY.replace("batch_size = 32", "batch_size = 32\nadam_fused = 1")))


def test_a_task_familys_code_version_changes_its_ids_and_no_others(monkeypatch):
    """A change to a family's env (``tasks.TASK_CODE``) must not reuse runs, fits or demo pools made before it."""
    import irlbench.tasks as tasks
    from irlbench.tasks.demos import DemoRequest

    runs = {r.task: r for r in load_protocol("fig14").expand("smoke") if r.method == "graphirl" and r.seed == 0}
    reach, push = runs["xarm/reach:xarm:standard"], runs["xarm/push:xarm:standard"]
    before = {name: (r.run_id, r.work_id, r.fit.key) for name, r in (("reach", reach), ("push", push))}
    recipe = DemoRequest(spec="xarm/reach", n=2).recipe()
    assert tasks.task_code("xarm/reach") == 1 and tasks.task_code("xmagical/sweep-to-top:longstick") == 2
    monkeypatch.setitem(tasks.TASK_CODE, "xarm/reach", 2)
    assert tasks.task_code("xarm/reach:xarm:standard") == 2
    assert all(a != b for a, b in zip(before["reach"], (reach.run_id, reach.work_id, reach.fit.key), strict=True))
    assert before["push"] == (push.run_id, push.work_id, push.fit.key)
    assert DemoRequest(spec="xarm/reach", n=2).recipe() != recipe
    monkeypatch.setitem(tasks.TASK_CODE, "xarm/reach", 1)  # version 1 hashes as an unlisted family
    assert before["reach"] == (reach.run_id, reach.work_id, reach.fit.key)
    assert DemoRequest(spec="xarm/reach", n=2).recipe() == recipe


def test_a_demonstrators_code_version_changes_its_demos_fits_and_runs_but_not_the_env_rewards(monkeypatch):
    """A change to how one demonstrator records (``tasks.DEMONSTRATOR_CODE``) refits what learns from its demos and
    keeps every id that does not read them: the robot demonstrator's demos, env-reward runs, other families."""
    import irlbench.tasks as tasks
    from irlbench.tasks.demos import DemoRequest

    assert tasks.demonstrator_code("xarm/push", "hand") == 2 and tasks.demonstrator_code("xarm/push", "") == 2
    assert tasks.demonstrator_code("xarm/push", "xarm") == 1 and tasks.demonstrator_code("xarm/reach", "hand") == 1

    def ids():
        grid = load_protocol("fig15").expand("smoke") + load_protocol("fig14").expand("smoke")
        return {(r.task, r.method, r.seed, r.demos.n if r.demos else 0): (r.run_id, r.fit.key) for r in grid}

    def recipes():
        return {(d, who): DemoRequest(spec=d, n=2, demonstrator=who).recipe()
                for d in ("xarm/reach", "xarm/push") for who in ("", "hand", "xarm")}

    before, made = ids(), recipes()
    monkeypatch.setitem(tasks.DEMONSTRATOR_CODE, ("xarm/reach", "hand"), 2)
    after, remade = ids(), recipes()
    changed = {k for k in before if before[k] != after[k]}
    assert changed and all(k[0].startswith("xarm/reach") and k[1] != "env_reward" for k in changed)
    assert {k for k in made if made[k] != remade[k]} == {("xarm/reach", ""), ("xarm/reach", "hand")}
    monkeypatch.delitem(tasks.DEMONSTRATOR_CODE, ("xarm/reach", "hand"))
    assert ids() == before and recipes() == made
