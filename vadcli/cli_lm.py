"""``vad lm``: train, evaluate and compare the sentence-to-VAD model on EmoBank (SPEC §7)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vadcli.cli_common import one_line_errors
from vadcli.errors import InvalidOptionError, OutputError, PreconditionError

if TYPE_CHECKING:
    from lexicon.sentence_train import TrainProgress

lm_app = typer.Typer(
    help="The sentence-to-VAD language model: train it on EmoBank, evaluate it, compare with baselines.",
    no_args_is_help=True,
)

REPO_ROOT = Path(__file__).resolve().parent.parent


def default_emobank() -> Path:
    """``$VAD_EMOBANK``, else ``../shared/data/emobank/emobank.csv`` next to the repository."""
    env = os.environ.get("VAD_EMOBANK")
    if env:
        return Path(env)
    return REPO_ROOT.parent / "shared" / "data" / "emobank" / "emobank.csv"


def _emobank(path: Path | None) -> Path:
    chosen = path if path is not None else default_emobank()
    if not chosen.is_file():
        raise PreconditionError(f"EmoBank CSV not found at {chosen}; pass --emobank PATH or set VAD_EMOBANK")
    return chosen


def _numbers(text: str, what: str = "layer numbers") -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.replace(",", " ").split())
    except ValueError:
        raise typer.BadParameter(f"expected {what} like 0,1,2,3; got {text!r}") from None


def _row(name: str, metrics: dict[str, Any]) -> str:
    r = metrics["pearson_r"]
    return f"{name:<34} {r['V']:>6.3f} {r['A']:>6.3f} {r['D']:>6.3f} {metrics['mean_r']:>6.3f}"


class _TrainDisplay:
    """Training events on stderr: on a terminal, a progress bar (steps, loss, elapsed, ETA) for each
    caching and training pass, with each epoch's dev r printed above it; otherwise plain lines (every
    25th step), which read well in a log. Text is printed as it is (no rich markup, no wrapping)."""

    def __init__(
        self, file: Any = None, force_terminal: bool | None = None, width: int | None = None
    ) -> None:
        from rich.console import Console

        self.console = Console(
            file=file,
            stderr=file is None,
            force_terminal=force_terminal,
            width=width,
            highlight=False,
            markup=False,
            soft_wrap=True,
            emoji=False,
        )
        self.live = self.console.is_terminal
        self._progress: Any = None
        self._task: Any = None
        self._key: tuple[str, int] | None = None
        self._last_step = 0

    def __call__(self, event: TrainProgress) -> None:
        if event.stage in ("cache", "train"):
            self._step(event)
            return
        if event.stage == "epoch":  # above the bar, which goes on for the whole training pass
            r = event.metrics["pearson_r"]
            self.console.print(f"epoch {event.epoch}: dev r V {r['V']:.3f} A {r['A']:.3f} D {r['D']:.3f}")
            return
        self.close()
        if event.message:
            self.console.print(event.message)

    def _step(self, event: TrainProgress) -> None:
        key = (event.stage, event.total_steps)
        new_pass = key != self._key or event.step < self._last_step
        self._last_step = event.step
        label = "caching" if event.stage == "cache" else f"epoch {event.epoch}"
        if event.loss is not None:
            label += f"  loss {event.loss:.4f}"
        if not self.live:
            if event.stage == "train" and (event.step % 25 == 0 or event.step == event.total_steps):
                self.console.print(f"  step {event.step}/{event.total_steps}  {label}")
            elif event.stage == "cache" and new_pass:
                self.console.print(event.message or "caching")
            self._key = key
            return
        if new_pass:
            from vadcli.console import progress_bar

            self.close()
            self._progress = progress_bar(self.console)
            self._progress.start()
            self._task = self._progress.add_task(label, total=event.total_steps)
            self._key = key
        self._progress.update(self._task, completed=event.step, description=label)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
        self._progress = None
        self._key = None


@lm_app.command("train")
@one_line_errors
def train(
    emobank: Path | None = typer.Option(None, "--emobank", help="emobank.csv (default: $VAD_EMOBANK)."),
    out: Path = typer.Option(
        Path("sentence_vad_minilm.safetensors"), "-o", "--out", help="Artefact to write."
    ),
    epochs: int = typer.Option(4, "--epochs", min=1, help="Passes over the train split."),
    learning_rate: float = typer.Option(1e-3, "--lr", help="AdamW learning rate of the LoRA factors."),
    rank: int = typer.Option(8, "--rank", min=0, help="LoRA rank (0: train the head only)."),
    layers: str = typer.Option("0,1,2,3,4,5", "--layers", help="Encoder layers that get LoRA adapters."),
    pooling: str = typer.Option("mean", "--pooling", help="mean or cls."),
    pool_layers: str = typer.Option(
        "6", "--pool-layers", help="Hidden states pooled and concatenated (0..6; 6 = last layer)."
    ),
    correlation_weight: float = typer.Option(
        0.0, "--correlation-weight", min=0.0, help="Weight of the batch (1 - Pearson r) term added to MSE."
    ),
    distil: bool = typer.Option(
        True,
        "--distil/--no-distil",
        help="Train teachers (--teacher-seeds) and distil their mean into the model, as the shipped one.",
    ),
    teacher_seeds: str | None = typer.Option(
        None, "--teacher-seeds", help="Seeds of the teachers, default 0,1,2,3 (kept beside --out, reused)."
    ),
    teachers: str = typer.Option(
        "", "--teachers", help="Comma-separated existing artefacts to distil instead of training teachers."
    ),
    teacher_weight: float | None = typer.Option(
        None,
        "--teacher-weight",
        min=0.0,
        max=1.0,
        help="Train target = (1 - w) gold + w teachers' mean [0.5].",
    ),
    seed: int = typer.Option(0, "--seed"),
    threads: int = typer.Option(
        1, "--threads", min=1, help="torch threads (1: reproducible, fastest when busy)."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing artefact."),
    as_json: bool = typer.Option(False, "--json", help="Print the artefact's metadata as JSON."),
) -> None:
    """Fine-tune MiniLM (LoRA + linear head) on EmoBank train; report dev and test Pearson r.

    The defaults reproduce the shipped artefact: four teachers (seeds 0-3, about 9-10 min each on one
    core), then the model trained on half gold, half the teachers' mean: about 50 min in all.
    --no-distil trains one model (about 9 min).
    """
    from lexicon.sentence_train import (
        DEFAULT_TEACHER_SEEDS,
        TrainOptions,
        check_artefact_path,
        check_teacher_seeds,
        train_distilled,
        train_sentence_model,
    )

    report = _TrainDisplay()
    teacher_files = tuple(t.strip() for t in teachers.split(",") if t.strip())
    try:
        # Everything that needs no data is checked first: a mistake costs nothing.
        if not distil and (teacher_files or teacher_seeds is not None or teacher_weight is not None):
            raise InvalidOptionError(
                "--teachers, --teacher-seeds and --teacher-weight need distillation; drop --no-distil"
            )
        if teacher_files and teacher_seeds is not None:
            raise InvalidOptionError("give --teachers or --teacher-seeds, not both")
        seeds = DEFAULT_TEACHER_SEEDS if teacher_seeds is None else _numbers(teacher_seeds, "teacher seeds")
        if out.exists() and not force:
            raise OutputError(f"{out} exists; pass --force to overwrite it")
        options = TrainOptions(
            epochs=epochs,
            learning_rate=learning_rate,
            lora_rank=rank,
            lora_layers=_numbers(layers),
            pooling=pooling,
            pool_layers=_numbers(pool_layers),
            correlation_weight=correlation_weight,
            teachers=teacher_files,
            teacher_weight=TrainOptions.teacher_weight if teacher_weight is None else teacher_weight,
            seed=seed,
            threads=threads,
        )
        options.validate()
        check_artefact_path(out)
        if distil and not teacher_files:
            check_teacher_seeds(seeds)
            data = _emobank(emobank)
            report.console.print(
                f"training {len(seeds)} teachers, then the model distilled from them "
                "(about 10 min each on one core; --no-distil trains one model)"
            )
            meta = train_distilled(data, out, options, seeds, report)
        else:
            meta = train_sentence_model(_emobank(emobank), out, options, report=report)
    finally:
        report.close()
    if as_json:
        typer.echo(json.dumps(meta, indent=2))
        return
    typer.echo(
        f"wrote {out} ({meta['artefact_bytes'] / 1e6:.2f} MB) in {meta['timing']['total_seconds']:.0f} s"
    )
    typer.echo(f"{'split':<34} {'V':>6} {'A':>6} {'D':>6} {'mean':>6}")
    for split in ("dev", "test"):
        typer.echo(_row(split, meta["metrics"][split]))


@lm_app.command("evaluate")
@one_line_errors
def evaluate(
    emobank: Path | None = typer.Option(None, "--emobank", help="emobank.csv (default: $VAD_EMOBANK)."),
    split: str = typer.Option("test", "--split", help="train, dev or test."),
    model: Path | None = typer.Option(None, "--model", help="Artefact (default: the shipped one)."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
) -> None:
    """Pearson r and MSE of the sentence model on an EmoBank split."""
    from lexicon.sentence_train import evaluate_sentence_model

    result = evaluate_sentence_model(_emobank(emobank), split=split, artefact=model)
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    typer.echo(f"{result['model']} {result['version']} on EmoBank {split} ({result['n']} sentences)")
    typer.echo(f"{'':<34} {'V':>6} {'A':>6} {'D':>6} {'mean':>6}")
    typer.echo(_row("Pearson r", result))
    mse = result["mse"]
    typer.echo(f"{'MSE (1..5 scale)':<34} {mse['V']:>6.4f} {mse['A']:>6.4f} {mse['D']:>6.4f}")


@lm_app.command("baselines")
@one_line_errors
def baselines(
    emobank: Path | None = typer.Option(None, "--emobank", help="emobank.csv (default: $VAD_EMOBANK)."),
    split: str = typer.Option("test", "--split", help="dev or test."),
    ridge: bool = typer.Option(True, "--ridge/--no-ridge", help="Include frozen encoder + ridge (~1 min)."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """Lexicon-only, frozen encoder + ridge, and the shipped model on an EmoBank split."""
    from lexicon.sentence_train import evaluate_sentence_model, lexicon_baseline, ridge_baseline

    if split not in ("dev", "test"):
        raise InvalidOptionError(f"--split must be dev or test, got {split!r}")
    rows: list[tuple[str, dict[str, Any]]] = []
    data = _emobank(emobank)
    rows.append(("Warriner word average", lexicon_baseline(data)[split]))
    if ridge:
        typer.echo("embedding EmoBank with the frozen encoder ...", err=True)
        result = ridge_baseline(data)
        rows.append((f"frozen MiniLM + ridge (a={result['alpha']:g})", result[split]))
    shipped = evaluate_sentence_model(data, split=split)
    rows.append((f"{shipped['model']} (shipped)", shipped))
    if as_json:
        typer.echo(json.dumps({name: metrics for name, metrics in rows}, indent=2))
        return
    typer.echo(f"EmoBank {split}, Pearson r")
    typer.echo(f"{'method':<34} {'V':>6} {'A':>6} {'D':>6} {'mean':>6}")
    for name, metrics in rows:
        typer.echo(_row(name, metrics))
    sys.stdout.flush()
