"""The questions of a human evaluation (SPEC §6) and their answers, shared by the plain lines and the
textual app (``eval_app``) of ``human_eval``: a ``Question`` about one trajectory (Likert or a top-1 /
top-2 choice), its ``Answer``, the checks that turn a rating or the picked emotions into an answer,
and the ``AnswerLog`` that appends each answer to a JSON-lines file the moment it is given.
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from vadcli.errors import InvalidInputError, SessionFileError
from vadcli.session.model import now_iso, trajectory_uid
from vadcli.types import Trajectory

LIKERT_POINTS = 7


@dataclass(frozen=True)
class Question:
    """One question about one trajectory.

    likert: "Is this motion more ``emotion_b`` than ``emotion_a``?", 1 (clearly A) .. 7 (clearly B).
    choose: which of ``emotions`` the motion shows most, and second most.
    """

    kind: Literal["likert", "choose"]
    trajectory: Trajectory = field(compare=False, repr=False)
    uid: str = ""
    emotion_a: str = ""
    emotion_b: str = ""
    emotions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.uid:
            object.__setattr__(self, "uid", trajectory_uid(self.trajectory))
        if self.kind == "likert" and not (self.emotion_a and self.emotion_b):
            raise InvalidInputError("a Likert question needs two emotions")
        if self.kind == "choose" and len(self.emotions) < 2:
            raise InvalidInputError("a choice question needs at least two emotions")

    @classmethod
    def likert(cls, trajectory: Trajectory, emotion_a: str, emotion_b: str, uid: str = "") -> Question:
        return cls("likert", trajectory, uid=uid, emotion_a=emotion_a, emotion_b=emotion_b)

    @classmethod
    def choose(cls, trajectory: Trajectory, emotions: Sequence[str], uid: str = "") -> Question:
        return cls("choose", trajectory, uid=uid, emotions=tuple(emotions))

    @property
    def key(self) -> str:
        if self.kind == "likert":
            return f"likert:{self.uid}:{self.emotion_a}>{self.emotion_b}"
        return f"choose:{self.uid}:{','.join(self.emotions)}"

    @property
    def prompt(self) -> str:
        if self.kind == "likert":
            return f"Is this motion more {self.emotion_b.upper()} than {self.emotion_a.upper()}?"
        return "Which emotion does this motion show most? And second most?"

    @property
    def needed_choices(self) -> int:
        """How many emotions the person picks (the last one of two is implied)."""
        return 1 if len(self.emotions) <= 2 else 2


@dataclass(frozen=True)
class Answer:
    key: str
    rating: int | None = None
    ranking: tuple[str, ...] = ()
    evaluator: str = "human"
    time: str = field(default_factory=now_iso)
    seconds: float = float("nan")
    """How long the person took (from the question appearing to the answer)."""

    def to_json(self) -> str:
        return json.dumps(
            {
                "key": self.key,
                "rating": self.rating,
                "ranking": list(self.ranking),
                "evaluator": self.evaluator,
                "time": self.time,
                "seconds": None if self.seconds != self.seconds else round(self.seconds, 3),
            }
        )

    @classmethod
    def from_json(cls, text: str) -> Answer:
        data = json.loads(text)
        return cls(
            key=str(data["key"]),
            rating=None if data.get("rating") is None else int(data["rating"]),
            ranking=tuple(str(e) for e in data.get("ranking", [])),
            evaluator=str(data.get("evaluator", "human")),
            time=str(data.get("time", "")),
            seconds=float("nan") if data.get("seconds") is None else float(data["seconds"]),
        )


def complete_ranking(picked: Sequence[str], emotions: Sequence[str]) -> tuple[str, ...]:
    """The picked emotions first, then the others in the given order."""
    return (*picked, *(e for e in emotions if e not in picked))


def likert_answer(question: Question, rating: int, *, evaluator: str, seconds: float) -> Answer:
    if not 1 <= rating <= LIKERT_POINTS:
        raise InvalidInputError(f"a rating is a whole number from 1 to {LIKERT_POINTS}, got {rating}")
    return Answer(question.key, rating=rating, evaluator=evaluator, seconds=seconds)


def choice_answer(question: Question, picked: Sequence[str], *, evaluator: str, seconds: float) -> Answer:
    if len(set(picked)) != len(picked) or not set(picked) <= set(question.emotions):
        raise InvalidInputError(f"pick different emotions among {', '.join(question.emotions)}")
    if len(picked) < question.needed_choices:
        raise InvalidInputError(f"pick {question.needed_choices} emotions: the one shown most, then the next")
    return Answer(
        question.key,
        ranking=complete_ranking(picked, question.emotions),
        evaluator=evaluator,
        seconds=seconds,
    )


class AnswerLog:
    """Answers as JSON lines; each new one is appended, flushed and fsynced at once."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.answers: dict[str, Answer] = {}
        if path is not None and path.exists():
            lines = path.read_text(encoding="utf-8").splitlines()
            for number, line in enumerate(lines, start=1):
                if not line.strip():
                    continue
                try:
                    answer = Answer.from_json(line)
                except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                    if number == len(lines):
                        continue  # the last line, cut by a crash while it was written
                    raise SessionFileError(f"{path}: line {number}: not an answer record") from None
                self.answers[answer.key] = answer

    def __contains__(self, key: object) -> bool:
        return key in self.answers

    def get(self, key: str) -> Answer | None:
        return self.answers.get(key)

    def append(self, answer: Answer) -> None:
        self.answers[answer.key] = answer
        if self.path is None:
            return
        with self.path.open("a", encoding="utf-8") as stream:
            stream.write(answer.to_json() + "\n")
            stream.flush()
            os.fsync(stream.fileno())


def random_order(questions: Sequence[Question], rng: random.Random) -> list[Question]:
    """Trajectories in random order; each trajectory's questions together, in their given order."""
    groups: dict[str, list[Question]] = {}
    for question in questions:
        groups.setdefault(question.uid, []).append(question)
    order = list(groups)
    rng.shuffle(order)
    return [question for uid in order for question in groups[uid]]


def evaluation_questions(
    items: Sequence[tuple[Trajectory, str]], emotions: Sequence[str], uids: Sequence[str] | None = None
) -> list[Question]:
    """The questions of SPEC §6 for trajectories optimised for evaluation emotions.

    ``items``: (trajectory, the emotion it was made for); ``emotions``: the N evaluation emotions in
    order, consecutive ones forming the opposite pairs (A, B). Each trajectory gets the Likert question
    of its pair and the choice question over all N.
    """
    pairs = {}
    for index in range(0, len(emotions) - 1, 2):
        pairs[emotions[index]] = (emotions[index], emotions[index + 1])
        pairs[emotions[index + 1]] = (emotions[index], emotions[index + 1])
    questions = []
    for index, (trajectory, emotion) in enumerate(items):
        if emotion not in pairs:
            raise InvalidInputError(
                f"{emotion!r} is not one of the evaluation emotions {', '.join(emotions)}"
            )
        uid = uids[index] if uids is not None else ""
        a, b = pairs[emotion]
        questions.append(Question.likert(trajectory, a, b, uid=uid))
        questions.append(Question.choose(trajectory, emotions, uid=uid))
    return questions
