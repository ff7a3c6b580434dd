"""Each participant's way through a study, derived from their files (so a restart resumes everyone):

consent → instructions with a practice motion → rounds of labelling (each round's queries planned in
the background from the participant's own model) → the evaluation questions of ``vad evaluate`` about
motions made with their final model → done.

``Study`` is used by the web app and by ``vad study status``; every answer is written durably (the
session file rewritten atomically and fsynced, an evaluation answer appended and fsynced) *before* the
method that takes it returns, under a per-participant lock, and a second answer for an item already
answered returns the stored one instead of adding another.
"""

from __future__ import annotations

import math
import random
import re
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from vadcli.errors import InvalidInputError, PreconditionError
from vadcli.seeding import child_seed
from vadcli.session.model import Label, Session, StoredTrajectory, now_iso
from vadcli.study import config as study_config
from vadcli.study import worker as jobs
from vadcli.study.store import COMMON, Participant, Registry
from vadcli.types import VAD

ITEM_PATTERN = re.compile(r"^[0-9a-f]{16}(-repeat)?$")
REPEAT = "-repeat"
MAX_TEXT = 500
"""Characters of a word or sentence label."""


@dataclass(frozen=True)
class Item:
    """One motion to label: ``id`` is its trajectory uid, with ``-repeat`` for an attention check's
    second showing."""

    id: str
    stored: StoredTrajectory
    attention: bool = False

    @property
    def uid(self) -> str:
        return self.stored.uid

    @property
    def repeat(self) -> bool:
        return self.id.endswith(REPEAT)


@dataclass(frozen=True)
class Question:
    """One evaluation question as ``vad evaluate`` asks it (the labeller's ``Question``)."""

    key: str
    question: Any
    """``vadcli.labeller.questions.Question``."""


@dataclass
class ParticipantState:
    participant: Participant
    rounds: list[Session | None]
    labels: list[Label]
    session_id: str = ""
    created_at: str = ""
    evaluation: Session | None = None
    questions: list[Question] = field(default_factory=list)
    answers: Any = None
    """``AnswerLog`` of the evaluation (None until the evaluation exists)."""
    metrics: dict[str, Any] | None = None
    error: str = ""
    lock: threading.Lock = field(default_factory=threading.Lock)
    writer: Any = None
    """The ``GrowingSessionWriter`` of their session file (made on the first label)."""


class Study:
    """A running study: its folder, settings, participants and background work."""

    def __init__(
        self, folder: Path, *, processes: int | None = None, text_to_vad: Any = None, read_only: bool = False
    ) -> None:
        """``processes``: background processes (None: the study's ``workers``; 0: a thread).
        ``read_only``: look, never start work (``vad study status`` and ``export`` beside a server)."""
        self.folder = folder
        self.config = study_config.load(folder)
        self.registry = Registry(folder)
        self.read_only = read_only
        pool = 0 if read_only else self.config.workers if processes is None else processes
        self.worker = jobs.Worker(pool, study=folder)
        from vadcli.registry import entry_for
        from vadcli.study.page_scene import page_draws

        self.page_draws = page_draws(entry_for(self.config.robot).renderer)
        """Whether the page draws this robot's motions itself, from their JSON (``page_scene``)."""
        self.draw_ahead = pool > 0 and not self.page_draws
        """Whether the pool draws each new round's motions before the page asks (not with a thread, and
        not where the page draws them)."""
        self._states: dict[str, ParticipantState] = {}
        self._states_lock = threading.Lock()
        self._text_to_vad = text_to_vad
        self._text_lock = threading.Lock()
        self.common: Session | None = None
        self.round_ready_s: list[float] = []
        """Seconds from a round's last answer to its next round being ready (every one this run)."""
        self._round_done_at: dict[str, float] = {}
        self._listeners: list[Callable[[str], None]] = []
        from vadcli.session.io import PreparedTrajectories

        self.prepared = PreparedTrajectories()
        """The trajectory groups of the motions people will label, built when their round is ready, so
        that an answer copies its motion into the session file instead of building it."""
        self._robot_spec: dict[str, Any] | None = None

    # ------------------------------------------------------------------------------ set-up
    def prepare_common(self) -> Session:
        """``common.h5`` (the practice and attention-check motions), planned now if missing."""
        from vadcli.session.io import read_session

        path = self.folder / COMMON
        if not path.exists() and self.read_only:
            raise PreconditionError(f"{self.folder}: the study has not been started yet (no {COMMON})")
        if not path.exists():
            jobs.plan_common(self.folder)
        self.common = read_session(path)
        if not self.read_only:
            self.worker.start()  # the pool's processes warm up on these motions before anyone waits
            self._draw("study", "", COMMON, [t.uid for t in self.common.trajectories])
            self.prepared.prepare(self.attention_items())
        return self.common

    def _draw(self, owner: str, participant_id: str, file: str, uids: Sequence[str]) -> None:
        """Have the pool draw a file's motions (``uids``, in the order the page shows them) ahead of the
        page, one job a motion. The server draws any still missing when a page asks, so a failure here
        costs only time (it is counted on the dashboard)."""
        if not self.draw_ahead:
            return
        for uid in dict.fromkeys(uids):
            self.worker.submit(
                f"{owner}:draw-{uid}",
                jobs.render_motion,
                str(self.folder),
                participant_id,
                file,
                uid,
                on_done=lambda *_: None,
                priority=jobs.PRIORITY_DRAW,
            )

    def on_change(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(participant_id)`` (in a background thread) when background work for that
        participant ends, so that a page waiting for its next round hears of it at once."""
        self._listeners.append(listener)

    def close(self) -> None:
        self.worker.close()

    # ------------------------------------------------------------------------------ participants
    def join(self, prolific: dict[str, str] | None = None) -> tuple[Participant, str]:
        seed = self.config.seed
        participant, token = self.registry.join(
            lambda number: child_seed(seed, "participant", number), self.config.max_participants, prolific
        )
        with self._states_lock:
            self._states.pop(participant.id, None)
        self.state(participant.id)
        return participant, token

    def state(self, participant_id: str) -> ParticipantState:
        with self._states_lock:
            found = self._states.get(participant_id)
            if found is None:
                found = self._load(self.registry.get(participant_id))
                self._states[participant_id] = found
        self._schedule(found)
        return found

    def _home(self, participant: Participant) -> Path:
        return participant.folder(self.folder)

    def _load(self, participant: Participant) -> ParticipantState:
        """Everything known about a participant, from their files alone."""
        from vadcli.session.io import read_session

        home = self._home(participant)
        home.mkdir(parents=True, exist_ok=True)
        rounds: list[Session | None] = []
        for index in range(self.config.rounds):
            path = home / jobs.ROUND_FILE.format(index + 1)
            rounds.append(read_session(path) if path.exists() else None)
        state = ParticipantState(participant, rounds, [])
        session_path = home / jobs.SESSION_FILE
        if session_path.exists():
            stored = read_session(session_path)
            state.labels = [label for label in stored.labels if label.labeller == participant.id]
            state.session_id, state.created_at = stored.session_id, stored.created_at
        if (home / jobs.EVALUATION_FILE).exists():
            self._load_evaluation(state)
        return state

    def _load_evaluation(self, state: ParticipantState) -> None:
        from vadcli.labeller.questions import AnswerLog
        from vadcli.session.io import read_session

        home = self._home(state.participant)
        evaluation = read_session(home / jobs.EVALUATION_FILE)
        state.evaluation = evaluation
        state.questions = evaluation_questions(
            evaluation, self.config.evaluation_emotions, state.participant.seed
        )
        state.answers = AnswerLog(home / jobs.ANSWERS_FILE)
        if evaluation.evaluation is not None:
            state.metrics = dict(evaluation.evaluation)

    # ------------------------------------------------------------------------------ background
    def _schedule(self, state: ParticipantState) -> None:
        """Queue the job a participant needs next (their next round, or their evaluation)."""
        participant = state.participant
        if state.error or self.read_only:
            return
        for index, queries in enumerate(state.rounds):
            if queries is not None:
                if not self._round_complete(state, index):
                    return
                continue
            if index > 0 and not self._round_complete(state, index - 1):
                return
            # A first round is planned as soon as someone joins; they need it once they have practised.
            ahead = index == 0 and not participant.practiced
            self.worker.submit(
                f"{participant.id}:round-{index + 1}",
                jobs.prepare_round,
                str(self.folder),
                participant.id,
                participant.seed,
                index,
                on_done=self._finished,
                priority=jobs.PRIORITY_AHEAD if ahead else jobs.PRIORITY_WAITING,
            )
            return
        if state.evaluation is None:
            self.worker.submit(
                f"{participant.id}:evaluation",
                jobs.prepare_evaluation,
                str(self.folder),
                participant.id,
                participant.seed,
                on_done=self._finished,
            )

    def _finished(self, key: str, result: dict[str, Any] | None, error: str | None) -> None:
        import time

        from vadcli.session.io import read_session

        participant_id, job = key.split(":", 1)
        with self._states_lock:
            state = self._states.get(participant_id)
        if state is None:
            return
        ready: Session | None = None
        try:
            with state.lock:
                if error is not None:
                    state.error = f"{key}: {error}"
                    return
                home = self._home(state.participant)
                if job.startswith("round-"):
                    # Only the new round is read; the rounds already shown keep their objects (the
                    # session writer keeps what it built from them).
                    index = int(job.removeprefix("round-")) - 1
                    if state.rounds[index] is None:
                        state.rounds[index] = read_session(home / jobs.ROUND_FILE.format(index + 1))
                    ready = state.rounds[index]
                    # The round's own motions, in the order the page shows them (the shared ones are drawn).
                    queries = state.rounds[index]
                    mine = set() if queries is None else {t.uid for t in queries.trajectories}
                    shown = [item.uid for item in self.round_items(state, index) or [] if item.uid in mine]
                    self._draw(participant_id, participant_id, jobs.ROUND_FILE.format(index + 1), shown)
                elif state.evaluation is None:
                    self._load_evaluation(state)
                    shown = [q.question.uid for q in state.questions]
                    self._draw(participant_id, participant_id, jobs.EVALUATION_FILE, shown)
                done_at = self._round_done_at.pop(key, None)
                if done_at is not None:
                    self.round_ready_s.append(time.perf_counter() - done_at)
        finally:
            for listener in self._listeners:
                listener(participant_id)
        if ready is not None:  # while they watch the round's first motion
            self.prepared.prepare(ready.trajectories)

    # ------------------------------------------------------------------------------ items
    def round_items(self, state: ParticipantState, index: int) -> list[Item] | None:
        """The motions of round ``index`` (0-based) in the order the participant sees them, or None
        while the round is being planned. Attention checks: first showing in the first round, the
        second at the end of the last round."""
        queries = state.rounds[index]
        if queries is None:
            return None
        items = [Item(t.uid, t) for t in queries.trajectories]
        checks = self.attention_items()
        if index == 0:
            items.extend(Item(t.uid, t, attention=True) for t in checks)
        order = random.Random(f"{state.participant.seed}:{index}")
        order.shuffle(items)
        if index == self.config.rounds - 1:
            items.extend(Item(t.uid + REPEAT, t, attention=True) for t in checks)
        return items

    def practice_item(self) -> StoredTrajectory:
        common = self.common if self.common is not None else self.prepare_common()
        return common.trajectories[0]

    def attention_items(self) -> list[StoredTrajectory]:
        common = self.common if self.common is not None else self.prepare_common()
        return list(common.trajectories[1 : 1 + self.config.attention_checks])

    def _label_counts(self, state: ParticipantState) -> dict[str, int]:
        counts: dict[str, int] = {}
        for label in state.labels:
            counts[label.trajectory] = counts.get(label.trajectory, 0) + 1
        return counts

    def _labelled(self, item: Item, counts: dict[str, int]) -> bool:
        return counts.get(item.uid, 0) >= (2 if item.repeat else 1)

    def _round_complete(self, state: ParticipantState, index: int) -> bool:
        items = self.round_items(state, index)
        if items is None:
            return False
        counts = self._label_counts(state)
        return all(self._labelled(item, counts) for item in items)

    def find_trajectory(self, state: ParticipantState, uid: str) -> StoredTrajectory | None:
        """A trajectory this participant may see (theirs, or a common one), by uid."""
        if self.common is not None:
            for item in self.common.trajectories:
                if item.uid == uid:
                    return item
        for queries in state.rounds:
            if queries is not None:
                for item in queries.trajectories:
                    if item.uid == uid:
                        return item
        if state.evaluation is not None:
            for item in state.evaluation.trajectories:
                if item.uid == uid:
                    return item
        return None

    # ------------------------------------------------------------------------------ where they are
    def stage(self, participant_id: str) -> dict[str, Any]:
        """Where the participant is: ``{"stage": consent | instructions | label | waiting | evaluate |
        done | failed, ...}`` with the current item and the next one (to prefetch its motion)."""
        state = self.state(participant_id)
        with state.lock:
            return self._stage(state)

    def _stage(self, state: ParticipantState) -> dict[str, Any]:
        participant = state.participant
        rounds = self.config.rounds
        if state.error:
            return {
                "stage": "failed",
                "message": "preparing your next motions failed; the researcher was told",
            }
        if not participant.consented:
            return {"stage": "consent"}
        if not participant.practiced:
            return {"stage": "instructions", "practice": self.practice_item().uid}
        counts = self._label_counts(state)
        for index in range(rounds):
            items = self.round_items(state, index)
            if items is None:
                return {"stage": "waiting", "round": index + 1, "rounds": rounds}
            todo = [item for item in items if not self._labelled(item, counts)]
            if todo:
                position = len(items) - len(todo)
                return {
                    "stage": "label",
                    "round": index + 1,
                    "rounds": rounds,
                    "position": position + 1,
                    "total": len(items),
                    "item": todo[0].id,
                    "next": todo[1].id if len(todo) > 1 else None,
                }
        if state.evaluation is None:
            return {"stage": "waiting", "round": rounds + 1, "rounds": rounds, "evaluation": True}
        unanswered = [q for q in state.questions if q.key not in state.answers]
        if unanswered:
            return {
                "stage": "evaluate",
                "position": len(state.questions) - len(unanswered) + 1,
                "total": len(state.questions),
                "question": describe_question(unanswered[0]),
                "next": describe_question(unanswered[1]) if len(unanswered) > 1 else None,
            }
        return {
            "stage": "done",
            "completion_code": self.config.completion_code,
            "redirect": self._redirect(state),
        }

    def _redirect(self, state: ParticipantState) -> str:
        if not state.participant.prolific.get("PROLIFIC_PID"):
            return ""
        return self.config.completion_link()

    # ------------------------------------------------------------------------------ answers
    def consent(self, participant_id: str) -> dict[str, Any]:
        state = self.state(participant_id)
        with state.lock:
            if not state.participant.consented:
                state.participant = self.registry.update(participant_id, consented=now_iso())
            return self._stage(state)

    def practiced(self, participant_id: str) -> dict[str, Any]:
        state = self.state(participant_id)
        with state.lock:
            if not state.participant.consented:
                raise PreconditionError("consent comes first")
            if not state.participant.practiced:
                state.participant = self.registry.update(participant_id, practiced=now_iso())
            stage = self._stage(state)
        self._schedule(state)  # their first round is needed now: ahead of rounds prepared for later
        return stage

    def text_to_vad(self, text: Any) -> tuple[VAD, str]:
        """A word or sentence mapped to VAD by the labeller's language path (loaded once, lazily)."""
        text = check_text(text)
        with self._text_lock:
            if self._text_to_vad is None:
                from vadcli.labeller.language import default_text_to_vad

                self._text_to_vad = default_text_to_vad()
            mapping = self._text_to_vad
        vad, backend = mapping(text)
        return vad, str(backend)

    def label(
        self, participant_id: str, item_id: str, vad: Sequence[float] | None, text: str = ""
    ) -> tuple[bool, Label]:
        """Store the participant's label for ``item_id`` (numbers, or a word/sentence mapped here) and
        return (stored now, the label). An item answered before returns (False, its stored label)."""
        if not ITEM_PATTERN.match(item_id):
            raise InvalidInputError("item: not a motion of this study")
        state = self.state(participant_id)
        with state.lock:
            current = self._stage(state)
            found = self._item(state, item_id)
            if found is None:
                raise InvalidInputError("item: not one of your motions")
            counts = self._label_counts(state)
            if self._labelled(found, counts):
                mine = [label for label in state.labels if label.trajectory == found.uid]
                return False, mine[1 if found.repeat else 0]
            if current.get("stage") != "label" or current.get("item") != item_id:
                raise PreconditionError("item: not the motion you are asked about now")
            if text:
                mapped, backend = self.text_to_vad(text)
                label = Label(
                    trajectory=found.uid,
                    vad=mapped,
                    source="language",
                    labeller=participant_id,
                    text=check_text(text),
                    text_backend=backend,
                )
            else:
                label = Label(
                    trajectory=found.uid, vad=check_vad(vad), source="human", labeller=participant_id
                )
            self._write_labels(state, [*state.labels, label])
            state.labels.append(label)
            after = self._stage(state)
        if after.get("stage") in ("waiting",):
            import time

            key = (
                f"{participant_id}:evaluation"
                if after.get("evaluation")
                else f"{participant_id}:round-{after['round']}"
            )
            self._round_done_at[key] = time.perf_counter()
        self._schedule(state)
        return True, label

    def _item(self, state: ParticipantState, item_id: str) -> Item | None:
        for index in range(self.config.rounds):
            for item in self.round_items(state, index) or []:
                if item.id == item_id:
                    return item
        return None

    def _write_labels(self, state: ParticipantState, labels: list[Label]) -> None:
        """The participant's session file with these labels, written atomically and fsynced.

        The participant's ``GrowingSessionWriter`` writes the same file ``write_session`` would, but
        builds only what changed since the last answer (the new motion, the labels, the history)."""
        from vadcli.session.io import GrowingSessionWriter

        session = self.session_of(state, labels)
        if state.writer is None:
            state.writer = GrowingSessionWriter(self.prepared)
        state.writer.write(session, self._home(state.participant) / jobs.SESSION_FILE)
        state.session_id, state.created_at = session.session_id, session.created_at

    def session_of(self, state: ParticipantState, labels: Sequence[Label]) -> Session:
        if self._robot_spec is None:
            from vadcli.registry import load_robot

            self._robot_spec = dict(load_robot(self.config.robot).spec.as_dict())
        session = Session(robot=self.config.robot, robot_spec=self._robot_spec)
        if state.session_id:
            session = replace(session, session_id=state.session_id, created_at=state.created_at)
        # Only the labelled motions, in the order they were first labelled: the file stays small, and
        # each answer only adds to it (the motions still to label are in the round files).
        known = {t.uid: t for t in self.attention_items()}
        for queries in state.rounds:
            if queries is not None:
                known.update((t.uid, t) for t in queries.trajectories)
        order = dict.fromkeys(label.trajectory for label in labels)
        session = session.with_trajectories(known[uid] for uid in order if uid in known)
        options = {
            "participant": state.participant.id,
            "study": self.config.title,
            "prolific": state.participant.prolific,
            "count": len(labels),
        }
        return session.with_labels(labels).with_history("study-label", options=options)

    def answer(
        self,
        participant_id: str,
        key: Any,
        rating: Any = None,
        picked: Any = None,
        seconds: Any = None,
    ) -> tuple[bool, Any]:
        """Store an evaluation answer (a Likert rating 1..7, or the emotions picked) and return (stored
        now, the answer); a question answered before returns (False, its stored answer)."""
        from vadcli.labeller.questions import choice_answer, likert_answer

        if not isinstance(key, str) or len(key) > 300:
            raise InvalidInputError("key: not a question of this study")
        state = self.state(participant_id)
        with state.lock:
            question = next((q for q in state.questions if q.key == key), None)
            if question is None:
                raise InvalidInputError("key: not one of your questions")
            stored = state.answers.get(key)
            if stored is not None:
                return False, stored
            spent = (
                float(seconds) if isinstance(seconds, int | float) and math.isfinite(seconds) else math.nan
            )
            evaluator = f"human:{participant_id}"
            if question.question.kind == "likert":
                if isinstance(rating, bool) or not isinstance(rating, int):
                    raise InvalidInputError("rating: a whole number from 1 to 7")
                answer = likert_answer(question.question, rating, evaluator=evaluator, seconds=spent)
            else:
                if not isinstance(picked, list) or not all(isinstance(p, str) for p in picked):
                    raise InvalidInputError("picked: a list of emotion names")
                answer = choice_answer(question.question, picked, evaluator=evaluator, seconds=spent)
            state.answers.append(answer)
            if all(q.key in state.answers for q in state.questions):
                state.metrics = self._score(state)
            return True, answer

    def _score(self, state: ParticipantState) -> dict[str, Any]:
        """The evaluation's result from the stored answers, by ``vad evaluate``'s own scoring, stored in
        ``evaluation.h5``."""
        from vadcli.evaluation import EvaluationOptions, evaluation_items, score
        from vadcli.labeller import HumanEvaluator
        from vadcli.session.io import write_session

        assert state.evaluation is not None and state.evaluation.model is not None
        config = self.config
        seed = state.participant.seed
        items = evaluation_items(config.robot, config.evaluation_emotions, config.evaluation_tasks, seed)
        human = HumanEvaluator(
            plain=True, answers_path=state.answers.path, evaluator=f"human:{state.participant.id}", seed=seed
        )
        result = score(
            state.evaluation.model,
            items,
            list(state.evaluation.trajectories),
            human,  # type: ignore[arg-type]
            config.evaluation_emotions,
            config.evaluation_tasks,
            seed,
            EvaluationOptions(plan=config.plan_settings()),
        )
        evaluated = state.evaluation.with_evaluation(result.as_dict())
        write_session(evaluated, self._home(state.participant) / jobs.EVALUATION_FILE)
        state.evaluation = evaluated
        return dict(result.as_dict())


def evaluation_questions(evaluation: Session, emotions: int, seed: int) -> list[Question]:
    """The questions ``vad evaluate`` puts to a person about these motions, in its order, with the
    emotions offered in its order (``vadcli.evaluation.ask`` with a recorder as the evaluator)."""
    from vadcli.evaluation import ask, evaluation_items
    from vadcli.labeller.questions import Question as Asked

    if evaluation.model is None:
        raise InvalidInputError("the evaluation file holds no model")
    asked: list[Question] = []
    uids = {id(t.trajectory): t.uid for t in evaluation.trajectories}

    class Recorder:
        name = "recorder"

        def likert(self, trajectory: Any, emotion_a: str, emotion_b: str) -> float:
            question = Asked.likert(trajectory, emotion_a, emotion_b, uid=uids[id(trajectory)])
            asked.append(Question(question.key, question))
            return 4.0

        def choose(self, trajectory: Any, offered: Sequence[str]) -> list[str]:
            question = Asked.choose(trajectory, offered, uid=uids[id(trajectory)])
            asked.append(Question(question.key, question))
            return list(offered)

    items = evaluation_items(evaluation.model.robot, emotions, _tasks(evaluation, emotions), seed)
    ask(items, list(evaluation.trajectories), Recorder(), emotions, seed)
    return asked


def _tasks(evaluation: Session, emotions: int) -> int:
    return len(evaluation.trajectories) // (2 * emotions)


def describe_question(question: Question) -> dict[str, Any]:
    asked = question.question
    described: dict[str, Any] = {
        "key": question.key,
        "kind": asked.kind,
        "motion": asked.uid,
        "prompt": asked.prompt,
    }
    if asked.kind == "likert":
        described.update(low=asked.emotion_a, high=asked.emotion_b)
    else:
        described.update(emotions=list(asked.emotions), picks=asked.needed_choices)
    return described


def check_vad(values: Any) -> VAD:
    """Three finite numbers in [-1, 1] (an InvalidInputError naming the problem otherwise)."""
    if not isinstance(values, list | tuple) or len(values) != 3:
        raise InvalidInputError("vad: three numbers (valence, arousal, dominance)")
    numbers = []
    for name, value in zip(("valence", "arousal", "dominance"), values, strict=True):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidInputError(f"vad: {name} is not a number")
        number = float(value)
        if not math.isfinite(number) or not -1.0 <= number <= 1.0:
            raise InvalidInputError(f"vad: {name} must lie in [-1, 1], got {value!r}")
        numbers.append(number)
    return VAD(*numbers)


def check_text(text: Any) -> str:
    if not isinstance(text, str):
        raise InvalidInputError("text: not text")
    text = text.strip()
    if not text:
        raise InvalidInputError("text: type a word or a sentence")
    if len(text) > MAX_TEXT or not all(ch.isprintable() for ch in text):
        raise InvalidInputError(f"text: at most {MAX_TEXT} printable characters")
    return text
