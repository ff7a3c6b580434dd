"""The human labeller: label store and queue, the textual app (headless pilot), the plain mode, a real
process killed with SIGKILL, human evaluation, terminal rendering and MP4 export."""

from __future__ import annotations

import asyncio
import contextlib
import io
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robots.vacuumbot import VacuumBot
from vadcli.errors import Interrupted, OutputError, PreconditionError, UnknownWordError
from vadcli.evaluation import EvaluationItem
from vadcli.labeller.human_eval import HumanEvaluator, parse_choices
from vadcli.labeller.language import WordLexiconTextToVad
from vadcli.labeller.questions import AnswerLog, Question, evaluation_questions, random_order
from vadcli.labeller.store import LabelQueue, LabelStore, make_label
from vadcli.labeller.terminal_render import (
    AnimationPreparer,
    build_animation,
    drawer_for,
    image_to_cells,
)
from vadcli.session.io import read_session, write_session
from vadcli.session.model import Label, ModelRecord, Session, StoredTrajectory
from vadcli.types import VAD, Task, Trajectory

ROBOT = VacuumBot()
HAPPY = VAD(0.9, 0.8, 0.7)


def fake_text_to_vad(text: str) -> tuple[VAD, str]:
    """A deterministic mapping for tests: 'happy ...' phrases are HAPPY, 'sad' is its opposite."""
    words = text.lower().split()
    if "happy" in words:
        return HAPPY, "test-map"
    if "sad" in words:
        return VAD(-0.9, -0.8, -0.7), "test-map"
    raise UnknownWordError(f"{text!r} is not known to the test mapping")


def vacuumbot_trajectory(index: int, steps: int = 10) -> Trajectory:
    """A short (2 s) motion from x = 200 + 60 i to the dust at 800, with jumps and an arm swing."""
    task = ROBOT.make_task(200.0 + 60.0 * index, 800.0)
    t = np.linspace(0.0, 1.0, steps + 1)
    states = np.zeros((steps + 1, 6))
    states[:, 0] = 200.0 + 60.0 * index + (600.0 - 60.0 * index) * t
    states[:, 1] = math.pi / 2 - 0.6 * np.sin(t * math.pi * (index + 1))
    states[:, 2] = np.maximum(0.0, 60.0 * np.sin(t * 2 * math.pi * (index + 1)))
    return Trajectory(task=task, states=states, controls=np.zeros((steps, 3)), dts=np.full(steps, 0.2))


def make_session(count: int, *, labelled: int = 0) -> Session:
    items = []
    for index in range(count):
        trajectory = vacuumbot_trajectory(index)
        items.append(StoredTrajectory(trajectory=trajectory, features=ROBOT.features(trajectory), round=0))
    session = Session(robot="vacuumbot", robot_spec=ROBOT.spec.as_dict()).with_trajectories(items)
    if labelled:
        session = session.with_labels(
            Label(trajectory=item.uid, vad=VAD(0.0, 0.0, 0.0)) for item in session.trajectories[:labelled]
        )
    return session


@pytest.fixture
def queries(tmp_path: Path) -> Path:
    path = tmp_path / "queries.h5"
    write_session(make_session(4), path)
    return path


def close(a: VAD, b: VAD) -> bool:
    return bool(np.allclose(a.as_array(), b.as_array(), atol=1e-9))


# ------------------------------------------------------------------------------------ the store
def test_store_saves_every_label_and_resumes(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.h5"
    store = LabelStore.open(queries, out, labeller="ann")
    queue = LabelQueue(store)
    uids = [item.uid for item in queue.items]
    assert not out.exists()
    queue.accept(make_label(uids[0], VAD(0.1, 0.2, 0.3), labeller="ann"))
    assert [label.trajectory for label in read_session(out).labels] == [uids[0]]
    queue.accept(make_label(uids[1], VAD(-0.5, 0.0, 1.0), labeller="ann"))
    assert len(read_session(out).labels) == 2
    removed = queue.undo()
    assert removed is not None and removed.trajectory == uids[1] and queue.index == 1
    assert [label.trajectory for label in read_session(out).labels] == [uids[0]]
    assert not list(tmp_path.glob(".labels.h5.*")), "no temporary file is left behind"

    again = LabelStore.open(queries, out, labeller="ann")
    resumed = LabelQueue(again)
    assert again.resumed == 1 and resumed.index == 1 and resumed.labelled == 1
    session = read_session(out)
    assert session.history[-1]["command"] == "label"
    assert session.history[-1]["options"]["labeller"] == "ann"
    assert session.history[-1]["parents"][0]["path"] == str(queries)


def test_store_keeps_input_labels_and_queues_only_unlabelled(tmp_path: Path) -> None:
    source = tmp_path / "partly.h5"
    write_session(make_session(3, labelled=1), source)
    out = tmp_path / "out.h5"
    store = LabelStore.open(source, out, labeller="ann")
    queue = LabelQueue(store)
    assert queue.total == 2
    queue.accept(make_label(queue.items[0].uid, VAD(0.5, 0.5, 0.5), labeller="ann"))
    labels = read_session(out).labels
    assert len(labels) == 2 and labels[0].source == "simulated" and labels[1].labeller == "ann"
    assert LabelStore.open(source, out, labeller="ann").resumed == 1
    assert LabelQueue(LabelStore.open(source, out, labeller="ann", relabel=True)).total == 3


def test_store_refuses_other_trajectories_and_the_input(queries: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    write_session(make_session(2), other)
    with pytest.raises(OutputError, match="other trajectories"):
        LabelStore.open(queries, other, labeller="ann")
    with pytest.raises(OutputError, match="input"):
        LabelStore.open(queries, queries, labeller="ann")
    with pytest.raises(OutputError, match="does not exist"):
        LabelStore.open(queries, tmp_path / "missing" / "o.h5", labeller="ann")
    done = tmp_path / "done.h5"
    write_session(make_session(2, labelled=2), done)
    with pytest.raises(PreconditionError, match="already labelled"):
        LabelStore.open(done, tmp_path / "x.h5", labeller="ann")


def test_queue_skip_back_and_wrap_to_skipped(queries: Path, tmp_path: Path) -> None:
    queue = LabelQueue(LabelStore.open(queries, tmp_path / "o.h5", labeller="ann"))
    uids = [item.uid for item in queue.items]
    queue.skip()
    assert queue.index == 1 and queue.upcoming is not None and queue.upcoming.uid == uids[2]
    queue.accept(make_label(uids[1], VAD(0, 0, 0), labeller="ann"))
    queue.accept(make_label(uids[2], VAD(0, 0, 0), labeller="ann"))
    queue.accept(make_label(uids[3], VAD(0, 0, 0), labeller="ann"))
    assert queue.done and queue.labelled == 3
    assert queue.back() and queue.current is not None and queue.current.uid == uids[3]
    queue.accept(make_label(uids[3], VAD(1, 1, 1), labeller="ann"))  # replaces, does not duplicate
    assert queue.done and len(queue.store.own) == 3
    assert queue.restart_skipped() and queue.current is not None and queue.current.uid == uids[0]


def test_background_saver_flushes(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "bg.h5"
    store = LabelStore.open(queries, out, labeller="ann")
    store.save_in_background()
    queue = LabelQueue(store)
    for item in queue.items[:3]:
        queue.accept(make_label(item.uid, VAD(0.25, 0.5, 0.75), labeller="ann"))
    store.close()
    assert len(read_session(out).labels) == 3 and store.saved_labels == 3 and not store.saving


# ------------------------------------------------------------------------------------ the app
def run_app(queue: LabelQueue, script, size: tuple[int, int] = (90, 28), fps: float = 10.0):  # type: ignore[no-untyped-def]
    """Run the labeller headless under textual's pilot (fewer frames per second than the default, so the
    pilot, which waits for the app to be idle after each key, is quick)."""
    from vadcli.labeller.app import LabellerApp

    app = LabellerApp(
        queue,
        robot="vacuumbot",
        text_to_vad=fake_text_to_vad,
        input_name="queries.h5",
        preparer=AnimationPreparer("vacuumbot", fps=fps),
    )

    async def main() -> None:
        async with app.run_test(size=size) as pilot:
            await pilot.pause(0.05)
            await script(app, pilot)

    asyncio.run(main())
    return app


async def settle(app, pilot) -> None:  # type: ignore[no-untyped-def]
    await app.workers.wait_for_complete()
    await pilot.pause(0.05)


def test_app_sliders_phrase_undo_quit_then_resume(queries: Path, tmp_path: Path) -> None:
    pytest.importorskip("textual")
    out = tmp_path / "labels.h5"
    store = LabelStore.open(queries, out, labeller="ann", mode="app")
    store.save_in_background()
    queue = LabelQueue(store)
    uids = [item.uid for item in queue.items]

    async def first_run(app, pilot) -> None:  # type: ignore[no-untyped-def]
        # Query 1 by sliders: V +0.10, A -0.05, D +1.
        await pilot.press("right", "right", "down", "left", "down", "end", "enter")
        await settle(app, pilot)
        # Query 2 by a phrase: the mapped VAD is shown on the sliders before it is accepted.
        await pilot.press("slash", *"a happy", "enter")
        await settle(app, pilot)
        assert close(app.sliders_vad(), HAPPY) and queue.index == 1, "mapped, not accepted yet"
        assert "test-map" in str(app.query_one("#status").render())
        await pilot.press("enter")
        await settle(app, pilot)
        # Query 3 by sliders, then undo it: it comes back with its values on the sliders.
        await pilot.press("left", "enter")
        await settle(app, pilot)
        assert queue.index == 3
        await pilot.press("u")
        await settle(app, pilot)
        assert queue.index == 2 and close(app.sliders_vad(), VAD(-0.05, 0.0, 0.0))
        await pilot.press("q")

    app = run_app(queue, first_run)
    store.close()
    labels = read_session(out).labels
    assert [label.trajectory for label in labels] == uids[:2]
    assert close(labels[0].vad, VAD(0.1, -0.05, 1.0)) and labels[0].source == "human"
    assert close(labels[1].vad, HAPPY) and labels[1].source == "language"
    assert labels[1].text == "a happy" and labels[1].text_backend == "test-map"
    assert all(label.labeller == "ann" for label in labels)
    # One recorded transition per query shown (the first, three answers forward, one undo back); how
    # fast they are is measured by `make bench` (benchmarks/bench_labeller.py), not asserted here.
    assert len(app.transitions_ms) == 5 and all(t >= 0.0 for t in app.transitions_ms)

    # Run the same thing again: it resumes at query 3.
    store = LabelStore.open(queries, out, labeller="ann", mode="app")
    store.save_in_background()
    queue = LabelQueue(store)
    assert store.resumed == 2 and queue.index == 2

    async def second_run(app, pilot) -> None:  # type: ignore[no-untyped-def]
        assert "query 3 of 4" in str(app.query_one("#title").render())
        assert "resumed" in str(app.query_one("#status").render())
        # Three numbers typed in the text box are a label as they are.
        await pilot.press("slash", *".3 -1 .5")
        assert queue.index == 2
        await pilot.press("enter")
        await settle(app, pilot)
        await pilot.press("home", "enter")  # query 4: V = -1
        await settle(app, pilot)
        assert queue.done
        assert "All 4 queries are labelled" in " ".join(app.view.message)
        await pilot.press("q")

    run_app(queue, second_run)
    store.close()
    labels = read_session(out).labels
    assert [label.trajectory for label in labels] == uids
    assert close(labels[2].vad, VAD(0.3, -1.0, 0.5)) and labels[2].source == "human"
    assert close(labels[3].vad, VAD(-1.0, 0.0, 0.0))

    # `vad train` gathers its data exactly like this (merge_sessions, then labelled()).
    from vadcli.session.model import merge_sessions

    pairs = merge_sessions([read_session(out)]).labelled()
    assert [item.uid for item, _ in pairs] == uids and all(item.features.shape[1] == 8 for item, _ in pairs)


def test_app_words_box_keeps_letters_and_unknown_words_are_errors(queries: Path, tmp_path: Path) -> None:
    pytest.importorskip("textual")
    store = LabelStore.open(queries, tmp_path / "o.h5", labeller="ann")
    queue = LabelQueue(store)

    async def script(app, pilot) -> None:  # type: ignore[no-untyped-def]
        await pilot.press("slash", *"sub quiet", "enter")
        await settle(app, pilot)
        assert queue.index == 0 and queue.labelled == 0
        assert "not known" in str(app.query_one("#status").render())
        await pilot.press("escape", "s")  # out of the box, s skips
        assert queue.index == 1
        await pilot.press("b")
        assert queue.index == 0
        await pilot.press("question_mark")
        await pilot.pause(0.05)
        assert type(app.screen).__name__ == "HelpScreen"
        await pilot.press("x")
        await pilot.pause(0.05)
        assert type(app.screen).__name__ != "HelpScreen"
        await pilot.resize_terminal(120, 30)  # the motion is drawn again at the new size
        for _ in range(50):
            await pilot.pause(0.05)
            if app.view.animation is not None and app.view.animation.columns == 120:
                break
        assert app.view.animation is not None and app.view.animation.columns == 120
        await pilot.press("ctrl+c")

    run_app(queue, script)
    assert not (tmp_path / "o.h5").exists()


class RecordingPreparer(AnimationPreparer):
    """An AnimationPreparer that remembers, for each animation the app shows, whether its build had
    been requested (in the background) before the app asked for it, and whether it was finished."""

    def __init__(self, robot: str, *, fps: float) -> None:
        super().__init__(robot, fps=fps)
        self.requested: list[str] = []
        self.shown: list[tuple[str, bool, bool]] = []
        """(uid, requested before it was shown, built before it was shown)"""

    def request(self, key: str, trajectory: Trajectory, columns: int, rows: int):  # type: ignore[no-untyped-def]
        self.requested.append(key)
        return super().request(key, trajectory, columns, rows)

    def get(self, key: str, trajectory: Trajectory, columns: int, rows: int):  # type: ignore[no-untyped-def]
        self.shown.append((key, key in self.requested, self.ready(key, columns, rows)))
        return super().get(key, trajectory, columns, rows)


def test_app_plays_the_motion_and_prepares_the_next_query_before_it_is_asked_for(
    queries: Path, tmp_path: Path
) -> None:
    """Values, not timings (the redraw rate and the next-query latency are in `make bench`:
    benchmarks/bench_labeller.py): the view keeps redrawing while a motion plays, and each next query's
    animation is built in the background while the person still looks at the current one."""
    pytest.importorskip("textual")
    from vadcli.labeller.app import LabellerApp

    store = LabelStore.open(queries, tmp_path / "o.h5", labeller="ann")
    store.save_in_background()
    queue = LabelQueue(store)
    preparer = RecordingPreparer("vacuumbot", fps=30.0)
    app = LabellerApp(
        queue,
        robot="vacuumbot",
        text_to_vad=fake_text_to_vad,
        input_name="queries.h5",
        preparer=preparer,
    )
    playing: list[int] = []
    upcoming_uids: list[str] = []

    async def wait_for(pilot, predicate) -> bool:  # type: ignore[no-untyped-def]
        for _ in range(400):  # a bound on waiting, not an assertion on time
            if predicate():
                return True
            await pilot.pause(0.05)
        return predicate()

    async def main() -> None:
        async with app.run_test(size=(90, 28)) as pilot:
            await pilot.pause(0.05)
            before = app.view.redraws
            assert await wait_for(pilot, lambda: app.view.redraws >= before + 3)
            playing.append(app.view.redraws - before)
            for _ in range(3):
                upcoming = queue.upcoming
                assert upcoming is not None
                upcoming_uids.append(upcoming.uid)
                columns, rows = app._cells()
                # The next motion is built while this one is on screen, without the person asking.
                assert await wait_for(
                    pilot, lambda u=upcoming, c=columns, r=rows: preparer.ready(u.uid, c, r)
                )
                await pilot.press("enter")
                await pilot.pause(0.05)
                assert app.shown_uid == upcoming.uid
            await pilot.press("q")

    asyncio.run(main())
    store.close()
    assert playing and playing[0] >= 3
    assert len(app.transitions_ms) == 4
    shown_next = [entry for entry in preparer.shown if entry[0] in upcoming_uids]
    assert [uid for uid, _, _ in shown_next][:3] == upcoming_uids
    assert all(requested and built for _, requested, built in shown_next), preparer.shown


# ------------------------------------------------------------------------------------ SIGKILL
def _wait(predicate, timeout: float, master: int, seen: bytearray | None = None) -> bool:  # type: ignore[no-untyped-def]
    """Read the terminal (so the child never blocks on output) until ``predicate()`` or the timeout."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        readable, _, _ = select.select([master], [], [], 0.05)
        if readable:
            with contextlib.suppress(OSError):
                data = os.read(master, 1 << 16)
                if seen is not None:
                    seen.extend(data)
        if predicate():
            return True
    return False


def _labels_on_disk(path: Path) -> int:
    try:
        return len(read_session(path).labels)
    except Exception:  # the file does not exist yet
        return 0


def _spawn_app_in_a_terminal(queries: Path, out: Path, shows: bytes) -> tuple[subprocess.Popen[bytes], int]:
    """The real labeller in a child process whose terminal is a pseudo-terminal (100 x 30)."""
    import fcntl
    import pty
    import struct
    import termios

    code = (
        "from vadcli.labeller.entry import label_interactive; "
        f"label_interactive({str(queries)!r}, {str(out)!r}, labeller='kim')"
    )
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    env = dict(os.environ, TERM="xterm-256color")
    process = subprocess.Popen(
        [sys.executable, "-c", code], stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True
    )
    os.close(slave)
    screen = bytearray()
    assert _wait(lambda: shows in screen, 30.0, master, screen), "the app did not start"
    return process, master


def _end(process: subprocess.Popen[bytes], master: int, how: signal.Signals) -> int:
    try:
        os.kill(process.pid, how)
        return process.wait(timeout=15)
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
        os.close(master)


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_killing_the_real_app_loses_no_label(queries: Path, tmp_path: Path) -> None:
    pytest.importorskip("textual")
    out = tmp_path / "killed.h5"
    process, master = _spawn_app_in_a_terminal(queries, out, b"query 1 of 4")
    os.write(master, b"\x1b[C\x1b[C\r")  # right, right, Enter: V = +0.10
    assert _wait(lambda: _labels_on_disk(out) == 1, 15.0, master)
    os.write(master, b"\x1b[D\r")  # left, Enter: V = -0.05
    assert _wait(lambda: _labels_on_disk(out) == 2, 15.0, master)
    assert _end(process, master, signal.SIGKILL) == -signal.SIGKILL  # between two labels
    labels = read_session(out).labels
    assert [round(label.vad.valence, 6) for label in labels] == [0.1, -0.05]
    assert all(label.labeller == "kim" for label in labels)

    # Resume in a new process; its terminal hangs up as soon as the third answer is taken (the app
    # shows the next query), while its save may still be running.
    process, master = _spawn_app_in_a_terminal(queries, out, b"query 3 of 4")
    os.write(master, b"\x1b[F\r")  # End, Enter: V = +1
    screen = bytearray()
    assert _wait(lambda: b"query 4 of 4" in screen, 30.0, master, screen)
    assert _end(process, master, signal.SIGHUP) == -signal.SIGHUP
    labels = read_session(out).labels
    assert [round(label.vad.valence, 6) for label in labels] == [0.1, -0.05, 1.0]


def test_hangup_waits_for_the_save_in_progress(
    queries: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vadcli.labeller.store as store_module
    from vadcli.labeller.entry import _flush_on_signals

    real_write = store_module.write_session

    def slow_write(session: Session, path: Path) -> None:
        time.sleep(0.4)
        real_write(session, path)

    monkeypatch.setattr(store_module, "write_session", slow_write)
    out = tmp_path / "slow.h5"
    store = LabelStore.open(queries, out, labeller="ann")
    store.save_in_background()
    queue = LabelQueue(store)

    class App:
        exited = False

        def exit(self) -> None:
            self.exited = True

    app = App()
    restore = _flush_on_signals(store, app)
    try:
        queue.accept(make_label(queue.items[0].uid, VAD(0.5, 0.5, 0.5), labeller="ann"))
        assert store.saving and not out.exists()
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs at once, in this thread
        assert app.exited and len(read_session(out).labels) == 1
    finally:
        restore()
        store.close()


def test_sigkill_of_plain_mode_between_labels_loses_nothing(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "plain-killed.h5"
    code = (
        "import sys; from vadcli.labeller.entry import label_interactive; "
        f"label_interactive({str(queries)!r}, {str(out)!r}, labeller='lee', plain=True, motion='none')"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        bufsize=1,
    )
    assert process.stdin is not None and process.stdout is not None

    def read_until(marker: str) -> None:
        seen = ""
        while marker not in seen:
            character = process.stdout.read(1)  # type: ignore[union-attr]
            assert character, f"process ended before {marker!r}: {seen}"
            seen += character

    try:
        read_until("query 1 of 4")
        process.stdin.write("0.1, 0.2, 0.3\n")
        process.stdin.flush()
        read_until("query 2 of 4")  # printed only after the label is on disk
        process.stdin.write("-0.4 0.5 -0.6\n")
        process.stdin.flush()
        read_until("query 3 of 4")
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    labels = read_session(out).labels
    assert [tuple(label.vad.as_array()) for label in labels] == [(0.1, 0.2, 0.3), (-0.4, 0.5, -0.6)]


# ------------------------------------------------------------------------------------ plain mode
def label_plain(
    queries: Path, out: Path, script: str, *, motion: str = "none", motion_dir: Path | None = None
) -> tuple[int, str]:
    """``label_interactive`` in plain mode with ``script`` as its input: (labels saved, what it printed)."""
    from vadcli.labeller.entry import label_interactive

    stdout = io.StringIO()
    count = label_interactive(
        queries,
        out,
        labeller="pat",
        plain=True,
        text_to_vad=fake_text_to_vad,
        stdin=io.StringIO(script),
        stdout=stdout,
        motion=motion,
        motion_dir=motion_dir,
    )
    return count, stdout.getvalue()


def test_plain_mode_driven_by_a_piped_script(queries: Path, tmp_path: Path) -> None:
    script = "\n".join(
        [
            "?",  # help
            "2, 0, 0",  # out of range: refused, asked again
            "0.5, -0.5, 0.25",  # query 1
            "sad",  # query 2: mapped and shown ...
            "n",  # ... and dropped
            "so happy",  # mapped again ...
            "",  # ... and accepted with Enter
            "s",  # skip query 3
            "u",  # undo query 2's label: back at query 2
            "sad",
            "0.1 0.1 0.1",  # numbers instead of the mapped value; the text is kept
            "0, 0, 1",  # query 3 (after undo the cursor moves on from query 2)
            "q",
        ]
    )
    out = tmp_path / "plain.h5"
    count, text = label_plain(queries, out, script + "\n")
    assert "valence must lie in [-1, 1]" in text
    assert "'so happy' → (+0.90, +0.80, +0.70)  [test-map]" in text
    assert "removed the label" in text
    labels = read_session(out).labels
    assert count == 3 and len(labels) == 3
    assert close(labels[0].vad, VAD(0.5, -0.5, 0.25)) and labels[0].source == "human"
    assert close(labels[1].vad, VAD(0.1, 0.1, 0.1)) and labels[1].text == "sad"
    assert labels[1].text_backend == "test-map; adjusted by hand"
    assert close(labels[2].vad, VAD(0.0, 0.0, 1.0))

    # Again: resumes at the one query left; the end of input stops it cleanly, ending the prompt's line.
    count, text = label_plain(queries, out, "")
    assert count == 0 and "resuming: 3 of 4 already labelled" in text
    assert text.endswith("V, A, D or words > \n")


def test_plain_mode_writes_the_motion_as_a_gif(queries: Path, tmp_path: Path) -> None:
    folder = tmp_path / "motions"
    _, text = label_plain(queries, tmp_path / "o.h5", "q\n", motion="gif", motion_dir=folder)
    gifs = sorted(folder.glob("query-001-*.gif"))
    assert len(gifs) == 1 and gifs[0].read_bytes()[:6] == b"GIF89a"
    assert f"motion: {gifs[0]}" in text


def test_word_lexicon_mapping() -> None:
    mapping = WordLexiconTextToVad()
    vad, backend = mapping("Happy!")
    assert vad.valence > 0.5 and backend.startswith("lexicon:warriner")
    with pytest.raises(UnknownWordError, match="phrase"):
        mapping("a lovely day")


# ------------------------------------------------------------------------------------ evaluation
def evaluation_items() -> list[tuple[Trajectory, str]]:
    return [
        (vacuumbot_trajectory(0), "sadness"),
        (vacuumbot_trajectory(1), "joy"),
        (vacuumbot_trajectory(2), "fear"),
    ]


EMOTIONS = ("sadness", "joy", "fear", "confidence")


def test_human_evaluator_plain_answers_in_random_order_and_resumes(tmp_path: Path) -> None:
    questions = evaluation_questions(evaluation_items(), EMOTIONS)
    assert [q.kind for q in questions] == ["likert", "choose"] * 3
    order = random_order(questions, __import__("random").Random(7))
    assert [q.uid for q in order][::2] == [q.uid for q in order][1::2], "a motion's questions stay together"
    answers_path = tmp_path / "answers.jsonl"
    stdout = io.StringIO()
    script = "8\n6\n2 4\n3\nfear joy\n5\n1 1\n1 3\n"
    evaluator = HumanEvaluator(
        plain=True, stdin=io.StringIO(script), stdout=stdout, answers_path=answers_path, seed=7, motion="none"
    )
    answers = evaluator.ask_all(questions)
    assert len(answers) == 6 and "answer a whole number from 1 to 7" in stdout.getvalue()
    assert "pick different emotions" in stdout.getvalue()
    asked = [q.key for q in order]
    ratings = [answers[key].rating for key in asked if key.startswith("likert")]
    rankings = [answers[key].ranking[:2] for key in asked if key.startswith("choose")]
    assert ratings == [6, 3, 5]
    assert rankings == [("joy", "confidence"), ("fear", "joy"), ("sadness", "fear")]
    first = order[0]
    assert evaluator.likert(first.trajectory, first.emotion_a, first.emotion_b) == 6.0
    assert evaluator.choose(order[1].trajectory, EMOTIONS)[:2] == ["joy", "confidence"]

    # A new evaluator with the same answers file asks nothing (empty input) and answers the same.
    printed = io.StringIO()
    again = HumanEvaluator(plain=True, stdin=io.StringIO(""), stdout=printed, answers_path=answers_path)
    assert again.likert(first.trajectory, first.emotion_a, first.emotion_b) == 6.0
    assert len(AnswerLog(answers_path).answers) == 6
    with pytest.raises(Interrupted, match="unanswered"):
        again.likert(first.trajectory, "anger", "patience")
    assert printed.getvalue().endswith("rating 1-7 > "), "the end of input stops it at the prompt"


def test_parse_choices() -> None:
    assert parse_choices("2 4", EMOTIONS) == ["joy", "confidence"]
    assert parse_choices("24", EMOTIONS) == ["joy", "confidence"]
    assert parse_choices("Fear, sadness", EMOTIONS) == ["fear", "sadness"]
    with pytest.raises(Exception, match="1 to 4"):
        parse_choices("5", EMOTIONS)


def test_evaluation_app_headless(tmp_path: Path) -> None:
    pytest.importorskip("textual")
    from vadcli.labeller.eval_app import EvaluationApp

    questions = evaluation_questions(evaluation_items()[:2], EMOTIONS)
    log = AnswerLog(tmp_path / "answers.jsonl")
    app = EvaluationApp(questions, log, evaluator="eve", preparer=AnimationPreparer("vacuumbot", fps=10.0))

    async def main() -> None:
        async with app.run_test(size=(100, 30)) as pilot:
            await pilot.pause(0.05)
            await pilot.press("enter")  # nothing picked: refused
            assert app.index == 0
            await pilot.press("2", "6", "enter")  # the last digit counts
            await pilot.press("3", "3")  # the same emotion twice is refused
            assert app.picked == ["fear"]
            await pilot.press("1", "enter")
            await pilot.press("7", "enter", "2", "enter")  # one emotion is not enough of four
            assert app.index == 3
            await pilot.press("1", "enter")
            await pilot.pause(0.05)

    asyncio.run(main())
    saved = AnswerLog(tmp_path / "answers.jsonl").answers
    by_key = {q.key: saved[q.key] for q in questions}
    values = list(by_key.values())
    assert values[0].rating == 6 and values[1].ranking[:2] == ("fear", "sadness")
    assert values[2].rating == 7 and values[3].ranking[:2] == ("joy", "sadness")
    assert all(answer.evaluator == "eve" for answer in values)


def test_two_emotions_need_one_choice() -> None:
    question = Question.choose(vacuumbot_trajectory(0), ("sadness", "joy"))
    assert question.needed_choices == 1


# ------------------------------------------------------------------------------------ rendering
def test_half_blocks_carry_upper_and_lower_pixels() -> None:
    from PIL import Image

    image = Image.new("RGB", (3, 4), (255, 0, 0))
    image.putpixel((0, 1), (0, 0, 255))
    rows = image_to_cells(image)
    assert len(rows) == 2
    first = rows[0]
    assert sum(len(segment.text) for segment in first) == 3
    assert first[0].text == "▀" and first[0].style is not None
    assert first[0].style.color is not None and first[0].style.color.triplet == (255, 0, 0)
    assert first[0].style.bgcolor is not None and first[0].style.bgcolor.triplet == (0, 0, 255)
    assert first[1].text == "▀▀", "equal neighbouring cells are merged"


@pytest.mark.parametrize("robot", ["vacuumbot", "cassie", "toy"])
def test_every_robot_gets_frames_of_the_asked_size(robot: str) -> None:
    if robot == "vacuumbot":
        trajectory = vacuumbot_trajectory(1)
    else:
        steps = 8
        t = np.linspace(0.0, 1.0, steps + 1)
        states = np.zeros((steps + 1, 12))
        states[:, 0], states[:, 1], states[:, 2] = 2 * t, np.sin(t), 0.9
        params = {"goal": [2.0, 1.0], "cones": [[0.7, 0.2], [1.4, 1.6]]} if robot == "cassie" else {}
        trajectory = Trajectory(Task(robot, params), states, np.zeros((steps, 6)), np.full(steps, 0.1))
    image = drawer_for(robot)(trajectory, 0.3, (90, 30))
    assert image.size == (90, 30) and image.mode == "RGB"
    colours = image.getcolors(maxcolors=1 << 16)
    assert colours is not None and len(colours) > 3, "something is drawn"


def test_animation_frames_and_preparer() -> None:
    trajectory = vacuumbot_trajectory(0)
    animation = build_animation("x", trajectory, drawer_for("vacuumbot"), 40, 8, fps=10.0)
    assert len(animation.frames) == 21 and animation.duration_s == pytest.approx(2.0)
    assert all(len(frame) == 8 for frame in animation.frames)
    assert all(sum(len(s.text) for s in row) == 40 for row in animation.frames[5])
    assert animation.index_at(0.0) == 0 and animation.index_at(0.15) == 1 and animation.index_at(9.0) == 20
    preparer = AnimationPreparer("vacuumbot", fps=10.0)
    future = preparer.request("x", trajectory, 40, 8)
    assert preparer.request("x", trajectory, 40, 8) is future
    assert preparer.get("x", trajectory, 40, 8).frames[3] == animation.frames[3]
    assert preparer.ready("x", 40, 8)
    preparer.close()


def test_write_mp4(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    from vadcli.labeller.video import write_motion, write_mp4

    path = write_mp4(vacuumbot_trajectory(0), tmp_path / "motion.mp4", fps=10.0, hold_s=0.5)
    assert path.read_bytes()[4:8] == b"ftyp"
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames == 21 + 5
    assert write_motion(vacuumbot_trajectory(0), tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------------------------------------------ vad evaluate
def _evaluation_setup(emotions: int = 4) -> tuple[ModelRecord, list[EvaluationItem], list[StoredTrajectory]]:
    model = ModelRecord(
        method="ours", robot="vacuumbot", architecture={}, networks={"vad": {"w": np.zeros(1)}}
    )
    items, stored = [], []
    for index, emotion in enumerate(EMOTIONS[:emotions]):
        trajectory = vacuumbot_trajectory(index)
        items.append(EvaluationItem(emotion, trajectory.task, 0, likert=True, choice=True))
        stored.append(
            StoredTrajectory(trajectory=trajectory, features=ROBOT.features(trajectory), origin="evaluate")
        )
    return model, items, stored


def test_human_evaluation_in_the_app_makes_the_same_metrics_file(tmp_path: Path) -> None:
    """`vadcli.evaluation.score` with a person answering in the app as the simulated human would
    (ratings rounded to whole points): quit after three answers, resume, then the same metrics layout
    and the same Top-1 / Top-2 as the simulated evaluator."""
    pytest.importorskip("textual")
    from vadcli.evaluation import EvaluationOptions, SimulatedEvaluator, score

    model, items, stored = _evaluation_setup()
    simulated = SimulatedEvaluator(ROBOT)
    expected = score(model, items, stored, simulated, 4, 1, 0, EvaluationOptions())
    answers = tmp_path / "answers.jsonl"
    asked: list[str] = []

    def driver(stop_after: int):  # type: ignore[no-untyped-def]
        def drive(app) -> None:  # type: ignore[no-untyped-def]
            async def main() -> None:
                async with app.run_test(size=(90, 28)) as pilot:
                    given = 0
                    for _ in range(300):
                        await pilot.pause(0.02)
                        question = app.current
                        if question is None:
                            if len(asked) == 8:
                                break
                            continue
                        if given == stop_after:
                            await pilot.press("q")
                            break
                        asked.append(question.key)
                        given += 1
                        if question.kind == "likert":
                            rating = simulated.likert(
                                question.trajectory, question.emotion_a, question.emotion_b
                            )
                            await pilot.press(str(round(rating)), "enter")
                        else:
                            first, second = simulated.choose(question.trajectory, question.emotions)[:2]
                            numbers = [str(question.emotions.index(e) + 1) for e in (first, second)]
                            await pilot.press(*numbers, "enter")
                    await pilot.pause(0.1)

            asyncio.run(main())

        return drive

    def evaluate(evaluator: HumanEvaluator):  # type: ignore[no-untyped-def]
        return score(model, items, stored, evaluator, 4, 1, 0, EvaluationOptions())

    human = HumanEvaluator(plain=False, answers_path=answers, evaluator="eve", animation_fps=10.0)
    human._run_app = driver(stop_after=3)  # type: ignore[method-assign]
    with pytest.raises(Interrupted, match="3 answers so far"):
        human.run(evaluate)
    assert len(AnswerLog(answers).answers) == 3

    again = HumanEvaluator(plain=False, answers_path=answers, evaluator="eve", animation_fps=10.0)
    again._run_app = driver(stop_after=99)  # type: ignore[method-assign]
    result = again.run(evaluate)
    assert len(asked) == 8 and len(set(asked)) == 8, "the three saved answers are not asked again"
    assert result.summary.keys() == expected.summary.keys()
    assert result.summary["evaluator"] == "eve"
    for metric in ("top1", "top2"):
        assert result.summary["overall"][metric] == expected.summary["overall"][metric]
    for mine, theirs in zip(result.records, expected.records, strict=True):
        assert mine.offered == theirs.offered and mine.rating == round(theirs.rating or 0)
    assert len(AnswerLog(answers).answers) == 8


def test_human_evaluation_in_plain_mode_through_score(tmp_path: Path) -> None:
    from vadcli.evaluation import EvaluationOptions, score

    model, items, stored = _evaluation_setup(emotions=2)
    # With two emotions "1" answers both kinds: a Likert 1 ("clearly sadness"), or the first offered.
    human = HumanEvaluator(plain=True, stdin=io.StringIO("1\n" * 4), stdout=io.StringIO(), motion="none")
    result = human.run(lambda evaluator: score(model, items, stored, evaluator, 2, 1, 0, EvaluationOptions()))
    qualities = {record.emotion: record.quality for record in result.records}
    assert qualities == {"sadness": 7.0, "joy": 1.0}  # 1 means "clearly sadness": right for sadness only
    assert all(record.choices[0] == record.offered[0] for record in result.records)


def test_the_help_overlay_fits_a_small_terminal_and_scrolls_to_its_last_line(
    queries: Path, tmp_path: Path
) -> None:
    pytest.importorskip("textual")
    from textual.containers import VerticalScroll

    from vadcli.labeller.app import LabellerApp
    from vadcli.labeller.widgets import HelpScreen

    store = LabelStore.open(queries, tmp_path / "o.h5", labeller="ann")
    store.save_in_background()
    app = LabellerApp(LabelQueue(store), robot="vacuumbot", text_to_vad=fake_text_to_vad)
    seen: dict[str, object] = {}

    async def main() -> None:
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("question_mark")
            await pilot.pause(0.1)
            screen = app.screen
            assert isinstance(screen, HelpScreen)
            box = screen.query_one(VerticalScroll)
            seen["region"] = box.region
            seen["lines"] = len(screen.text.splitlines())
            await pilot.press("end")
            await pilot.pause(0.1)
            seen["scrolled"] = (box.scroll_y, box.max_scroll_y)
            await pilot.press("x")  # any other key closes it
            await pilot.pause(0.1)
            seen["closed"] = not isinstance(app.screen, HelpScreen)
            await pilot.press("q")

    asyncio.run(main())
    store.close()
    region = seen["region"]
    assert region.y >= 0 and region.bottom <= 24 and region.right <= 80, region  # type: ignore[attr-defined]
    scroll_y, max_scroll_y = seen["scrolled"]  # type: ignore[misc]
    assert int(seen["lines"]) + 2 > 24 - 2 or max_scroll_y == 0  # type: ignore[call-overload]
    assert scroll_y == max_scroll_y
    assert seen["closed"]
