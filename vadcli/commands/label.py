"""``vad label``: attach VAD labels to a session's unlabelled trajectories.

One seam for whoever answers: ``run_answers(session, answer, options)`` asks ``answer(trajectory) ->
VAD`` for each trajectory that needs a label (the simulated human is ``run_simulated``: the robot's
``perceive``, or a simulated teacher of ``vadcli.teachers`` with noise, a slider, lapses or another
perception; a script or notebook passes its own function). Labels typed elsewhere come from a CSV
(``--from-csv``: columns ``trajectory`` (uid or index) and ``valence,arousal,dominance``, or ``text``);
the person at a terminal answers through ``vadcli.labeller``, which saves every answer at once.

A CSV is imported whole or not at all, under ``CSV_RULES`` (printed by ``vad label --help`` and in
docs/labelling.md): every row labels a different trajectory (a second row for one trajectory is refused,
naming both lines: two answers for one motion are a mistake in the sheet, and keeping either would
hide it), indices are ASCII digits, and rows, fields and the file are capped. Each imported row
becomes exactly one stored label, and ``vad train`` uses each one.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from vadcli.console import NULL_REPORTER, Reporter, printable
from vadcli.errors import InvalidInputError, PreconditionError
from vadcli.registry import load_robot
from vadcli.session.model import Label, Session, now_iso
from vadcli.session.schema import LABEL_SOURCES
from vadcli.types import VAD, Trajectory

if TYPE_CHECKING:
    from vadcli.teachers import Teacher

TextToVad = Callable[[str], tuple[VAD, str]]
"""text -> (VAD, backend description)"""
Answer = Callable[[Trajectory], VAD]
"""trajectory -> the labeller's VAD for it"""


@dataclass(frozen=True)
class LabelOptions:
    labeller: str = "simulated-human"
    relabel: bool = False
    """Label every trajectory again, not only the unlabelled ones."""

    def __post_init__(self) -> None:
        check_labeller(self.labeller, "--labeller")


MAX_CSV_BYTES = 64 * 1024 * 1024
"""A label CSV larger than this is refused before it is read."""
MAX_CSV_ROWS = 100_000
"""Label rows in one CSV (more rows than any session has trajectories to label)."""
MAX_CSV_FIELD = 10_000
"""Characters in one CSV field (a text label is a sentence or a paragraph, not a book)."""
MAX_LABELLER = 100
"""Characters in a labeller's name."""
CSV_RULES = (
    "CSV rules: columns 'trajectory' (a uid, or a 0-based index in ASCII digits) and "
    "valence,arousal,dominance (ASCII numbers in [-1, 1]) or text, optionally labeller; one row per "
    f"trajectory (a trajectory named twice is refused, naming both lines); at most {MAX_CSV_ROWS:,} rows, "
    f"{MAX_CSV_FIELD:,} characters a field and {MAX_CSV_BYTES // 2**20} MiB; UTF-8 text. A trajectory "
    "labelled before needs --relabel (its new label is added to the old). The whole file is imported or "
    "nothing: each row is one stored label, and `vad train` uses each."
)


def check_labeller(name: str, where: str) -> str:
    """``name`` if it can be a labeller's name: UTF-8 text (not the shell's undecodable bytes), no
    control characters, at most ``MAX_LABELLER`` characters; an InvalidInputError naming ``where``."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        raise InvalidInputError(f"{where}: the labeller name is not UTF-8 text (undecodable bytes)") from None
    if not all(ch.isprintable() for ch in name):
        raise InvalidInputError(
            f"{where}: the labeller name '{printable(name, 40)}' holds control characters"
        )
    if len(name) > MAX_LABELLER:
        raise InvalidInputError(f"{where}: the labeller name is longer than {MAX_LABELLER} characters")
    return name


def run_answers(
    session: Session,
    answer: Answer,
    options: LabelOptions,
    *,
    source: str = "human",
    report: Reporter = NULL_REPORTER,
    description: str = "labelling",
    recorded_extra: dict[str, object] | None = None,
) -> Session:
    """Label the trajectories that need it (all of them with ``relabel``) with ``answer``'s VAD."""
    if source not in LABEL_SOURCES:
        raise InvalidInputError(f"label source must be one of {', '.join(LABEL_SOURCES)}, got {source!r}")
    todo = list(session.trajectories) if options.relabel else session.unlabelled()
    if not todo:
        raise PreconditionError("every trajectory in the session is already labelled (use --relabel)")
    labels = []
    with report.progress(description, total=len(todo)) as bar:
        for item in todo:
            vad = answer(item.trajectory)
            if not isinstance(vad, VAD):
                raise InvalidInputError(f"the labeller answered {vad!r} for {item.uid}, not a VAD")
            labels.append(Label(trajectory=item.uid, vad=vad, source=source, labeller=options.labeller))
            bar.advance()
    recorded: dict[str, object] = {"labeller": options.labeller}
    recorded |= {"simulated": True} if source == "simulated" else {"source": source}
    recorded |= recorded_extra or {}
    return (
        session.renewed().with_labels(labels).with_history("label", options=recorded | {"count": len(labels)})
    )


def run_simulated(
    session: Session,
    options: LabelOptions,
    *,
    teacher: Teacher | None = None,
    report: Reporter = NULL_REPORTER,
) -> Session:
    """A simulated teacher labels the trajectories: the robot's simulated human (its ``perceive``)
    without ``teacher``; else ``teacher`` (``vadcli.teachers``), whose ``labeller`` name
    (``teacher:NAME;seed=S``) each label records unless ``options`` names another, and whose full
    description the session history records."""
    robot = load_robot(session.robot)
    if teacher is None:
        return run_answers(
            session,
            robot.perceive,
            options,
            source="simulated",
            report=report,
            description="labelling (simulated human)",
        )
    if options.labeller == LabelOptions().labeller:
        options = replace(options, labeller=check_labeller(teacher.labeller, "--teacher"))
    return run_answers(
        session,
        teacher.answerer(robot),
        options,
        source="simulated",
        report=report,
        description=f"labelling (teacher {teacher.name})",
        recorded_extra={"teacher": teacher.description()},
    )


def read_label_csv(
    text: str,
    session: Session,
    *,
    source_name: str,
    labeller: str,
    text_to_vad: TextToVad | None = None,
    relabel: bool = False,
) -> list[Label]:
    """Labels from CSV text under ``CSV_RULES``: each row names a trajectory by uid or 0-based index
    in the session, and no trajectory twice. Every error names the line."""
    lines = _CountedLines(text)
    reader = csv.reader(lines)
    try:
        header = [f.strip().lower() for f in next(reader, [])]
        rows = [(reader.line_num, fields) for fields in _capped(reader, source_name)]
    except csv.Error as error:
        raise InvalidInputError(f"{source_name}: line {lines.count}: {_csv_problem(error)}") from None
    if "trajectory" not in header:
        raise InvalidInputError(f"{source_name}: line 1: needs a 'trajectory' column (uid or index)")
    repeated = sorted({f for f in header if f and header.count(f) > 1})
    if repeated:
        raise InvalidInputError(
            f"{source_name}: line 1: column '{printable(repeated[0], 40)}' is given twice"
        )
    numeric = {"valence", "arousal", "dominance"} <= set(header)
    if not numeric and "text" not in header:
        raise InvalidInputError(
            f"{source_name}: line 1: needs valence,arousal,dominance columns or a text column"
        )
    uids = [t.uid for t in session.trajectories]
    known = set(uids)
    labelled = {label.trajectory for label in session.labels}
    first_line: dict[str, int] = {}
    time = now_iso()
    labels = []
    for line, fields in rows:
        where = f"{source_name}: line {line}"
        if len(fields) > len(header):
            raise InvalidInputError(f"{where}: {len(fields)} fields, the header names {len(header)}")
        row = dict(zip(header, (field.strip() for field in fields), strict=False))
        uid = _trajectory(row.get("trajectory", ""), uids, known, where)
        if uid in first_line:
            raise InvalidInputError(
                f"{where}: trajectory {uid} is labelled again (first on line {first_line[uid]}); "
                "give each trajectory one row"
            )
        first_line[uid] = line
        if uid in labelled and not relabel:
            raise InvalidInputError(f"{where}: trajectory {uid} is already labelled (use --relabel)")
        given_text = row.get("text", "")
        backend = ""
        if numeric and row.get("valence", "") != "":
            vad = _numbers(row, where)
            source = "csv"
        elif given_text:
            if text_to_vad is None:
                raise InvalidInputError(f"{where}: text labels need the language backend")
            try:
                vad, backend = text_to_vad(given_text)
            except InvalidInputError as error:
                raise InvalidInputError(f"{where}: {error}") from None
            source = "language"
        else:
            raise InvalidInputError(f"{where}: no VAD numbers and no text")
        labels.append(
            Label(
                trajectory=uid,
                vad=vad,
                source=source,
                labeller=check_labeller(row.get("labeller", ""), f"{where}: labeller") or labeller,
                time=time,
                text=given_text,
                text_backend=backend,
            )
        )
    if not labels:
        raise InvalidInputError(f"{source_name}: no label rows")
    return labels


class _CountedLines:
    """The lines of ``text`` for ``csv.reader``, counting them: after a ``csv.Error``, ``count`` is the
    line it stopped on (``reader.line_num`` is not always advanced then)."""

    def __init__(self, text: str) -> None:
        self._lines = io.StringIO(text, newline="")
        self.count = 0

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        line = self._lines.readline()
        if not line:
            raise StopIteration
        self.count += 1
        return line


def _capped(reader: Iterator[list[str]], source_name: str) -> Iterator[list[str]]:
    """The non-empty rows of ``reader``, refusing more than ``MAX_CSV_ROWS`` and over-long fields."""
    count = 0
    for fields in reader:
        if not any(field.strip() for field in fields):
            continue
        count += 1
        line = getattr(reader, "line_num", count + 1)
        if count > MAX_CSV_ROWS:
            raise InvalidInputError(f"{source_name}: line {line}: more than {MAX_CSV_ROWS:,} label rows")
        if any(len(field) > MAX_CSV_FIELD for field in fields):
            raise InvalidInputError(
                f"{source_name}: line {line}: a field is longer than {MAX_CSV_FIELD:,} characters"
            )
        yield fields


def _csv_problem(error: csv.Error) -> str:
    if "field larger than field limit" in str(error):
        return f"a field is longer than {MAX_CSV_FIELD:,} characters"
    return f"not valid CSV ({error})"


def _trajectory(ref: str, uids: Sequence[str], known: set[str], where: str) -> str:
    """The uid that ``ref`` names: a uid of the session, or an index written in ASCII digits (``'²'``
    and other Unicode digits are not indices)."""
    if ref in known:
        return ref
    if ref.isascii() and ref.isdigit() and len(ref) <= 18 and int(ref) < len(uids):
        return uids[int(ref)]
    if ref.isascii() and ref.isdigit():
        raise InvalidInputError(
            f"{where}: trajectory index {printable(ref, 40)} is out of range: the session holds "
            f"{len(uids)} trajectories (0 to {len(uids) - 1})"
        )
    raise InvalidInputError(f"{where}: no trajectory '{printable(ref, 80)}' in the session")


def _numbers(row: dict[str, str], where: str) -> VAD:
    values = [row.get(axis, "") for axis in ("valence", "arousal", "dominance")]
    try:
        if not all(value.isascii() for value in values):
            raise ValueError
        return VAD(*(float(value) for value in values))
    except ValueError:
        raise InvalidInputError(f"{where}: valence/arousal/dominance must be numbers") from None
    except InvalidInputError as error:
        raise InvalidInputError(f"{where}: {error}") from None


def read_csv_file(csv_path: Path) -> str:
    """The text of a label CSV (UTF-8, a BOM allowed); a directory, a missing, unreadable, too large
    or undecodable file is one InvalidInputError."""
    try:
        size = csv_path.stat().st_size
        if csv_path.is_dir():
            raise InvalidInputError(f"{csv_path}: is a directory, not a CSV file")
        if size > MAX_CSV_BYTES:
            raise InvalidInputError(
                f"{csv_path}: {size:,} bytes; a label CSV may hold at most {MAX_CSV_BYTES // 2**20} MiB"
            )
        return csv_path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InvalidInputError(f"{csv_path}: no such file") from None
    except UnicodeDecodeError as error:
        raise InvalidInputError(f"{csv_path}: not UTF-8 text (byte {error.start})") from None
    except OSError as error:
        raise InvalidInputError(f"{csv_path}: cannot read it ({error.strerror or error})") from None


def run_csv(
    session: Session,
    csv_path: Path,
    options: LabelOptions,
    *,
    text_to_vad: TextToVad | None = None,
    report: Reporter = NULL_REPORTER,
) -> Session:
    """The session with one label per row of ``csv_path`` (``CSV_RULES``)."""
    labels = read_label_csv(
        read_csv_file(csv_path),
        session,
        source_name=str(csv_path),
        labeller=options.labeller,
        text_to_vad=text_to_vad,
        relabel=options.relabel,
    )
    from rich.markup import escape

    report.info(f"imported {len(labels)} labels from {escape(printable(csv_path))}")
    return (
        session.renewed()
        .with_labels(labels)
        .with_history("label", options={"from_csv": str(csv_path), "count": len(labels)})
    )


def summarise(labels: Sequence[Label]) -> dict[str, int]:
    out: dict[str, int] = {}
    for label in labels:
        out[label.source] = out.get(label.source, 0) + 1
    return out
