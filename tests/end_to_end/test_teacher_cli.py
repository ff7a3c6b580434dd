"""``vad label --simulated --teacher``: the teacher's answers and its name in every label."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from tests.helpers import one_line_error, small_session, vad
from vadcli.session.io import read_session, write_session


def test_a_noisy_slider_teacher_labels_on_the_grid_and_is_recorded(tmp_path: Path) -> None:
    queries = tmp_path / "q.h5"
    write_session(small_session(4, labelled=False), queries)
    out = tmp_path / "l.h5"
    done = vad(
        "label", "--simulated", "--teacher", "noisy:sigma=0.5+slider7", "--teacher-seed", "3",
        str(queries), "-o", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr.decode()
    session = read_session(out)
    assert len(session.labels) == 4
    name = "teacher:paper+noisy(sigma=0.5)+slider(points=7);seed=3"
    assert {label.labeller for label in session.labels} == {name}
    grid = np.array([label.vad.as_array() for label in session.labels])
    assert np.allclose((grid + 1) * 3, np.round((grid + 1) * 3))
    history = session.history[-1]
    assert history["options"]["teacher"]["seed"] == 3
    assert history["options"]["teacher"]["perception"] == "paper"
    exported = vad("labels", "export", str(out), "-o", "-")
    rows = list(csv.DictReader(io.StringIO(exported.stdout.decode())))
    assert [row["labeller"] for row in rows] == [name] * 4


def test_teacher_errors_are_one_line(tmp_path: Path) -> None:
    queries = tmp_path / "q.h5"
    write_session(small_session(2, labelled=False), queries)
    out = tmp_path / "l.h5"
    one_line_error(
        vad("label", "--simulated", "--teacher", "noisy:sigma=9", str(queries), "-o", str(out)), "[0, 5]"
    )
    one_line_error(vad("label", "--teacher", "paper", str(queries), "-o", str(out)), "with --simulated")
    assert not out.exists()
