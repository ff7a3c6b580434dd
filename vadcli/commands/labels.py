"""``vad labels export``: every label of some session files as one CSV table (RFC 4180).

Columns (``COLUMNS``, in this order; one row per label, files in the order given, labels in file order):

=================  ==============================================================================
trajectory_uid     the labelled trajectory's content hash (16 hex digits; names it across files)
trajectory_index   its 0-based position among the trajectories of its file
file               the session file the label was read from (as given on the command line)
valence            the label's V in [-1, 1] (a decimal number, ``repr`` precision)
arousal            the label's A in [-1, 1]
dominance          the label's D in [-1, 1]
labeller           who answered (``simulated-human``, a person's name, ...)
source             how (``simulated``, ``terminal``, ``csv``, ``text``, ...)
text               the words the labeller typed, when the label came from text ('' otherwise)
text_backend       which text-to-VAD back end mapped them ('' otherwise)
time               when the answer was given (ISO 8601)
=================  ==============================================================================

Quoting is RFC 4180: comma separated, CRLF line ends, a field quoted with ``"`` when it holds a comma,
a quote or a line break, a quote inside doubled. Text from the files is untrusted, and a spreadsheet
runs a cell that starts with ``=``, ``+``, ``-`` or ``@`` (or a tab or carriage return) as a formula:
such a text cell is written with a leading ``'`` (which spreadsheets hide). So that the rule can be
undone without ambiguity, a text cell that already starts with ``'`` gets one more; ``unescape_cell``
(and ``read_rows``) take exactly one leading ``'`` off a text cell. The number columns are written by
vad itself and never prefixed.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from vadcli.session.io import LoadedSession

COLUMNS = (
    "trajectory_uid",
    "trajectory_index",
    "file",
    "valence",
    "arousal",
    "dominance",
    "labeller",
    "source",
    "text",
    "text_backend",
    "time",
)
NUMBER_COLUMNS = ("trajectory_index", "valence", "arousal", "dominance")
TEXT_COLUMNS = tuple(c for c in COLUMNS if c not in NUMBER_COLUMNS)
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r", "'")
"""A text cell starting with one of these gets a leading ``'``."""


def escape_cell(text: str) -> str:
    """``text`` safe for a spreadsheet: prefixed with ``'`` when it could start a formula."""
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def unescape_cell(text: str) -> str:
    """``escape_cell`` undone."""
    return text[1:] if text.startswith("'") else text


def rows(files: Sequence[LoadedSession]) -> list[dict[str, Any]]:
    """One dict per label (``COLUMNS`` keys, unescaped values), files in order, labels in file order."""
    out = []
    for loaded in files:
        session = loaded.session
        index = {item.uid: position for position, item in enumerate(session.trajectories)}
        for label in session.labels:
            valence, arousal, dominance = (float(v) for v in label.vad.as_array())
            out.append(
                {
                    "trajectory_uid": label.trajectory,
                    "trajectory_index": index.get(label.trajectory, -1),
                    "file": loaded.path,
                    "valence": valence,
                    "arousal": arousal,
                    "dominance": dominance,
                    "labeller": label.labeller,
                    "source": label.source,
                    "text": label.text,
                    "text_backend": label.text_backend,
                    "time": label.time,
                }
            )
    return out


def to_csv(table: Iterable[dict[str, Any]]) -> str:
    """The CSV text (header first) of ``rows``' dicts, text cells escaped."""
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\r\n", quoting=csv.QUOTE_MINIMAL)
    writer.writerow(COLUMNS)
    for row in table:
        writer.writerow([escape_cell(str(row[c])) if c in TEXT_COLUMNS else repr(row[c]) for c in COLUMNS])
    return buffer.getvalue()


def read_rows(text: str) -> list[dict[str, Any]]:
    """A CSV written by ``to_csv`` back into ``rows``' dicts (numbers as numbers, cells unescaped)."""
    reader = csv.DictReader(io.StringIO(text, newline=""))
    out = []
    for row in reader:
        parsed: dict[str, Any] = {c: unescape_cell(row[c]) for c in TEXT_COLUMNS}
        parsed["trajectory_index"] = int(row["trajectory_index"])
        for column in ("valence", "arousal", "dominance"):
            parsed[column] = float(row[column])
        out.append({c: parsed[c] for c in COLUMNS})
    return out


def write_csv(table: Iterable[dict[str, Any]], path: str | Path) -> None:
    """Write the CSV to ``path`` atomically (UTF-8, no BOM)."""
    from vadcli.atomic import replacing

    with replacing(path) as temp:
        temp.write_bytes(to_csv(table).encode("utf-8"))
