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
import contextlib
import functools
import heapq
import itertools
import multiprocessing
import os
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


WORKER_NICENESS = 10
"""How much lower than the server the pool's processes run: training and planning take whatever CPU the
answers leave, so an answer never waits for a core behind a background job."""
PRIORITY_WAITING = 0
"""A job a participant is waiting for now (their round is complete)."""
PRIORITY_AHEAD = 1
"""A job prepared ahead of time (a new participant's first round, while they read the consent)."""
PRIORITY_DRAW = 2
"""Drawing a ready round's motions ahead of the page asking for them (the server draws any not yet
drawn when asked, so this only ever saves time)."""


def _start_worker(study: str | None = None) -> None:
    """A pool process's start: lower priority, one thread for BLAS (and for torch, should a job fall back
    to it), and the modules a job needs imported and run once (the first training step and the first
    plan are slower than the next ones), so that the first participant's job does not pay for them.
    Training (in C) and VacuumBot's planner need no torch; it is not imported here."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    with contextlib.suppress(OSError):  # not allowed here: the pool still works, at the server's priority
        os.nice(WORKER_NICENESS)
    threading.Thread(target=_exit_with_server, args=(os.getppid(),), daemon=True).start()
    if study is not None:
        warm_up(Path(study))


def _exit_with_server(server: int) -> None:
    """End this pool process once the server that started it is gone (stopped with a signal, killed
    with -9, crashed): the process is then adopted by another, so its parent changes. Without this, a
    worker in the middle of a job outlived the server and kept a core busy."""
    while os.getppid() == server:
        time.sleep(PARENT_CHECK_S)
    os._exit(0)


PARENT_CHECK_S = 0.5
"""How often a pool process checks that its server is still there."""


def warm_up(study: Path) -> dict[str, Any]:
    """Train a network on one practice label for a few steps and plan one motion: everything a job
    imports and compiles, nothing written."""
    from vadcli.commands import query, train
    from vadcli.registry import load_robot
    from vadcli.session.io import read_session
    from vadcli.session.model import Label
    from vadcli.study import config as study_config
    from vadcli.study.store import COMMON

    start = time.perf_counter()
    config = study_config.load(study)
    if not (study / COMMON).exists():
        return {"total_s": 0.0}
    common = read_session(study / COMMON)
    robot = load_robot(config.robot)
    first = common.trajectories[0]
    labelled = common.with_labels(
        [Label(trajectory=first.uid, vad=robot.perceive(first.trajectory), source="simulated")]
    )
    trained = train.run([labelled], train.TrainOptions(seed=0, iterations=5))
    options = query.QueryOptions(
        robot=config.robot,
        batch=1,
        strategy=config.strategy,
        seed=0,
        round=1,
        plan=config.plan_settings(),
        evaluation_emotions=config.evaluation_emotions,
    )
    query.run([labelled], options, model=trained.model)
    return {"total_s": time.perf_counter() - start}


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
        trained = train.run(labels, config.train_options(seed))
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
    planned_at = time.perf_counter()
    queries = query.run(labels, options, model=model)
    write_session(queries, home / ROUND_FILE.format(round_index + 1))
    end = time.perf_counter()
    return {"train_s": trained_s, "plan_s": end - planned_at, "total_s": end - start}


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
    trained = train.run([labelled], config.train_options(seed))
    write_session(trained, home / MODEL_FILE.format(config.rounds))
    trained_s = time.perf_counter() - start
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
    end = time.perf_counter()
    return {"train_s": trained_s, "plan_s": end - start - trained_s, "total_s": end - start}


def render_motion(study: str, participant: str, file: str, uid: str) -> dict[str, Any]:
    """Draw motion ``uid`` of ``file`` (a participant's round or evaluation, or with ``participant``
    "" the shared motions; names the server made) into the study's motion cache, unless it is there.
    One motion a job, so that a participant's round never waits long behind drawing."""
    from vadcli.registry import entry_for
    from vadcli.session.io import read_session
    from vadcli.study import config as study_config
    from vadcli.study.motion import cached_path, render_to_cache

    start = time.perf_counter()
    folder = Path(study)
    config = study_config.load(folder)
    renderer = entry_for(config.robot).renderer_module()
    path = folder / file if participant == "" else folder / "participants" / participant / file
    if renderer is None or cached_path(folder, uid).exists() or not path.exists():
        return {"drawn": 0, "total_s": time.perf_counter() - start}
    for item in read_session(path).trajectories:
        if item.uid == uid:
            render_to_cache(folder, renderer, uid, item.trajectory)
            return {"drawn": 1, "total_s": time.perf_counter() - start}
    return {"drawn": 0, "total_s": time.perf_counter() - start}


MAX_RESTARTS = 10
"""A pool broken this many times is not replaced again: its jobs fail, and the dashboard says so."""


class Worker:
    """A pool for the jobs above; ``submit(key, function, *args, on_done=..., priority=...)`` runs each
    key once at a time. ``on_done(key, result, error)`` is called in a pool thread when a job ends.

    Jobs wait in the pool's own queue, lowest ``priority`` first and then in the order they came, and go
    to a process only when one is free: a participant waiting for their next round is served before a
    round prepared ahead for someone still reading the consent."""

    def __init__(self, processes: int, study: Path | None = None) -> None:
        """``study``: warm each process up on this study's shared motions as it starts."""
        self._processes = processes
        self._study = study
        self._executor = self._new_executor()
        self.restarts = 0
        """How many times a broken pool (a process killed, e.g. by the kernel when memory ran out) was
        replaced by a fresh one; the jobs it held were queued again (every job can run twice)."""
        self._slots = max(processes, 1)
        self._running = 0
        self._queue: list[tuple[int, int, str, Callable[..., dict[str, Any]], tuple[Any, ...]]] = []
        self._order = itertools.count()
        self._pending: dict[str, float] = {}
        self._queued: dict[str, tuple[int, int]] = {}
        """The queue entry (priority, order) that stands for each key still waiting for a process."""
        self._callbacks: dict[str, Callable[[str, dict[str, Any] | None, str | None], None]] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._warming: list[concurrent.futures.Future[Any]] = []
        self.finished: list[dict[str, Any]] = []
        """Every job that ended: key, seconds from submission (``seconds``) and in the queue
        (``queued_s``), the job's own timings, and its error line (if it failed)."""

    def _new_executor(self) -> concurrent.futures.Executor:
        if self._processes > 0:
            context = multiprocessing.get_context("spawn")
            return concurrent.futures.ProcessPoolExecutor(
                self._processes,
                mp_context=context,
                initializer=_start_worker,
                initargs=(None if self._study is None else str(self._study),),
            )
        return concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vad-study-worker")

    def _replace_broken(self, broken: concurrent.futures.Executor) -> None:
        """A fresh pool for one that broke (called with the lock held; once per broken pool)."""
        if self._executor is broken and not self._closed:
            broken.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new_executor()
            self._warming = []
            self.restarts += 1

    def start(self) -> None:
        """Start the processes now (they warm up while nobody waits), not at the first job."""
        if isinstance(self._executor, concurrent.futures.ProcessPoolExecutor) and not self._warming:
            # A spawning pool starts one process per job it is given; each warms up as it starts.
            self._warming = [self._executor.submit(time.perf_counter) for _ in range(self._slots)]

    def warm(self) -> bool:
        """Whether the processes have started and warmed up (a thread pool is always warm)."""
        return all(future.done() for future in self._warming)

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
        priority: int = PRIORITY_WAITING,
    ) -> bool:
        with self._lock:
            if self._closed:
                return False
            if key in self._pending:
                queued = self._queued.get(key)
                if queued is None or queued[0] <= priority:
                    return False
                # Still waiting, and now needed sooner: a new entry takes the old one's place.
            else:
                self._pending[key] = time.perf_counter()
                self._callbacks[key] = on_done
            entry = (priority, next(self._order))
            self._queued[key] = entry
            heapq.heappush(self._queue, (*entry, key, function, args))
            self._dispatch()
        return True

    def _dispatch(self) -> None:
        """Hand queued jobs to free processes (called with the lock held)."""
        while self._queue and self._running < self._slots and not self._closed:
            priority, order, key, function, args = heapq.heappop(self._queue)
            if self._queued.get(key) != (priority, order):
                continue  # an entry replaced by a sooner one
            del self._queued[key]
            started = time.perf_counter()
            executor = self._executor
            try:
                future = executor.submit(function, *args)
            except concurrent.futures.BrokenExecutor:
                self._replace_broken(executor)
                future = self._executor.submit(function, *args)
            self._running += 1
            future.add_done_callback(
                functools.partial(self._finished, key, started, executor, priority, function, args)
            )

    def _finished(
        self,
        key: str,
        started: float,
        executor: concurrent.futures.Executor,
        priority: int,
        function: Callable[..., dict[str, Any]],
        args: tuple[Any, ...],
        done: concurrent.futures.Future[Any],
    ) -> None:
        error: str | None = None
        result: dict[str, Any] | None = None
        if done.cancelled() or isinstance(done.exception(), concurrent.futures.BrokenExecutor):
            with self._lock:
                self._running -= 1
                if self._closed:
                    self._pending.pop(key, None)
                    self._callbacks.pop(key, None)
                    return
                if self.restarts < MAX_RESTARTS:
                    # The job did not fail: its process was killed. Run it again in a fresh pool.
                    self._replace_broken(executor)
                    entry = (priority, next(self._order))
                    self._queued[key] = entry
                    heapq.heappush(self._queue, (*entry, key, function, args))
                    self._dispatch()
                    return
                self._running += 1  # given up: reported below as the job's failure
        try:
            result = done.result()
        except concurrent.futures.CancelledError:
            error = "cancelled"
        except Exception as failure:  # recorded and shown on the dashboard, never hidden
            error = f"{type(failure).__name__}: {failure}".splitlines()[0]
            if not isinstance(failure, concurrent.futures.process.BrokenProcessPool):
                error += " | " + traceback.format_exception_only(failure)[-1].strip()
        with self._lock:
            self._running -= 1
            on_done = self._callbacks.pop(key, None)
        try:
            if on_done is not None:
                on_done(key, result, error)  # while the key is still pending: nobody queues it again
        finally:
            with self._lock:
                submitted = self._pending.pop(key, started)
                self.finished.append(
                    {
                        "key": key,
                        "seconds": time.perf_counter() - submitted,
                        "queued_s": started - submitted,
                        "error": error,
                        **(result or {}),
                    }
                )
                self._dispatch()

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._queue.clear()
            self._queued.clear()
        self._executor.shutdown(wait=False, cancel_futures=True)
