"""``vad say "Great weather today!"``: text -> VAD -> an emotive trajectory, exported for people and tools."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from lexicon.text import TextVAD, text_to_vad
from vadcli.commands import generate
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.planning import PlanSettings
from vadcli.queries import QueryTarget
from vadcli.registry import check_robot_name, load_robot
from vadcli.session.model import ModelRecord, Session
from vadcli.types import Task


@dataclass(frozen=True)
class SayOptions:
    robot: str = "vacuumbot"
    task_seed: int = 0
    plan: PlanSettings = field(default_factory=PlanSettings)
    lexicon: str | None = None

    def __post_init__(self) -> None:
        check_robot_name(self.robot)


def run(
    text: str,
    options: SayOptions,
    *,
    model: ModelRecord | None = None,
    task: Task | None = None,
    report: Reporter = NULL_REPORTER,
) -> tuple[Session, TextVAD]:
    if model is not None and model.robot != options.robot:
        from vadcli.errors import InvalidOptionError

        raise InvalidOptionError(
            f"robot {options.robot} contradicts the model, which is for robot {model.robot}"
        )
    mapped = text_to_vad(text, lexicon=options.lexicon)
    for warning in mapped.warnings:
        report.warn(warning)
    if model is None:
        from vadcli.default_models import load_default_model

        model = load_default_model(options.robot)
    name = mapped.text.lower() if mapped.source == "evaluation-emotion" else ""
    if model.method != "ours" and not name:
        from vadcli.errors import InvalidInputError

        raise InvalidInputError(
            f"a {model.method} model only knows evaluation emotions by name, not {text!r}"
        )
    target = QueryTarget(vad=mapped.vad, name=name)
    gen_options = generate.GenerateOptions(plan=options.plan, task_seed=options.task_seed)
    session = generate.run(
        model, [target], gen_options, tasks=[task] if task else None, origin="say", report=report
    )
    item = session.trajectories[0]
    meta = dict(item.trajectory.meta) | {
        "text": mapped.text,
        "text_source": mapped.source,
        "text_backend": mapped.backend,
    }
    item = replace(item, trajectory=replace(item.trajectory, meta=meta))
    session = replace(session, trajectories=(item,))
    history = list(session.history)
    history[-1] = dict(history[-1]) | {"options": asdict(options) | {"text": mapped.text}}
    return replace(session, history=tuple(history)), mapped


def describe(session: Session, mapped: TextVAD) -> dict[str, Any]:
    robot = load_robot(session.robot)
    item = session.trajectories[0]
    traj = item.trajectory
    solve = traj.solve
    return {
        "text": mapped.to_dict(),
        "perceived": list(robot.perceive(traj).as_array()),
        "solver": {
            "status": solve.status if solve else "",
            "success": solve.success if solve else None,
            "iterations": solve.iterations if solve else None,
            "constraint_violation": solve.constraint_violation if solve else None,
        },
        "duration_s": traj.duration_s,
        "uid": item.uid,
        "task": dict(traj.task.params),
    }
