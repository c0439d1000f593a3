"""One name per input (issue 18): what a learner ``consumes``, what a task provides (``Task.inputs``) and
the ``ObsBatch`` / ``Trajectory`` field it arrives in are the same word, ``states`` included."""

from __future__ import annotations

import dataclasses
import re

import pytest

from irlbench.methods.base import INPUTS, ObsBatch
from irlbench.methods.registry import registered
from irlbench.methods.template import TemplateLearner
from irlbench.methods.testing import check_learner, tiny_demos
from irlbench.protocols.protocol import parse_protocol
from irlbench.tasks import get_task
from irlbench.tasks import registry as task_registry
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.errors import ConfigError
from tests.toy_task import toy_protocol


def test_inputs_are_the_batch_and_trajectory_fields():
    assert INPUTS == ("frames", "boxes", "states")
    assert set(INPUTS) <= {f.name for f in dataclasses.fields(ObsBatch)}
    assert set(INPUTS) <= {f.name for f in dataclasses.fields(Trajectory)}


@pytest.mark.parametrize("task", task_registry.names())
def test_every_task_provides_inputs_by_their_field_names(task):
    assert set(get_task(task).inputs) <= set(INPUTS)


def test_a_states_method_runs_its_checks_and_a_protocol_on_a_states_task():
    learner = TemplateLearner()
    assert learner.consumes == {"states"}
    batch = ObsBatch.from_trajectory(tiny_demos("states", 1)[0])
    assert batch.require(next(iter(learner.consumes)), "template") is batch.states
    check_learner(learner, tiny_demos("states", 4), {"iterations": 5})
    with registered("template", TemplateLearner):
        import tomllib

        doc = tomllib.loads(toy_protocol("states", ["template"]))
        runs = parse_protocol(doc, "states.toml").expand("smoke")
        assert [r.method for r in runs] == ["template"]


def test_a_task_without_the_input_is_refused_naming_what_it_provides(monkeypatch):
    import tomllib

    from tests.toy_task import ToyReachTask

    monkeypatch.setattr(ToyReachTask, "inputs", frozenset({"frames", "boxes"}))
    with registered("template", TemplateLearner):
        proto = parse_protocol(tomllib.loads(toy_protocol("states", ["template"])), "states.toml")
        with pytest.raises(ConfigError, match=re.escape("consumes ['states'], which task toy/reach does not "
                                                        "provide (it provides: boxes, frames)")):
            proto.expand("smoke")


def test_the_old_spelling_is_read_as_states_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match=r"'state'; it is now spelled 'states'") as caught:
        class OldSpelling(TemplateLearner):
            consumes = frozenset({"state"})

    assert OldSpelling.consumes == frozenset({"states"})
    assert "OldSpelling.consumes" in str(caught[0].message)
    assert caught[0].filename == __file__  # points at the class statement, where the rename is to be made
