"""Human evaluation (SPEC §6): a person answers the Likert and top-1 / top-2 questions.

``HumanEvaluator`` implements ``vadcli.evaluation.Evaluator`` — ``likert(trajectory, emotion_a,
emotion_b) -> float`` (1..7, "is this more B than A?") and ``choose(trajectory, emotions) -> list[str]``
(ranked: the emotion shown most first, then the second; the rest follow in the order offered) — in the
textual app or, with ``plain=True`` (or without a terminal), on plain lines.

``vadcli.evaluation.ask`` already puts the questions in a seeded random order and offers the emotions
in a random order; the person sees exactly that. To keep one full-screen session for a whole
evaluation, run it inside ``HumanEvaluator.run``::

    human = HumanEvaluator(answers_path="eval.answers.jsonl", evaluator="alice")
    session, result = human.run(lambda ev: run_result(model, options, evaluator=ev, report=human.reporter()))

In app mode ``run`` shows the app in this (main) thread and runs the evaluation in a helper thread;
each ``likert``/``choose`` call waits for the person's answer in the app, and the reporter's messages
and progress (trajectory optimisation) appear in the app. ``ask_all(questions)`` asks a given list in
one sitting instead (its trajectories shuffled, each trajectory's questions together).

Nothing is lost: every answer is appended to ``answers_path`` (JSON lines, flushed and fsynced) as
soon as it is given; a later run with the same file reuses the answers it holds and asks the rest.
One person at a time: each sitting (``run``, ``ask_all``, a question asked on its own) holds the
answers file's lock (``vadcli.locks``); a second evaluator on the same file is refused, naming the first.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import random
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO, TypeVar

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import Interrupted, InvalidInputError
from vadcli.labeller.questions import (
    LIKERT_POINTS,
    Answer,
    AnswerLog,
    Question,
    choice_answer,
    likert_answer,
    random_order,
)
from vadcli.labeller.terminal_render import DEFAULT_FPS
from vadcli.locks import acquire
from vadcli.types import Trajectory

if TYPE_CHECKING:
    from vadcli.labeller.eval_app import EvaluationApp

Result = TypeVar("Result")


class HumanEvaluator:
    """A person as the evaluator of ``vad evaluate`` (textual app, or plain lines with ``plain=True``)."""

    def __init__(
        self,
        *,
        plain: bool | None = None,
        stdin: TextIO | None = None,
        stdout: TextIO | None = None,
        answers_path: str | Path | None = None,
        evaluator: str = "human",
        seed: int = 0,
        motion: str = "gif",
        motion_dir: str | Path | None = None,
        animation_fps: float = DEFAULT_FPS,
    ) -> None:
        """``plain``: True for plain lines, False for the app, None (default) for the app when both
        streams are terminals. ``motion``/``motion_dir``: how plain mode shows motions (``gif``,
        ``strip`` or ``none``). ``animation_fps``: frames per second drawn for the app's animations."""
        self.name = evaluator
        """Recorded as the evaluator of the results (``Evaluator.name``)."""
        self.rng = random.Random(seed)
        self.log = AnswerLog(Path(answers_path) if answers_path is not None else None)
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        self.plain = not _terminals(self.stdin, self.stdout) if plain is None else plain
        self.motion = motion
        self.motion_dir = motion_dir
        self.animation_fps = animation_fps
        self._app: EvaluationApp | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------------------ protocol
    def likert(self, trajectory: Trajectory, emotion_a: str, emotion_b: str) -> float:
        answer = self._answer(Question.likert(trajectory, emotion_a, emotion_b))
        assert answer.rating is not None
        return float(answer.rating)

    def choose(self, trajectory: Trajectory, emotions: Sequence[str]) -> list[str]:
        return list(self._answer(Question.choose(trajectory, emotions)).ranking)

    # ------------------------------------------------------------------------------ sittings
    def ask_all(self, questions: Sequence[Question]) -> dict[str, Answer]:
        """Ask every question not answered yet, trajectories in random order; all answers by key."""
        self._ask(random_order(questions, self.rng))
        return {q.key: self.log.answers[q.key] for q in questions}

    def run(self, work: Callable[[HumanEvaluator], Result]) -> Result:
        """``work(self)`` with the interface open for all its questions (see the module docstring)."""
        with self._sitting():
            return self._run(work)

    def _run(self, work: Callable[[HumanEvaluator], Result]) -> Result:
        if self.plain:
            return work(self)
        from vadcli.labeller.eval_app import EvaluationApp

        outcome: dict[str, Any] = {}

        def body() -> None:
            try:
                outcome["result"] = work(self)
            except BaseException as error:  # handed to the main thread below
                outcome["error"] = error

        app = EvaluationApp([], self.log, evaluator=self.name, work=body, fps=self.animation_fps)
        self._app = app
        try:
            self._run_app(app)
        finally:
            self._app = None
        if "result" in outcome:
            return outcome["result"]  # type: ignore[no-any-return]
        error = outcome.get("error")
        if isinstance(error, Exception) and not isinstance(error, Interrupted | _AppClosed):
            raise error
        raise Interrupted(self._stopped_message())

    def reporter(self, fallback: Reporter = NULL_REPORTER) -> Reporter:
        """A reporter for the work inside ``run``: shown in the app, or ``fallback`` in plain mode."""
        return _AppReporter(self) if not self.plain else fallback

    @property
    def answers(self) -> dict[str, Answer]:
        return dict(self.log.answers)

    # ------------------------------------------------------------------------------ asking
    def _answer(self, question: Question) -> Answer:
        found = self.log.get(question.key)
        if found is not None:
            return found
        app = self._app
        if app is not None and threading.current_thread() is not threading.main_thread():
            try:
                answer: Answer = app.call_from_thread(app.ask, question)  # type: ignore[arg-type]
                return answer
            except (RuntimeError, _AppClosed, concurrent.futures.CancelledError):
                raise _AppClosed() from None
        self._ask([question])
        found = self.log.get(question.key)
        assert found is not None
        return found

    @contextmanager
    def _sitting(self) -> Iterator[None]:
        """Hold the answers file's lock (taking it again inside a sitting is counted, not refused)."""
        if self.log.path is None:
            yield
            return
        with acquire(self.log.path, labeller=self.name):
            yield

    def _ask(self, questions: Sequence[Question]) -> None:
        with self._sitting():
            self._ask_unlocked(questions)

    def _ask_unlocked(self, questions: Sequence[Question]) -> None:
        todo = [q for q in questions if q.key not in self.log]
        if todo:
            if self.plain:
                run_plain_evaluation(
                    todo,
                    self.log,
                    evaluator=self.name,
                    stdin=self.stdin,
                    stdout=self.stdout,
                    motion=self.motion,
                    motion_dir=self.motion_dir,
                )
            else:
                from vadcli.labeller.eval_app import EvaluationApp

                self._run_app(EvaluationApp(todo, self.log, evaluator=self.name, fps=self.animation_fps))
        missing = [q for q in questions if q.key not in self.log]
        if missing:
            raise Interrupted(self._stopped_message(len(missing), len(questions)))

    def _run_app(self, app: EvaluationApp) -> None:
        """Run the app in this thread until it exits (tests drive it headless instead)."""
        app.run()

    def _stopped_message(self, missing: int | None = None, total: int | None = None) -> str:
        counts = f" with {missing} of {total} questions unanswered" if missing is not None else ""
        where = f"; the {len(self.log.answers)} answers so far are in {self.log.path}, run again to go on"
        return f"evaluation stopped{counts}{where if self.log.path else ''}"


class _AppClosed(Exception):
    """The app closed while a question waited for its answer."""


class _AppTask:
    def __init__(self, reporter: _AppReporter, description: str, total: float) -> None:
        self.reporter = reporter
        self.description = description
        self.total = total
        self.completed = 0.0

    def advance(self, amount: float = 1.0) -> None:
        self.update(self.completed + amount)

    def update(self, completed: float, total: float | None = None) -> None:
        self.completed = completed
        if total is not None:
            self.total = total
        self.reporter.info(f"{self.description}: {self.completed:g} of {self.total:g}")


class _AppReporter:
    """Reporter whose messages go to the evaluation app's status line (from any thread)."""

    def __init__(self, evaluator: HumanEvaluator) -> None:
        self.evaluator = evaluator

    def info(self, message: str) -> None:
        app = self.evaluator._app
        if app is not None:
            with contextlib.suppress(RuntimeError, concurrent.futures.CancelledError):  # app not running
                app.call_from_thread(app.show_progress, message)

    def warn(self, message: str) -> None:
        self.info(f"warning: {message}")

    def show(self, renderable: Any) -> None:
        pass

    @contextmanager
    def progress(self, description: str, total: float) -> Iterator[_AppTask]:
        task = _AppTask(self, description, total)
        self.info(f"{description} …")
        yield task


def _terminals(stdin: TextIO, stdout: TextIO) -> bool:
    from vadcli.labeller.entry import full_screen_possible

    return full_screen_possible(stdin, stdout)


# ---------------------------------------------------------------------------------- plain mode
def parse_choices(text: str, emotions: Sequence[str]) -> list[str]:
    """``"2 4"``, ``"2,4"``, ``"joy fear"`` or ``"24"`` (digits) -> the named emotions, in order."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) == 1 and parts[0].isdigit() and len(parts[0]) > 1 and len(emotions) < 10:
        parts = list(parts[0])
    picked = []
    lowered = {e.lower(): e for e in emotions}
    for part in parts:
        if part.isdigit():
            number = int(part)
            if not 1 <= number <= len(emotions):
                raise InvalidInputError(f"choose numbers from 1 to {len(emotions)}, got {number}")
            picked.append(emotions[number - 1])
        elif part.lower() in lowered:
            picked.append(lowered[part.lower()])
        else:
            raise InvalidInputError(f"{part!r} is not one of {', '.join(emotions)}")
    return picked


def run_plain_evaluation(
    questions: Sequence[Question],
    log: AnswerLog,
    *,
    evaluator: str,
    stdin: TextIO,
    stdout: TextIO,
    motion: str = "gif",
    motion_dir: str | Path | None = None,
) -> None:
    """Ask each question on a line; stops quietly at ``q`` or the end of input."""
    from vadcli.labeller.plain import MotionFiles, PlainTalk

    motions = MotionFiles(motion, motion_dir)
    talk = PlainTalk(stdin, stdout)
    say, ask = talk.say, talk.ask
    say(f"vad evaluate: {len(questions)} questions for {evaluator}; q quits (answers are kept)")
    shown = ""
    numbers: dict[str, int] = {}
    try:
        for index, question in enumerate(questions, start=1):
            if question.uid != shown:
                shown = question.uid
                numbers.setdefault(question.uid, len(numbers) + 1)
                say(f"\nmotion {numbers[question.uid]} · question {index} of {len(questions)}")
                future = motions.request(_Item(question.uid, question.trajectory), numbers[question.uid])
                if future is not None:
                    say(f"  motion: {future.result()}")
            start = time.monotonic()
            while True:
                if question.kind == "likert":
                    say(
                        f"{question.prompt}  1 = clearly {question.emotion_a} … 4 = equal / unsure … "
                        f"7 = clearly {question.emotion_b}"
                    )
                    line = ask("rating 1-7 > ")
                    if line is None or line.lower() in ("q", "quit"):
                        return
                    if not (line.isdigit() and 1 <= int(line) <= LIKERT_POINTS):
                        say(f"  answer a whole number from 1 to {LIKERT_POINTS}")
                        continue
                    log.append(
                        likert_answer(
                            question, int(line), evaluator=evaluator, seconds=time.monotonic() - start
                        )
                    )
                    break
                listing = "  ".join(f"{n} {e}" for n, e in enumerate(question.emotions, start=1))
                say(f"{question.prompt}  {listing}")
                hint = "most" if question.needed_choices == 1 else "most, then second most (e.g. 2 4)"
                line = ask(f"{hint} > ")
                if line is None or line.lower() in ("q", "quit"):
                    return
                try:
                    picked = parse_choices(line, question.emotions)
                    answer = choice_answer(
                        question,
                        picked[: question.needed_choices],
                        evaluator=evaluator,
                        seconds=time.monotonic() - start,
                    )
                except InvalidInputError as error:
                    say(f"  {error}")
                    continue
                log.append(answer)
                break
        say(f"\nall {len(questions)} questions answered")
    finally:
        motions.close()


@dataclass(frozen=True)
class _Item:
    """What ``MotionFiles`` needs of a stored trajectory: its uid and motion."""

    uid: str
    trajectory: Trajectory


def describe(answers: dict[str, Answer]) -> dict[str, Any]:
    """A small JSON summary of a set of answers (counts and median response time)."""
    seconds = sorted(a.seconds for a in answers.values() if a.seconds == a.seconds)
    return {
        "answers": len(answers),
        "likert": sum(1 for a in answers.values() if a.rating is not None),
        "choices": sum(1 for a in answers.values() if a.ranking),
        "median_seconds": seconds[len(seconds) // 2] if seconds else None,
    }
