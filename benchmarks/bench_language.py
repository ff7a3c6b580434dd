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

``python -m benchmarks.bench_language [--repeats N]``
"""

from __future__ import annotations

import argparse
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


def _cold(args: list[str], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(args, capture_output=True, text=True, check=False)
        times.append(time.perf_counter() - start)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} failed: {done.stderr.strip()[-300:]}")
    return times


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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=5)
    args, _ = parser.parse_known_args(argv)
    print_tables(run(args.repeats), args.repeats)


if __name__ == "__main__":
    main()
