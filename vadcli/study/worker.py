"""The background work of a study: train a participant's model and plan their next round or their
evaluation, off the server's event loop, with the same command functions as ``vad train``,
``vad query`` and ``vad evaluate``.

Each job reads the participant's files and writes its result as new files (atomically), so a job killed
half-way leaves nothing half-written and is simply run again; the server derives every participant's
state from the files. ``Worker`` runs jobs in a pool of processes (training and planning hold the CPU,
and the processes keep them away from answer handling) or, with ``processes=0``, in one thread of the
server (tests). A job already queued for a participant is not queued twice.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from vadcli.seeding import child_seed

ROUND_FILE = "round-{}.h5"
MODEL_FILE = "model-{}.h5"
SESSION_FILE = "session.h5"
EVALUATION_FILE = "evaluation.h5"
ANSWERS_FILE = "answers.jsonl"


def _quiet_torch() -> None:
    import torch

    torch.set_num_threads(1)


def plan_common(study: Path) -> dict[str, Any]:
    """The practice motion and the attention-check motions (``common.h5``), the same for everyone:
    a ``vad query`` round with uniform targets, planned with the study's starting model (or an
    untrained one)."""
    from vadcli.commands import query
    from vadcli.session.io import read_session, write_session
    from vadcli.study import config as study_config
    from vadcli.study.store import COMMON

    config = study_config.load(study)
    model_file = study_config.model_path(study, config)
    model = read_session(model_file).model if model_file is not None else None
    options = query.QueryOptions(
        robot=config.robot,
        batch=1 + config.attention_checks,
        strategy="uniform",
        seed=child_seed(config.seed, "common"),
        round=0,
        plan=config.plan_settings(),
    )
    session = query.run([], options, model=model)
    write_session(session, study / COMMON)
    return {"trajectories": len(session.trajectories)}


def prepare_round(study: str, participant: str, seed: int, round_index: int) -> dict[str, Any]:
    """Round ``round_index`` (0-based) of a participant's queries: round 0 with the study's starting
    model (or an untrained one), later rounds with a model trained on every label so far
    (``model-K.h5``). Writes ``round-(K+1).h5``."""
    from vadcli.commands import query, train
    from vadcli.session.io import read_session, write_session
    from vadcli.study import config as study_config

    start = time.perf_counter()
    folder = Path(study)
    config = study_config.load(folder)
    home = folder / "participants" / participant
    if (home / ROUND_FILE.format(round_index + 1)).exists():
        return {"total_s": 0.0, "skipped": True}  # done before (a job queued twice)
    labels = []
    model = None
    if round_index == 0:
        model_file = study_config.model_path(folder, config)
        model = read_session(model_file).model if model_file is not None else None
    else:
        labelled = read_session(home / SESSION_FILE)
        labels = [labelled]
        trained = train.run(labels, train.TrainOptions(seed=seed, iterations=config.train_iterations))
        write_session(trained, home / MODEL_FILE.format(round_index))
        model = trained.model
    trained_s = time.perf_counter() - start
    options = query.QueryOptions(
        robot=config.robot,
        batch=config.queries_per_round,
        strategy=config.strategy,
        seed=seed,
        round=round_index,
        plan=config.plan_settings(),
        evaluation_emotions=config.evaluation_emotions,
    )
    queries = query.run(labels, options, model=model)
    write_session(queries, home / ROUND_FILE.format(round_index + 1))
    return {"train_s": trained_s, "total_s": time.perf_counter() - start}


def prepare_evaluation(study: str, participant: str, seed: int) -> dict[str, Any]:
    """The final model (trained on every label, ``model-R.h5``) and the evaluation motions it makes
    (``evaluation.h5``: exactly the trajectories ``vad evaluate --model model-R.h5 -N N -M M --seed
    SEED`` with the study's plan settings optimises)."""
    from vadcli.commands import train
    from vadcli.evaluation import evaluation_items, evaluation_requests
    from vadcli.planning import plan
    from vadcli.registry import load_robot
    from vadcli.session.io import read_session, write_session
    from vadcli.session.model import Session
    from vadcli.study import config as study_config

    start = time.perf_counter()
    folder = Path(study)
    config = study_config.load(folder)
    home = folder / "participants" / participant
    if (home / EVALUATION_FILE).exists():
        return {"total_s": 0.0, "skipped": True}  # done before (a job queued twice)
    labelled = read_session(home / SESSION_FILE)
    trained = train.run([labelled], train.TrainOptions(seed=seed, iterations=config.train_iterations))
    write_session(trained, home / MODEL_FILE.format(config.rounds))
    model = trained.model
    assert model is not None
    items = evaluation_items(model.robot, config.evaluation_emotions, config.evaluation_tasks, seed)
    stored = plan(
        model.robot,
        evaluation_requests(items, config.evaluation_emotions),
        model,
        config.plan_settings(),
        description="evaluation",
    )
    robot = load_robot(model.robot)
    session = (
        Session(robot=model.robot, robot_spec=robot.spec.as_dict())
        .with_model(model)
        .with_trajectories(stored)
        .with_history(
            "study-evaluation",
            options={
                "participant": participant,
                "emotions": config.evaluation_emotions,
                "tasks": config.evaluation_tasks,
                "plan": asdict(config.plan_settings()),
            },
            seed=seed,
        )
    )
    write_session(session, home / EVALUATION_FILE)
    return {"total_s": time.perf_counter() - start}


class Worker:
    """A pool for the jobs above; ``submit(key, function, *args, on_done=...)`` runs each key once at
    a time. ``on_done(key, result, error)`` is called in a pool thread when a job ends."""

    def __init__(self, processes: int) -> None:
        self._executor: concurrent.futures.Executor
        if processes > 0:
            context = multiprocessing.get_context("spawn")
            self._executor = concurrent.futures.ProcessPoolExecutor(
                processes, mp_context=context, initializer=_quiet_torch
            )
        else:
            self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vad-study-worker")
        self._pending: dict[str, concurrent.futures.Future[Any]] = {}
        self._lock = threading.Lock()
        self.finished: list[dict[str, Any]] = []
        """Every job that ended: key, seconds from submission, and its error line (if it failed)."""

    def busy(self, key: str) -> bool:
        with self._lock:
            return key in self._pending

    def pending(self) -> int:
        with self._lock:
            return len(self._pending)

    def submit(
        self,
        key: str,
        function: Callable[..., dict[str, Any]],
        *args: Any,
        on_done: Callable[[str, dict[str, Any] | None, str | None], None],
    ) -> bool:
        with self._lock:
            if key in self._pending:
                return False
            submitted = time.perf_counter()
            future = self._executor.submit(function, *args)
            self._pending[key] = future

        def finished(done: concurrent.futures.Future[Any]) -> None:
            error: str | None = None
            result: dict[str, Any] | None = None
            try:
                result = done.result()
            except Exception as failure:  # recorded and shown on the dashboard, never hidden
                error = f"{type(failure).__name__}: {failure}".splitlines()[0]
                if not isinstance(failure, concurrent.futures.process.BrokenProcessPool):
                    error += " | " + traceback.format_exception_only(failure)[-1].strip()
            try:
                on_done(key, result, error)  # while the key is still pending: nobody queues it again
            finally:
                with self._lock:
                    self._pending.pop(key, None)
                    self.finished.append(
                        {
                            "key": key,
                            "seconds": time.perf_counter() - submitted,
                            "error": error,
                            **(result or {}),
                        }
                    )

        future.add_done_callback(finished)
        return True

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
