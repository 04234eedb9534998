"""The command line's status line: what a long command is doing, and for how long.

``with status("predicting placements") as line: …; line.update("writing the report")``
shows a spinner, the text and the seconds elapsed on stderr, on one line that is erased
when the block ends. It appears only once the block has run for :data:`DELAY_S` seconds,
so a quick command prints nothing more, and never when it is not wanted: with ``quiet``
(the commands pass ``--json``) or when stderr is not a terminal (a pipe, a log file, the
tests). Results go to stdout as before; nothing here writes to it.

Only :mod:`stableplace.cli` uses this module: the library reports progress through return
values and callbacks, not through the console.
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from typing import Iterator

#: Seconds a block runs before its status line appears.
DELAY_S = 2.0


class StatusLine:
    """One status line (see the module docstring); a disabled one does nothing."""

    def __init__(self, text: str, enabled: bool, delay_s: float = DELAY_S):
        self._text = text
        self._started = time.monotonic()
        self._progress = None
        self._task = None
        self._lock = threading.Lock()
        self._timer = threading.Timer(delay_s, self._show) if enabled else None

    def update(self, text: str) -> None:
        """Say what the command does now."""
        with self._lock:
            self._text = text
            if self._progress is not None:
                self._progress.update(self._task, description=text)

    def _show(self) -> None:
        from rich.console import Console
        from rich.progress import Progress, SpinnerColumn, TextColumn
        started = self._started

        def seconds(_task) -> str:           # since the block began, not since shown
            return f"{time.monotonic() - started:.0f} s"
        with self._lock:
            if self._timer is None:          # already closed
                return
            # Not redirected: what the command prints while the line shows goes where it
            # always goes (stdout may be a pipe while stderr is the terminal).
            self._progress = Progress(SpinnerColumn(), TextColumn("{task.description}"),
                                      _Column(seconds), console=Console(stderr=True),
                                      transient=True, redirect_stdout=False,
                                      redirect_stderr=False)
            self._task = self._progress.add_task(self._text, total=None)
            self._progress.start()

    def _start(self) -> None:
        if self._timer is not None:
            self._timer.daemon = True
            self._timer.start()

    def _close(self) -> None:
        with self._lock:
            timer, self._timer = self._timer, None
            if timer is not None:
                timer.cancel()
            if self._progress is not None:
                self._progress.stop()
                self._progress = None


def _Column(render):
    """A rich progress column that shows ``render(task)``."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class Column(ProgressColumn):
        def render(self, task):
            return Text(render(task), style="progress.elapsed")
    return Column()


def stderr_is_terminal() -> bool:
    from rich.console import Console
    return Console(stderr=True).is_terminal


@contextmanager
def status(text: str, quiet: bool = False, delay_s: float = DELAY_S) -> Iterator[StatusLine]:
    """A :class:`StatusLine` for the block, shown on stderr after ``delay_s`` seconds unless
    ``quiet`` or stderr is not a terminal."""
    line = StatusLine(text, enabled=not quiet and stderr_is_terminal(), delay_s=delay_s)
    line._start()
    try:
        yield line
    finally:
        line._close()
