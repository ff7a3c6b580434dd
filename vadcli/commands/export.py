"""``vad export`` and ``vad render --all``: a session's trajectories as files for robot stacks and studies.

Pure over a loaded session: the CLI reads the file, these functions write through
``vadcli.exports.write_output`` (the one export rule) and return a JSON-able summary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError

if TYPE_CHECKING:
    from vadcli.session.model import Session

RENDER_FORMATS = ("gif", "png", "mp4")


@dataclass(frozen=True)
class ExportOptions:
    output: str
    format: str | None = None
    """A built-in format or one of the robot's exporters; None: by the output's suffix."""
    indices: Sequence[int] | None = None
    """Which trajectories (0-based); None: all."""
    rate_hz: float | None = None
    """Resample csv, json and rosbag2 exports at this rate with the robot's interpolation."""


def run(
    session: Session, options: ExportOptions, *, inputs: Sequence[str] = (), report: Reporter = NULL_REPORTER
) -> dict[str, Any]:
    """Write the export; its summary (format, files, trajectories)."""
    from vadcli.exports import is_folder_output, output_format, write_output

    kind = output_format(options.output, options.format, session.robot)
    count = len(session.trajectories) if options.indices is None else len(options.indices)
    per_file = is_folder_output(options.output) and kind not in ("csv", "json", "rosbag2", "session")
    with report.progress(f"export {kind}", total=count if per_file else 1) as task:
        written = write_output(
            session,
            options.output,
            inputs=inputs,
            format=kind,
            indices=options.indices,
            rate_hz=options.rate_hz,
            progress=lambda done: task.update(done),
        )
    return {"format": kind, "trajectories": count, "rate_hz": options.rate_hz, "files": written}


def render_all(
    session: Session,
    folder: str,
    *,
    format: str = "gif",
    inputs: Sequence[str] = (),
    report: Reporter = NULL_REPORTER,
) -> dict[str, Any]:
    """Every trajectory as ``folder/NNN_target.{gif,png,mp4}`` (study stimuli), with a progress bar."""
    from vadcli.exports import write_output

    if format not in RENDER_FORMATS:
        raise InvalidOptionError(f"--format {format!r}: render --all writes {', '.join(RENDER_FORMATS)}")
    target = folder if folder.endswith(("/", "\\")) else folder + "/"
    count = len(session.trajectories)
    with report.progress(f"render {format}", total=count) as task:
        written = write_output(
            session, target, inputs=inputs, format=format, progress=lambda d: task.update(d)
        )
    return {"format": format, "trajectories": count, "files": written}
