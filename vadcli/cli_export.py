"""``vad export`` and ``vad render`` (one trajectory, or ``--all`` of them): added by ``register(app)``.

Conventions of ``vadcli.cli``: heavy imports inside the commands, ``-o/--output``, ``--json`` on
stdout, human output and progress on stderr (``--quiet`` silences it); errors are ``vadcli.errors``
exceptions, which the main wrapper prints as one line.
"""

from __future__ import annotations

from typing import Annotated

import typer

from vadcli.cli_common import AsJson, Quiet, emit_json, load, reporter


def register(app: typer.Typer) -> None:
    """Add ``export`` to ``app`` and replace its ``render`` with the one that also renders ``--all``."""
    app.registered_commands[:] = [c for c in app.registered_commands if _name(c) != "render"]
    app.command("export")(export)
    app.command("render")(render)


def _name(command: object) -> str | None:
    name = getattr(command, "name", None)
    callback = getattr(command, "callback", None)
    return name or (getattr(callback, "__name__", None) if callback is not None else None)


def export(
    session_file: Annotated[
        str, typer.Argument(help="Any vad session file with trajectories ('-' for stdin).")
    ],
    output: Annotated[
        str,
        typer.Option(
            "--output",
            "-o",
            help="OUT.csv, OUT.json, OUT.gif/.png/.mp4, OUT.h5, a bag folder (--format rosbag2) or DIR/ "
            "(one file per trajectory); '-' writes csv/json to stdout.",
        ),
    ],
    format: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="csv, json, rosbag2, gif, png, mp4, session, or a robot's exporter "
            "(Cassie: pelvis-csv, motion-csv); default: by OUT's suffix.",
        ),
    ] = None,
    index: Annotated[
        list[int] | None, typer.Option(help="Only these trajectories (0-based, repeatable).")
    ] = None,
    rate: Annotated[
        float | None, typer.Option(help="Resample csv/json/rosbag2 at HZ with the robot's interpolation.")
    ] = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Write every trajectory of a session for a robot stack: CSV, JSON, ROS 2 bag, pictures, robot files."""
    from vadcli.commands.export import ExportOptions, run
    from vadcli.errors import InvalidOptionError

    if output == "-" and as_json:
        raise InvalidOptionError("--json and -o - both want stdout; write the export to a file")
    loaded = load([session_file])[0]
    report = reporter(quiet or output == "-")
    options = ExportOptions(output=output, format=format, indices=index or None, rate_hz=rate)
    result = run(loaded.session, options, inputs=[session_file], report=report)
    if as_json:
        emit_json(result)
        return
    report.info(f"{result['trajectories']} trajectories → {', '.join(result['files'])} ({result['format']})")


def render(
    session_file: Annotated[str, typer.Argument(help="Session file with trajectories.")],
    output: Annotated[
        str, typer.Option("--output", "-o", help="out.gif, out.png or out.mp4; with --all a folder DIR/")
    ],
    index: Annotated[int, typer.Option(help="Which trajectory (0-based).")] = 0,
    every: Annotated[
        bool, typer.Option("--all", help="Render every trajectory into the folder -o DIR/.")
    ] = False,
    format: Annotated[
        str | None, typer.Option("--format", help="gif, png or mp4 (with --all; default gif).")
    ] = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Draw one trajectory (or --all of them) as animated GIFs, MP4 videos or PNG frame strips."""
    from vadcli.commands.export import RENDER_FORMATS, render_all
    from vadcli.errors import InvalidOptionError
    from vadcli.exports import output_format, write_output

    loaded = load([session_file])[0]
    report = reporter(quiet)
    if every:
        result = render_all(
            loaded.session, output, format=format or "gif", inputs=[session_file], report=report
        )
    else:
        kind = output_format(output, format)
        if kind not in RENDER_FORMATS:
            raise InvalidOptionError(f"{output}: choose a .gif, .png or .mp4 output")
        files = write_output(loaded.session, output, inputs=[session_file], format=kind, indices=[index])
        result = {"format": kind, "trajectories": 1, "files": files}
    if as_json:
        emit_json(result)
        return
    report.info(f"{result['trajectories']} {result['format']} → {output}")
