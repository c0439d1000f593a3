"""Config values are checked for type and range when the config is made (issue 18).

One check serves every route: ``RewardLearner.make_config`` (which ``--set``, a protocol's
``[method_config.<m>]`` and ``[profiles.<p>.fit.<m>]`` tables, and saved model.json files go through)
checks each value against its field's declared type, and each config's ``__post_init__`` checks ranges.
A bad value is a ``ConfigError`` naming the method and the field, never a TypeError, and it comes before
any demo is rendered.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, get_args, get_origin

import pytest

from irlbench.cli import main
from irlbench.methods.base import config_field_types
from irlbench.methods.registry import BUILTINS, get_learner
from irlbench.methods.template import TemplateConfig, TemplateLearner
from irlbench.protocols.protocol import load_protocol
from irlbench.tasks.errors import ConfigError
from tests.toy_task import toy_protocol

LEARNERS = {**{m: type(get_learner(m)) for m in BUILTINS}, "template": TemplateLearner}


def wrong_values(hint: Any) -> list[Any]:
    """Values of the wrong type for a field declared ``hint``."""
    if hint is bool:
        return [1, "yes"]
    if hint is int:
        return ["abc", 2.5, 2.0, True, None]
    if hint is float:
        return ["abc", True, [1.0], math.nan, math.inf]
    if hint is str:
        return [3, True, ["a"]]
    if get_origin(hint) is tuple:
        args = get_args(hint)
        if args[1:] == (Ellipsis,):
            return ["random_resized_crop", [1], [None]]  # a bare string, wrong items
        return [["a", "b"], [0.5], 0.5, [0.5, 1.0, 1.0]]  # wrong items, too short, not a list, too long
    raise AssertionError(f"no wrong values for {hint!r}: add them here")


TYPE_CASES = [(m, f, v) for m, cls in LEARNERS.items()
              for f, hint in config_field_types(cls.config_cls).items() for v in wrong_values(hint)]


@pytest.mark.parametrize(("method", "field", "value"), TYPE_CASES,
                         ids=[f"{m}-{f}-{v!r}" for m, f, v in TYPE_CASES])
def test_a_value_of_the_wrong_type_is_a_config_error_naming_the_field(method, field, value):
    learner = LEARNERS[method]
    with pytest.raises(ConfigError, match=re.escape(f"{method} config field {field!r} must be ")) as err:
        learner.make_config({field: value})
    assert repr(value) in str(err.value)
    # The same check when the config is built directly (the configs check types in __post_init__).
    with pytest.raises(ConfigError, match=re.escape(f"field {field!r}")):
        learner.config_cls(**{field: value})


def test_every_builtin_method_is_covered():
    assert {m for m, _, _ in TYPE_CASES} == set(BUILTINS) - {"env_reward"} | {"template"}
    assert dataclasses.fields(LEARNERS["env_reward"].config_cls) == ()  # nothing to check


def test_right_types_are_normalised():
    """JSON and TOML give lists for tuple fields and ints for float fields: both are fine."""
    xirl = get_learner("xirl").make_config({"crop_scale": [0.6, 1], "augmentations": ["grayscale"],
                                            "learning_rate": 1, "iterations": 7})
    assert xirl.crop_scale == (0.6, 1.0) and isinstance(xirl.crop_scale[1], float)
    assert xirl.augmentations == ("grayscale",) and type(xirl.learning_rate) is float and xirl.iterations == 7
    assert TemplateConfig(learning_rate=1).learning_rate == 1.0
    # A saved model's config (asdict: tuples become lists) reads back equal.
    assert get_learner("xirl").make_config(dataclasses.asdict(xirl)) == xirl


NUMERIC = [(m, f) for m, cls in LEARNERS.items() for f, hint in config_field_types(cls.config_cls).items()
           if hint in (int, float)]


@pytest.mark.parametrize(("method", "field"), NUMERIC, ids=[f"{m}-{f}" for m, f in NUMERIC])
def test_every_numeric_field_has_a_range_check(method, field):
    """No built-in numeric field accepts −1 (counts, sizes, rates, radii, weights, views)."""
    with pytest.raises(ConfigError, match=re.escape(field)):
        LEARNERS[method].make_config({field: -1})


@pytest.mark.parametrize(("method", "values"), [
    ("graphirl", {"batch_size": 1}), ("graphirl", {"temperature": 0.0}), ("graphirl", {"loss": "l1"}),
    ("xirl", {"crop_scale": [0.5, 2.0]}), ("xirl", {"crop_scale": [0.9, 0.5]}), ("xirl", {"image_size": 4}),
    ("xirl", {"augmentations": ["sharpen"]}), ("tcn", {"neg_radius": 30, "num_frames": 40}),
    ("lifs", {"batch_size": 1}), ("template", {"learning_rate": 0.0}),
])
def test_out_of_range_values_are_config_errors(method, values):
    with pytest.raises(ConfigError, match=method):
        LEARNERS[method].make_config(values)


def test_a_plugin_config_that_raises_a_type_error_is_reported_as_a_config_error():
    @dataclasses.dataclass(frozen=True)
    class Loose:
        steps: Any = 5

        def __post_init__(self) -> None:
            if self.steps < 0:  # "abc" < 0 is a TypeError: make_config reports it as a ConfigError
                raise ConfigError(f"steps must be >= 0, got {self.steps}")

    class LooseLearner(TemplateLearner):
        name = "loose"
        config_cls = Loose

    with pytest.raises(ConfigError, match=r"loose config refuses \{'steps': 'abc'\}.*TypeError"):
        LooseLearner.make_config({"steps": "abc"})


# --- the same checks from a protocol file ---------------------------------------------------------


@pytest.mark.parametrize(("tail", "method", "field"), [
    ('[method_config.graphirl]\niterations = "lots"\n', "graphirl", "iterations"),
    ("[profiles.smoke.fit.graphirl]\niterations = 2.5\n", "graphirl", "iterations"),
    ("[profiles.smoke.fit.graphirl]\niterations = true\n", "graphirl", "iterations"),
    ('[method_config.xirl]\ncrop_scale = ["a", "b"]\n', "xirl", "crop_scale"),
    ("[method_config.xirl]\nlearning_rate = nan\n", "xirl", "learning_rate"),
    ("[profiles.smoke.fit.xirl]\nimage_size = 2\n", "xirl", "image_size"),
])
def test_a_protocol_with_a_bad_value_is_refused_naming_the_file_and_field(tmp_path, tail, method, field):
    path = tmp_path / "bad.toml"
    path.write_text(toy_protocol("bad", ["graphirl", "xirl"], head='views = ["top"]\n', tail=tail))
    proto = load_protocol(path)
    with pytest.raises(ConfigError, match=re.escape(str(path))) as err:
        proto.expand("smoke")
    assert method in str(err.value) and field in str(err.value)


# --- and from the command line: an error before any demo is rendered --------------------------------


@pytest.mark.parametrize("setting", ["iterations=abc", "iterations=2.5", "learning_rate=true", "loss=3"])
def test_fit_with_a_bad_set_value_fails_before_any_demo(tmp_path, capsys, setting):
    code = main(["fit", "graphirl", "toy/reach", "--n", "2", "--set", setting, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    field = setting.partition("=")[0]
    assert code != 0 and f"graphirl config field {field!r}" in err and "Traceback" not in err
    assert not (tmp_path / "cache" / "demos").exists() and not list(tmp_path.rglob("*.npz"))
