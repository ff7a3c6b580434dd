"""``study.toml``: what a study asks of its participants, written with comments and read back checked.

``write`` writes the file by hand (every field with a comment saying what it does); ``load`` reads it
with ``tomllib`` and checks every value, naming the file and the key of the first problem.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from vadcli import defaults
from vadcli.errors import InvalidInputError, InvalidOptionError, PreconditionError

FILE_NAME = "study.toml"
STRATEGIES = ("uniform", "active", "kmeans", "eval")
LABEL_MODES = ("sliders", "words", "both")
MAX_ROUNDS = 20
MAX_QUERIES = 100
MAX_TEXT = 20_000
MAX_PARTICIPANTS_LIMIT = 100_000

DEFAULT_CONSENT = (
    "You are invited to take part in a study of how people perceive the motion of a robot. You will "
    "watch short animations of a robot doing a task and say which emotion each motion shows. It takes "
    "about 15 minutes. Your answers are stored under a random participant number, never with your name. "
    "You may stop at any time by closing the page."
)
DEFAULT_INSTRUCTIONS = (
    "Each motion plays as an animation. Watch it (replay it as often as you like), then move the three "
    "sliders to say how the motion feels: unpleasant to pleasant, calm to excited, submissive to "
    "dominant. Or type a word or a short sentence and the sliders show what it means. Try it on the "
    "practice motion below; the practice answer is not stored."
)


@dataclass(frozen=True)
class StudyConfig:
    """Every setting of a study (``study.toml``); the comments written beside each key say the rest."""

    title: str = "How does this robot move?"
    robot: str = "vacuumbot"
    model: str = ""
    """A model file (relative to the study folder, or absolute) that plans round 1; '' for untrained."""
    rounds: int = 2
    queries_per_round: int = 8
    strategy: str = "active"
    evaluation_emotions: int = 2
    evaluation_tasks: int = 1
    attention_checks: int = 1
    """Motions shown to every participant twice (first round and last round)."""
    label_mode: str = "both"
    consent: str = DEFAULT_CONSENT
    instructions: str = DEFAULT_INSTRUCTIONS
    completion_code: str = ""
    completion_url: str = ""
    """Where a Prolific participant is sent at the end ('' : https://app.prolific.com/submissions/complete?cc=CODE)."""
    max_participants: int = 500
    seed: int = 0
    alpha: float = defaults.ALPHA
    base_iterations: int = defaults.BASE_ITERATIONS
    style_iterations: int = defaults.STYLE_ITERATIONS
    train_iterations: int = 3000
    augment: str = ""
    """Symmetries of the robot's world to train with, comma-separated (``vad train --augment``)."""
    workers: int = 2
    """Background processes that train and plan (0: threads in the server process, for tests)."""

    def __post_init__(self) -> None:
        check(self)

    def plan_settings(self) -> Any:
        from vadcli.planning import PlanSettings

        return PlanSettings(
            alpha=self.alpha, base_iterations=self.base_iterations, style_iterations=self.style_iterations
        )

    def augment_names(self) -> tuple[str, ...]:
        """``augment`` as ``TrainOptions.augment``: the names, in order."""
        return tuple(name.strip() for name in self.augment.split(",") if name.strip())

    def train_options(self, seed: int) -> Any:
        """The ``TrainOptions`` of every training of a participant's model."""
        from vadcli.commands.train import TrainOptions

        return TrainOptions(seed=seed, iterations=self.train_iterations, augment=self.augment_names())

    def completion_link(self) -> str:
        if self.completion_url:
            return self.completion_url
        if self.completion_code:
            return f"https://app.prolific.com/submissions/complete?cc={self.completion_code}"
        return ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _whole(config: StudyConfig, name: str, low: int, high: int) -> None:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InvalidOptionError(f"{name} must be a whole number from {low} to {high:,}, got {value!r}")


def check(config: StudyConfig) -> None:
    """An InvalidOptionError naming the first field out of its range."""
    from vadcli.registry import check_robot_name

    names = (
        "title",
        "robot",
        "model",
        "consent",
        "instructions",
        "completion_code",
        "completion_url",
        "augment",
    )
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, str):
            raise InvalidOptionError(f"{name} must be text, got {type(value).__name__}")
        if len(value) > MAX_TEXT or "\x00" in value:
            raise InvalidOptionError(f"{name} must be text of at most {MAX_TEXT:,} characters without NUL")
    check_robot_name(config.robot)
    _whole(config, "rounds", 1, MAX_ROUNDS)
    _whole(config, "queries_per_round", 1, MAX_QUERIES)
    _whole(config, "evaluation_tasks", 1, 100)
    _whole(config, "attention_checks", 0, 20)
    _whole(config, "max_participants", 1, MAX_PARTICIPANTS_LIMIT)
    _whole(config, "seed", 0, 2**63 - 1)
    _whole(config, "base_iterations", 0, 100_000)
    _whole(config, "style_iterations", 0, 100_000)
    _whole(config, "train_iterations", 1, 100_000)
    _whole(config, "workers", 0, 64)
    if config.evaluation_emotions not in (2, 4, 6) or isinstance(config.evaluation_emotions, bool):
        raise InvalidOptionError(f"evaluation_emotions must be 2, 4 or 6, got {config.evaluation_emotions!r}")
    if config.strategy not in STRATEGIES:
        raise InvalidOptionError(f"strategy must be one of {', '.join(STRATEGIES)}, got {config.strategy!r}")
    if config.label_mode not in LABEL_MODES:
        raise InvalidOptionError(
            f"label_mode must be one of {', '.join(LABEL_MODES)}, got {config.label_mode!r}"
        )
    alpha = config.alpha
    if (
        isinstance(alpha, bool)
        or not isinstance(alpha, int | float)
        or not (math.isfinite(alpha) and alpha >= 0)
    ):
        raise InvalidOptionError(f"alpha must be a non-negative number, got {alpha!r}")
    if config.augment:
        from vadcli.commands.train import symmetries
        from vadcli.registry import load_robot

        symmetries(load_robot(config.robot), config.augment_names(), option="augment")
    url = config.completion_url
    if url and not url.startswith(("https://", "http://")):
        raise InvalidOptionError(f"completion_url must start with https:// or http://, got {url!r}")
    if not all(ch.isalnum() or ch in "-_" for ch in config.completion_code):
        raise InvalidOptionError("completion_code may hold only letters, digits, '-' and '_'")


_COMMENTS: dict[str, str] = {
    "title": "Shown at the top of every page.",
    "robot": "The robot whose motions participants see (`vad robots` lists them).",
    "model": 'A model file (`vad train`) that plans the first round; "" starts from an untrained network.\n'
    "Relative paths are relative to this folder.",
    "rounds": "Labelling rounds. After each round the participant's own model is trained on their labels\n"
    "and plans their next round in the background.",
    "queries_per_round": "Motions labelled per round (the attention checks come on top).",
    "strategy": "How the target emotions of a round are chosen: uniform, active (the paper's coverage\n"
    "objective), kmeans or eval.",
    "evaluation_emotions": "N: the evaluation emotions (2, 4 or 6: sadness/joy, fear/confidence,\n"
    "anger/patience), as `vad evaluate -N`.",
    "evaluation_tasks": "M: random tasks per emotion, as `vad evaluate -M`; the evaluation asks about\n"
    "2*N*M motions (a Likert question and a choice question each) made with the participant's final model.",
    "attention_checks": "Motions every participant labels twice, in the first and the last round: they give\n"
    "each person's consistency and the agreement between people (Krippendorff's alpha).",
    "label_mode": "sliders (three VAD sliders), words (a word or sentence mapped to VAD) or both.",
    "consent": "The consent text; a participant must agree before anything else.",
    "instructions": "The instructions, shown with a practice motion (its answer is not stored).",
    "completion_code": "The Prolific completion code, shown on the last page.",
    "completion_url": 'Where participants who came from Prolific are sent at the end ("": Prolific\'s\n'
    "completion page for completion_code).",
    "max_participants": "The most participants the study admits.",
    "seed": "The study's seed; each participant's tasks and targets come from it and their number.",
    "alpha": "Style weight against the task cost (`vad query --alpha`).",
    "base_iterations": "Iteration cap of the base solve (`--base-iterations`).",
    "style_iterations": "Iteration cap of the style solve (`--style-iterations`).",
    "train_iterations": "Iteration cap of training (`vad train --iterations`).",
    "augment": "Symmetries of the robot's world to train with, comma-separated (`vad train --augment`):\n"
    '"mirror,shift" for VacuumBot, "mirror" for Cassie. They assume a person reads a motion and its mirror\n'
    'image (or the same motion elsewhere in the room) alike; "" trains on the labels alone.',
    "workers": "Background processes that train and plan while participants work.",
}


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(value, ensure_ascii=True)  # a valid TOML basic string


def render(config: StudyConfig) -> str:
    """The text of ``study.toml`` for ``config``, each key under its comment."""
    lines = [
        "# A vad study (`vad study serve DIR` runs it; `vad study status DIR` and `vad study export DIR`",
        "# work while it runs). Edit a value and restart the server; participants keep their progress.",
        "",
    ]
    for item in fields(StudyConfig):
        for comment in _COMMENTS[item.name].splitlines():
            lines.append(f"# {comment}")
        lines.append(f"{item.name} = {_toml_value(getattr(config, item.name))}")
        lines.append("")
    return "\n".join(lines)


def write(folder: Path, config: StudyConfig, *, overwrite: bool = False) -> Path:
    from vadcli.atomic import replace_with_bytes
    from vadcli.errors import OutputError

    path = folder / FILE_NAME
    if path.exists() and not overwrite:
        raise OutputError(f"{path}: exists already; choose another folder (a study folder holds one study)")
    replace_with_bytes(path, render(config).encode("utf-8"), create_folder=True)
    return path


def from_mapping(data: Mapping[str, Any], where: str) -> StudyConfig:
    known = {item.name for item in fields(StudyConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InvalidInputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    try:
        return replace(StudyConfig(), **dict(data))
    except InvalidInputError as error:
        raise InvalidInputError(f"{where}: {error}") from None


def load(folder: Path) -> StudyConfig:
    """The checked ``study.toml`` of a study folder."""
    path = folder / FILE_NAME
    if not path.is_file():
        raise PreconditionError(f"{folder}: no {FILE_NAME} here; make one with `vad study init {folder}`")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InvalidInputError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as error:
        raise InvalidInputError(f"{path}: not valid TOML ({error})") from None
    return from_mapping(data, str(path))


def model_path(folder: Path, config: StudyConfig) -> Path | None:
    if not config.model:
        return None
    path = Path(config.model)
    return path if path.is_absolute() else folder / path
