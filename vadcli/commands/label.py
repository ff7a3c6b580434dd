"""``vad label``: attach VAD labels to a session's unlabelled trajectories.

One seam for whoever answers: ``run_answers(session, answer, options)`` asks ``answer(trajectory) ->
VAD`` for each trajectory that needs a label (the simulated human is ``run_simulated``: the robot's
``perceive``; a script or notebook passes its own function). Labels typed elsewhere come from a CSV
(``--from-csv``: columns ``trajectory`` (uid or index) and ``valence,arousal,dominance``, or ``text``);
the person at a terminal answers through ``vadcli.labeller``, which saves every answer at once.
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
from vadcli.session.schema import LABEL_SOURCES
from vadcli.types import VAD, Trajectory

TextToVad = Callable[[str], tuple[VAD, str]]
"""text -> (VAD, backend description)"""
Answer = Callable[[Trajectory], VAD]
"""trajectory -> the labeller's VAD for it"""


@dataclass(frozen=True)
class LabelOptions:
    labeller: str = "simulated-human"
    relabel: bool = False
    """Label every trajectory again, not only the unlabelled ones."""


def run_answers(
    session: Session,
    answer: Answer,
    options: LabelOptions,
    *,
    source: str = "human",
    report: Reporter = NULL_REPORTER,
    description: str = "labelling",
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
    return (
        session.renewed().with_labels(labels).with_history("label", options=recorded | {"count": len(labels)})
    )


def run_simulated(session: Session, options: LabelOptions, *, report: Reporter = NULL_REPORTER) -> Session:
    """The robot's simulated human labels the trajectories (its ``perceive``)."""
    robot = load_robot(session.robot)
    return run_answers(
        session,
        robot.perceive,
        options,
        source="simulated",
        report=report,
        description="labelling (simulated human)",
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
