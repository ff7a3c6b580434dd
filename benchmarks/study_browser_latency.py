"""How soon the next motion is on screen after a participant answers, in a real browser (Debian's
headless Chromium through Playwright) against a real ``vad study serve``.

One participant labels a study's motions in the page. For each answer the page itself times, with
``performance.now()``, from the click on *Submit* to the first frame of the next motion drawn on the
canvas (the animation frame that draws it), and to the frame after it (when that picture has been
presented). The answer's POST is timed too (the browser's resource timing). An answer that ends a round
(the page then waits for the next one) is counted apart. ``--others N`` adds N simulated participants
(``benchmarks.study_load``, fetching every motion as a page does: its JSON, and its sprite sheet only
where the JSON carries no scene for the page to draw) working at the same time, as load.

    .venv/bin/python -m benchmarks.study_browser_latency --queries 10 [--others 10] [--think 1.5]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.study_load import SimulatedParticipant, free_port, start_server, summary, wait_until_warm

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync",
]  # fmt: skip

# Set up before a click on Submit: the click's time, then (watching the canvas) the first frame of a
# motion other than ``previous`` drawn, and the next animation frame; or the stage the page moved to.
MEASURE = """([previous]) => {
  window.__answer = undefined;
  const canvas = document.getElementById('motion');
  const started = { at: 0 };
  document.getElementById('submit').addEventListener(
    'click', () => { started.at = performance.now(); }, { once: true, capture: true });
  const watch = new MutationObserver(() => {
    const stage = document.body.dataset.stage;
    if (!started.at) return;
    if (stage !== 'label') { watch.disconnect(); window.__answer = { stage: stage }; return; }
    if (canvas.dataset.uid !== previous && +canvas.dataset.frame >= 0) {
      const drawn = performance.now();
      watch.disconnect();
      requestAnimationFrame(() => {
        const posts = performance.getEntriesByType('resource').filter((e) => e.name.endsWith('/label'));
        const post = posts.length ? posts[posts.length - 1] : null;
        window.__answer = { stage: stage, drawn_ms: drawn - started.at,
          presented_ms: performance.now() - started.at, post_ms: post ? post.duration : null };
      });
    }
  });
  watch.observe(canvas, { attributes: true });
  watch.observe(document.body, { attributes: true });
}"""


def run_browser(
    queries: int = 10, others: int = 0, think_s: float = 1.5, workers: int = 2, headless: bool = True
) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    from vadcli.study import config as study_config

    temporary = tempfile.TemporaryDirectory(prefix="vad-study-browser-")
    folder = Path(temporary.name) / "study"
    settings = study_config.StudyConfig(
        rounds=2, queries_per_round=queries, attention_checks=1, evaluation_emotions=2, evaluation_tasks=1,
        base_iterations=20, style_iterations=40, train_iterations=300, workers=workers,
        max_participants=others + 1,
    )  # fmt: skip
    study_config.write(folder, settings)
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    load_before = Path("/proc/loadavg").read_text().split()[0]
    server = start_server(folder, port)
    answers: list[dict[str, Any]] = []
    boundaries = 0
    load_during: list[float] = []
    try:
        wait_until_warm(folder, port)
        crowd = [SimulatedParticipant(base, folder, think_s, seed, motions=True) for seed in range(others)]
        threads = [threading.Thread(target=person.run, daemon=True) for person in crowd]
        for thread in threads:
            thread.start()
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=headless)
            # bypass_csp: Playwright's waits evaluate strings, which the pages' strict CSP forbids
            page = browser.new_page(viewport={"width": 900, "height": 900}, bypass_csp=True)
            page.set_default_timeout(300_000)
            page.goto(base + "/join")
            page.wait_for_selector("#stage-consent:not([hidden])")
            page.check("#consent-box")
            page.click("#consent-button")
            page.wait_for_selector("#stage-instructions:not([hidden])")
            page.click("#submit")  # done practising
            while True:
                page.wait_for_function(
                    "() => ['label', 'evaluate', 'done', 'failed'].includes(document.body.dataset.stage) && "
                    "(document.body.dataset.stage !== 'label' || "
                    "+document.getElementById('motion').dataset.frame >= 0)"
                )
                if page.evaluate("document.body.dataset.stage") != "label":
                    break
                time.sleep(think_s)  # watching the motion
                load_during.append(float(Path("/proc/loadavg").read_text().split()[0]))
                previous = page.evaluate("document.getElementById('motion').dataset.uid")
                page.evaluate(MEASURE, [previous])
                page.click("#submit")
                page.wait_for_function("() => window.__answer !== undefined")
                measured = page.evaluate("window.__answer")
                if measured["stage"] == "label":
                    answers.append(measured)
                else:
                    boundaries += 1
            browser.close()
        for thread in threads:
            thread.join(0)
    finally:
        server.terminate()
        server.wait(30)
        temporary.cleanup()
    return {
        "answers_timed": len(answers),
        "round_ends": boundaries,
        "others": others,
        "think_s": think_s,
        "click_to_first_frame_drawn_ms": summary([a["drawn_ms"] for a in answers]),
        "click_to_frame_presented_ms": summary([a["presented_ms"] for a in answers]),
        "answer_post_ms": summary([a["post_ms"] for a in answers if a["post_ms"] is not None]),
        "loadavg_before": load_before,
        "loadavg_during": {"mean": float(np.mean(load_during)), "max": max(load_during)}
        if load_during
        else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=10, help="queries per round (2 rounds)")
    parser.add_argument("--others", type=int, default=0, help="simulated participants working meanwhile")
    parser.add_argument("--think", type=float, default=1.5, help="seconds spent watching each motion")
    parser.add_argument("--workers", type=int, default=2)
    options = parser.parse_args()
    if not CHROMIUM.exists():
        sys.exit(f"{CHROMIUM} is not installed (apt-get install chromium)")
    result = run_browser(options.queries, options.others, options.think, options.workers)
    print(json.dumps(result, indent=2))
    drawn, presented = result["click_to_first_frame_drawn_ms"], result["click_to_frame_presented_ms"]
    if drawn["median"] is not None:
        print(
            f"next motion after an answer ({result['answers_timed']} answers, "
            f"{options.others} others working): "
            f"first frame drawn median / p95 / max {drawn['median']:.0f} / {drawn['p95']:.0f} / "
            f"{drawn['max']:.0f} ms; presented {presented['median']:.0f} / {presented['p95']:.0f} / "
            f"{presented['max']:.0f} ms; load average {result['loadavg_before']} before",
            file=sys.stderr,
        )


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
