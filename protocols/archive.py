"""Archiving results a protocol no longer makes: a whole folder (an older protocol version) or only its stale runs.

``irlbench archive <protocol> --profile P --why "..."`` moves ``<out>/<protocol>/<P>`` to
``<archive>/<protocol>-v<version>-<P>/`` (the version its records were made at) with a README saying what made
them, how many runs, on which engines, why they were archived and what replaces them. With ``--stale``, only the
run records whose id the protocol's current grid no longer holds move, into ``...-stale-<date>/runs/``, and the
folder keeps the rest: what an env, demonstrator or method change re-keyed is set apart, what it did not
touch is kept and resumed. Nothing is overwritten: an existing archive folder is an error naming it.
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from irlbench.protocols.protocol import Protocol
from irlbench.protocols.records import engine_label, results_folder
from irlbench.protocols.spec import RunResult
from irlbench.tasks.errors import ConfigError


@dataclass(frozen=True)
class Archived:
    """What :func:`archive_results` moved: the archive folder, the runs it holds and the runs left in place."""

    folder: Path
    runs: int
    kept: int


def _readme(proto_name: str, version: object, profile: str, records: list[RunResult], why: str, note: str) -> str:
    engines = Counter(engine_label(r.spec) for r in records)
    cells = Counter((r.spec.get("task"), r.spec.get("method")) for r in records)
    lines = [f"# {proto_name}, version {version}, profile {profile} (archived {datetime.now(UTC):%Y-%m-%d})", "",
             f"{len(records)} run record(s), {note}", "", f"Why: {why}", "", "Engines:", ""]
    lines += [f"- {n} run(s): {label}" for label, n in sorted(engines.items())]
    lines += ["", "Cells (task, method: runs):", ""]
    lines += [f"- {task}, {method}: {n}" for (task, method), n in sorted(cells.items(), key=str)]
    lines += ["", "Kept for comparison; no report or protocol reads this folder.", ""]
    return "\n".join(lines)


def archive_results(proto: Protocol, profile: str, out: Path, archive: Path, why: str, *,
                    stale_only: bool = False) -> Archived:
    """Move ``proto``'s results at ``profile`` under ``out`` into ``archive`` (see the module docstring).

    Raises:
        ConfigError: no results folder, nothing to archive, no reason given, or the archive folder exists.
    """
    if not why.strip():
        raise ConfigError("say why the results are archived (--why \"...\"): the archive's README records it")
    folder = results_folder(out, proto.name, profile)
    if not (folder / "runs").is_dir():
        raise ConfigError(f"no results of {proto.name} at profile {profile} under {out} (no {folder / 'runs'})")
    try:
        made_at = json.loads((folder / "protocol.json").read_text()).get("version", "unknown")
    except (OSError, json.JSONDecodeError):
        made_at = "unknown"
    paths = sorted((folder / "runs").glob("*.json"))
    if stale_only:
        current = {r.run_id for r in proto.expand(profile)}
        paths = [p for p in paths if p.stem not in current]
        if not paths:
            raise ConfigError(f"every run in {folder} is in {proto.name}'s current grid at {profile}: none is stale")
        target = Path(archive) / f"{proto.name}-v{made_at}-{profile}-stale-{datetime.now(UTC):%Y%m%d}"
    else:
        target = Path(archive) / f"{proto.name}-v{made_at}-{profile}"
    if target.exists():
        raise ConfigError(f"{target} exists: archive into another folder (--archive) or remove it first; "
                          "nothing was moved")
    records = [RunResult.load(p) for p in paths]  # a corrupt record fails here, before anything moves
    if stale_only:
        (target / "runs").mkdir(parents=True)
        for p in paths:
            shutil.move(str(p), str(target / "runs" / p.name))
        kept = len(list((folder / "runs").glob("*.json")))
        note = (f"made by protocol file version {made_at}, whose ids the current grid (version {proto.version}) no "
                f"longer holds; the other {kept} run(s) stayed in {folder}")
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(folder), str(target))
        kept = 0
        note = f"made by protocol file version {made_at}; the current file is version {proto.version}"
    (target / "README.md").write_text(_readme(proto.name, made_at, profile, records, why, note))
    return Archived(folder=target, runs=len(records), kept=kept)
