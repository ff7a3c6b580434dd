"""Screenshots for the docs and speed measurements of the labeller, on a demo VacuumBot session.

    python -m vadcli.labeller.showcase screenshots docs/figures   # SVG (+ PNG when cairosvg is there)
    python -m vadcli.labeller.showcase bench                      # redraw rate, next-query latency

The demo motions are rolled out with VacuumBot's own dynamics from bang-bang controls plus random jumps
and arm swings (no optimiser, so this takes a second).
"""

from __future__ import annotations

import asyncio
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vadcli.session.io import write_session
from vadcli.session.model import Session, StoredTrajectory
from vadcli.types import VAD

if TYPE_CHECKING:
    from vadcli.labeller.motion_app import MotionApp


def demo_session(count: int = 6, seed: int = 0) -> Session:
    """``count`` VacuumBot motions with random tasks, jumps and arm swings (real dynamics)."""

    from robots.vacuumbot import VacuumBot

    robot = VacuumBot()
    rng = np.random.default_rng(seed)
    items = []
    for _ in range(count):
        task = robot.sample_task(rng)
        controls = robot.initial_controls(task)
        steps = controls.shape[0]
        for _ in range(int(rng.integers(1, 3))):
            controls[int(rng.integers(1, max(2, steps - 4))), 2] = 1.0  # a jump
        swing = int(rng.integers(2, max(3, steps - 3)))
        controls[swing, 1] = float(rng.uniform(0.4, 1.0)) * float(rng.choice([-1.0, 1.0]))
        controls[min(swing + 1, steps - 1), 1] = -controls[swing, 1]
        trajectory = robot.simulate(task, controls, float(rng.uniform(0.15, 0.25)))
        items.append(StoredTrajectory(trajectory=trajectory, features=robot.features(trajectory), round=0))
    return Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()).with_trajectories(items)


def _screenshot(app: MotionApp, out_dir: Path, name: str) -> Path:
    """Save what ``app`` shows now as ``out_dir/name``."""
    path = out_dir / name
    app.save_screenshot(path.name, str(out_dir))
    return path


def _to_png(svg: Path) -> Path | None:
    try:
        import cairosvg  # type: ignore[import-not-found]
    except (ImportError, OSError):
        return None
    png = svg.with_suffix(".png")
    cairosvg.svg2png(url=str(svg), write_to=str(png), output_width=1400)
    return png


async def _labeller_screenshot(session_path: Path, out_dir: Path) -> list[Path]:
    from vadcli.labeller.app import LabellerApp
    from vadcli.labeller.language import default_text_to_vad
    from vadcli.labeller.store import LabelQueue, LabelStore, make_label

    written = []
    with tempfile.TemporaryDirectory() as folder:
        store = LabelStore.open(session_path, Path(folder) / "labels.h5", labeller="alice")
        queue = LabelQueue(store)
        queue.accept(make_label(queue.items[0].uid, VAD(0.4, 0.6, 0.2), labeller="alice"))
        app = LabellerApp(
            queue, robot="vacuumbot", text_to_vad=default_text_to_vad(), input_name="queries.h5"
        )
        async with app.run_test(size=(110, 36)) as pilot:
            await pilot.pause(0.3)
            await pilot.press("slash", *"cheerful", "enter")
            await app.workers.wait_for_complete()
            await pilot.pause(0.1)
            app.view.playing = False
            animation = app.view.animation
            assert animation is not None
            app.view.position_s = animation.duration_s * 0.45
            app.view.step(0)
            app._update_bars()
            await pilot.pause(0.1)
            written.append(_screenshot(app, out_dir, "labeller.svg"))
            await pilot.press("escape", "question_mark")
            await pilot.pause(0.1)
            written.append(_screenshot(app, out_dir, "labeller-help.svg"))
            await pilot.press("x", "q")
    return written


async def _evaluation_screenshots(session: Session, out_dir: Path) -> list[Path]:
    from vadcli.labeller.eval_app import EvaluationApp
    from vadcli.labeller.questions import AnswerLog, evaluation_questions

    emotions = ("sadness", "joy", "fear", "confidence")
    items = [(session.trajectories[i].trajectory, emotions[i % 4]) for i in range(2)]
    questions = evaluation_questions(items, emotions)
    app = EvaluationApp(questions, AnswerLog(None), evaluator="bob")
    written = []
    async with app.run_test(size=(110, 32)) as pilot:
        await pilot.pause(0.3)
        await pilot.press("5")
        app.view.playing = False
        app.view.step(8)
        await pilot.pause(0.1)
        written.append(_screenshot(app, out_dir, "evaluation-likert.svg"))
        await pilot.press("enter", "2")
        await pilot.pause(0.1)
        written.append(_screenshot(app, out_dir, "evaluation-choice.svg"))
        await pilot.press("q")
    return written


def save_screenshots(out_dir: Path) -> list[Path]:
    """SVG screenshots of the labeller, its help and the human evaluation (and PNGs if possible)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    session = demo_session(6, seed=3)
    with tempfile.TemporaryDirectory() as folder:
        session_path = Path(folder) / "queries.h5"
        write_session(session, session_path)
        svgs = asyncio.run(_labeller_screenshot(session_path, out_dir))
    svgs += asyncio.run(_evaluation_screenshots(session, out_dir))
    written = list(svgs)
    for svg in svgs:
        png = _to_png(svg)
        if png is not None:
            written.append(png)
    return written


# ------------------------------------------------------------------------------------ bench
async def _bench_app(
    session_path: Path, answers: int, size: tuple[int, int], look_s: float
) -> dict[str, Any]:
    from vadcli.labeller.app import LabellerApp
    from vadcli.labeller.language import WordLexiconTextToVad
    from vadcli.labeller.store import LabelQueue, LabelStore

    with tempfile.TemporaryDirectory() as folder:
        store = LabelStore.open(session_path, Path(folder) / "labels.h5", labeller="bench")
        store.save_in_background()
        queue = LabelQueue(store)
        app = LabellerApp(queue, robot="vacuumbot", text_to_vad=WordLexiconTextToVad(), input_name="bench")
        rates = []
        async with app.run_test(size=size) as pilot:
            await pilot.pause(0.3)
            for _ in range(answers):
                start, before = time.perf_counter(), app.view.redraws
                await pilot.pause(look_s)  # the person watches; the next motion is prepared meanwhile
                rates.append((app.view.redraws - before) / (time.perf_counter() - start))
                await pilot.press("right", "enter")
            await pilot.pause(0.3)
            await pilot.press("q")
        store.close()
        saves = store.saves
        last_save_ms = store.last_save_s * 1e3
    return {
        "terminal": f"{size[0]}x{size[1]}",
        "redraws_per_s_median": round(statistics.median(rates), 1),
        "redraws_per_s_min": round(min(rates), 1),
        "next_query_ms_median": round(statistics.median(app.transitions_ms[1:]), 1),
        "next_query_ms_max": round(max(app.transitions_ms[1:]), 1),
        "first_paint_ms_median": round(statistics.median(app.first_paints_ms[1:]), 1),
        "first_paint_ms_max": round(max(app.first_paints_ms[1:]), 1),
        "saves": saves,
        "last_save_ms": round(last_save_ms, 1),
    }


def bench(queries: int = 20, answers: int = 6, look_s: float = 1.5) -> dict[str, Any]:
    """Redraw rate while a motion plays, and the time from an answer to the next motion."""
    from vadcli.labeller.terminal_render import build_animation, drawer_for

    session = demo_session(queries, seed=1)
    results: dict[str, Any] = {"queries": queries}
    item = session.trajectories[0]
    builds = {}
    for columns, rows in ((100, 20), (200, 40)):
        animation = build_animation("x", item.trajectory, drawer_for("vacuumbot"), columns, rows)
        builds[f"{columns}x{rows}"] = {
            "frames": len(animation.frames),
            "seconds": round(animation.build_s, 3),
            "ms_per_frame": round(animation.build_s / len(animation.frames) * 1e3, 2),
        }
    results["animation_build"] = builds
    with tempfile.TemporaryDirectory() as folder:
        session_path = Path(folder) / "queries.h5"
        write_session(session, session_path)
        results["app"] = [
            asyncio.run(_bench_app(session_path, answers, size, look_s)) for size in ((100, 34), (200, 60))
        ]
    return results


def main(argv: list[str]) -> int:
    if len(argv) >= 1 and argv[0] == "screenshots":
        for path in save_screenshots(Path(argv[1] if len(argv) > 1 else "docs/figures")):
            print(path)
        return 0
    if len(argv) >= 1 and argv[0] == "bench":
        queries = int(argv[1]) if len(argv) > 1 else 20
        print(json.dumps(bench(queries), indent=2))
        return 0
    sys.stderr.write("usage: python -m vadcli.labeller.showcase screenshots [DIR] | bench [QUERIES]\n")
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
