"""``vad evaluate``: score a style model on the paper's evaluation (SPEC §6; protocol in
``vadcli.evaluation``).

The result is a new session holding the evaluated model, every evaluation trajectory (origin
``"evaluate"``) and, under /evaluation, the settings, the metrics and one record per trajectory with
every question and answer, so that a result can be audited or re-scored.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError
from vadcli.evaluation import EvaluationOptions, EvaluationResult, Evaluator, evaluate, make_evaluator
from vadcli.planning import PlanSettings
from vadcli.registry import load_robot
from vadcli.seeding import check_seed
from vadcli.session.model import ModelRecord, Session

MAX_TASKS = 100
"""The most random tasks per emotion (``-M/--tasks``): 6 emotions x 100 x 2 questions = 1,200 solves."""


@dataclass(frozen=True)
class EvaluateOptions:
    emotions: int = 6
    """N: the first N evaluation emotions (2, 4 or 6)."""
    tasks: int = 6
    """M: random tasks per emotion (Likert; as many again for the choice question unless ``reuse``)."""
    seed: int = 0
    evaluator: str = "simulated"
    reuse: bool = False
    plan: PlanSettings = field(default_factory=PlanSettings)

    def __post_init__(self) -> None:
        check_seed(self.seed)
        if self.emotions not in (2, 4, 6):
            raise InvalidOptionError(f"-N/--emotions must be 2, 4 or 6, got {self.emotions}")
        if not 0 < self.tasks <= MAX_TASKS:
            raise InvalidOptionError(f"-M/--tasks must be between 1 and {MAX_TASKS}, got {self.tasks}")

    def evaluation_options(self) -> EvaluationOptions:
        return EvaluationOptions(reuse=self.reuse, plan=self.plan)


def run_result(
    model: ModelRecord,
    options: EvaluateOptions,
    *,
    evaluator: Evaluator | None = None,
    report: Reporter = NULL_REPORTER,
) -> tuple[Session, EvaluationResult]:
    """The evaluation session and the result object (the CLI prints the latter)."""
    robot = load_robot(model.robot)
    evaluator = evaluator or make_evaluator(options.evaluator, robot)
    result = evaluate(
        model,
        options.emotions,
        options.tasks,
        options.seed,
        evaluator,
        options.evaluation_options(),
        report,
    )
    session = (
        Session(robot=model.robot, robot_spec=robot.spec.as_dict())
        .with_model(model)
        .with_trajectories(result.trajectories)
        .with_evaluation(result.as_dict())
        .with_history("evaluate", options=asdict(options), seed=options.seed)
    )
    return session, result


def run(
    model: ModelRecord,
    options: EvaluateOptions,
    *,
    evaluator: Evaluator | None = None,
    report: Reporter = NULL_REPORTER,
) -> Session:
    return run_result(model, options, evaluator=evaluator, report=report)[0]
