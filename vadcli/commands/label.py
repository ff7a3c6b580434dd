"""``vad label``: attach VAD labels to a session's unlabelled trajectories.

Labellers: the simulated human (``--simulated``, the robot's perceive), or a CSV typed elsewhere
(``--from-csv``: columns ``trajectory`` (uid or index) and ``valence,arousal,dominance``, or ``text``).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, PreconditionError
from vadcli.registry import load_robot
from vadcli.session.model import Label, Session, now_iso
from vadcli.types import VAD

TextToVad = Callable[[str], tuple[VAD, str]]
"""text -> (VAD, backend description)"""


@dataclass(frozen=True)
class LabelOptions:
    labeller: str = "simulated-human"
    relabel: bool = False
    """Label every trajectory again, not only the unlabelled ones."""


def run_simulated(session: Session, options: LabelOptions, *, report: Reporter = NULL_REPORTER) -> Session:
    robot = load_robot(session.robot)
    todo = list(session.trajectories) if options.relabel else session.unlabelled()
    if not todo:
        raise PreconditionError("every trajectory in the session is already labelled (use --relabel)")
    labels = []
    with report.progress("labelling (simulated human)", total=len(todo)) as bar:
        for item in todo:
            vad = robot.perceive(item.trajectory)
            labels.append(Label(trajectory=item.uid, vad=vad, source="simulated", labeller=options.labeller))
            bar.advance()
    return (
        session.renewed()
        .with_labels(labels)
        .with_history(
            "label", options={"labeller": options.labeller, "simulated": True, "count": len(labels)}
        )
    )


def read_label_csv(
    text: str, session: Session, *, source_name: str, labeller: str, text_to_vad: TextToVad | None = None
) -> list[Label]:
    """Labels from CSV text. Each row names a trajectory by uid or 0-based index in the session."""
    reader = csv.DictReader(io.StringIO(text))
    fields = {f.strip().lower() for f in reader.fieldnames or []}
    if "trajectory" not in fields:
        raise InvalidInputError(f"{source_name}: line 1: needs a 'trajectory' column (uid or index)")
    numeric = {"valence", "arousal", "dominance"} <= fields
    if not numeric and "text" not in fields:
        raise InvalidInputError(
            f"{source_name}: line 1: needs valence,arousal,dominance columns or a text column"
        )
    uids = [t.uid for t in session.trajectories]
    labels = []
    for line, row in enumerate(reader, start=2):
        row = {k.strip().lower(): (v or "").strip() for k, v in row.items() if k is not None}
        ref = row.get("trajectory", "")
        if ref in uids:
            uid = ref
        elif ref.isdigit() and int(ref) < len(uids):
            uid = uids[int(ref)]
        else:
            raise InvalidInputError(f"{source_name}: line {line}: no trajectory {ref!r} in the session")
        given_text = row.get("text", "")
        backend = ""
        if numeric and row.get("valence", "") != "":
            try:
                vad = VAD(float(row["valence"]), float(row["arousal"]), float(row["dominance"]))
            except ValueError:
                raise InvalidInputError(
                    f"{source_name}: line {line}: valence/arousal/dominance must be numbers"
                ) from None
            except InvalidInputError as error:
                raise InvalidInputError(f"{source_name}: line {line}: {error}") from None
            source = "csv"
        elif given_text:
            if text_to_vad is None:
                raise InvalidInputError(f"{source_name}: line {line}: text labels need the language backend")
            try:
                vad, backend = text_to_vad(given_text)
            except InvalidInputError as error:
                raise InvalidInputError(f"{source_name}: line {line}: {error}") from None
            source = "language"
        else:
            raise InvalidInputError(f"{source_name}: line {line}: no VAD numbers and no text")
        labels.append(
            Label(
                trajectory=uid,
                vad=vad,
                source=source,
                labeller=row.get("labeller", "") or labeller,
                time=now_iso(),
                text=given_text,
                text_backend=backend,
            )
        )
    if not labels:
        raise InvalidInputError(f"{source_name}: no label rows")
    return labels


def run_csv(
    session: Session,
    csv_path: Path,
    options: LabelOptions,
    *,
    text_to_vad: TextToVad | None = None,
    report: Reporter = NULL_REPORTER,
) -> Session:
    try:
        text = csv_path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InvalidInputError(f"{csv_path}: no such file") from None
    except UnicodeDecodeError as error:
        raise InvalidInputError(f"{csv_path}: not UTF-8 text (byte {error.start})") from None
    labels = read_label_csv(
        text, session, source_name=str(csv_path), labeller=options.labeller, text_to_vad=text_to_vad
    )
    report.info(f"imported {len(labels)} labels from {csv_path}")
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
