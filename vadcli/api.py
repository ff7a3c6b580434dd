"""vad from Python: the commands as functions, and sessions as numpy arrays (docs/api.md).

Use it as ``from vadcli import api as vad``::

    q1 = vad.query(robot="vacuumbot", batch=10, seed=1)   # a Session, like `vad query -o q1.h5`
    l1 = vad.label(q1)                                     # the simulated human labels it
    m1 = vad.train([l1])
    joy = vad.generate(m1, emotion="joy")
    vad.labels(l1).vad                                     # (N, 3) numpy array

Every command function is a thin wrapper of the pure command in ``vadcli.commands`` with the command
line's defaults: it takes a ``Session`` or a path wherever a session is expected, returns a new
``Session`` (nothing is written until you ``save`` it), and records its inputs in the session's
history as the command line does. Bad input raises ``vadcli.errors`` exceptions (``VadError``) with
the command line's one-line messages. Human output (warnings, progress) goes to stderr through a
reporter, as on the command line; ``quiet=True`` silences it and ``report=`` injects another one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from vadcli.errors import InvalidInputError, InvalidOptionError, PreconditionError
from vadcli.session.model import Session, StoredTrajectory
from vadcli.types import VAD, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    import pandas

    from vadcli.console import Reporter
    from vadcli.planning import PlanSettings
    from vadcli.session.model import ModelRecord

__all__ = [
    "LabelArrays",
    "ModelArrays",
    "SessionLike",
    "TrajectoryArrays",
    "evaluate",
    "evaluation",
    "generate",
    "label",
    "labels",
    "labels_frame",
    "load",
    "model",
    "predict",
    "query",
    "robots",
    "save",
    "say",
    "train",
    "trajectories",
    "untrained",
]

SessionLike = Session | str | os.PathLike[str]
"""A session in memory, or the path of a session file."""

StringArray = npt.NDArray[np.str_]


# ------------------------------------------------------------------------------------------ arrays
@dataclass(frozen=True)
class TrajectoryArrays:
    """One trajectory of a session as numpy arrays (copies: changing them changes no session).

    With T control intervals, S states, U controls and F features (names below):
    states (T + 1, S), the initial state first; controls (T, U), control k held for dts[k] seconds;
    dts (T,); times (T + 1,), the time of each state from 0; features (T, F), the style network's input.
    """

    index: int
    """Position in the session (``session.trajectories[index]``)."""
    uid: str
    """Content hash that names the trajectory across files (labels refer to it)."""
    states: FloatArray
    controls: FloatArray
    dts: FloatArray
    times: FloatArray
    features: FloatArray
    target: FloatArray | None
    """Shape (3,): the VAD the trajectory was optimised for (None: no target)."""
    target_name: str
    """The evaluation emotion or word it was made for ("" when none)."""
    origin: str
    """``query``, ``generate``, ``say`` or ``evaluate``."""
    round: int
    """Teaching round of a query (-1: not a query)."""
    seed: int
    """Seed of its task (-1: a given task)."""
    task: Mapping[str, Any]
    """The task's parameters (e.g. ``start_x``, ``dust_x`` for VacuumBot)."""
    status: str
    """The solver's status (``converged``, ``max_iterations``, ``infeasible``; "" if not recorded)."""
    success: bool | None
    """Whether the plan meets the task's success constraint (None: not recorded)."""
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    feature_names: tuple[str, ...]


@dataclass(frozen=True)
class LabelArrays:
    """A session's labels as numpy arrays, one row per label in label order (N labels)."""

    vad: FloatArray
    """Shape (N, 3): valence, arousal, dominance, each in [-1, 1]."""
    index: npt.NDArray[np.int64]
    """Shape (N,): the labelled trajectory's position in the session (``trajectories(s)[index[i]]``)."""
    trajectory: StringArray
    """Shape (N,): the labelled trajectory's uid."""
    source: StringArray
    """Shape (N,): ``simulated``, ``csv``, ``language``, ``human`` ..."""
    labeller: StringArray
    """Shape (N,): who labelled (``simulated-human``, a person's name ...)."""
    time: StringArray
    """Shape (N,): when, ISO 8601."""
    text: StringArray
    """Shape (N,): the words a labeller typed ("" for numbers)."""
    text_backend: StringArray
    """Shape (N,): which lexicon or sentence model turned the text into VAD."""

    def __len__(self) -> int:
        return int(self.vad.shape[0])


@dataclass(frozen=True)
class ModelArrays:
    """A trained style model: its weights as numpy arrays and how it was made."""

    method: str
    """``ours`` (one network to VAD), ``sep`` or ``sep-all`` (one cost network per emotion)."""
    robot: str
    architecture: Mapping[str, Any]
    """Feature width, hidden sizes and kind (``vad`` or ``cost``) of the network."""
    networks: Mapping[str, Mapping[str, FloatArray]]
    """Network name (``vad`` for ours, an emotion for SEP) -> parameter name -> weight array."""
    training: Mapping[str, Any]
    """The training summary: labels, iterations, losses, options."""
    sha256: str
    """Hash of the weights (trajectories made with the model record it as ``model_hash``)."""


# ------------------------------------------------------------------------------------- sessions
def robots() -> tuple[str, ...]:
    """The names of every registered robot (built in and installed), sorted."""
    from vadcli.registry import robot_names

    return robot_names()


def load(path: str | os.PathLike[str]) -> Session:
    """The session in a file; a ``SessionFileError`` naming the file when it is not a valid one."""
    return _open(path).session


def save(session: Session, path: str | os.PathLike[str]) -> Path:
    """Write ``session`` to ``path`` atomically (temp file + rename) and return the path.

    As on the command line, a session is never written over a file it was made from (``OutputError``).
    """
    from vadcli.session.io import write_session

    if not isinstance(session, Session):
        raise InvalidInputError(f"save needs a Session, got {type(session).__name__}")
    last = session.history[-1] if session.history else {}
    inputs = [str(p["path"]) for p in last.get("parents", ()) if p.get("path")]
    write_session(session, os.fspath(path), inputs=inputs)
    return Path(path)


# ------------------------------------------------------------------------------------- commands
def query(
    *,
    model: SessionLike | None = None,
    labels: SessionLike | Sequence[SessionLike] = (),
    robot: str | None = None,
    batch: int = 20,
    strategy: str = "active",
    seed: int = 0,
    round: int | None = None,
    lexicon: str | None = None,
    alpha: float | None = None,
    base_iterations: int | None = None,
    style_iterations: int | None = None,
    plan: PlanSettings | None = None,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad query``: pick ``batch`` target emotions and optimise one query trajectory for each.

    model: a session holding a trained model (default: an untrained network, as in round 1).
    labels: the label sessions so far (the ``active`` strategy covers what they leave out; the round
    defaults to one more than theirs). robot: default the inputs' robot, else ``vacuumbot``.
    strategy: ``uniform``, ``active``, ``kmeans``, ``eval``, ``disagreement`` or ``info-gain`` (the last
    two read the model's ensemble). alpha / base_iterations /
    style_iterations (or ``plan=PlanSettings(...)``): the planner's settings (defaults 1000, 100, 300).
    """
    from vadcli.commands import query as command
    from vadcli.commands.summary import choose_robot
    from vadcli.seeding import check_seed

    check_seed(seed)
    label_inputs = [_open(source) for source in _many(labels, "labels")]
    model_input = _open(model) if model is not None else None
    record = _require_model(model_input) if model_input is not None else None
    inputs = [*label_inputs, *([model_input] if model_input is not None else [])]
    options = command.QueryOptions(
        robot=choose_robot(robot, [source.session for source in inputs]),
        batch=batch,
        strategy=strategy,
        seed=seed,
        round=round,
        plan=_plan(plan, alpha, base_iterations, style_iterations),
        lexicon=lexicon,
    )
    session = command.run(
        [source.session for source in label_inputs], options, model=record, report=_reporter(quiet, report)
    )
    return _stamped(session, "query", inputs)


def label(
    session: SessionLike,
    *,
    csv: str | os.PathLike[str] | None = None,
    answer: Callable[[Trajectory], VAD] | None = None,
    labeller: str | None = None,
    relabel: bool = False,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad label``: label a session's unlabelled trajectories.

    Without ``csv`` or ``answer`` the simulated human labels them (the robot's ``perceive``). With
    ``answer``, your function ``answer(trajectory) -> VAD`` labels each (source ``human``, labeller
    ``labeller`` or "python"). With ``csv``, labels come from a CSV file: a ``trajectory`` column (uid
    or 0-based index) and ``valence,arousal,dominance`` columns or a ``text`` column (mapped to VAD by
    the language back end). relabel: label every trajectory again, not only the unlabelled ones.
    """
    from vadcli.commands import label as command

    source = _open(session)
    reporter = _reporter(quiet, report)
    if csv is not None and answer is not None:
        raise InvalidOptionError("give csv= or answer=, not both")
    if answer is not None:
        options = command.LabelOptions(labeller=labeller or "python", relabel=relabel)
        result = command.run_answers(source.session, answer, options, source="human", report=reporter)
    elif csv is None:
        options = command.LabelOptions(labeller=labeller or "simulated-human", relabel=relabel)
        result = command.run_simulated(source.session, options, report=reporter)
    else:
        from lexicon.text import text_to_vad_for_labels

        options = command.LabelOptions(labeller=labeller or "csv-import", relabel=relabel)
        result = command.run_csv(
            source.session, Path(csv), options, text_to_vad=text_to_vad_for_labels, report=reporter
        )
    return _stamped(result, "label", [source])


def train(
    sessions: SessionLike | Sequence[SessionLike],
    *,
    method: str = "ours",
    iterations: int = 3000,
    learning_rate: float = 1e-2,
    l1: float = 2e-4,
    emotions: int = 6,
    ensemble: int = 1,
    prior: SessionLike | Sequence[SessionLike] | None = None,
    adapt: str = "finetune",
    prior_weight: float = 0.1,
    augment: Sequence[str] = (),
    seed: int = 0,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad train``: fit the style model to every label in ``sessions``; a session holding the model.

    method: ``ours``, ``sep`` or ``sep-all``. iterations: the cap of full-batch Adam (training also stops
    when the loss fell by less than 0.01 % over 100 iterations). emotions: SEP's evaluation emotions.
    ensemble: K networks (ours). prior: a session holding a population model, or label sessions to
    train one on, adapted to these labels as ``adapt`` (``finetune``, pulled towards the prior with
    ``prior_weight``, or ``head``) says. augment: symmetries of the robot's world (``"mirror"``) whose
    transform of every labelled trajectory is trained on too, with its label.
    """
    from vadcli.commands import train as command
    from vadcli.seeding import check_seed

    check_seed(seed)
    inputs = [_open(source) for source in _many(sessions, "sessions")]
    options = command.TrainOptions(
        method=method,
        iterations=iterations,
        learning_rate=learning_rate,
        l1=l1,
        seed=seed,
        evaluation_emotions=emotions,
        ensemble=ensemble,
        adapt=adapt,
        prior_weight=prior_weight,
        augment=tuple(augment),
    )
    reporter = _reporter(quiet, report)
    priors = [_open(source) for source in _many(prior, "prior")] if prior is not None else []
    record = None
    if priors:
        pairs = [(source.where, source.session) for source in priors]
        record = command.population_prior(pairs, options, report=reporter)
    session = command.run([source.session for source in inputs], options, report=reporter, prior=record)
    return _stamped(session, "train", [*inputs, *priors])


def generate(
    model: SessionLike,
    *,
    emotion: str | None = None,
    vad: str | Sequence[float] | None = None,
    task_seed: int = 0,
    tasks: int = 1,
    task: Task | Mapping[str, Any] | None = None,
    lexicon: str | None = None,
    alpha: float | None = None,
    base_iterations: int | None = None,
    style_iterations: int | None = None,
    plan: PlanSettings | None = None,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad generate``: optimise trajectories for one emotion with a trained model.

    Give exactly one of ``emotion`` (an evaluation emotion or a lexicon word) and ``vad`` (three numbers
    in [-1, 1], or ``"V,A,D"``). Tasks: ``tasks`` random ones from ``task_seed``, or one given ``task``:
    a ``Task`` or the robot's task options, e.g. ``{"start": 100, "dust": 700}`` for VacuumBot.
    """
    from vadcli.commands import generate as command

    source = _open(model)
    record = _require_model(source)
    target = command.resolve_target(emotion, _vad_text(vad), lexicon)
    options = command.GenerateOptions(
        plan=_plan(plan, alpha, base_iterations, style_iterations), task_seed=task_seed, tasks=tasks
    )
    given = _task(record.robot, task)
    session = command.run(
        record,
        [target],
        options,
        tasks=None if given is None else [given],
        report=_reporter(quiet, report),
    )
    return _stamped(session, "generate", [source])


def say(
    text: str,
    *,
    model: SessionLike | None = None,
    robot: str | None = None,
    task_seed: int = 0,
    task: Task | Mapping[str, Any] | None = None,
    lexicon: str | None = None,
    alpha: float | None = None,
    base_iterations: int | None = None,
    style_iterations: int | None = None,
    plan: PlanSettings | None = None,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad say``: text -> VAD -> one emotive trajectory; a session holding it.

    A word goes to the lexicon, a sentence to the sentence model; the trajectory's ``meta`` records the
    text, where its VAD came from and the back end. model: default the model shipped for ``robot``
    (default: the model's robot, else ``vacuumbot``). Task as for ``generate``.
    """
    from vadcli.commands import say as command
    from vadcli.commands.summary import choose_robot

    source = _open(model) if model is not None else None
    record = _require_model(source) if source is not None else None
    chosen = choose_robot(robot, [source.session] if source is not None else [])
    options = command.SayOptions(
        robot=chosen,
        task_seed=task_seed,
        plan=_plan(plan, alpha, base_iterations, style_iterations),
        lexicon=lexicon,
    )
    session, _ = command.run(
        text, options, model=record, task=_task(chosen, task), report=_reporter(quiet, report)
    )
    return _stamped(session, "say", [source] if source is not None else [])


def evaluate(
    model: SessionLike,
    *,
    emotions: int = 6,
    tasks: int = 6,
    seed: int = 0,
    reuse: bool = False,
    alpha: float | None = None,
    base_iterations: int | None = None,
    style_iterations: int | None = None,
    plan: PlanSettings | None = None,
    quiet: bool = False,
    report: Reporter | None = None,
) -> Session:
    """``vad evaluate``: Quality, Top-1 and Top-2 of a model, answered by the simulated human.

    emotions: the first N evaluation emotions (2, 4 or 6); tasks: M random tasks per emotion (and as
    many again for the choice question unless ``reuse``). The session holds the model, every evaluation
    trajectory and the results; ``evaluation(session)`` gives the metrics.
    """
    from vadcli.commands import evaluate as command

    source = _open(model)
    record = _require_model(source)
    options = command.EvaluateOptions(
        emotions=emotions,
        tasks=tasks,
        seed=seed,
        reuse=reuse,
        plan=_plan(plan, alpha, base_iterations, style_iterations),
    )
    session = command.run(record, options, report=_reporter(quiet, report))
    return _stamped(session, "evaluate", [source])


def untrained(robot: str = "vacuumbot", *, seed: int = 0) -> Session:
    """A session holding the untrained (seeded, randomly initialised) network of ``robot``: the one
    ``query(seed=seed)`` optimises with when it is given no model. A baseline for ``predict``."""
    from vadcli.model.records import untrained_model
    from vadcli.registry import load_robot
    from vadcli.seeding import check_seed

    check_seed(seed)
    robot_model = load_robot(robot)
    record = untrained_model(robot_model, seed)
    session = Session(robot=robot_model.spec.name, robot_spec=robot_model.spec.as_dict()).with_model(record)
    return _stamped(session.with_history("untrained", options={"robot": robot}, seed=seed), "untrained", [])


# ------------------------------------------------------------------------------------ looking in
def trajectories(session: SessionLike) -> list[TrajectoryArrays]:
    """Every trajectory of a session as numpy arrays, in the session's order."""
    loaded = _open(session).session
    spec = loaded.robot_spec
    names = tuple(spec["state_names"]), tuple(spec["control_names"]), tuple(spec["feature_names"])
    return [_arrays(index, item, *names) for index, item in enumerate(loaded.trajectories)]


def labels(session: SessionLike) -> LabelArrays:
    """A session's labels as numpy arrays (``vad`` has shape (N, 3); N may be 0)."""
    loaded = _open(session).session
    rows = list(loaded.labels)
    position = {item.uid: index for index, item in enumerate(loaded.trajectories)}

    def strings(name: str) -> StringArray:
        return np.array([getattr(row, name) for row in rows], dtype=np.str_)

    return LabelArrays(
        vad=np.array([row.vad.as_array() for row in rows], dtype=np.float64).reshape(-1, 3),
        index=np.array([position[row.trajectory] for row in rows], dtype=np.int64),
        trajectory=strings("trajectory"),
        source=strings("source"),
        labeller=strings("labeller"),
        time=strings("time"),
        text=strings("text"),
        text_backend=strings("text_backend"),
    )


def labels_frame(session: SessionLike) -> pandas.DataFrame:
    """A session's labels as a pandas DataFrame, one row per label: ``trajectory`` (uid), ``index``,
    ``valence``, ``arousal``, ``dominance``, ``source``, ``labeller``, ``time``, ``text``,
    ``text_backend``. Needs pandas (a ``PreconditionError`` says so when it is not installed)."""
    try:
        import pandas
    except ImportError:
        raise PreconditionError(
            "labels_frame needs pandas, which is not installed (pip install pandas); "
            "labels(session) gives the same columns as numpy arrays"
        ) from None
    table = labels(session)
    return pandas.DataFrame(
        {
            "trajectory": table.trajectory,
            "index": table.index,
            "valence": table.vad[:, 0],
            "arousal": table.vad[:, 1],
            "dominance": table.vad[:, 2],
            "source": table.source,
            "labeller": table.labeller,
            "time": table.time,
            "text": table.text,
            "text_backend": table.text_backend,
        }
    )


def model(session: SessionLike) -> ModelArrays:
    """The model a session holds, its weights as numpy arrays (copies); ``PreconditionError`` if none."""
    record = _require_model(_open(session))
    return ModelArrays(
        method=record.method,
        robot=record.robot,
        architecture=dict(record.architecture),
        networks={
            name: {parameter: np.array(array) for parameter, array in parameters.items()}
            for name, parameters in record.networks.items()
        },
        training=dict(record.training),
        sha256=record.sha256,
    )


def predict(
    model: SessionLike, trajectories: SessionLike | Sequence[TrajectoryArrays | StoredTrajectory]
) -> FloatArray:
    """Shape (N, 3): the model's VAD for each trajectory (a session's, in its order, or a list of them).

    Only ``ours`` models predict VAD (SEP models predict costs: ``PreconditionError``).
    """
    from vadcli.model.records import predict as network_predict

    record = _require_model(_open(model))
    if isinstance(trajectories, Session | str | os.PathLike):
        holder = _open(trajectories).session
        if holder.robot != record.robot:
            raise InvalidInputError(
                f"the model is for robot {record.robot!r}, the trajectories for {holder.robot!r}"
            )
        features = [item.features for item in holder.trajectories]
    else:
        features = [np.asarray(item.features, dtype=np.float64) for item in trajectories]
    if not features:
        raise PreconditionError("no trajectories to predict the VAD of")
    width = int(record.architecture["feature_dim"])
    for index, feature in enumerate(features):
        if feature.ndim != 2 or feature.shape[1] != width:
            raise InvalidInputError(
                f"trajectory {index}: features of shape {feature.shape}, the model takes (T, {width})"
            )
    return np.asarray(network_predict(record, features), dtype=np.float64)


def evaluation(session: SessionLike) -> dict[str, Any]:
    """What ``evaluate`` found: ``chance``, ``overall`` and ``per_emotion`` metrics (Quality, Top-1,
    Top-2 with standard errors, success rate), the settings, and one record per trajectory."""
    source = _open(session)
    if source.session.evaluation is None:
        raise PreconditionError(f"{source.where}: holds no evaluation (make one with evaluate(model))")
    return dict(source.session.evaluation)


# ------------------------------------------------------------------------------------- internals
@dataclass(frozen=True)
class _Input:
    """A session argument: the session, how messages name it, and how its history entry names it."""

    session: Session
    where: str
    parent: dict[str, str]
    """path and SHA-256 of the file it was read from ("" for a session in memory) and its session id."""


def _open(source: SessionLike) -> _Input:
    if isinstance(source, Session):
        memory = {"path": "", "sha256": "", "session_id": source.session_id}
        return _Input(source, f"session {source.session_id[:8]}", memory)
    if isinstance(source, str | os.PathLike):
        from vadcli.session.io import load_session

        loaded = load_session(os.fspath(source))
        return _Input(loaded.session, loaded.path, loaded.parent_record())
    raise InvalidInputError(f"expected a Session or a session file's path, got {type(source).__name__}")


def _many(value: SessionLike | Sequence[SessionLike], name: str) -> list[SessionLike]:
    if isinstance(value, Session | str | os.PathLike):
        return [value]
    if not isinstance(value, Sequence):
        raise InvalidInputError(f"{name}: expected sessions or paths, got {type(value).__name__}")
    return list(value)


def _require_model(source: _Input) -> ModelRecord:
    if source.session.model is None:
        raise PreconditionError(f"{source.where}: holds no model (make one with train(labels))")
    return source.session.model


def _stamped(session: Session, function: str, inputs: Sequence[_Input]) -> Session:
    """``session`` with its last history entry naming this call and its inputs (as the CLI's write)."""
    from dataclasses import replace

    history = list(session.history)
    if history:
        parents = [source.parent for source in inputs]
        history[-1] = dict(history[-1]) | {"argv": [f"vadcli.api.{function}"], "parents": parents}
    return replace(session, history=tuple(history))


def _plan(
    plan: PlanSettings | None, alpha: float | None, base_iterations: int | None, style_iterations: int | None
) -> PlanSettings:
    from vadcli import defaults
    from vadcli.planning import PlanSettings

    given = {"alpha": alpha, "base_iterations": base_iterations, "style_iterations": style_iterations}
    if plan is not None:
        if any(value is not None for value in given.values()):
            raise InvalidOptionError(
                "give plan=PlanSettings(...) or alpha/base_iterations/style_iterations, not both"
            )
        return plan
    return PlanSettings(
        alpha=defaults.ALPHA if alpha is None else alpha,
        base_iterations=defaults.BASE_ITERATIONS if base_iterations is None else base_iterations,
        style_iterations=defaults.STYLE_ITERATIONS if style_iterations is None else style_iterations,
    )


def _vad_text(vad: str | Sequence[float] | None) -> str | None:
    """``vad`` as the command line's ``V,A,D`` text (numbers written exactly)."""
    if vad is None or isinstance(vad, str):
        return vad
    values = np.asarray(vad, dtype=np.float64).reshape(-1)
    return ",".join(repr(float(value)) for value in values)


def _task(robot: str, task: Task | Mapping[str, Any] | None) -> Task | None:
    if task is None or isinstance(task, Task):
        return task
    from vadcli.registry import entry_for

    return entry_for(robot).make_task(dict(task))


def _reporter(quiet: bool, report: Reporter | None) -> Reporter:
    if report is not None:
        return report
    from vadcli.console import RichReporter

    return RichReporter(quiet=quiet)


def _arrays(
    index: int,
    item: StoredTrajectory,
    state_names: tuple[str, ...],
    control_names: tuple[str, ...],
    feature_names: tuple[str, ...],
) -> TrajectoryArrays:
    trajectory = item.trajectory
    solve = trajectory.solve
    return TrajectoryArrays(
        index=index,
        uid=item.uid,
        states=np.array(trajectory.states),
        controls=np.array(trajectory.controls),
        dts=np.array(trajectory.dts),
        times=np.array(trajectory.times),
        features=np.array(item.features),
        target=None if trajectory.target is None else trajectory.target.as_array(),
        target_name=item.target_name,
        origin=item.origin,
        round=item.round,
        seed=item.seed,
        task=dict(trajectory.task.params),
        status="" if solve is None else solve.status,
        success=None if solve is None else solve.success,
        state_names=state_names,
        control_names=control_names,
        feature_names=feature_names,
    )
