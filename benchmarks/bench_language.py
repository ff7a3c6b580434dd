"""Language speed: sentence -> VAD latency, `vad say` cold and warm, and the shipped artefact's size.

Targets (the language issue): warm sentence -> VAD at most 20 ms on one thread; `vad say` for
VacuumBot at most 6 s from a cold start and at most 1 s warm (a library call); report the installed
size of the shipped artefacts.

* **sentence -> VAD, warm**: ``SentenceModel.predict_one`` (1 torch thread) on 200 EmoBank test
  sentences (or a fixed list of 20 when EmoBank is not next to the repository), after one warm-up call.
* **cold**: a new process each time, as a user types it: ``vad say "Great weather today!" -q -o
  out.h5`` (imports, MiniLM load, default model, one trajectory optimised with 3 starts, file
  written), and for the breakdown ``vad vad "Great weather today!"`` (the same without the motion) and
  ``vad --version`` (interpreter start and the CLI's imports).
* **warm**: ``vadcli.commands.say.run`` in this process after a first call (1 torch thread).
* **before/after** (``--baseline DIR``, a copy of the code before a change): the cold commands once
  with this tree and once with ``PYTHONPATH=DIR``, interleaved run by run so that both see the same
  machine load; the 1-minute load average is printed before and after.

``python -m benchmarks.bench_language [--repeats N] [--baseline DIR]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SENTENCE = "Great weather today!"
FALLBACK_SENTENCES = (
    "I am furious with you.",
    "What a wonderful day it has been!",
    "I feel calm and relaxed by the sea.",
    "The results were announced at noon.",
    "I'm terrified of what comes next.",
    "We finally won the championship!",
    "He sat alone in the empty house, missing her.",
    "Please submit the form by Friday.",
    "That was the most boring lecture ever.",
    "She proudly accepted the award.",
    "Stop shouting at me!",
    "The tea is warm and the garden is quiet.",
    "Our flight was cancelled again.",
    "I can't believe how lucky we are.",
    "The committee will meet on Tuesday.",
    "Everything is going wrong today.",
    "Thank you so much for your help!",
    "I am worried about the exam.",
    "The storm destroyed the village.",
    "Let's dance all night!",
)


def _vad_command() -> str:
    script = Path(sys.executable).with_name("vad")
    return str(script) if script.exists() else "vad"


def _sentences() -> list[str]:
    from vadcli.cli_lm import default_emobank

    path = default_emobank()
    if not path.is_file():
        return list(FALLBACK_SENTENCES)
    from lexicon.sentence_train import read_emobank

    data = read_emobank(path)
    return [data.texts[i] for i in data.indices("test")[:200]]


def _stats(values: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(values),
        "p90": float(np.percentile(values, 90)),
        "min": min(values),
        "max": max(values),
    }


def _cold(args: list[str], repeats: int, code: Path | None = None) -> list[float]:
    """Wall time of ``args`` in a new process, ``repeats`` times; with ``code``, run that copy of vad."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if code is not None:
        env["PYTHONPATH"] = str(code)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(args, capture_output=True, text=True, check=False, env=env)
        times.append(time.perf_counter() - start)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} failed: {done.stderr.strip()[-300:]}")
    return times


COLD_COMMANDS = {
    "say": ["say", SENTENCE, "-q", "-o"],
    "vad": ["vad", SENTENCE],
    "version": ["--version"],
}
"""The cold commands compared by ``--baseline`` (``say`` gets an output path appended)."""


def compare_cold(baseline: Path, repeats: int) -> dict[str, Any]:
    """Cold commands with this tree and with ``baseline``, interleaved: (this, baseline) per repeat."""
    vad = _vad_command()
    times: dict[str, dict[str, list[float]]] = {name: {"this": [], "baseline": []} for name in COLD_COMMANDS}
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "out.h5"
        for _ in range(repeats):
            for name, args in COLD_COMMANDS.items():
                command = [vad, *args, str(out)] if name == "say" else [vad, *args]
                for which, code in (("this", None), ("baseline", baseline)):
                    out.unlink(missing_ok=True)
                    times[name][which] += _cold(command, 1, code)
    stats = {name: {which: _stats(values) for which, values in pair.items()} for name, pair in times.items()}
    return {
        "cold": stats,
        "load_before": load_before,
        "load_after": os.getloadavg()[0],
        "baseline": str(baseline),
    }


def run(repeats: int) -> dict[str, Any]:
    import torch

    from lexicon.sentence import ARTEFACT_PATH, load_sentence_model, meta_path_for
    from vadcli.commands import say

    torch.set_num_threads(1)
    results: dict[str, Any] = {}
    results["artefact_bytes"] = {
        "safetensors": ARTEFACT_PATH.stat().st_size,
        "json": meta_path_for(ARTEFACT_PATH).stat().st_size,
    }
    default_models = Path(say.__file__).resolve().parents[1] / "data" / "default_models"
    results["default_model_bytes"] = {p.name: p.stat().st_size for p in sorted(default_models.glob("*.h5"))}

    model = load_sentence_model()
    sentences = _sentences()
    model.predict_one(sentences[0])
    latencies = []
    for text in sentences:
        start = time.perf_counter()
        model.predict_one(text)
        latencies.append(time.perf_counter() - start)
    results["sentence_warm_s"] = _stats(latencies) | {"sentences": len(sentences)}

    options = say.SayOptions()
    say.run(SENTENCE, options)
    warm = []
    for _ in range(max(repeats, 3)):
        start = time.perf_counter()
        say.run(SENTENCE, options)
        warm.append(time.perf_counter() - start)
    results["say_warm_s"] = _stats(warm)

    vad = _vad_command()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "out.h5"
        cold_say = []
        for _ in range(repeats):
            out.unlink(missing_ok=True)
            cold_say += _cold([vad, "say", SENTENCE, "-q", "-o", str(out)], 1)
        results["say_cold_s"] = _stats(cold_say)
    results["text_to_vad_cold_s"] = _stats(_cold([vad, "vad", SENTENCE], repeats))
    results["cli_start_s"] = _stats(_cold([vad, "--version"], repeats))
    return results


def print_tables(results: dict[str, Any], repeats: int) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=150)
    table = Table(title=f"Language and `vad say` (VacuumBot, 1 torch thread; {repeats} runs unless noted)")
    for column in ("measurement", "median", "p90", "min", "max", "target"):
        table.add_column(column, justify="right")

    def row(name: str, key: str, unit: str, target: str) -> None:
        stats = results[key]
        scale = 1000.0 if unit == "ms" else 1.0
        cells = [f"{scale * stats[k]:.1f} {unit}" if unit == "ms" else f"{stats[k]:.2f} s" for k in stats]
        table.add_row(name, *cells[:4], target)

    sentences = results["sentence_warm_s"]["sentences"]
    row(f"sentence -> VAD, warm ({sentences} sentences)", "sentence_warm_s", "ms", "<= 20 ms")
    row('`vad say "Great weather today!"`, cold', "say_cold_s", "s", "<= 6 s")
    row("say.run(...), warm library call", "say_warm_s", "s", "<= 1 s")
    row('`vad vad "Great weather today!"`, cold (no motion)', "text_to_vad_cold_s", "s", "")
    row("`vad --version`, cold (interpreter + CLI imports)", "cli_start_s", "s", "")
    console.print(table)
    sizes = results["artefact_bytes"] | results["default_model_bytes"]
    console.print("shipped artefacts: " + ", ".join(f"{name} {size:,} bytes" for name, size in sizes.items()))


def print_comparison(results: dict[str, Any], repeats: int) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=150)
    table = Table(
        title=f"Cold starts, this tree vs {results['baseline']} (interleaved, {repeats} runs each; "
        f"load {results['load_before']:.2f} -> {results['load_after']:.2f})"
    )
    for column in ("command", "median", "p90", "baseline median", "baseline p90", "saved"):
        table.add_column(column, justify="right")
    for name, pair in results["cold"].items():
        this, base = pair["this"], pair["baseline"]
        table.add_row(
            f"vad {' '.join(COLD_COMMANDS[name])}".replace(" -o", " -o out.h5"),
            f"{this['median']:.2f} s",
            f"{this['p90']:.2f} s",
            f"{base['median']:.2f} s",
            f"{base['p90']:.2f} s",
            f"{base['median'] - this['median']:.2f} s",
        )
    console.print(table)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--baseline", type=Path, default=None, help="a copy of the code before a change: time it interleaved"
    )
    args, _ = parser.parse_known_args(argv)
    if args.baseline is not None:
        print_comparison(compare_cold(args.baseline, args.repeats), args.repeats)
        return
    print_tables(run(args.repeats), args.repeats)


if __name__ == "__main__":
    main()
