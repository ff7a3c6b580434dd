"""``label_interactive``: the entry point of ``vad label`` for a person (textual app or plain lines)."""

from __future__ import annotations

import contextlib
import getpass
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from vadcli.errors import InvalidOptionError, VadError
from vadcli.labeller.language import TextToVad, default_text_to_vad
from vadcli.labeller.store import LabelQueue, LabelStore
from vadcli.labeller.terminal_render import DEFAULT_FPS, AnimationPreparer


def default_labeller() -> str:
    """The login name, else 'human'."""
    try:
        name = getpass.getuser()
    except (KeyError, OSError):
        name = ""
    return name or "human"


def full_screen_possible(stdin: TextIO, stdout: TextIO) -> bool:
    """Whether a full-screen app can run: both streams are terminals and TERM is not 'dumb'."""
    try:
        terminals = stdin.isatty() and stdout.isatty()
    except (AttributeError, ValueError):
        return False
    return terminals and os.environ.get("TERM", "") not in ("", "dumb")


def _flush_on_signals(store: LabelStore, app: Any) -> Callable[[], None]:
    """A closed terminal (SIGHUP) or a polite kill (SIGTERM) first waits for the pending save.

    SIGHUP then ends the process as it would have (the terminal is gone); SIGTERM quits the app
    normally, which restores the terminal. Returns a function that puts the old handlers back.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGHUP"):
        return lambda: None
    previous: dict[int, Any] = {}

    def on_signal(number: int, frame: Any) -> None:
        # A failed save is already shown in the title bar; nothing more can be done here.
        with contextlib.suppress(VadError):
            store.flush(timeout=10.0)
        if number == signal.SIGHUP:
            signal.signal(number, signal.SIG_DFL)
            signal.raise_signal(number)
        else:
            app.exit()

    for number in (signal.SIGHUP, signal.SIGTERM):
        previous[number] = signal.signal(number, on_signal)

    def restore() -> None:
        for number, handler in previous.items():
            signal.signal(number, handler)

    return restore


def label_interactive(
    input_path: str | Path,
    output_path: str | Path,
    *,
    labeller: str | None = None,
    plain: bool = False,
    text_to_vad: TextToVad | None = None,
    stdin: TextIO | None = None,
    stdout: TextIO | None = None,
    relabel: bool = False,
    motion: str = "gif",
    motion_dir: str | Path | None = None,
    lexicon: str | None = None,
    fps: float = DEFAULT_FPS,
    argv: Sequence[str] = (),
    add_labeller: bool = False,
) -> int:
    """Label the input's unlabelled queries by hand, saving ``output_path`` after every answer.

    Resumes from ``output_path`` when it exists and holds the same trajectories. ``plain`` (or streams
    that are not terminals) prompts line by line on ``stdin``/``stdout``; ``motion`` (``gif``, ``strip``,
    ``none``) is how plain mode shows each motion, written into ``motion_dir`` (default: a temporary
    folder); ``fps`` is how many frames per second of motion the app draws (lower it over a slow
    connection). The output is locked for the run: a second labeller on it is refused, and so is
    resuming another labeller's output unless ``add_labeller``. Returns the number of labels this run
    added to the output (less the ones it undid).
    """
    if str(input_path) == "-":
        raise InvalidOptionError(
            "interactive labelling needs the session as a file (standard input is for answers)"
        )
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    use_plain = plain or not full_screen_possible(stdin, stdout)
    name = (labeller or "").strip() or default_labeller()
    store = LabelStore.open(
        input_path,
        output_path,
        labeller=name,
        relabel=relabel,
        mode="plain" if use_plain else "app",
        argv=argv,
        add_labeller=add_labeller,
    )
    try:
        before = len(store.own)
        queue = LabelQueue(store)
        mapper = text_to_vad or default_text_to_vad(lexicon)
        if use_plain:
            from vadcli.labeller.plain import run_plain

            run_plain(
                queue, text_to_vad=mapper, stdin=stdin, stdout=stdout, motion=motion, motion_dir=motion_dir
            )
        else:
            from vadcli.labeller.app import LabellerApp

            store.save_in_background()
            app = LabellerApp(
                queue,
                robot=store.base.robot,
                text_to_vad=mapper,
                input_name=Path(input_path).name,
                preparer=AnimationPreparer(store.base.robot, fps=fps),
            )
            restore = _flush_on_signals(store, app)
            try:
                app.run()
            finally:
                restore()
    finally:
        store.close()
    return len(store.own) - before
