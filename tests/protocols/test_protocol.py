"""Protocol files: validation with errors that name the file and field; expansion into RunSpecs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from protocols.protocol import available, load_protocol
from protocols.spec import RunSpec
from tasks.errors import ConfigError, UnknownNameError

TOY = """
name = "toy"
version = 1
tasks = ["toy/reach"]
methods = ["env_reward", "graphirl"]
[demos]
demonstrator = "scripted"
[profiles.smoke]
seeds = 2
demos = 6
[profiles.smoke.rl]
total_steps = 300
eval_every = 150
eval_episodes = 2
learning_starts = 100
batch_size = 32
net_arch = [16, 16]
[profiles.smoke.fit.graphirl]
iterations = 30
embedding_size = 8
num_frames = 8
"""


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
    assert g_runs[0].fit_key == g_runs[1].fit_key  # reward_seeds = "shared": RL seeds share one model
    assert dict(g_runs[0].method_config) == {"iterations": 30, "embedding_size": 8, "num_frames": 8}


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
    (("iterations = 30", "iterationz = 30"), "profiles.smoke.fit.graphirl: graphirl config has no field 'iterationz'"),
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
