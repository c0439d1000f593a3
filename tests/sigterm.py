"""Stopping a driver process with SIGTERM once its run has started, for the clean-stop tests."""

from __future__ import annotations

import signal
import subprocess
import threading
import time

DUMPS = ("Fatal Python error", "most recent call first", "Traceback", "*** SIGTERM received")
"""What a clean stop must not print: native or Python dumps."""


def sigterm_after_fit(proc: subprocess.Popen, watchdog_s: float) -> tuple[str, str, float]:
    """Wait for the fit stage's progress line (the run has started), send SIGTERM a second later, and return
    the driver's stdout, stderr and the seconds it took to stop. A driver that ignores the signal is killed
    after ``watchdog_s``, so it cannot hang the test run."""
    watchdog = threading.Timer(watchdog_s, proc.kill)
    watchdog.start()
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("[fit 1/1]"):
                break
        assert lines and lines[-1].startswith("[fit 1/1]"), "".join(lines)
        time.sleep(1.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
        return stdout, stderr, time.monotonic() - t0
    finally:
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
