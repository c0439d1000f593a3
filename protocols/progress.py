"""Live progress of a protocol's RL stage, and the renderer ``irlbench run`` prints it with.

Each running RL run reports the env steps it has done (``train_sac``'s ``on_steps``; the runner carries them to
the driver, in-process or through a Ray actor). ``RunBoard`` keeps the latest report of every run of the stage and
derives from them the stage's env steps per second (every step done so far, finished and partial runs alike,
over the stage's elapsed time) and its ETA (the stage's remaining env steps at that rate). The ETA is None until
steps have been measured: it never extrapolates from the first run to finish.

``ProgressPrinter`` renders the runner's ``Progress`` reports: on a terminal, one status line rewritten in place
under the finished-item lines; on a log, the finished-item lines and a status line at most every ``every_s``.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from irlbench.protocols.runner import Progress

__all__ = ["ActiveRun", "LOG_EVERY_S", "ProgressPrinter", "RunBoard", "format_duration", "status_line"]

LOG_EVERY_S = 60.0
"""How often, at most, a log (stderr not a terminal) gets a status line while runs train."""


def format_duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


@dataclass(frozen=True)
class ActiveRun:
    """A run that has reported steps and not finished."""

    label: str
    steps: int
    total: int

    def text(self) -> str:
        return f"{self.label} {self.steps}/{self.total}"


class RunBoard:
    """The RL stage's runs, keyed by their index in the stage's items: what each has done, and the stage's rate
    and ETA.

    ``runs``: each run's label and total env steps (its ``RunSpec.rl.total_steps``), in the stage's order.
    ``clock``: seconds, monotonic (tests pass their own).
    """

    def __init__(self, runs: Sequence[tuple[str, int]], clock: Callable[[], float] = time.monotonic):
        self.labels = [label for label, _ in runs]
        self.totals = [int(total) for _, total in runs]
        self.steps = [0] * len(runs)
        self.reported = [False] * len(runs)
        self.finished: dict[int, bool] = {}
        """Index -> whether the run succeeded."""
        self.clock = clock
        self.t0 = clock()

    @property
    def total(self) -> int:
        return len(self.totals)

    @property
    def done(self) -> int:
        return len(self.finished)

    def update(self, index: int, steps: int, total: int | None = None) -> bool:
        """Run ``index`` has done ``steps`` of ``total`` env steps; False if that is ignored (a late report of a
        finished run, or of no run of this stage)."""
        if index in self.finished or not 0 <= index < len(self.totals):
            return False
        if total:
            self.totals[index] = int(total)
        self.steps[index] = max(self.steps[index], min(int(steps), self.totals[index]))
        self.reported[index] = True
        return True

    def finish(self, index: int, ok: bool = True) -> None:
        """Run ``index`` is over: done all its steps (``ok``), or failed after those it reported."""
        self.finished[index] = ok
        if ok:
            self.steps[index] = self.totals[index]

    def active(self) -> list[ActiveRun]:
        return [ActiveRun(self.labels[i], self.steps[i], self.totals[i]) for i in range(len(self.totals))
                if self.reported[i] and i not in self.finished]

    def steps_done(self) -> int:
        """Env steps done in this stage so far: finished runs' and partial runs' (a failed run's until it failed)."""
        return sum(self.steps)

    def steps_left(self) -> int:
        """Env steps the unfinished runs still have to do (a failed run has none left)."""
        return sum(self.totals[i] - self.steps[i] for i in range(len(self.totals)) if i not in self.finished)

    def elapsed(self, now: float | None = None) -> float:
        return (self.clock() if now is None else now) - self.t0

    def rate(self, now: float | None = None) -> float | None:
        """Env steps per second over the stage so far; None before any step has been reported."""
        elapsed, steps = self.elapsed(now), self.steps_done()
        return steps / elapsed if steps > 0 and elapsed > 0 else None

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds to finish the stage's remaining env steps at the measured rate; None without a rate."""
        rate = self.rate(now)
        return None if rate is None else self.steps_left() / rate


def status_line(stage: str, done: int, total: int, active: Sequence[ActiveRun], rate: float | None,
                eta_s: float | None, width: int | None = None, most: int = 8) -> str:
    """``[run 3/12] 2 active: graphirl on xarm/reach seed 0 4200/6000, ... | 512 env steps/s | ETA 4m10s``.

    At most ``most`` active runs are listed, fewer if the line would be wider than ``width``; the others are
    counted as ``+N more``.
    """
    head = f"[{stage} {done}/{total}] {len(active)} active"
    tail = (f" | {'?' if rate is None else f'{rate:.0f}'} env steps/s | "
            f"ETA {'?' if eta_s is None else format_duration(eta_s)}")
    texts = [a.text() for a in active]
    for shown in range(min(len(texts), most), -1, -1):
        more = len(texts) - shown
        listed = ", ".join(texts[:shown] + ([f"+{more} more"] if more else []))
        line = head + (f": {listed}" if listed else "") + tail
        if width is None or len(line) <= width or shown == 0:
            break
    return line if width is None or len(line) <= width else line[:max(width - 1, 0)] + "…"


class ProgressPrinter:
    """A ``run_protocol(progress=...)`` callback that prints to ``stream``.

    Finished items print their ``Progress.line()`` as they always have. Live updates (``event == "update"``): on
    a terminal, one status line rewritten in place (``\\r`` and clear to the end of the line), kept under the
    finished-item lines; elsewhere (a log, CI), a status line at most every ``every_s`` seconds. ``close()``
    clears a status line left on the terminal (before anything else is printed there).
    """

    CLEAR = "\r\033[K"

    def __init__(self, stream: TextIO, every_s: float = LOG_EVERY_S, clock: Callable[[], float] = time.monotonic):
        self.stream, self.every_s, self.clock = stream, every_s, clock
        isatty = getattr(stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self._shown = False  # a status line is on the terminal's last line
        self._last_log = clock()

    def __call__(self, p: Progress) -> None:
        if p.event == "update":
            self._status(p)
            return
        self._clear()
        print(p.line(), file=self.stream, flush=True)
        if self.tty and p.stage == "run" and p.done < p.total and p.active:
            self._status(p)  # the runs still training, under the line of the one that finished

    def _status(self, p: Progress) -> None:
        if self.tty:
            width = shutil.get_terminal_size((120, 24)).columns - 1
            self.stream.write(self.CLEAR + p.status(width=width))
            self.stream.flush()
            self._shown = True
        elif self.clock() - self._last_log >= self.every_s:
            self._last_log = self.clock()
            print(p.status(), file=self.stream, flush=True)

    def _clear(self) -> None:
        if self._shown:
            self.stream.write(self.CLEAR)
            self.stream.flush()
            self._shown = False

    def close(self) -> None:
        self._clear()
