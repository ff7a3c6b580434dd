"""The full-screen human evaluation (textual): the same motion view as the labeller, then a Likert
scale (1..7, "is this more B than A?") or a top-1 / top-2 choice, answered with digits and Enter.

Each answer is appended to the ``AnswerLog`` (fsynced) the moment it is confirmed.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import threading
import time
from asyncio import Future
from collections.abc import Callable, Sequence
from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.widgets import Static

from vadcli.console import printable
from vadcli.errors import InvalidInputError
from vadcli.labeller.motion_app import FRAME_CSS, MotionApp
from vadcli.labeller.questions import LIKERT_POINTS, Answer, AnswerLog, Question, choice_answer, likert_answer
from vadcli.labeller.terminal_render import DEFAULT_FPS, AnimationPreparer, TerminalAnimation, preferred_rows
from vadcli.labeller.widgets import call_in_app, playback_bindings

EVAL_HELP = """[b]vad evaluate — human[/b]

[b]Motion[/b]   space pause / play · r replay · + / - speed · , / . one frame back / on
[b]Likert[/b]   1 … 7: 1 = clearly the first emotion · 4 = equal or unsure · 7 = clearly the second
[b]Choice[/b]   the number of the emotion shown most, then of the one shown second most
[b]Answer[/b]   Enter confirms · Backspace clears · ? help · q or Ctrl-C quit (answers so far are kept)

Press any key to close this help."""


class EvaluationApp(MotionApp):
    TITLE = "vad evaluate"
    CSS = (
        FRAME_CSS
        + """
    #question { height: 1; padding: 0 1; text-style: bold; }
    #choices { height: 3; padding: 0 1; }
    #status { height: 1; }
    """
    )

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "confirm", "confirm"),
        Binding("backspace", "clear", "clear"),
        *[Binding(str(n), f"pick({n})", str(n), show=False) for n in range(1, 10)],
        *playback_bindings(show_replay=True),
    ]

    def __init__(
        self,
        questions: Sequence[Question],
        log: AnswerLog,
        *,
        evaluator: str = "human",
        preparer: AnimationPreparer | None = None,
        work: Callable[[], None] | None = None,
        fps: float = DEFAULT_FPS,
    ) -> None:
        """Ask ``questions``, then exit; or, with ``work``, run ``work`` in a helper thread and ask the
        questions it sends through ``ask`` until it ends."""
        super().__init__()
        self.questions = list(questions)
        self.answer_log = log
        self.evaluator = evaluator
        self._preparer = preparer
        self.fps = fps
        self.work = work
        self.index = 0
        self.picked: list[str] = []
        self.rating: int | None = None
        self.asked_at = time.monotonic()
        self.motion_numbers: dict[str, int] = {}
        self.waiting: list[Future[Answer]] = []
        """Futures of questions sent by ``ask``, answered in order."""
        self.progress = "preparing the evaluation …"
        for question in self.questions:
            self.motion_numbers.setdefault(question.uid, len(self.motion_numbers) + 1)

    def _compose_answer(self) -> ComposeResult:
        yield Static(id="question")
        yield Static(id="choices")

    def _rows_for_width(self, columns: int) -> int | None:
        question = self.current or (self.questions[0] if self.questions else None)
        return preferred_rows(question.trajectory.task.robot, columns) if question is not None else None

    def _help_text(self) -> str:
        return EVAL_HELP

    @property
    def current(self) -> Question | None:
        return self.questions[self.index] if self.index < len(self.questions) else None

    def preparer(self, robot: str) -> AnimationPreparer:
        if self._preparer is None:
            self._preparer = AnimationPreparer(robot, fps=self.fps)
        return self._preparer

    def on_mount(self) -> None:
        self.set_interval(0.1, self._update_bars)
        self.call_after_refresh(self._show, True)
        if self.work is not None:
            threading.Thread(target=self._run_work, name="vad-evaluation", daemon=True).start()

    def _run_work(self) -> None:
        assert self.work is not None
        try:
            self.work()
        finally:
            if self.is_running:
                with contextlib.suppress(RuntimeError, concurrent.futures.CancelledError):  # closed meanwhile
                    self.call_from_thread(self.exit)

    def on_unmount(self) -> None:
        if self._preparer is not None:
            self._preparer.close()
        for future in self.waiting:
            if not future.done():
                future.cancel()

    # ------------------------------------------------------------------------------ questions
    async def ask(self, question: Question) -> Answer:
        """Queue a question from the work thread (through ``call_from_thread``) and wait for its answer."""
        future: Future[Answer] = asyncio.get_running_loop().create_future()
        self.questions.append(question)
        self.waiting.append(future)
        self.motion_numbers.setdefault(question.uid, len(self.motion_numbers) + 1)
        if self.index == len(self.questions) - 1:
            self._show(True)
        return await future

    def show_progress(self, message: str) -> None:
        self.progress = message
        if self.current is None:
            self.view.show_message(message)
            self._status(message)

    def _show(self, new_motion: bool) -> None:
        question = self.current
        self.picked, self.rating = [], None
        if question is None:
            if self.work is None:
                self.exit()
                return
            self.view.show_message(self.progress)
            self.query_one("#question", Static).update("")
            self.query_one("#choices", Static).update("")
            self._update_bars()
            return
        columns, rows = self._cells()
        preparer = self.preparer(question.trajectory.task.robot)
        if new_motion or self.view.animation is None or self.view.animation.key != question.uid:
            future = preparer.request(question.uid, question.trajectory, columns, rows)
            if future.done():
                self.view.show(future.result())
            else:
                self.view.show_message("drawing the motion …")
                future.add_done_callback(
                    lambda done: call_in_app(self, self._motion_ready, question.uid, done)
                )
        for later in self.questions[self.index + 1 :]:
            if later.uid != question.uid:
                preparer.request(later.uid, later.trajectory, columns, rows)
                break
        self.asked_at = time.monotonic()
        self.query_one("#question", Static).update(question.prompt)
        self._update_choices()
        self._update_bars()

    def _motion_ready(self, uid: str, done: concurrent.futures.Future[TerminalAnimation]) -> None:
        question = self.current
        if question is not None and question.uid == uid and not done.cancelled() and done.exception() is None:
            self.view.show(done.result())

    def _update_choices(self) -> None:
        question = self.current
        text = Text()
        if question is None:
            return
        if question.kind == "likert":
            text.append(f"{question.emotion_a:>12}  ", style="bold")
            for point in range(1, LIKERT_POINTS + 1):
                style = "bold reverse rgb(231,111,81)" if self.rating == point else "bold"
                text.append(f" {point} ", style=style)
                text.append("  ")
            text.append(f" {question.emotion_b}", style="bold")
            text.append("\n")
            text.append(
                f"1 = clearly {question.emotion_a} · 4 = equal / unsure · "
                f"{LIKERT_POINTS} = clearly {question.emotion_b}",
                style="dim",
            )
            text.append("\nEnter confirms", style="dim")
        else:
            for number, emotion in enumerate(question.emotions, start=1):
                rank = self.picked.index(emotion) + 1 if emotion in self.picked else 0
                marker = {1: "1st ", 2: "2nd "}.get(rank, "")
                style = "bold reverse rgb(42,157,143)" if rank else "bold"
                text.append(f" {number} {marker}{emotion} ", style=style)
                text.append("  ")
            need = question.needed_choices
            text.append("\n")
            if len(self.picked) < need:
                which = "shown most" if not self.picked else "second most"
                text.append(f"press the number of the emotion {which}", style="dim")
            else:
                text.append("Enter confirms · Backspace changes", style="dim")
        self.query_one("#choices", Static).update(text)

    def _update_bars(self) -> None:
        elapsed = self._elapsed()
        question = self.current
        title = Text()
        title.append("vad evaluate", style="bold")
        title.append(f"  ·  {printable(self.evaluator)}  ·  ")
        if question is not None:
            title.append(f"question {self.index + 1} of {len(self.questions)}", style="bold")
            title.append(f"  ·  motion {self.motion_numbers[question.uid]} of {len(self.motion_numbers)}")
        title.append(f"  ·  {elapsed}  ·  ")
        title.append(f"✓ saved: {len(self.answer_log.answers)} answers", style="green")
        self._show_bars(title)

    # ------------------------------------------------------------------------------ answering
    def action_pick(self, number: int) -> None:
        question = self.current
        if question is None:
            return
        if question.kind == "likert":
            if number > LIKERT_POINTS:
                self._status(f"ratings go from 1 to {LIKERT_POINTS}", error=True)
                return
            self.rating = number
        else:
            if number > len(question.emotions):
                self._status(f"choose from 1 to {len(question.emotions)}", error=True)
                return
            emotion = question.emotions[number - 1]
            if len(self.picked) >= question.needed_choices:
                self.picked = []
            if emotion in self.picked:
                self._status("pick a different emotion for the second place", error=True)
                return
            self.picked.append(emotion)
        self._status("")
        self._update_choices()

    def action_clear(self) -> None:
        if self.picked:
            self.picked.pop()
        self.rating = None
        self._update_choices()

    def action_confirm(self) -> None:
        question = self.current
        if question is None:
            return
        seconds = time.monotonic() - self.asked_at
        try:
            if question.kind == "likert":
                if self.rating is None:
                    raise InvalidInputError(f"press a number from 1 to {LIKERT_POINTS} first")
                answer = likert_answer(question, self.rating, evaluator=self.evaluator, seconds=seconds)
            else:
                answer = choice_answer(question, self.picked, evaluator=self.evaluator, seconds=seconds)
        except InvalidInputError as error:
            self._status(str(error), error=True)
            return
        self.answer_log.append(answer)
        if self.work is not None and self.index < len(self.waiting) and not self.waiting[self.index].done():
            self.waiting[self.index].set_result(answer)  # the work thread goes on
        self.index += 1
        following = self.current
        self._status("saved")
        self._show(following is None or following.uid != question.uid)
