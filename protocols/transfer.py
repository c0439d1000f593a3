"""Demos and reward models between the driver's cache and Ray workers that cannot see it.

A protocol's artefacts live in the driver's cache (``<out>/cache``: ``demos/<recipe>/`` and
``models/<method>-<key>/``, both content-addressed). A worker whose node shares that folder (one machine, or
a cluster on one NFS) reads and writes it directly, as before. A worker on a node that does not see it (its
own disk, a cloud node, a Ray Client driver on a laptop) works in a cache of its node's own
(:func:`node_cache`) and the artefacts travel through Ray's object store:

* the worker asks for what its item reads and the node lacks (:class:`Need`): a fit's demo sets, a run's
  or a measurement's reward model; the driver puts each once per stage (``ray.put``) and sends the item
  again with references to them, which the worker unpacks into its node cache;
* what the item made (a demo set, a fitted model, held-out demos of a measurement) comes back with its
  result (:class:`Done`) and the driver unpacks it into its own cache, so a rerun or a report finds it
  there and no node ever fits a model the driver already has.

Why the object store rather than a storage URI (``pyarrow.fs``, Ray Train's ``storage_path``): it needs
nothing a Ray cluster does not already have (no bucket, credentials or mount to set up on every node), it
works the same through Ray Client, and the driver's folder stays the one place results live. Its cost is that
every artefact passes through the driver: demo sets and models here are megabytes (a paper-size X-MAGICAL
demo set a few hundred), and each is sent once per stage and kept by a node for the stages after.

Whether a worker shares the driver's cache is decided by a token, not by the path: the driver writes a random
id into ``cache/.irlbench-cache-id``; a worker that reads the same id at the same path shares the folder.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

CACHE_ID_FILE = ".irlbench-cache-id"
NODE_CACHE_ENV = "IRLBENCH_NODE_CACHE"
"""Where a node that does not see the driver's cache keeps its own (default: ``<tmp>/irlbench-node-cache``)."""

Bundle = dict[str, bytes]
"""A folder's files by their path relative to it (POSIX separators)."""


@dataclass(frozen=True)
class Need:
    """A worker's answer when its node lacks inputs: the cache-relative folders to send it."""

    folders: tuple[str, ...]


@dataclass
class Done:
    """A worker's result, with the artefacts it made (cache-relative folder -> bundle) for the driver."""

    result: Any
    made: dict[str, Bundle] = field(default_factory=dict)


def cache_id(cache: Path) -> str:
    """The cache's id (made once, kept in the cache): what tells a worker that it sees the driver's folder."""
    cache = Path(cache)
    path = cache / CACHE_ID_FILE
    try:
        return path.read_text().strip()
    except FileNotFoundError:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = cache / f"{CACHE_ID_FILE}.{os.getpid()}.tmp"
        tmp.write_text(uuid.uuid4().hex)
        try:
            os.link(tmp, path)  # the first writer wins; a concurrent one reads its id
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
        return path.read_text().strip()


def sees_cache(cache: str | Path, token: str) -> bool:
    """Whether this process sees the driver's cache folder ``cache`` (its id file holds ``token``)."""
    try:
        return (Path(cache) / CACHE_ID_FILE).read_text().strip() == token
    except OSError:
        return False


def node_cache() -> Path:
    """This node's own cache, for workers that do not see the driver's (``$IRLBENCH_NODE_CACHE``)."""
    root = os.environ.get(NODE_CACHE_ENV) or os.path.join(tempfile.gettempdir(), "irlbench-node-cache")
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def is_complete(cache: Path, folder: str) -> bool:
    """Whether cache-relative ``folder`` (``demos/<recipe>`` or ``models/<name>``) holds a finished artefact:
    both are written to a temporary name and renamed into place, and their index file marks them done."""
    marker = "manifest.json" if folder.startswith("demos/") else "model.json"
    return (Path(cache) / folder / marker).exists()


def artefacts(cache: Path) -> set[str]:
    """The finished artefacts in ``cache``, as cache-relative folders."""
    cache = Path(cache)
    found = set()
    for kind in ("demos", "models"):
        if (cache / kind).is_dir():
            found |= {f"{kind}/{p.name}" for p in (cache / kind).iterdir()
                      if p.is_dir() and ".tmp" not in p.name and is_complete(cache, f"{kind}/{p.name}")}
    return found


def _check_folder_name(folder: str) -> PurePosixPath:
    path = PurePosixPath(folder)
    if path.is_absolute() or ".." in path.parts or len(path.parts) != 2 or path.parts[0] not in ("demos", "models"):
        raise ValueError(f"not a cache artefact folder: {folder!r} (expected demos/<recipe> or models/<name>)")
    return path


def pack(cache: Path, folder: str) -> Bundle:
    """The files of cache-relative ``folder``."""
    root = Path(cache) / _check_folder_name(folder)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def unpack(bundle: Bundle, cache: Path, folder: str) -> bool:
    """Write ``bundle`` as cache-relative ``folder`` (atomically: a temporary folder renamed into place).
    An artefact already there is kept (the same content, by its key). Returns whether it was written."""
    cache = Path(cache)
    if is_complete(cache, folder):
        return False
    dest = cache / _check_folder_name(folder)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        for rel, data in bundle.items():
            path = PurePosixPath(rel)
            if path.is_absolute() or ".." in path.parts:
                raise ValueError(f"bundle for {folder} names a file outside it: {rel!r}")
            target = tmp / path
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        if dest.exists() and not is_complete(cache, folder):  # a half-written leftover of a killed writer
            shutil.rmtree(dest, ignore_errors=True)
        try:
            os.replace(tmp, dest)
        except OSError:  # another worker put the same artefact there first
            return False
        return True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def inputs_of(kind: str, item: Any) -> list[str]:
    """The cache-relative artefacts a stage's item reads, which the driver may hold."""
    from irlbench.methods.fitting import FitSpec, model_folder

    def model(fit: FitSpec) -> str:
        return model_folder(fit, Path("")).as_posix()

    if kind == "fit":
        return [f"demos/{q.recipe()}" for q in item.demos.requests()] if item.demos else []
    if kind == "run":
        return [model(item.fit)]
    if kind == "measure":
        return [model(FitSpec.from_json(item.fit))] if item.fit else []
    return []


def outputs_of(kind: str, item: Any) -> list[str]:
    """The cache-relative artefact a stage's item makes (besides any new held-out demos)."""
    from irlbench.methods.fitting import model_folder

    if kind == "demos":
        return [f"demos/{item.recipe()}"]
    if kind == "fit":
        return [model_folder(item, Path("")).as_posix()]
    return []
