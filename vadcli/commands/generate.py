"""``vad generate``: optimise trajectories for a target emotion with a trained style model."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError
from vadcli.planning import PlanRequest, PlanSettings, plan, sample_tasks
from vadcli.queries import QueryTarget
from vadcli.registry import load_robot
from vadcli.seeding import check_seed, child_seed
from vadcli.session.model import ModelRecord, Session
from vadcli.types import VAD, Task

MAX_TASKS = 1_000
"""The most random tasks of one ``vad generate`` (``--tasks``), refused before planning."""


@dataclass(frozen=True)
class GenerateOptions:
    plan: PlanSettings = field(default_factory=PlanSettings)
    task_seed: int = 0
    tasks: int = 1

    def __post_init__(self) -> None:
        if not 0 < self.tasks <= MAX_TASKS:
            raise InvalidOptionError(f"--tasks must be between 1 and {MAX_TASKS:,}, got {self.tasks}")
        check_seed(self.task_seed, "--task-seed")


def random_tasks(robot_name: str, seed: int, count: int, name: str = "generate-task") -> list[Task]:
    """``count`` random tasks of the robot, the i-th from ``child_seed(seed, name, i)``."""
    return sample_tasks(load_robot(robot_name), [child_seed(seed, name, i) for i in range(count)])


def run(
    model: ModelRecord,
    targets: Sequence[QueryTarget],
    options: GenerateOptions,
    *,
    tasks: Sequence[Task] | None = None,
    origin: str = "generate",
    report: Reporter = NULL_REPORTER,
) -> Session:
    """One trajectory per (task, target): every target on every task."""
    robot = load_robot(model.robot)
    if tasks is None:
        tasks = random_tasks(model.robot, options.task_seed, options.tasks)
    pairs = [(task, target) for target in targets for task in tasks]
    items = plan(
        model.robot,
        [PlanRequest(task, target, origin) for task, target in pairs],
        model,
        options.plan,
        report=report,
        description=f"optimising {len(pairs)} trajectories",
    )
    session = Session(robot=model.robot, robot_spec=robot.spec.as_dict())
    return session.with_trajectories(items).with_history(
        origin,
        options={
            **asdict(options),
            "targets": [str(t.vad) for t in targets],
            "names": [t.name for t in targets],
        },
    )


def resolve_target(emotion: str | None, vad: str | None, lexicon: str | None = None) -> QueryTarget:
    """``--emotion NAME`` (evaluation emotion or lexicon word) or ``--vad v,a,d``."""
    if (emotion is None) == (vad is None):
        raise InvalidOptionError("give exactly one of --emotion NAME or --vad V,A,D")
    if vad is not None:
        return QueryTarget(vad=VAD.parse(vad))
    from lexicon import EVALUATION_EMOTIONS, emotion_vad

    assert emotion is not None
    name = emotion.strip().lower()
    value = emotion_vad(name, lexicon)
    return QueryTarget(vad=value, name=name if name in EVALUATION_EMOTIONS else "")
