"""Human output: a Reporter that library code takes, writing to stderr with rich (quiet when asked).

stdout carries data only (session bytes for ``-o -``, or JSON with ``--json``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Protocol


def printable(text: object, limit: int = 200) -> str:
    """Text from a file (or any stranger) made safe to print: control characters (ESC, BEL, CR, ...)
    shown as ``\\x1b``-style escapes, and cut to ``limit`` characters with "…". It stays plain text:
    print it with rich's ``markup=False`` or pass it through ``rich.markup.escape``."""
    value = str(text)
    out = "".join(
        ch if ch.isprintable() or ch == " " else ch.encode("unicode_escape").decode("ascii") for ch in value
    )
    return out if len(out) <= limit else out[: limit - 1] + "…"


class ProgressTask(Protocol):
    def advance(self, amount: float = 1.0) -> None: ...

    def update(self, completed: float, total: float | None = None) -> None: ...


class Reporter(Protocol):
    def info(self, message: str) -> None: ...

    def warn(self, message: str) -> None: ...

    def show(self, renderable: Any) -> None: ...

    def progress(self, description: str, total: float) -> Any:
        """A context manager yielding a ProgressTask."""
        ...


class _NullTask:
    def advance(self, amount: float = 1.0) -> None:
        pass

    def update(self, completed: float, total: float | None = None) -> None:
        pass


class NullReporter:
    """Says nothing (library default, ``--quiet``)."""

    def info(self, message: str) -> None:
        pass

    def warn(self, message: str) -> None:
        pass

    def show(self, renderable: Any) -> None:
        pass

    @contextmanager
    def progress(self, description: str, total: float) -> Iterator[ProgressTask]:
        yield _NullTask()


NULL_REPORTER = NullReporter()


class _RichTask:
    def __init__(self, progress: Any, task_id: Any) -> None:
        self._progress = progress
        self._task_id = task_id

    def advance(self, amount: float = 1.0) -> None:
        self._progress.advance(self._task_id, amount)

    def update(self, completed: float, total: float | None = None) -> None:
        self._progress.update(self._task_id, completed=completed, total=total)


LOG_WIDTH = 200
"""Columns of human output written to a file or pipe (CI logs stay readable and greppable)."""


class RichReporter:
    """Writes to stderr; progress bars (count, rate, ETA) only when stderr is a terminal."""

    def __init__(self, quiet: bool = False) -> None:
        from rich.console import Console

        self.console = Console(stderr=True, quiet=quiet, highlight=False)
        if not self.console.is_terminal:
            # A log or a CI job: tables one row per line, never wrapped at 80 columns.
            self.console.width = LOG_WIDTH
        self.quiet = quiet

    def info(self, message: str) -> None:
        self.console.print(message)

    def warn(self, message: str) -> None:
        self.console.print(f"[yellow]warning:[/yellow] {message}")

    def show(self, renderable: Any) -> None:
        self.console.print(renderable)

    @contextmanager
    def progress(self, description: str, total: float) -> Iterator[ProgressTask]:
        if self.quiet or not self.console.is_terminal:
            yield _NullTask()
            return
        with progress_bar(self.console) as progress:
            task_id = progress.add_task(description, total=total)
            yield _RichTask(progress, task_id)


def progress_bar(console: Any) -> Any:
    """vad's rich progress display on ``console``: description, bar, count, elapsed time and ETA;
    transient (it disappears when stopped). Use it as a context manager or start()/stop() it."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
