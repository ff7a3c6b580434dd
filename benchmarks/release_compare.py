"""`vad query` against the authors' release, as whole cold processes timed from start to exit, interleaved.

The targets: a cold ``vad query --batch 6`` at least 50x faster than the release planning the
same six VacuumBot queries, and a cold ``vad query --robot cassie --batch 3`` at least 20x faster than the
release planning three Cassie trajectories. Each round runs release, vad, release, vad (VacuumBot, then
Cassie), so a change in the machine's load reaches both sides alike; the table gives medians over the
rounds, the CPU time (user + system of the process and its children), and the 1-minute load average read
before each run. The release's side is ``benchmarks/release_driver.py`` run with the release's Python (it
imports the release's modules from ``--release``; no release code is in this repository).

    python -m benchmarks.release_compare --release /tmp/release/src \
        --release-python /tmp/release/venv/bin/python --rounds 5

Setting up the release (what was done on the benchmark machine, 2026-12-18; Python 3.11, x86_64, CPU):

1. The code: the public repository ``arjunsripathy/robot_emotive_space`` (commit 2b7b029, "added feature
   names"), unpacked into a directory of its own, for example
   ``git clone https://github.com/arjunsripathy/robot_emotive_space /tmp/release/src``. It has no licence:
   read it, run it, copy none of it.
2. Its environment, apart from ours::

       python3.11 -m venv /tmp/release/venv
       /tmp/release/venv/bin/pip install torch==2.13.0 numpy==2.4.6 pyglet==1.5.31 scipy pandas matplotlib \
           pillow six scikit-learn nltk transformers==5.27.1 casadi==3.6.7

   (torch from the CPU wheel our venv uses). pyglet must be 1.5 (the 1.x API the release uses).
   ``casadi==3.6.7`` is the newest CasADi on which the release's Cassie optimiser runs unmodified: from 3.7.0
   its ``0.0 ** expr`` height term has a NaN gradient, IPOPT stops at iteration 0 and the release silently
   returns its initial guess (anchor study Cassie §6.2). With a newer CasADi this benchmark still runs, and
   its notes report the IPOPT statuses so the failure shows; to see it, give ``--release-python`` a second
   venv whose only package is ``casadi==3.8.2`` plus a ``.pth`` file naming the first venv's
   site-packages. ``transformers`` is only imported.
3. A virtual display: the release opens a pyglet window and loads its sprites at import time (its VacuumBot
   constants come from the sprites' sizes). Debian: ``apt-get install xvfb``. This script starts one
   ``Xvfb`` for the whole run, outside the timed processes.
4. Nothing else: ``release_driver.py`` stubs ``wandb``, ``boxsdk`` and nltk's tagger (its data cannot be
   downloaded), answers the release's ``input()`` prompt, runs torch on one thread, and works in a scratch
   copy of the release's directory layout so the checkout is never written to (see its docstring).

What each side does (seed 1 for the release, ``--seed`` for vad, both their first round with an untrained
network and uniform-random targets): the release builds its ``Interface`` as its entry point does, draws the
targets from its first-round curriculum and plans each (VacuumBot: Adam on the torch rollout, base then
style; Cassie: CasADi/IPOPT base and style solves, whole-body motion, ``motion.csv``); vad runs
``vad query [--robot cassie] --batch N -q -o OUT``.

vad compiles its Cassie NLPs in the background the first time it meets them (``docs/cassie.md`` §4):
fill the cache before timing (one untimed ``VAD_COMPILE=now vad query --robot cassie --batch 3``, with
the same ``VAD_CACHE_DIR``), or set ``VAD_COMPILE=off`` to time symbolic builds, so that no compile
runs beside a timed process.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.table import Table

DRIVER = Path(__file__).with_name("release_driver.py")
WORKS = {"vacuumbot": 6, "cassie": 3}
"""Robot and batch size of each comparison (the project's speed targets)."""
TARGET_RATIO = {"vacuumbot": 50.0, "cassie": 20.0}


@dataclass
class Run:
    seconds: float
    cpu_seconds: float
    load_before: float
    details: dict[str, object] = field(default_factory=dict)


def _timed(command: list[str], env: dict[str, str], log: Path) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, the process and what it waited for) of ``command``."""
    with open(log, "wb") as handle:
        start = time.perf_counter()
        process = subprocess.Popen(command, env=env, stdout=handle, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(process.pid, 0)
        seconds = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        tail = log.read_text(errors="replace")[-3000:]
        raise SystemExit(f"{' '.join(command)} exited with {process.returncode}; its output ends:\n{tail}")
    return seconds, usage.ru_utime + usage.ru_stime


@contextlib.contextmanager
def _virtual_display() -> Iterator[str]:
    """An Xvfb display for the release's pyglet window, started once and outside the timings."""
    if shutil.which("Xvfb") is None:
        raise SystemExit("Xvfb not found: install Debian's xvfb (the release opens a window at import)")
    read, write = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-nolisten", "tcp", "-screen", "0", "1280x1024x24"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as handle:
        number = handle.readline().strip()
    try:
        if not number:
            raise SystemExit("Xvfb did not start")
        yield f":{number}"
    finally:
        server.terminate()
        server.wait()


def _release_run(args: argparse.Namespace, robot: str, display: str, scratch: Path, index: int) -> Run:
    out = scratch / f"release-{robot}-{index}.json"
    command = [str(args.release_python), str(DRIVER), "--release", str(args.release), "--robot", robot]
    command += ["--count", str(WORKS[robot]), "--seed", "1", "--json", str(out)]
    env = {**os.environ, "DISPLAY": display, "MPLBACKEND": "Agg"}
    load = os.getloadavg()[0]
    seconds, cpu = _timed(command, env, scratch / f"release-{robot}-{index}.log")
    return Run(seconds, cpu, load, json.loads(out.read_text()))


def _vad_run(args: argparse.Namespace, robot: str, scratch: Path, index: int) -> Run:
    out = scratch / f"vad-{robot}-{index}.h5"
    command = [str(args.vad), "query", "--robot", robot, "--batch", str(WORKS[robot])]
    command += ["--seed", str(args.seed), "-q", "-o", str(out)]
    load = os.getloadavg()[0]
    seconds, cpu = _timed(command, dict(os.environ), scratch / f"vad-{robot}-{index}.log")
    if not out.is_file():
        raise SystemExit(f"{' '.join(command)} wrote no {out}")
    return Run(seconds, cpu, load)


def _release_note(robot: str, runs: list[Run]) -> str:
    """What the release's own timers and solver statuses say, over all rounds (medians)."""

    def median(key: str) -> float:
        return statistics.median(float(run.details[key]) for run in runs)  # type: ignore[arg-type]

    trajectories: list[dict[str, object]] = [t for run in runs for t in run.details["trajectories"]]  # type: ignore[attr-defined]
    wall = statistics.median(float(t["seconds"]) for t in trajectories)  # type: ignore[arg-type]
    cpu = statistics.median(float(t["cpu_seconds"]) for t in trajectories)  # type: ignore[arg-type]
    note = (
        f"imports {median('import_s'):.1f} s ({median('import_cpu_s'):.1f} s CPU), set-up "
        f"{median('setup_s'):.1f} s ({median('setup_cpu_s'):.1f} s CPU), per trajectory {wall:.1f} s "
        f"({cpu:.1f} s CPU)"
    )
    if robot == "cassie":
        solved = sum(t["base_status"] == t["style_status"] == "Solve_Succeeded" for t in trajectories)
        moved = sum(bool(t["style_moved"]) for t in trajectories)
        note += (
            f"; CasADi {runs[0].details['casadi']}: {solved}/{len(trajectories)} with both IPOPT solves "
            f"Solve_Succeeded, {moved}/{len(trajectories)} style solutions differ from their base "
            "(each counted as a trajectory either way)"
        )
    return note


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--release", type=Path, required=True, help="checkout of robot_emotive_space")
    parser.add_argument("--release-python", type=Path, required=True, help="Python of the release's venv")
    parser.add_argument(
        "--vad", type=Path, default=Path(sys.executable).with_name("vad"), help="vad executable"
    )
    parser.add_argument("--rounds", type=int, default=3, help="interleaved release/vad pairs per work")
    parser.add_argument("--seed", type=int, default=0, help="vad's --seed")
    parser.add_argument("--only", choices=sorted(WORKS), help="one robot only")
    args = parser.parse_args()
    for path, what in (
        (args.release / "robot_style_cost", "--release"),
        (args.release_python, "--release-python"),
    ):
        if not path.exists():
            raise SystemExit(f"{what}: {path} does not exist")
    if not args.vad.is_file():
        raise SystemExit(f"--vad: {args.vad} does not exist")
    args.release = args.release.resolve()
    robots = [args.only] if args.only else list(WORKS)
    console = Console(width=max(110, shutil.get_terminal_size().columns))
    results: dict[str, tuple[list[Run], list[Run]]] = {robot: ([], []) for robot in robots}
    with tempfile.TemporaryDirectory(prefix="release-compare-") as temporary, _virtual_display() as display:
        scratch = Path(temporary)
        for index in range(args.rounds):
            for robot in robots:
                release_run = _release_run(args, robot, display, scratch, index)
                results[robot][0].append(release_run)
                vad_run = _vad_run(args, robot, scratch, index)
                results[robot][1].append(vad_run)
                print(
                    f"round {index + 1}/{args.rounds} {robot}: release {release_run.seconds:.1f} s "
                    f"(load {release_run.load_before:.1f}), vad {vad_run.seconds:.2f} s "
                    f"(load {vad_run.load_before:.1f})",
                    file=sys.stderr,
                    flush=True,
                )
    table = Table(
        title=f"Cold processes, release vs vad query, interleaved, {args.rounds} round(s)",
        caption="vacuumbot: vad query --batch 6; cassie: vad query --robot cassie --batch 3 (-q -o OUT)",
    )
    for column in ("work", "release s", "vad s", "ratio (CPU)", "target", "CPU s release/vad",
                   "load release", "load vad"):  # fmt: skip
        table.add_column(column)
    notes = []
    for robot in robots:
        release_runs, vad_runs = results[robot]
        release_s = statistics.median(run.seconds for run in release_runs)
        vad_s = statistics.median(run.seconds for run in vad_runs)
        release_cpu = statistics.median(run.cpu_seconds for run in release_runs)
        vad_cpu = statistics.median(run.cpu_seconds for run in vad_runs)
        table.add_row(
            f"{robot} x{WORKS[robot]}",
            f"{release_s:.1f}",
            f"{vad_s:.2f}",
            f"{release_s / vad_s:.1f}x ({release_cpu / vad_cpu:.1f}x)",
            f"≥ {TARGET_RATIO[robot]:.0f}x",
            f"{release_cpu:.1f} / {vad_cpu:.1f}",
            " ".join(f"{run.load_before:.1f}" for run in release_runs),
            " ".join(f"{run.load_before:.1f}" for run in vad_runs),
        )
        notes.append(f"release, {robot}: {_release_note(robot, release_runs)}")
    console.print(table)
    for note in notes:
        console.print(note)


if __name__ == "__main__":
    main()
