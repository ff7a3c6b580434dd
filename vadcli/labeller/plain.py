"""The plain labeller: one prompt per line on a text stream, for terminals without full-screen support
and for scripts. Same queue, validation and autosave as the textual app.

For each query the motion is written to a file (a GIF by default, or a PNG strip) whose path is
printed; the next query's file is prepared in the background while the person answers. Answers:

* ``0.5, -0.2, 0.8`` (commas or spaces): V, A, D in [-1, 1], accepted at once;
* a word or sentence: its mapped VAD is shown, then ``y``/Enter accepts it, ``n`` drops it, and three
  numbers replace it (the text is kept with the label);
* ``s`` skip, ``b`` back, ``u`` undo, ``m`` write the motion again, ``?`` help, ``q`` quit (end of
  input quits too). Quote a word that is also a command (``"back"``) to label with it.
"""

from __future__ import annotations

import shlex
import tempfile
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Protocol, TextIO

from vadcli.errors import InvalidInputError, VadError
from vadcli.labeller.language import TextToVad
from vadcli.labeller.store import LabelQueue, make_label
from vadcli.session.model import StoredTrajectory
from vadcli.types import VAD, Trajectory

MOTION_KINDS = ("gif", "strip", "none")
COMMANDS = {
    "s": "skip",
    "skip": "skip",
    "b": "back",
    "back": "back",
    "u": "undo",
    "undo": "undo",
    "?": "help",
    "h": "help",
    "help": "help",
    "q": "quit",
    "quit": "quit",
    "exit": "quit",
    "m": "motion",
    "motion": "motion",
}
HELP = """answers:
  V, A, D           three numbers in [-1, 1]: valence (unpleasant..pleasant), arousal (calm..excited),
                    dominance (submissive..dominant), e.g. 0.5, -0.2, 0.8
  a word/sentence   mapped to VAD and shown; then Enter or y accepts, n drops, or type V, A, D instead
  s skip   b back   u undo the last label   m write the motion file again   ? help   q quit
every accepted label is saved at once; run the same command again to resume"""


def try_numbers(text: str) -> VAD | None:
    """Three numbers as a VAD; None when ``text`` is not three numbers; InvalidInputError if out of range."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) != 3:
        return None
    try:
        [float(p) for p in parts]
    except ValueError:
        return None
    return VAD.parse(text)


class PlainTalk:
    """Talk with a person on two text streams: ``say`` writes a line, ``ask`` writes a prompt and reads
    the answer (both flushed at once, so a piped script sees each prompt)."""

    def __init__(self, stdin: TextIO, stdout: TextIO, *, newline_at_end: bool = False) -> None:
        self.stdin = stdin
        self.stdout = stdout
        self.newline_at_end = newline_at_end
        """Whether ``ask`` ends the prompt's line when the input ends (so what follows starts a line)."""

    def say(self, text: str = "") -> None:
        self.stdout.write(text + "\n")
        self.stdout.flush()

    def ask(self, prompt: str) -> str | None:
        """The answer without surrounding whitespace; None at the end of the input."""
        self.stdout.write(prompt)
        self.stdout.flush()
        line = self.stdin.readline()
        if not line:
            if self.newline_at_end:
                self.say()
            return None
        return line.strip()


class HasMotion(Protocol):
    @property
    def uid(self) -> str: ...

    @property
    def trajectory(self) -> Trajectory: ...


_SENTENCE_MODEL_READY: list[bool] = []
"""Non-empty once a sentence was mapped in this process (the model stays loaded)."""


class MotionFiles:
    """Writes each query's motion file in a background thread, one query ahead. Without a folder the
    files go to a temporary one, removed when labelling ends (give --motion-dir to keep them)."""

    def __init__(self, kind: str, folder: str | Path | None) -> None:
        if kind not in MOTION_KINDS:
            raise InvalidInputError(f"motion display must be one of {', '.join(MOTION_KINDS)}, got {kind!r}")
        self.kind = kind
        self.folder = Path(folder) if folder is not None else None
        self._temporary: Path | None = None
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vad-motion")
        self._futures: dict[str, Future[Path]] = {}

    def _path(self, item: HasMotion, number: int) -> Path:
        if self.folder is None:
            self.folder = self._temporary = Path(tempfile.mkdtemp(prefix="vad-label-"))
        self.folder.mkdir(parents=True, exist_ok=True)
        suffix = ".gif" if self.kind == "gif" else ".png"
        return self.folder / f"query-{number:03d}-{item.uid}{suffix}"

    def request(self, item: HasMotion, number: int, *, again: bool = False) -> Future[Path] | None:
        if self.kind == "none":
            return None
        if again or item.uid not in self._futures:
            from vadcli.labeller.video import write_motion

            path = self._path(item, number)
            self._futures[item.uid] = self._pool.submit(write_motion, item.trajectory, path)
        return self._futures[item.uid]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self._temporary is not None:
            import shutil

            shutil.rmtree(self._temporary, ignore_errors=True)
            self._temporary = None


def run_plain(
    queue: LabelQueue,
    *,
    text_to_vad: TextToVad,
    stdin: TextIO,
    stdout: TextIO,
    motion: str = "gif",
    motion_dir: str | Path | None = None,
    clock: Callable[[], float] | None = None,
) -> None:
    """Label until every query has a label, the person quits, or the input ends."""
    import time

    now = clock or time.monotonic
    started = now()
    store = queue.store
    motions = MotionFiles(motion, motion_dir)
    talk = PlainTalk(stdin, stdout, newline_at_end=True)
    say, ask = talk.say, talk.ask
    say(
        f"vad label: {queue.total} queries → {store.output_path} (labeller {store.labeller}); "
        f"answer with V, A, D numbers or words; ? for help"
    )
    if store.resumed:
        say(f"resuming: {queue.labelled} of {queue.total} already labelled in {store.output_path}")
    shown: tuple[int, str, int] | None = None
    try:
        while True:
            if queue.done:
                remaining = queue.total - queue.labelled
                if remaining == 0:
                    say(f"all {queue.total} queries labelled; saved in {store.output_path}")
                    return
                line = ask(
                    f"end of the queries: {remaining} without a label. Enter revisits them, q quits > "
                )
                if line is None or line.strip().lower() in ("q", "quit", "exit"):
                    return
                if line.strip().lower() in ("b", "back"):
                    queue.back()
                elif line.strip().lower() in ("u", "undo"):
                    _undo(queue, say)
                else:
                    queue.restart_skipped()
                continue
            item = queue.current
            assert item is not None
            number = queue.index + 1
            if shown != (number, item.uid, len(store.own)):  # a new query (or the same one again)
                shown = (number, item.uid, len(store.own))
                minutes, seconds = divmod(int(now() - started), 60)
                existing = store.label_for(item.uid)
                note = f", labelled {existing.vad} (a new answer replaces it)" if existing else ""
                say(
                    f"\nquery {number} of {queue.total} · {queue.labelled} labelled · "
                    f"{minutes:02d}:{seconds:02d} · {item.trajectory.duration_s:.1f} s motion{note}"
                )
                future = motions.request(item, number)
                if future is not None:
                    try:
                        say(f"  motion: {future.result()}")
                    except VadError as error:
                        say(f"  motion: not available ({error})")
                upcoming = queue.upcoming
                if upcoming is not None:
                    motions.request(upcoming, queue.items.index(upcoming) + 1)
            line = ask("V, A, D or words > ")
            if line is None:
                return
            text = line.strip()
            if not text:
                continue
            command = COMMANDS.get(text.lower())
            if command == "quit":
                return
            if command == "help":
                say(HELP)
                continue
            if command == "skip":
                queue.skip()
                continue
            if command == "back":
                if not queue.back():
                    say("  already at the first query")
                continue
            if command == "undo":
                _undo(queue, say)
                continue
            if command == "motion":
                again = motions.request(item, number, again=True)
                say(
                    f"  motion: {again.result()}"
                    if again is not None
                    else "  motion files are off (--motion none)"
                )
                continue
            _answer(queue, item, _unquote(text), text_to_vad=text_to_vad, ask=ask, say=say)
    finally:
        motions.close()


def _unquote(text: str) -> str:
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
        try:
            return " ".join(shlex.split(text))
        except ValueError:
            return text[1:-1]
    return text


def _undo(queue: LabelQueue, say: Callable[[str], None]) -> None:
    removed = queue.undo()
    if removed is None:
        say("  nothing to undo")
    else:
        say(f"  removed the label {removed.vad} of query {queue.index + 1}; saved")


def _answer(
    queue: LabelQueue,
    item: StoredTrajectory,
    text: str,
    *,
    text_to_vad: TextToVad,
    ask: Callable[[str], str | None],
    say: Callable[[str], None],
) -> None:
    store = queue.store
    try:
        numbers = try_numbers(text)
    except InvalidInputError as error:
        say(f"  {error}")
        return
    if numbers is not None:
        queue.accept(make_label(item.uid, numbers, labeller=store.labeller, source="human"))
        say(f"  saved {numbers} ({queue.labelled} of {queue.total})")
        return
    from lexicon.text import single_word

    if single_word(text) is None and not _SENTENCE_MODEL_READY:
        say("  mapping the sentence… (the first one loads the sentence model: a few seconds)")
    try:
        mapped, backend = text_to_vad(text)
    except VadError as error:
        say(f"  {error}")
        return
    if single_word(text) is None:
        _SENTENCE_MODEL_READY.append(True)
    say(f"  {text!r} → {mapped}  [{backend}]")
    while True:
        reply = ask("  accept? Enter/y yes, n no, or V, A, D instead > ")
        if reply is None:
            return
        reply = reply.strip()
        if reply.lower() in ("", "y", "yes"):
            label = make_label(
                item.uid, mapped, labeller=store.labeller, source="language", text=text, text_backend=backend
            )
            queue.accept(label)
            say(f"  saved {mapped} ({queue.labelled} of {queue.total})")
            return
        if reply.lower() in ("n", "no"):
            say("  dropped")
            return
        try:
            numbers = try_numbers(reply)
        except InvalidInputError as error:
            say(f"  {error}")
            continue
        if numbers is None:
            say("  answer Enter/y, n, or three numbers")
            continue
        label = make_label(
            item.uid,
            numbers,
            labeller=store.labeller,
            source="human",
            text=text,
            text_backend=f"{backend}; adjusted by hand",
        )
        queue.accept(label)
        say(f"  saved {numbers} ({queue.labelled} of {queue.total})")
        return
