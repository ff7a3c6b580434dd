"""The autosaving label store and the query queue shared by the textual app and the plain mode.

The output labels file is the input session (its trajectories and any labels it already had) plus the
labels given here, with one ``label`` history entry. It is rewritten after *every* accepted label and
every undo through ``write_session``: the session is written to a temporary file in the output's folder,
flushed to disk (``fsync``), renamed over the output (``os.replace``, atomic) and the folder is synced
(``vadcli.atomic``), so a crash, Ctrl-C, a closed terminal or a power cut leaves either the previous
complete file or the new one.

Saving happens in the calling thread (plain mode: the next prompt appears only once the label is on
disk), or, after ``save_in_background()`` (the app), in one writer thread, so that the next query
appears at once however large the session; ``flush``/``close`` wait for it, and a failed save is kept
in ``save_error`` (the next change writes everything again).

Resume: when the output already exists and holds the same trajectories as the input (same uids in the
same order), its labels are taken back and the queue starts at the first query without one. Labels
there by another labeller are not mixed with this one's unless asked for (``add_labeller``).

One writer per output: the store holds the output's lock (``vadcli.locks``) from ``open`` to
``close``; a second labeller on the same output is refused at once, naming the first.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from vadcli.errors import OutputError, PreconditionError
from vadcli.locks import OutputLock, acquire
from vadcli.session.io import load_session, write_session
from vadcli.session.model import Label, Session, StoredTrajectory, now_iso

INTERACTIVE_SOURCES = ("human", "language")
"""Sources of the labels a person gives here: numbers (sliders or typed) and mapped words."""


def _signature(label: Label) -> tuple[str, str, str, str, tuple[float, float, float]]:
    return (label.trajectory, label.labeller, label.time, label.source, tuple(label.vad.as_array().tolist()))


def _check_writable(path: Path) -> None:
    """Fail now, before anyone labels, if ``path``'s folder is missing or read-only."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{path}: folder {folder} does not exist")
    try:
        handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".check", dir=folder)
    except OSError as error:
        raise OutputError(f"{path}: cannot write in {folder} ({error.strerror or error})") from None
    os.close(handle)
    os.unlink(name)


@dataclass
class LabelStore:
    """Labels of one labelling run, saved to ``output_path`` after every change.

    ``base`` is the input session; ``own`` are the labels given in this output (resumed ones first,
    then this run's, in the order given; undo removes from the end).
    """

    base: Session
    output_path: Path
    labeller: str
    queue_uids: tuple[str, ...]
    own: list[Label] = field(default_factory=list)
    history_options: Mapping[str, Any] = field(default_factory=dict)
    argv: Sequence[str] = ()
    parents: Sequence[Mapping[str, Any]] = ()
    session_id: str = ""
    created_at: str = ""
    resumed: int = 0
    """Labels found in an existing output when the store was opened."""
    saves: int = 0
    last_save_s: float = 0.0
    saved_labels: int = 0
    """How many of ``own`` the output file held after the last completed save."""
    _saver: _BackgroundSaver | None = field(default=None, repr=False)
    _output_lock: OutputLock | None = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    # ------------------------------------------------------------------------------- opening
    @classmethod
    def open(
        cls,
        input_path: str | Path,
        output_path: str | Path,
        *,
        labeller: str,
        relabel: bool = False,
        mode: str = "app",
        argv: Sequence[str] = (),
        add_labeller: bool = False,
    ) -> LabelStore:
        """Take the output's lock, read the input and the output if it exists (to resume); nothing is
        written yet. ``add_labeller``: resume an output holding another labeller's labels."""
        if str(output_path) == "-":
            raise OutputError("interactive labelling saves after every label; give a file with -o, not '-'")
        output = Path(output_path)
        loaded = load_session(input_path)
        if str(input_path) != "-" and output.exists() and os.path.samefile(input_path, output):
            raise OutputError(f"{output}: refusing to overwrite the input file; choose another output path")
        base = loaded.session
        if not base.trajectories:
            raise PreconditionError(f"{loaded.path}: holds no trajectories to label")
        done = {label.trajectory for label in base.labels}
        queue = tuple(t.uid for t in base.trajectories if relabel or t.uid not in done)
        if not queue:
            raise PreconditionError(f"{loaded.path}: every trajectory is already labelled (use --relabel)")
        store = cls(
            base=base,
            output_path=output,
            labeller=labeller,
            queue_uids=queue,
            history_options={"labeller": labeller, "interactive": mode, "relabel": relabel},
            argv=tuple(argv),
            parents=(loaded.parent_record(),),
        )
        _check_writable(output)
        store._output_lock = acquire(output, labeller=labeller)
        try:
            if output.exists():
                store._resume(load_session(output).session, add_labeller=add_labeller)
        except BaseException:
            store.close()
            raise
        return store

    def _resume(self, previous: Session, *, add_labeller: bool = False) -> None:
        mine = [t.uid for t in self.base.trajectories]
        theirs = [t.uid for t in previous.trajectories]
        if mine != theirs:
            raise OutputError(
                f"{self.output_path}: exists but holds other trajectories ({len(theirs)}) than the input "
                f"({len(mine)}); choose another output path to start afresh"
            )
        inherited = {_signature(label) for label in self.base.labels}
        queued = set(self.queue_uids)
        self.own = [
            label
            for label in previous.labels
            if _signature(label) not in inherited and label.trajectory in queued
        ]
        others = sorted({label.labeller for label in self.own if label.labeller != self.labeller})
        if others and not add_labeller:
            names = ", ".join(repr(name) for name in others)
            raise OutputError(
                f"{self.output_path}: holds labels by {names}; resuming as {self.labeller!r} would mix "
                "two people's labels (add --add-labeller to do so, or choose another output)"
            )
        self.session_id = previous.session_id
        self.created_at = previous.created_at
        self.resumed = len(self.own)
        self.saved_labels = len(self.own)

    # ------------------------------------------------------------------------------- queries
    @property
    def items(self) -> list[StoredTrajectory]:
        by_uid = {t.uid: t for t in self.base.trajectories}
        return [by_uid[uid] for uid in self.queue_uids]

    def label_for(self, uid: str) -> Label | None:
        """The label given here for a trajectory (the latest one), if any."""
        for label in reversed(self.own):
            if label.trajectory == uid:
                return label
        return None

    @property
    def labelled_uids(self) -> set[str]:
        return {label.trajectory for label in self.own}

    def session(self) -> Session:
        """The output session as it is now."""
        session = self.base.renewed()
        if self.session_id:
            session = replace(session, session_id=self.session_id, created_at=self.created_at)
        options = {**self.history_options, "count": len(self.own)}
        return session.with_labels(self.own).with_history(
            "label", argv=self.argv, options=options, parents=self.parents
        )

    # ------------------------------------------------------------------------------- changes
    def save(self) -> None:
        """Write the output now (in this thread)."""
        start = time.perf_counter()
        session = self.session()
        write_session(session, self.output_path)
        self._saved(session, time.perf_counter() - start)

    def _saved(self, session: Session, seconds: float) -> None:
        with self._lock:
            if not self.session_id:
                self.session_id, self.created_at = session.session_id, session.created_at
            self.saves += 1
            self.last_save_s = seconds
            self.saved_labels = len(session.labels) - len(self.base.labels)

    def _commit(self, rollback: list[Label]) -> None:
        if self._saver is None:
            try:
                self.save()
            except OutputError:
                self.own = rollback
                raise
        else:
            self._saver.submit(self.session())

    def add(self, label: Label) -> None:
        """Record ``label`` (replacing an earlier one for the same trajectory) and save it at once."""
        if label.trajectory not in self.queue_uids:
            raise PreconditionError(f"trajectory {label.trajectory} is not one of this run's queries")
        previous = list(self.own)
        self.own = [old for old in self.own if old.trajectory != label.trajectory]
        self.own.append(label)
        self._commit(previous)

    def undo(self) -> Label | None:
        """Remove the last label given by this labeller and save; returns it (None if there is none)."""
        for index in range(len(self.own) - 1, -1, -1):
            if self.own[index].labeller == self.labeller:
                previous = list(self.own)
                removed = self.own.pop(index)
                self._commit(previous)
                return removed
        return None

    # ------------------------------------------------------------------------------- background
    def save_in_background(self) -> None:
        """From now on ``add`` and ``undo`` return at once and a writer thread saves (see ``flush``)."""
        if self._saver is None:
            self._saver = _BackgroundSaver(self)

    @property
    def saving(self) -> bool:
        """A save is queued or being written."""
        return self._saver is not None and self._saver.busy

    @property
    def save_error(self) -> OutputError | None:
        return None if self._saver is None else self._saver.error

    def flush(self, timeout: float | None = None) -> None:
        """Wait until every change is on disk; raise the last save error, if the last save failed."""
        if self._saver is not None:
            self._saver.wait(timeout)
            if self._saver.error is not None:
                raise self._saver.error

    def close(self) -> None:
        """Flush, stop the writer thread and give back the output's lock."""
        try:
            if self._saver is not None:
                try:
                    self.flush()
                finally:
                    self._saver.stop()
                    self._saver = None
        finally:
            if self._output_lock is not None:
                self._output_lock.release()
                self._output_lock = None


class _BackgroundSaver:
    """One writer thread; each submitted session holds every label so far, so only the newest is written."""

    def __init__(self, store: LabelStore) -> None:
        self.store = store
        self.error: OutputError | None = None
        self._latest: Session | None = None
        self._writing = False
        self._stopping = False
        self._condition = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="vad-label-saver", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        with self._condition:
            return self._writing or self._latest is not None

    def submit(self, session: Session) -> None:
        with self._condition:
            self._latest = session
            self._condition.notify_all()

    def wait(self, timeout: float | None = None) -> None:
        with self._condition:
            self._condition.wait_for(lambda: not self._writing and self._latest is None, timeout)

    def stop(self) -> None:
        with self._condition:
            self._stopping = True
            self._condition.notify_all()
        self._thread.join()

    def _run(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: self._latest is not None or self._stopping)
                if self._latest is None:
                    return
                session, self._latest = self._latest, None
                self._writing = True
            start = time.perf_counter()
            try:
                write_session(session, self.store.output_path)
                error = None
            except OutputError as failure:
                error = failure
            if error is None:
                self.store._saved(session, time.perf_counter() - start)
            with self._condition:
                self.error = error
                self._writing = False
                self._condition.notify_all()


def make_label(
    uid: str, vad: Any, *, labeller: str, source: str = "human", text: str = "", text_backend: str = ""
) -> Label:
    return Label(
        trajectory=uid,
        vad=vad,
        source=source,
        labeller=labeller,
        time=now_iso(),
        text=text,
        text_backend=text_backend,
    )


class LabelQueue:
    """Where the person is: a cursor over the store's queries, with skip, back and undo.

    Accepting moves to the next query without a label after the cursor (wrapping around to skipped
    ones only when none is left after it); ``done`` is true when the cursor has passed the end.
    """

    def __init__(self, store: LabelStore) -> None:
        self.store = store
        self.items = store.items
        self.index = self._next_unlabelled(0, wrap=True)
        self.skipped: set[str] = set()

    @property
    def total(self) -> int:
        return len(self.items)

    @property
    def labelled(self) -> int:
        return len(self.store.labelled_uids & {t.uid for t in self.items})

    @property
    def done(self) -> bool:
        return self.index >= self.total

    @property
    def current(self) -> StoredTrajectory | None:
        return None if self.done else self.items[self.index]

    @property
    def upcoming(self) -> StoredTrajectory | None:
        """The query that accepting the current one would move to (for preparing its animation)."""
        if self.done:
            return None
        index = self._next_unlabelled(self.index + 1, wrap=False, exclude=self.items[self.index].uid)
        return None if index >= self.total else self.items[index]

    def _next_unlabelled(self, start: int, *, wrap: bool, exclude: str | None = None) -> int:
        done = self.store.labelled_uids
        for index in range(start, self.total):
            if self.items[index].uid not in done and self.items[index].uid != exclude:
                return index
        if wrap:
            for index in range(0, min(start, self.total)):
                if self.items[index].uid not in done and self.items[index].uid != exclude:
                    return index
        return self.total

    def accept(self, label: Label) -> None:
        self.store.add(label)
        self.skipped.discard(label.trajectory)
        self.index = self._next_unlabelled(self.index + 1, wrap=False)

    def skip(self) -> None:
        if not self.done:
            self.skipped.add(self.items[self.index].uid)
            self.index += 1

    def back(self) -> bool:
        if self.index == 0:
            return False
        self.index -= 1
        return True

    def undo(self) -> Label | None:
        removed = self.store.undo()
        if removed is not None:
            uids = [t.uid for t in self.items]
            self.index = uids.index(removed.trajectory)
        return removed

    def restart_skipped(self) -> bool:
        """After the end: go to the first query still without a label (a skipped one)."""
        index = self._next_unlabelled(0, wrap=False)
        if index >= self.total:
            return False
        self.index = index
        return True
