"""Clean stops of long runs: a time limit and SIGINT / SIGTERM, honoured at chunk boundaries.

The training loop runs in a worker thread while the main thread only waits,
so Python's signal handlers (which run in the main thread) fire at once even
while a jitted chunk is executing: the first signal asks the loop to stop
after the current chunk and checkpoint; a second one exits the process at
once. Orbax writes each checkpoint to a temporary folder and renames it when
complete, so exiting mid-save leaves the last complete checkpoint intact.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Callable, TypeVar

T = TypeVar("T")

# exit codes of every entry point
EXIT_OK = 0
EXIT_FAILED = 1  # training stopped on a non-finite quantity (or another fault)
EXIT_USAGE = 2  # bad input, reported in one line before anything is traced
EXIT_TIME_LIMIT = 3  # --max-minutes reached: checkpointed, resumable
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def signal_exit_code(signum: int) -> int:
    return 128 + signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM


class StopControl:
    """Why a loop should stop at its next chunk boundary, if it should: None, 'time limit' or a signal name."""

    def __init__(self, max_minutes: float | None = None):
        self._deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
        self._signal: int | None = None

    def request(self, signum: int) -> None:
        self._signal = signum

    @property
    def signum(self) -> int | None:
        return self._signal

    def reason(self) -> str | None:
        if self._signal is not None:
            return signal.Signals(self._signal).name
        if self._deadline is not None and time.monotonic() >= self._deadline:
            return "time limit"
        return None

    def exit_code(self) -> int:
        return signal_exit_code(self._signal) if self._signal is not None else EXIT_TIME_LIMIT


def run_interruptible(fn: Callable[[], T], stop: StopControl, poll_s: float = 0.1) -> T:
    """fn() in a worker thread; SIGINT / SIGTERM: first asks `stop`, second exits at once.

    Outside the main thread (where handlers cannot be installed) fn runs directly."""
    if threading.current_thread() is not threading.main_thread():
        return fn()
    result: dict = {}

    def target():
        try:
            result["value"] = fn()
        except BaseException as e:  # re-raised in the main thread
            result["error"] = e

    def handler(signum, _frame):
        name = signal.Signals(signum).name
        if stop.signum is None:
            stop.request(signum)
            print(
                f"{name}: finishing the current chunk, then a checkpoint (send it again to exit at once)",
                file=sys.stderr,
                flush=True,
            )
            return
        print(f"{name} again: exiting now; the last complete checkpoint is kept", file=sys.stderr, flush=True)
        os._exit(signal_exit_code(signum))

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    worker = threading.Thread(target=target, name="train-loop", daemon=True)
    try:
        worker.start()
        while worker.is_alive():
            worker.join(poll_s)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if "error" in result:
        raise result["error"]
    return result["value"]
