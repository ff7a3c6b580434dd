"""``vad study``: browser studies with many participants (init, serve, status, export).

Thin: each command parses its flags and calls ``vadcli.study``; nothing heavy is imported at load.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from vadcli.cli_common import AsJson, one_line_errors

study_app = typer.Typer(
    help="Browser studies: teach and evaluate with many participants at once.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)

Folder = Annotated[Path, typer.Argument(help="The study folder.", metavar="DIR")]


@study_app.command("init")
@one_line_errors
def init(
    folder: Folder,
    robot: Annotated[str, typer.Option(help="The robot participants see.")] = "vacuumbot",
    model: Annotated[str, typer.Option(help="A model file that plans round 1 ('' : untrained).")] = "",
    rounds: Annotated[int, typer.Option(help="Labelling rounds.")] = 2,
    queries: Annotated[int, typer.Option("--queries", help="Queries per round.")] = 8,
    strategy: Annotated[str, typer.Option(help="uniform, active, kmeans or eval.")] = "active",
    emotions: Annotated[int, typer.Option("--emotions", "-N", help="Evaluation emotions N (2, 4, 6).")] = 2,
    tasks: Annotated[int, typer.Option("--tasks", "-M", help="Evaluation tasks per emotion M.")] = 1,
    attention_checks: Annotated[int, typer.Option(help="Motions everyone labels twice.")] = 1,
    label_mode: Annotated[str, typer.Option(help="sliders, words or both.")] = "both",
    completion_code: Annotated[str, typer.Option(help="Prolific completion code.")] = "",
    completion_url: Annotated[str, typer.Option(help="Where Prolific participants go at the end.")] = "",
    title: Annotated[str, typer.Option(help="The pages' title.")] = "How does this robot move?",
    seed: Annotated[int, typer.Option(help="The study's seed.")] = 0,
    base_iterations: Annotated[int, typer.Option(help="Base solve iteration cap.")] = 100,
    style_iterations: Annotated[int, typer.Option(help="Style solve iteration cap.")] = 300,
    train_iterations: Annotated[int, typer.Option(help="Training iteration cap.")] = 3000,
    workers: Annotated[int, typer.Option(help="Background processes that train and plan.")] = 2,
) -> None:
    """Make a study folder with a commented study.toml (edit it, then `vad study serve DIR`)."""
    from vadcli.study import config

    settings = config.StudyConfig(
        title=title,
        robot=robot,
        model=model,
        rounds=rounds,
        queries_per_round=queries,
        strategy=strategy,
        evaluation_emotions=emotions,
        evaluation_tasks=tasks,
        attention_checks=attention_checks,
        label_mode=label_mode,
        completion_code=completion_code,
        completion_url=completion_url,
        seed=seed,
        base_iterations=base_iterations,
        style_iterations=style_iterations,
        train_iterations=train_iterations,
        workers=workers,
    )
    path = config.write(folder, settings)
    sys.stderr.write(f"wrote {path}; run it with: vad study serve {folder}\n")


@study_app.command("serve")
@one_line_errors
def serve(
    folder: Folder,
    host: Annotated[str, typer.Option(help="Address to bind (127.0.0.1: this machine only).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port.")] = 8000,
) -> None:
    """Run the study: participants open http://HOST:PORT/join; the dashboard's link is printed."""
    from vadcli.errors import InvalidOptionError

    if not 0 < port < 65536:
        raise InvalidOptionError(f"--port must be between 1 and 65535, got {port}")
    from vadcli.study.server import run

    run(folder, host, port)


@study_app.command("status")
@one_line_errors
def status(folder: Folder, as_json: AsJson = False) -> None:
    """Participants and their progress (works while the study runs)."""
    from vadcli.study.export import status_rows

    rows = status_rows(folder)
    if as_json:
        import json

        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    _print_status(rows)


def _print_status(rows: dict[str, Any]) -> None:
    from vadcli.console import printable

    counts = rows["counts"]
    sys.stdout.write(
        f"{counts['participants']} participants, {counts['done']} finished, {counts['labels']} labels, "
        f"{counts['answers']} evaluation answers\n"
    )
    sys.stdout.write(f"{'id':<8} {'stage':<13} {'labels':>6} {'answers':>8}  prolific\n")
    for row in rows["participants"]:
        sys.stdout.write(
            f"{row['id']:<8} {row['stage']:<13} {row['labels']:>6} {row['answers']:>8}  "
            f"{printable(row['prolific'], 40)}\n"
        )


@study_app.command("export")
@one_line_errors
def export(
    folder: Folder,
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for the exported files.")],
    as_json: AsJson = False,
) -> None:
    """One labels file per participant, a pooled labels file, and CSVs (works while the study runs)."""
    from vadcli.study.export import export_study

    written = export_study(folder, output)
    if as_json:
        import json

        sys.stdout.write(json.dumps({"files": [str(p) for p in written]}, indent=2) + "\n")
    else:
        sys.stderr.write(f"wrote {len(written)} files to {output}\n")
