"""``vad study status`` and ``vad study export``: read a study folder (also while its server runs:
every file there is replaced atomically, so a reader sees whole files only)."""

from __future__ import annotations

import csv
import io
from dataclasses import replace
from pathlib import Path
from typing import Any

from vadcli.errors import OutputError, PreconditionError
from vadcli.study import metrics
from vadcli.study import worker as jobs


def _study(folder: Path) -> Any:
    from vadcli.study.engine import Study

    return Study(folder, read_only=True)


def status_rows(folder: Path) -> dict[str, Any]:
    study = _study(folder)
    try:
        return metrics.overview(study)
    finally:
        study.close()


def _csv(header: list[str], rows: list[list[Any]]) -> bytes:
    from vadcli.commands.labels import escape_cell

    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\r\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(
            [escape_cell(v) if isinstance(v, str) else repr(v) if isinstance(v, float) else v for v in row]
        )
    return buffer.getvalue().encode("utf-8")


def export_study(folder: Path, output: Path) -> list[Path]:
    """Write into ``output``: ``p0001.labels.h5`` per participant with labels, ``pooled.labels.h5``,
    ``labels.csv`` (every label), ``participants.csv`` (one row each, with their metrics) and
    ``answers.csv`` (every evaluation answer). Returns the files written."""
    from vadcli.atomic import replace_with_bytes
    from vadcli.commands.labels import rows as label_rows
    from vadcli.commands.labels import to_csv
    from vadcli.session.io import load_session, write_session
    from vadcli.session.model import merge_sessions

    if output.resolve() == folder.resolve() or folder.resolve() in output.resolve().parents:
        raise OutputError(f"{output}: inside the study folder; export to another folder")
    study = _study(folder)
    try:
        overview = metrics.overview(study)
        output.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        loaded = []
        answer_rows: list[list[Any]] = []
        for participant in study.registry.all():
            home = participant.folder(folder)
            session_file = home / jobs.SESSION_FILE
            if session_file.exists():
                one = load_session(session_file)
                target = output / f"{participant.id}.labels.h5"
                write_session(one.session, target)
                written.append(target)
                loaded.append(load_session(target))
            state = study.state(participant.id)
            if state.answers is not None:
                for question in state.questions:
                    answer = state.answers.get(question.key)
                    if answer is None:
                        continue
                    asked = question.question
                    answer_rows.append(
                        [
                            participant.id,
                            asked.kind,
                            asked.uid,
                            asked.emotion_a if asked.kind == "likert" else "|".join(asked.emotions),
                            asked.emotion_b if asked.kind == "likert" else "",
                            "" if answer.rating is None else answer.rating,
                            "|".join(answer.ranking),
                            answer.time,
                        ]
                    )
        if not loaded:
            raise PreconditionError(f"{folder}: no participant has given a label yet")
        # Every file is read once, so every label is kept: merge_sessions' de-duplication would fold a
        # participant's two equal labels of an attention check given within the same second into one.
        unlabelled = merge_sessions([replace(item.session, labels=()) for item in loaded])
        every = [label for item in loaded for label in item.session.labels]
        pooled = unlabelled.with_labels(every).with_history(
            "study-export", options={"participants": len(loaded)}
        )
        target = output / "pooled.labels.h5"
        write_session(pooled, target)
        written.append(target)
        replace_with_bytes(output / "labels.csv", to_csv(label_rows(loaded)).encode("utf-8"))
        written.append(output / "labels.csv")
        header = ["participant", "stage", "labels", "answers", "quality", "top1", "top2", "repeat_distance",
                  "prolific_pid", "created"]  # fmt: skip
        rows = [
            [
                r["id"],
                r["stage"],
                r["labels"],
                r["answers"],
                _cell(r["quality"]),
                _cell(r["top1"]),
                _cell(r["top2"]),
                _cell(r["consistency"]["distance"]),
                r["prolific"],
                r["created"],
            ]
            for r in overview["participants"]
        ]
        replace_with_bytes(output / "participants.csv", _csv(header, rows))
        written.append(output / "participants.csv")
        answer_header = [
            "participant", "kind", "trajectory_uid", "emotion_a_or_offered", "emotion_b", "rating", "ranking",
            "time",
        ]  # fmt: skip
        replace_with_bytes(output / "answers.csv", _csv(answer_header, answer_rows))
        written.append(output / "answers.csv")
        return written
    finally:
        study.close()


def _cell(value: Any) -> Any:
    return "" if value is None else float(value)
