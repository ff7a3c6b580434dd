"""Where independent jobs run: in this process, in a local process pool, or on a Ray cluster.

A job is a JSON-able dict handed to a module-level function that returns a JSON-able dict, so every
executor moves only plain data. Results never depend on the executor or the number of workers: each
job seeds itself from its own description and runs PyTorch on one thread (``single_thread_torch``), so
the same job gives the same floating-point numbers wherever it runs.

* ``serial``: one job after the other in this process (``--workers 1``).
* ``process``: ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method (no forked
  copies of a half-initialised torch), one thread per worker; default: all local cores.
* ``ray``: the same jobs as Ray tasks (``pip install vad[ray]``); ``address`` joins a running cluster
  (e.g. ``ray://head:10001`` or ``auto``), no address starts a local instance. Workers must have vad
  installed (the same version, so the numbers agree).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

from vadcli.errors import InvalidOptionError, PreconditionError, VadError

Job = dict[str, Any]
JobFunction = Callable[[Job], Job]
EXECUTORS = ("process", "serial", "ray")
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@contextmanager
def single_thread_torch() -> Iterator[None]:
    """Run the body with one intra-op PyTorch thread (restored afterwards)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _initialise_worker() -> None:
    for name in _THREAD_VARIABLES:
        os.environ[name] = "1"
    import torch

    torch.set_num_threads(1)


class Executor(Protocol):
    name: str
    workers: int

    def map_unordered(self, function: JobFunction, jobs: Sequence[Job]) -> Iterator[tuple[int, Job]]:
        """Run ``function`` on every job; yield (job index, result) as each finishes, in any order.

        Closing the iterator early (an error, Ctrl-C) cancels the jobs that have not started.
        """
        ...


class SerialExecutor:
    name = "serial"
    workers = 1

    def map_unordered(self, function: JobFunction, jobs: Sequence[Job]) -> Iterator[tuple[int, Job]]:
        for index, job in enumerate(jobs):
            yield index, function(job)


class ProcessExecutor:
    name = "process"

    def __init__(self, workers: int, start_method: str = "spawn") -> None:
        if workers <= 0:
            raise InvalidOptionError(f"--workers must be positive, got {workers}")
        if start_method not in ("spawn", "forkserver"):
            raise InvalidOptionError(f"start method must be spawn or forkserver, got {start_method!r}")
        self.workers = workers
        self.start_method = start_method

    def map_unordered(self, function: JobFunction, jobs: Sequence[Job]) -> Iterator[tuple[int, Job]]:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        if not jobs:
            return
        context = multiprocessing.get_context(self.start_method)
        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(jobs)), mp_context=context, initializer=_initialise_worker
        )
        pending: dict[Future[Job], int] = {}
        try:
            pending = {pool.submit(function, job): index for index, job in enumerate(jobs)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    index = pending.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        raise VadError(
                            "a worker process died (out of memory or killed); the runs finished so far "
                            "are kept, run the same command again to resume"
                        ) from None
                    yield index, result
        finally:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise PreconditionError(
                "--executor ray needs Ray: pip install 'vad[ray]' (or pip install ray)"
            ) from None
        self._ray = ray
        self.address = address
        self._started_here = not ray.is_initialized()
        if self._started_here:
            runtime_env = {"env_vars": dict.fromkeys(_THREAD_VARIABLES, "1")}
            if address:
                ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
            else:
                ray.init(
                    num_cpus=workers or os.cpu_count() or 1,
                    include_dashboard=False,
                    runtime_env=runtime_env,
                    log_to_driver=False,
                )
        self.workers = int(ray.cluster_resources().get("CPU", 1))

    def map_unordered(self, function: JobFunction, jobs: Sequence[Job]) -> Iterator[tuple[int, Job]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=0)(function)
        pending = {remote.remote(job): index for index, job in enumerate(jobs)}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for reference in done:
                    index = pending.pop(reference)
                    yield index, ray.get(reference)
        finally:
            for reference in pending:
                ray.cancel(reference, force=True)

    def shutdown(self) -> None:
        if self._started_here:
            self._ray.shutdown()


def make_executor(name: str, workers: int | None = None, address: str | None = None) -> Executor:
    """An executor by its command-line name; ``workers`` None or 0 means every local core."""
    if workers is not None and workers < 0:
        raise InvalidOptionError(f"--workers must be positive (0 = all cores), got {workers}")
    count = workers or os.cpu_count() or 1
    if address and name != "ray":
        raise InvalidOptionError("--address is for --executor ray")
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return SerialExecutor() if count == 1 else ProcessExecutor(count)
    if name == "ray":
        return RayExecutor(address, workers or None)
    raise InvalidOptionError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
