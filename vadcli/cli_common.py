"""What every ``vad`` command-line module shares: option types, reading, writing and output rules.

Importing this module is cheap (typer and vadcli's light modules only): option and usage errors are
answered before torch, casadi or h5py are imported. The CLI modules (``cli``, ``cli_eval``,
``cli_lexicon``, ``cli_lm``) import from here and never from each other.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
import typing
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from vadcli.console import RichReporter
    from vadcli.planning import PlanSettings
    from vadcli.session.io import LoadedSession
    from vadcli.session.model import Session
    from vadcli.types import Task

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No human output on stderr.")]
AsJson = Annotated[bool, typer.Option("--json", help="Print a JSON result on stdout.")]
Output = Annotated[str, typer.Option("--output", "-o", help="Output session file ('-' for stdout).")]
Seed = Annotated[int, typer.Option("--seed", help="Seed of every random choice (0 is a valid seed).")]
Alpha = Annotated[float, typer.Option(help="Style weight against the base cost (in the robot's unit).")]
BaseIterations = Annotated[int, typer.Option(help="Iteration cap of the base solve.")]
StyleIterations = Annotated[int, typer.Option(help="Iteration cap of the style solve.")]
PlanWith = Annotated[
    str,
    typer.Option(
        help="With an ensemble model (vad train --ensemble K): plan with member 0 (first), the "
        "members' mean VAD (mean) or the members' mean cost (expected: also avoids motions they "
        "disagree about)."
    ),
]
Start = Annotated[float | None, typer.Option(help="VacuumBot start x (px), with --dust.")]
Dust = Annotated[float | None, typer.Option(help="VacuumBot dust x (px), with --start.")]
Goal = Annotated[str | None, typer.Option(help="Cassie goal X,Y (m), with --cones.")]
Cones = Annotated[str | None, typer.Option(help="Cassie cones X1,Y1,X2,Y2,... (m), with --goal.")]
Lexicon = Annotated[str | None, typer.Option(help="Word lexicon (default: the bundled Warriner norms).")]
Robot = Annotated[str | None, typer.Option(help="Robot: vacuumbot, cassie, toy or an installed one.")]
TaskValues = Annotated[
    list[str] | None,
    typer.Option(
        "--task",
        help="A task option of the robot as NAME=VALUE (repeatable; any robot's, see `vad robots`).",
    ),
]


def check_robot(name: str | None) -> str | None:
    """``name`` if registered (None passes); an UnknownRobotError before any heavy import otherwise."""
    if name is None:
        return None
    from vadcli.registry import check_robot_name

    return check_robot_name(name)


def plan_settings(
    alpha: float, base_iterations: int, style_iterations: int, plan_with: str = "first"
) -> PlanSettings:
    from vadcli.planning import PlanSettings

    return PlanSettings(
        alpha=alpha,
        base_iterations=base_iterations,
        style_iterations=style_iterations,
        plan_with=plan_with,
    )


def explicit_task(robot: str, pairs: Sequence[str] | None = None, **values: Any) -> Task | None:
    """The task given by the robot's task options (``start=.., dust=..``, and ``--task NAME=VALUE``
    pairs), or None when none is given."""
    from vadcli.errors import InvalidOptionError
    from vadcli.registry import entry_for

    given = {name: value for name, value in values.items() if value is not None}
    for pair in pairs or ():
        name, equals, value = pair.partition("=")
        name = name.strip().removeprefix("--")
        if not equals or not name:
            raise InvalidOptionError(f"--task needs NAME=VALUE (e.g. --task goal=2,1), got {pair!r}")
        if name in given:
            raise InvalidOptionError(f"task option {name} is given twice")
        given[name] = value.strip()
    return entry_for(robot).make_task(given)


def reporter(quiet: bool) -> RichReporter:
    from vadcli.console import RichReporter

    return RichReporter(quiet=quiet)


def load(paths: Sequence[str]) -> list[LoadedSession]:
    from vadcli.session.io import read_sessions

    return read_sessions(list(paths))


def write(session: Session, output: str, inputs: Sequence[str], parents: Sequence[LoadedSession]) -> None:
    """Write ``session`` to ``output`` (atomically), recording this command line and its parents."""
    from vadcli.session.io import write_session

    history = list(session.history)
    if history:
        last = dict(history[-1])
        last["argv"] = ["vad", *sys.argv[1:]]
        last["parents"] = [p.parent_record() for p in parents]
        history[-1] = last
    write_session(replace(session, history=tuple(history)), output, inputs=inputs)
    claim = _claims.pop(output, None)
    if claim is not None:
        claim.release()


def emit_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, default=float) + "\n")


def check_output(output: str, inputs: Sequence[str], as_json: bool = False) -> None:
    """Refuse outputs that cannot work, and claim the output for this command.

    Refused: JSON and HDF5 both on stdout, HDF5 to a terminal or a closed stdout, an input, anything
    but a regular file (``/dev/null``, a FIFO, a directory, a device). The claim is the output's lock
    (``vadcli.locks``): a second command writing the same output is refused at once, naming this one.
    It is held until ``write`` has written the output or the command ends (``reported_errors``).
    """
    from vadcli.atomic import check_replaceable
    from vadcli.errors import InvalidOptionError, OutputError

    if output == "-" and as_json:
        raise InvalidOptionError("--json and -o - both want stdout; write the session to a file")
    if output == "-" and sys.stdout is None:
        raise OutputError("standard output is closed; give a file with -o")
    if output == "-" and sys.stdout.isatty():
        raise InvalidOptionError("refusing to write binary HDF5 to a terminal; use -o FILE or pipe it")
    if output != "-":
        for source in inputs:
            same = source != "-" and Path(source).exists() and Path(output).exists()
            if same and Path(source).resolve() == Path(output).resolve():
                raise OutputError(
                    f"{output}: refusing to overwrite an input file; choose another output path"
                )
        check_replaceable(output)
        _claim(output)


_claims: dict[str, Any] = {}
"""The outputs this process's command claimed (``check_output``): path -> ``vadcli.locks.OutputLock``."""


def _claim(output: str) -> None:
    folder = Path(output).parent
    if output in _claims or not folder.is_dir() or not os.access(folder, os.W_OK):
        return  # a missing or read-only folder is reported by the write, as before
    from vadcli.locks import acquire

    _claims[output] = acquire(output)


def _release_claims(keep: int = 0) -> None:
    for output in list(_claims)[keep:]:
        _claims.pop(output).release()


@contextmanager
def reported_errors() -> Iterator[None]:
    """Every VadError as one ``error: ...`` line on stderr and its exit code; Ctrl-C as exit 130; a
    closed pipe quietly. The one mapping of every ``vad`` command (and of sub-apps run on their own).

    A file-size limit (``ulimit -f``) makes a write fail with EFBIG, one line, instead of killing the
    process with SIGXFSZ; the outputs claimed inside are released on leaving."""
    from vadcli.errors import VadError

    if hasattr(signal, "SIGXFSZ") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    claimed = len(_claims)
    try:
        yield
    except VadError as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        sys.stderr.write(f"error: {message}\n")
        raise SystemExit(error.exit_code) from None
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted; every finished file is on disk, nothing half-written\n")
        raise SystemExit(130) from None
    except BrokenPipeError:
        raise SystemExit(1) from None
    finally:
        _release_claims(keep=claimed)


def one_line_errors(command: Callable[..., None]) -> Callable[..., None]:
    """A command that maps its errors itself (``reported_errors``), for sub-apps run on their own."""

    @functools.wraps(command)
    def wrapped(*args: Any, **kwargs: Any) -> None:
        with reported_errors():
            command(*args, **kwargs)

    return wrapped


_FILE_WORDS = (
    "model", "file", "output", "labels", "csv", "answers", "dir", "emobank", "figure", "out", "plot",
)  # fmt: skip


def plain_metavars(typer_app: typer.Typer) -> None:
    """Name every option's value by what it is (``FILE``, ``N``, ``NUMBER``, ``TEXT``) where the
    command does not, instead of typer's Python types (``<list[Path]>``, ``{session_file}``)."""
    import inspect

    for command in typer_app.registered_commands:
        if command.callback is None:
            continue
        # The annotations are strings (postponed evaluation): resolve them once and keep the objects,
        # so typer reads the very ParameterInfo objects given a metavar here.
        hints = typing.get_type_hints(command.callback, include_extras=True)
        defaults = inspect.signature(command.callback).parameters
        for name, annotation in hints.items():
            if name == "return":
                continue
            info = defaults[name].default
            base = annotation
            if typing.get_origin(annotation) is typing.Annotated:
                base, *extra = typing.get_args(annotation)
                info = next((e for e in extra if isinstance(e, typer.models.ParameterInfo)), info)
            if isinstance(info, typer.models.ParameterInfo) and info.metavar is None:
                info.metavar = _metavar(name, base, isinstance(info, typer.models.ArgumentInfo))
        command.callback.__annotations__.update(hints)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            plain_metavars(group.typer_instance)


def _metavar(name: str, annotation: Any, argument: bool) -> str | None:
    kinds = [a for a in typing.get_args(annotation) if a is not type(None)] or [annotation]
    kind = kinds[0]
    if typing.get_origin(kind) is list:
        kind = typing.get_args(kind)[0]
    if kind is bool:
        return None
    if any(word in name for word in _FILE_WORDS) or kind is Path:
        return "FILE" if argument or kind is not Path or "dir" not in name else "DIR"
    if argument:
        return name.upper()
    return {int: "N", float: "NUMBER"}.get(kind, "TEXT")
