"""The method contract: a RewardLearner fits a RewardModel from a DemoSet.

A model scores a *batch* of observations at once (``rewards(batch) -> (B,)``), can ``embed``
them, and saves itself as ``model.json`` (method, config, meta) plus ``weights.pt`` (a flat dict
of tensors, read back with ``torch.load(weights_only=True)``): no pickle anywhere.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import json
import math
import numbers
import os
import types
import typing
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from irlbench.tasks.demos import DemoSet, Trajectory
from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError, UnknownNameError

INPUTS = ("frames", "boxes", "states")
"""What a learner may consume: the names of the ``Trajectory`` / ``ObsBatch`` fields it reads."""
RENAMED_INPUTS = {"state": "states"}
"""Old input spellings, still accepted (with a DeprecationWarning) in a learner's ``consumes``."""
MODEL_FORMAT = 1

LogFn = Callable[[int, Mapping[str, float]], None]
"""``log(step, {"fit/loss": value, ...})``: how ``fit`` reports its training curve."""


@dataclass(frozen=True)
class Preset:
    """A named setting of a method: config values over the paper's defaults, and why they are what they are.

    Presets say what a method *is* in a run (the paper's ResNet-18, or the CPU's small CNN); profiles only
    scale its budgets (``RewardLearner.budget_fields``). Protocols choose a preset per method and profile;
    reports print it.
    """

    name: str
    values: Mapping[str, Any]
    about: str
    """One or two sentences: where the values come from (cite the paper or the measurement)."""


PAPER = Preset("paper", {}, "the paper's settings: the config's defaults")


@dataclass
class ObsBatch:
    """A batch of B observations; only the fields a model consumes need to be set.

    Attributes:
        frames: (B, V, H, W, 3) uint8, V camera views.
        boxes: (B, N, 4) float32 normalised object boxes in the task's object order.
        states: (B, S) float32 task states.
        env_rewards: (B,) float32 the env's reward for the step into each observation.
    """

    frames: np.ndarray | None = None
    boxes: np.ndarray | None = None
    states: np.ndarray | None = None
    env_rewards: np.ndarray | None = None

    def __len__(self) -> int:
        for v in (self.frames, self.boxes, self.states, self.env_rewards):
            if v is not None:
                return len(v)
        return 0

    @classmethod
    def from_trajectory(cls, traj: Trajectory) -> ObsBatch:
        """All T observations of an episode (observation 0 gets the first step's env reward)."""
        r = traj.env_rewards
        return cls(frames=traj.frames, boxes=traj.boxes, states=traj.states,
                   env_rewards=np.concatenate([r[:1], r]).astype(np.float32))

    def require(self, field: str, method: str) -> np.ndarray:
        value = getattr(self, field)
        if value is None or (field == "frames" and value.shape[1] == 0):
            raise ShapeError(f"method {method!r} needs '{field}' in its observation batch, but none were given")
        return value


class RewardModel(ABC):
    """A fitted reward. Subclasses set ``method`` and implement ``rewards`` (and usually ``embed``)."""

    method: ClassVar[str]

    def __init__(self, config: Any, meta: dict | None = None):
        self.config = config
        self.meta: dict = dict(meta or {})

    @abstractmethod
    def rewards(self, batch: ObsBatch) -> np.ndarray:
        """Rewards of a batch of observations, shape (B,), float32."""

    def embed(self, batch: ObsBatch) -> np.ndarray:
        """Embeddings (B, E) for analysis; models without one return their reward as (B, 1)."""
        return self.rewards(batch)[:, None]

    def tensors(self) -> dict[str, torch.Tensor]:
        """Everything learned, as a flat dict of tensors (what ``save`` writes)."""
        return {}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:  # noqa: B027 - nothing to load by default
        """Inverse of :meth:`tensors`."""

    # --- persistence ---------------------------------------------------------------------------

    def save(self, folder: Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        torch.save(self.tensors(), folder / "weights.pt.tmp")
        os.replace(folder / "weights.pt.tmp", folder / "weights.pt")
        doc = {"format": MODEL_FORMAT, "method": self.method,
               "config": dataclasses.asdict(self.config) if dataclasses.is_dataclass(self.config) else {},
               "meta": self.meta}
        (folder / "model.json.tmp").write_text(json.dumps(doc, indent=1, default=_jsonable))
        os.replace(folder / "model.json.tmp", folder / "model.json")
        return folder

    def load_tensors_from(self, folder: Path) -> RewardModel:
        """Read ``folder/weights.pt`` (``weights_only``: no pickle) into this model; returns it.

        Loading a saved model by folder is ``irlbench.methods.registry.load_model``, which finds the method.
        """
        folder = Path(folder)
        try:
            tensors = torch.load(folder / "weights.pt", map_location="cpu", weights_only=True)
            self.load_tensors(tensors)
        except FileNotFoundError as e:
            raise CorruptFileError(f"checkpoint {folder} has no weights.pt; fit the model again") from e
        except Exception as e:  # truncated zip, unpickling refused, missing/mis-shaped keys
            raise CorruptFileError(
                f"checkpoint {folder / 'weights.pt'} cannot be loaded ({type(e).__name__}: {e}); "
                "delete the folder and fit again") from e
        return self


def read_model_json(folder: Path) -> dict:
    path = Path(folder) / "model.json"
    try:
        doc = json.loads(path.read_text())
        doc["method"]
    except FileNotFoundError as e:
        raise CorruptFileError(f"no reward model at {folder} (model.json missing); give a model folder, or fit "
                               "the model again") from e
    except NotADirectoryError as e:
        raise CorruptFileError(f"{folder} is a file, not a reward model folder; give the folder that holds "
                               "model.json, or fit the model again") from e
    except (ValueError, KeyError, TypeError) as e:  # ValueError: JSON and Unicode decoding errors
        raise CorruptFileError(f"{path} is corrupt ({e}); delete {folder} and fit again") from e
    if doc.get("format") != MODEL_FORMAT:
        raise CorruptFileError(f"{path} has format {doc.get('format')}, this irlbench reads {MODEL_FORMAT}")
    return doc


def _jsonable(x: object) -> object:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot store {type(x).__name__} in model.json")


def canonical_inputs(inputs: Iterable[str], owner: str, stacklevel: int = 2) -> frozenset[str]:
    """``inputs`` with old spellings (``state``) replaced by the current ones (``states``), with a
    DeprecationWarning naming ``owner``; ``stacklevel`` as for ``warnings.warn``."""
    inputs = frozenset(inputs)
    old = sorted(inputs & set(RENAMED_INPUTS))
    if not old:
        return inputs
    warnings.warn(f"{owner} declares the input {', '.join(map(repr, old))}; it is now spelled "
                  f"{', '.join(repr(RENAMED_INPUTS[o]) for o in old)} (the ObsBatch/Trajectory field): rename it "
                  "there (the old spelling is read as the new one for now)", DeprecationWarning, stacklevel=stacklevel)
    return frozenset(RENAMED_INPUTS.get(i, i) for i in inputs)


# --- config values: type checks shared by make_config and the configs' __post_init__ ------------


class _WrongType(Exception):
    """Internal: a value does not match a declared type (``args[0]`` says what was expected)."""


@functools.cache
def config_field_types(config_cls: type) -> dict[str, Any]:
    """Each field's declared type, string annotations resolved (``Any`` where one cannot be resolved)."""
    try:
        hints = typing.get_type_hints(config_cls)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: check what can be checked
        hints = {}
    return {f.name: hints.get(f.name, Any if isinstance(f.type, str) else f.type)
            for f in dataclasses.fields(config_cls)}


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return f"a list [{', '.join(_describe(a) for a in args)}]"
    if origin is typing.Literal:
        return "one of " + ", ".join(map(repr, args))
    if hint is type(None):
        return "None"
    return getattr(hint, "__name__", str(hint))


def _coerce(value: Any, hint: Any) -> Any:
    """``value`` as ``hint`` (lists become tuples, ints floats for a float field); _WrongType if it is not one."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any or isinstance(hint, typing.TypeVar):
        return value
    if origin in (typing.Union, types.UnionType):
        for a in args:
            try:
                return _coerce(value, a)
            except _WrongType:
                pass
        raise _WrongType(_describe(hint))
    if hint is type(None):
        if value is None:
            return None
        raise _WrongType("None")
    if hint is bool:
        if isinstance(value, bool | np.bool_):
            return bool(value)
        raise _WrongType("bool (true or false)")
    if hint is int:  # a bool is not a number of iterations, nor is 2.5 or 2.0
        if isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_):
            return int(value)
        raise _WrongType("int")
    if hint is float:  # an int is fine for a float field
        if isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_):
            if not math.isfinite(value):
                raise _WrongType("a finite float")
            return float(value)
        raise _WrongType("float")
    if origin is tuple or hint is tuple:  # JSON and TOML give lists where the dataclass holds tuples
        if not isinstance(value, list | tuple):
            raise _WrongType(_describe(hint))
        if not args:
            return tuple(value)
        item_hints = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(item_hints) != len(value):
            raise _WrongType(_describe(hint))
        try:
            return tuple(_coerce(v, h) for v, h in zip(value, item_hints))
        except _WrongType:
            raise _WrongType(_describe(hint)) from None
    if origin is typing.Literal:
        if value in args:
            return value
        raise _WrongType(_describe(hint))
    check = origin if isinstance(origin, type) else hint
    if isinstance(check, type) and not isinstance(value, check):
        raise _WrongType(_describe(hint))
    return value


def check_config_value(method: str, config_cls: type, field: str, value: Any) -> Any:
    """``value`` checked against the declared type of ``config_cls.field`` (and normalised: JSON/TOML lists
    become tuples, ints become floats for a float field).

    Raises:
        ConfigError: naming the method, the field, the value and the type expected.
    """
    hint = config_field_types(config_cls).get(field, Any)
    try:
        return _coerce(value, hint)
    except _WrongType as e:
        default = next((f.default for f in dataclasses.fields(config_cls) if f.name == field), dataclasses.MISSING)
        shown = "" if default is dataclasses.MISSING else f" (default: {json.dumps(default, default=str)})"
        raise ConfigError(f"{method} config field {field!r} must be {e.args[0]}, got {value!r} "
                          f"({type(value).__name__}){shown}") from None


def check_config_types(config: Any, method: str) -> None:
    """Check (and normalise) every field of a config dataclass against its declared type.

    Call it first in a config's ``__post_init__``, so that a wrong type is a ``ConfigError`` naming the
    field before any range check compares it (``"abc" < 0`` would be a TypeError).
    """
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        checked = check_config_value(method, type(config), f.name, value)
        if checked is not value:
            object.__setattr__(config, f.name, checked)  # frozen dataclass: normalise in place, once


_fit_device: contextvars.ContextVar[torch.device | None] = contextvars.ContextVar("irlbench_fit_device",
                                                                                default=None)


def fit_device() -> torch.device:
    """Where the fit in progress trains (``RewardLearner.fit(device=)``): a method's ``_fit`` puts its nets and
    batches there."""
    return _fit_device.get() or torch.device("cpu")


class RewardLearner(ABC):
    """Fits a RewardModel from demos. Subclasses set the class attributes and implement ``_fit``."""

    name: ClassVar[str]
    consumes: ClassVar[frozenset[str]]
    """Which demo inputs the method reads: a subset of ``frames``, ``boxes``, ``states`` (``INPUTS``)."""
    config_cls: ClassVar[type]
    """A dataclass whose defaults are the paper's values."""
    presets: ClassVar[Mapping[str, Preset]] = {"paper": PAPER}
    """The method's named settings; ``paper`` (the config's defaults) always among them."""
    budget_fields: ClassVar[frozenset[str]] = frozenset({"iterations", "log_every"})
    """Config fields that are budgets: the only ones a protocol's profile may set (``fit`` tables)."""
    code_version: ClassVar[int] = 1
    """Bump when a change to the method changes the model a fit makes: its fits and runs get new keys, so no
    stale model is reused. Part of every ``FitSpec`` key (``irlbench.methods.fitting``)."""
    model_cls: ClassVar[type[RewardModel]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "consumes" in cls.__dict__:  # the old spelling "state" still works, with a DeprecationWarning
            # stacklevel 4: past __init_subclass__ and ABCMeta.__new__, to the class statement
            cls.consumes = canonical_inputs(cls.consumes, f"{cls.__module__}.{cls.__qualname__}.consumes",
                                            stacklevel=4)

    @classmethod
    def make_config(cls, overrides: Mapping[str, Any] | None = None, base: Any = None) -> Any:
        """The config with ``overrides`` applied (from ``--set``, a protocol's tables, a saved model.json).

        Every value is checked against its field's declared type here, and its range by the config's
        ``__post_init__``, so a bad value fails when a protocol is expanded or a command starts, not in a fit.

        Raises:
            ConfigError: an unknown field (listing the real ones), a value of the wrong type (naming the
                field, the value and the type expected), or a value the config's own checks refuse.
        """
        name = getattr(cls, "name", cls.__name__)
        overrides = dict(overrides or {})
        fields = {f.name: f for f in dataclasses.fields(cls.config_cls)}
        unknown = sorted(set(overrides) - set(fields))
        if unknown:
            raise ConfigError(f"{name} config has no field {', '.join(map(repr, unknown))}; "
                              f"fields: {', '.join(sorted(fields))}")
        checked = {k: check_config_value(name, cls.config_cls, k, v) for k, v in overrides.items()}
        try:
            base = base if base is not None else cls.config_cls()
            return dataclasses.replace(base, **checked)
        except ConfigError:
            raise
        except (TypeError, ValueError, AttributeError) as e:  # a plugin's own checks, less careful than ours
            raise ConfigError(f"{name} config refuses {checked} ({type(e).__name__}: {e}); "
                              f"check the values against {cls.config_cls.__name__}'s fields") from e

    @classmethod
    def preset(cls, name: str) -> Preset:
        """The preset called ``name``; an unknown name lists the method's presets."""
        if name not in cls.presets:
            raise UnknownNameError(f"preset of method {cls.name!r}", name, cls.presets)
        return cls.presets[name]

    def check_demos(self, demos: DemoSet, config: Any = None) -> None:
        """Raise ShapeError, naming the fix, if ``demos`` cannot train this method with ``config``.

        Runs before any training; cheap, so a protocol can check its demo sets before a grid starts.
        """
        for need in self.consumes:
            traj = demos[0]
            if need == "frames" and traj.num_views == 0:
                raise ShapeError(f"method {self.name!r} consumes frames, but these demos were recorded without "
                                 "camera views; request them with views=(...)")
            if need == "boxes" and traj.boxes.shape[1] == 0:
                raise ShapeError(f"method {self.name!r} consumes object boxes, but task {traj.spec} has no objects")

    def fit(self, demos: DemoSet, config: Any = None, seed: int = 0, *, log: LogFn | None = None,
            device: str | torch.device = "cpu") -> RewardModel:
        """Fit on ``demos``; the same demos, config and seed give the same model.

        ``device``: where the training runs (``fit_device()`` inside ``_fit``; a method that ignores it trains
        on the CPU). The model is returned on the CPU either way, so it saves and loads the same.
        """
        config = config if config is not None else self.config_cls()
        if not isinstance(config, self.config_cls):
            raise ConfigError(f"{self.name} expects a {self.config_cls.__name__}, got {type(config).__name__}")
        self.check_demos(demos, config)
        torch.manual_seed(seed)
        token = _fit_device.set(torch.device(device))
        try:
            model = self._fit(demos, config, np.random.default_rng(seed), log or (lambda step, values: None))
        finally:
            _fit_device.reset(token)
        if callable(getattr(model, "to", None)):
            model.to("cpu")
        model.meta.setdefault("demo_key", demos.key)
        model.meta.setdefault("fit_seed", seed)
        return model

    @abstractmethod
    def _fit(self, demos: DemoSet, config: Any, rng: np.random.Generator, log: LogFn) -> RewardModel:
        """The method's own training, readable top to bottom."""
