"""Looking inside a model: ``vad predict``, ``vad inspect`` and ``vad labels export``.

``register(app)`` adds them to the main typer app. Conventions of ``vadcli.cli``: heavy imports inside
the commands (``vad --help`` stays instant), ``-o/--output``, ``--json`` on stdout, human output on
stderr (``--quiet`` silences it); errors are ``vadcli.errors`` exceptions, which the main wrapper
prints as one line.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from vadcli.cli_common import AsJson, Lexicon, Quiet, emit_json, load, reporter

labels_app = typer.Typer(
    name="labels",
    help="Label files as tables: export every label to CSV.",
    no_args_is_help=True,
    add_completion=False,
)

ModelFile = Annotated[str, typer.Option("--model", help="Model file from `vad train` ('-' for stdin).")]


def register(app: typer.Typer) -> None:
    """Add ``predict``, ``inspect`` and the ``labels`` sub-app (``labels export``) to ``app``."""
    app.command("predict")(predict)
    app.command("inspect")(inspect)
    app.add_typer(labels_app, name="labels", help="Label files as tables: export every label to CSV.")


# --------------------------------------------------------------------------------------- predict
def predict(
    model: ModelFile,
    session_file: Annotated[str, typer.Argument(help="Any session file with trajectories ('-' for stdin).")],
    emotions: Annotated[int, typer.Option(help="Nearest evaluation emotions to list (1-6).")] = 3,
    words: Annotated[int, typer.Option(help="Nearest lexicon words to list (0: none).")] = 3,
    lexicon: Lexicon = None,
    as_json: AsJson = False,
) -> None:
    """Score every trajectory of a file: predicted VAD and its nearest emotions and words.

    A SEP / SEP-ALL model has no VAD output: each emotion's cost and the lowest-cost emotion instead.
    """
    from vadcli.commands.predict import PredictOptions, render, run
    from vadcli.errors import InvalidInputError

    options = PredictOptions(emotions=emotions, words=words, lexicon=lexicon)
    if model == "-" and session_file == "-":
        raise InvalidInputError("standard input ('-') can be read only once")
    model_file = load([model])[0]
    record = model_file.require_model()
    trajectories = load([session_file])[0]
    result = run(record, trajectories.session, options)
    result["file"] = trajectories.path
    result["model"]["path"] = model_file.path
    if as_json:
        emit_json(result)
        return
    from rich.console import Console

    count = len(result["trajectories"])
    title = f"{model_file.path} ({record.method}) on {trajectories.path}: {count} trajectories"
    console = Console(highlight=False)
    if not console.is_terminal:
        console.width = 160  # piped or captured: a wide table that does not wrap every cell
    console.print(render(result, title))


# --------------------------------------------------------------------------------------- inspect
def inspect(
    model: ModelFile,
    labels: Annotated[list[str], typer.Argument(help="Label files (those it was trained on, and others).")],
    output: Annotated[str, typer.Option("--output", "-o", help="Figure: .png, .pdf or .svg.")],
    lexicon: Lexicon = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Draw what a model has learned: labels against predictions, coverage, error, its training."""
    from pathlib import Path

    from vadcli.commands.model_views import FIGURE_SUFFIXES, draw, view
    from vadcli.errors import InvalidOptionError

    if Path(output).suffix.lower() not in FIGURE_SUFFIXES:
        raise InvalidOptionError(f"-o {output}: the figure must end in {', '.join(FIGURE_SUFFIXES)}")
    _refuse_to_overwrite(output, [model, *labels])
    model_file = load([model])[0]
    record = model_file.require_model()
    files = load(labels)
    result = view(record, model_file.path, files)
    draw(result, output, lexicon=lexicon)
    summary = {**result.as_dict(), "figure": output}
    if as_json:
        emit_json(summary)
    report = reporter(quiet)
    parts = [
        f"{name} {m['labels']} labels, RMSE V {_fmt(m['valence_rmse'])} A {_fmt(m['arousal_rmse'])} "
        f"D {_fmt(m['dominance_rmse'])}"
        for name, m in summary["sets"].items()
    ]
    from rich.markup import escape

    from vadcli.console import printable

    report.info(escape(printable(f"wrote {output}: " + "; ".join(parts), limit=400)))


def _refuse_to_overwrite(output: str, inputs: list[str]) -> None:
    from pathlib import Path

    from vadcli.errors import OutputError

    target = Path(output)
    for source in inputs:
        if source != "-" and Path(source).exists() and target.exists() and Path(source).samefile(target):
            raise OutputError(f"{output}: refusing to overwrite an input file; choose another output path")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


# ---------------------------------------------------------------------------------- labels export
@labels_app.command("export")
def labels_export(
    labels: Annotated[list[str], typer.Argument(help="Label files ('-' for stdin).")],
    output: Annotated[str, typer.Option("--output", "-o", help="CSV file ('-' for stdout).")],
    quiet: Quiet = False,
) -> None:
    """Every label of the files as one CSV table (columns and quoting: docs/guide.md)."""
    from rich.markup import escape

    from vadcli.commands.labels import rows, to_csv, write_csv
    from vadcli.console import printable

    if output != "-":
        _refuse_to_overwrite(output, labels)
    table = rows(load(labels))
    if output == "-":
        sys.stdout.write(to_csv(table))
        sys.stdout.flush()
    else:
        write_csv(table, output)
    reporter(quiet).info(escape(printable(f"{len(table)} labels from {len(labels)} file(s) → {output}")))
