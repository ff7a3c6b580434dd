"""Timings moved out of the test suite (which asserts on values only): the terminal labeller's redraw
rate and next-query latency, and how fast a 40-step VacuumBot plan executes in pymunk.

Targets (the old test bounds, loose for a loaded machine): at least 15 redraws per second at 30 fps,
the next query on screen in under 200 ms, a 40-step plan executed in under 0.2 s.
"""

from __future__ import annotations

import asyncio
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

REDRAWS_PER_S_TARGET = 15.0
NEXT_QUERY_MS_TARGET = 200.0
EXECUTE_S_TARGET = 0.2


def labeller_timings(repeats: int) -> dict[str, float]:
    """Redraws per second while a motion plays and ms from Enter to the next query on screen."""
    from tests.helpers import small_session
    from vadcli.labeller.app import LabellerApp
    from vadcli.labeller.store import LabelQueue, LabelStore
    from vadcli.labeller.terminal_render import AnimationPreparer
    from vadcli.session.io import write_session

    rates: list[float] = []
    transitions: list[float] = []
    with tempfile.TemporaryDirectory() as folder:
        queries = Path(folder) / "queries.h5"
        write_session(small_session(max(4, repeats + 1), labelled=False), queries)
        store = LabelStore.open(queries, Path(folder) / "o.h5", labeller="bench")
        store.save_in_background()
        app = LabellerApp(
            LabelQueue(store),
            robot="vacuumbot",
            text_to_vad=lambda text: (_ for _ in ()).throw(NotImplementedError(text)),
            input_name="queries.h5",
            preparer=AnimationPreparer("vacuumbot", fps=30.0),
        )

        async def main() -> None:
            async with app.run_test(size=(90, 28)) as pilot:
                await pilot.pause(0.2)
                for _ in range(repeats):
                    start, before = time.perf_counter(), app.view.redraws
                    await pilot.pause(0.8)  # the person looks; the next motion is prepared meanwhile
                    rates.append((app.view.redraws - before) / (time.perf_counter() - start))
                    await pilot.press("enter")
                await pilot.pause(0.1)
                await pilot.press("q")

        asyncio.run(main())
        store.close()
        transitions = list(app.transitions_ms[1:])
    return {
        "redraws_per_s": statistics.median(rates),
        "redraws_per_s_min": min(rates),
        "next_query_ms": statistics.median(transitions),
        "next_query_ms_max": max(transitions),
    }


def execute_seconds(repeats: int) -> list[float]:
    from robots.vacuumbot import VacuumBot
    from vadcli.sim.vacuumbot_world import execute

    robot = VacuumBot()
    task = robot.make_task(start_x=0, dust_x=1150)
    controls = np.zeros((40, 3))
    controls[:20, 0] = 0.3
    controls[20:, 0] = -0.3
    forty = robot.simulate(task, controls, 0.2)
    execute(forty)  # warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        execute(forty)
        times.append(time.perf_counter() - start)
    return times


def run(repeats: int = 5, console: Any = None) -> None:
    console = console or Console(width=150)
    table = Table(title="Interactive timings (moved from the tests; medians, worst in brackets)")
    for column in ("case", "measured", "target", "ok"):
        table.add_column(column, justify="right" if column != "case" else "left")
    try:
        import textual  # noqa: F401
    except ImportError:
        console.print("[yellow]textual not installed: no labeller timings[/yellow]")
    else:
        timing = labeller_timings(repeats)
        rate, worst_rate = timing["redraws_per_s"], timing["redraws_per_s_min"]
        table.add_row(
            "labeller redraws per second (30 fps)",
            f"{rate:.1f} ({worst_rate:.1f})",
            f">= {REDRAWS_PER_S_TARGET:g}",
            "yes" if worst_rate >= REDRAWS_PER_S_TARGET else "NO",
        )
        latency, worst = timing["next_query_ms"], timing["next_query_ms_max"]
        table.add_row(
            "labeller next query on screen, ms",
            f"{latency:.1f} ({worst:.1f})",
            f"< {NEXT_QUERY_MS_TARGET:g}",
            "yes" if worst < NEXT_QUERY_MS_TARGET else "NO",
        )
    times = execute_seconds(repeats)
    table.add_row(
        "40-step VacuumBot plan in pymunk, s",
        f"{statistics.median(times):.3f} ({max(times):.3f})",
        f"< {EXECUTE_S_TARGET:g}",
        "yes" if max(times) < EXECUTE_S_TARGET else "NO",
    )
    console.print(table)


if __name__ == "__main__":
    run()
