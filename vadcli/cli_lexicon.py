"""`vad lexicon ...`: look words up, and register lexicon files (e.g. the NRC VAD Lexicon) by name.

Human output goes to stderr through rich; ``--json`` results go to stdout. Nothing heavy is imported
at module level (the lexicon package pulls in numpy), so ``vad --help`` stays instant.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vadcli.cli_common import reported_errors
from vadcli.errors import InvalidOptionError

if TYPE_CHECKING:
    from rich.console import Console

lexicon_app = typer.Typer(
    name="lexicon",
    help="Word lexicons: look a word up in VAD space; add your own (e.g. the NRC VAD Lexicon) by name.",
    no_args_is_help=True,
)

KIND_CHOICES = ("auto", "nrc", "csv", "warriner")


def _console() -> Console:
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=True)


def _attribution_printer(console: Console) -> Callable[[str], None]:
    from rich.markup import escape

    return lambda text: console.print(f"[dim]{escape(text)}[/dim]")


def parse_scale(text: str) -> tuple[float, float]:
    """``"1,5"`` -> (1.0, 5.0); also accepts ``1..5`` and ``"1 5"``."""
    parts = text.replace("..", ",").replace(",", " ").split()
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise InvalidOptionError(f"--scale needs two numbers LOW,HIGH such as 1,5; got {text!r}") from None
    if not low < high:
        raise InvalidOptionError(f"--scale needs LOW < HIGH, got {text!r}")
    return low, high


@lexicon_app.command("lookup")
def lookup_command(
    word: str = typer.Argument(
        ..., help="The word (case-insensitive; plurals and -ed/-ing/-ly forms fall back)."
    ),
    lexicon: str | None = typer.Option(
        None, "--lexicon", "-l", help="A registered name, a file path, or 'warriner' (the default)."
    ),
    json_output: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Show a word's entry: the matched word, the rule used, its raw ratings and its VAD."""
    console = _console()
    with reported_errors():
        from lexicon import EVALUATION_EMOTIONS, load_lexicon
        from lexicon.words import fold_word

        # NRC's credit goes to stderr too in JSON mode; humans see any attribution below the result.
        found = load_lexicon(lexicon, report=_attribution_printer(console) if json_output else None)
        result = found.lookup(word)
        fixed = EVALUATION_EMOTIONS.get(fold_word(word))
        if json_output:
            payload: dict[str, Any] = result.to_dict()
            payload.update(
                lexicon_kind=found.kind,
                lexicon_source=str(found.source) if found.source else None,
                anchor_compatible=found.anchor_compatible,
                attribution=found.attribution,
                evaluation_target=[fixed.valence, fixed.arousal, fixed.dominance] if fixed else None,
            )
            sys.stdout.write(json.dumps(payload) + "\n")
            return
        from rich.markup import escape

        via = "" if result.rule == "exact" else f"  [dim](rule {result.rule})[/dim]"
        console.print(f"[bold]{escape(result.query.strip())}[/bold] -> {escape(result.matched_word)}{via}")
        raw = "  ".join(f"{axis[0].upper()} {value:g}" for axis, value in zip("VAD", result.raw, strict=True))
        console.print(f"  raw      {raw}   (scale {found.scale_text})")
        console.print(f"  VAD      {result.vad}")
        console.print(f"  lexicon  {escape(found.description)}")
        if fixed is not None:
            console.print(f"  [dim]evaluation emotion: its fixed target {fixed} is used for evaluation[/dim]")
        if found.attribution:
            _attribution_printer(console)(found.attribution)


@lexicon_app.command("add")
def add_command(
    path: Path = typer.Argument(
        ..., help="The lexicon file (it stays where it is; only its path is recorded)."
    ),
    name: str | None = typer.Option(None, "--name", "-n", help="The name to use (default: the file name)."),
    kind: str = typer.Option("auto", "--kind", help="auto, nrc, csv or warriner."),
    scale: str | None = typer.Option(None, "--scale", help="LOW,HIGH rating scale of a csv table, e.g. 1,5."),
    anchor_compatible: bool = typer.Option(
        False, "--anchor-compatible", help="NRC v1 only: use the paper's fixed mean and std."
    ),
) -> None:
    """Register a lexicon file under a name, after checking that it loads."""
    console = _console()
    with reported_errors():
        if kind not in KIND_CHOICES:
            raise InvalidOptionError(f"--kind must be one of {', '.join(KIND_CHOICES)}, got {kind!r}")
        from rich.markup import escape

        from lexicon import load_lexicon, register_lexicon, registered_lexicons

        before = registered_lexicons()
        chosen = register_lexicon(
            path,
            name,
            kind,
            parse_scale(scale) if scale is not None else None,
            anchor_compatible=anchor_compatible,
            report=_attribution_printer(console),
        )
        added = load_lexicon(chosen)
        verb = "replaced" if chosen in before else "added"
        console.print(f"{verb} lexicon [bold]{escape(chosen)}[/bold]: {escape(added.description)}")
        console.print(f"  [dim]{escape(str(added.source))}[/dim]")


@lexicon_app.command("remove")
def remove_command(name: str = typer.Argument(..., help="A registered lexicon name.")) -> None:
    """Forget a registered lexicon (its file is left alone)."""
    with reported_errors():
        from lexicon import unregister_lexicon

        unregister_lexicon(name)
        typer.echo(f"removed lexicon {name.strip().casefold()}", err=True)


@lexicon_app.command("list")
def list_command(
    json_output: bool = typer.Option(False, "--json", help="Print the lexicons as JSON on stdout."),
) -> None:
    """List the built-in lexicon and the ones you registered."""
    with reported_errors():
        from lexicon import load_warriner, registered_lexicons
        from lexicon.registry import index_path

        bundled = load_warriner()
        rows: list[dict[str, Any]] = [
            {
                "name": bundled.name,
                "kind": bundled.kind,
                "words": len(bundled),
                "scale": list(bundled.scale),
                "path": str(bundled.source),
            }
        ]
        for entry in registered_lexicons().values():
            rows.append(
                {
                    "name": entry.name,
                    "kind": entry.detected or entry.kind,
                    "words": entry.words,
                    "scale": list(entry.scale) if entry.scale else None,
                    "path": str(entry.path),
                    "anchor_compatible": entry.anchor_compatible,
                    "missing": not entry.path.is_file(),
                }
            )
        if json_output:
            sys.stdout.write(json.dumps(rows) + "\n")
            return
        from rich.markup import escape
        from rich.table import Table

        table = Table(title=f"lexicons (index: {index_path()})", title_justify="left")
        for column in ("name", "format", "words", "path"):
            table.add_column(column, justify="right" if column == "words" else "left")
        for row in rows:
            path = escape(row["path"]) + (" [red](missing)[/red]" if row.get("missing") else "")
            table.add_row(row["name"], row["kind"], f"{row['words']:,}", path)
        _console().print(table)
