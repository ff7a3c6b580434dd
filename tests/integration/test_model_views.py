"""``vad predict``, ``vad inspect`` and ``vad labels export`` as pure functions, on a real teaching loop."""

from __future__ import annotations

import csv
import io
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from lexicon import EVALUATION_EMOTIONS
from tests.helpers import teach
from vadcli.commands import labels as label_table
from vadcli.commands import train
from vadcli.commands.model_views import draw, uids_hash, view
from vadcli.commands.predict import PredictOptions, run
from vadcli.errors import InvalidInputError, InvalidOptionError, PreconditionError
from vadcli.model.records import predict
from vadcli.model.style_net import Architecture, StyleNet, pad_features
from vadcli.session import write_session
from vadcli.session.io import LoadedSession, load_session
from vadcli.session.model import Label, Session
from vadcli.types import VAD


@pytest.fixture(scope="module")
def taught() -> tuple[list[Session], Session]:
    return teach(2, 4, seed=1)


@pytest.fixture(scope="module")
def files(
    taught: tuple[list[Session], Session], tmp_path_factory: pytest.TempPathFactory
) -> list[LoadedSession]:
    folder = tmp_path_factory.mktemp("labels")
    out = []
    for index, session in enumerate(taught[0]):
        write_session(session, folder / f"l{index}.h5")
        out.append(load_session(folder / f"l{index}.h5"))
    return out


def test_predictions_are_the_networks_and_the_nearest_emotions_are_sorted(
    taught: tuple[list[Session], Session],
) -> None:
    sessions, trained = taught
    model = trained.model
    assert model is not None
    result = run(model, sessions[1], PredictOptions(emotions=6, words=2))
    expected = predict(model, [item.features for item in sessions[1].trajectories])
    assert result["kind"] == "vad" and len(result["trajectories"]) == len(sessions[1].trajectories)
    np.testing.assert_allclose([row["vad"] for row in result["trajectories"]], expected, rtol=0, atol=0)
    for row, point in zip(result["trajectories"], expected, strict=True):
        distances = [e["distance"] for e in row["nearest_emotions"]]
        assert distances == sorted(distances)
        nearest = min(
            EVALUATION_EMOTIONS, key=lambda n: np.linalg.norm(point - EVALUATION_EMOTIONS[n].as_array())
        )
        assert row["nearest_emotions"][0]["emotion"] == nearest
        assert len(row["nearest_words"]) == 2


def test_a_sep_model_gives_each_emotions_cost_and_the_lowest(taught: tuple[list[Session], Session]) -> None:
    sessions, _ = taught
    sep = train.run(sessions, train.TrainOptions(method="sep-all", iterations=30)).model
    assert sep is not None
    result = run(sep, sessions[0], PredictOptions())
    assert result["kind"] == "cost"
    architecture = Architecture.from_dict(dict(sep.architecture))
    batch, mask = pad_features([item.features for item in sessions[0].trajectories])
    net = StyleNet.from_weights(architecture, dict(sep.networks["joy"]))
    with torch.no_grad():
        joy = ((net(batch, mask)) ** 2).mean(-1).numpy()
    np.testing.assert_allclose([row["costs"]["joy"] for row in result["trajectories"]], joy)
    for row in result["trajectories"]:
        assert row["lowest_cost_emotion"] == min(row["costs"], key=row["costs"].get)
    with pytest.raises(PreconditionError, match="cost per emotion"):
        view(sep, "sep.h5", [])


def test_predict_refuses_another_robots_trajectories(taught: tuple[list[Session], Session]) -> None:
    sessions, trained = taught
    assert trained.model is not None
    with pytest.raises(InvalidInputError, match="robot"):
        run(replace(trained.model, robot="toy"), sessions[0], PredictOptions())
    with pytest.raises(InvalidOptionError):
        PredictOptions(emotions=7)


def test_inspect_splits_trained_from_held_out_labels_by_the_training_hash(
    taught: tuple[list[Session], Session], files: list[LoadedSession], tmp_path: Path
) -> None:
    first_only = train.run([files[0].session], train.TrainOptions(iterations=200)).model
    assert first_only is not None
    assert first_only.training["trained_on_sha256"] == uids_hash(
        {t.uid for t, _ in files[0].session.labelled()}
    )
    result = view(first_only, "m.h5", files)
    assert result.split_known and result.trained_files == (files[0].path,)
    trained, held = result.sets
    assert (trained.name, trained.size, held.name, held.size) == ("trained", 4, "held-out", 4)
    pairs = files[1].session.labelled()
    labels = np.array([label.vad.as_array() for _, label in pairs])
    predicted = predict(first_only, [item.features for item, _ in pairs])
    np.testing.assert_allclose(held.labels, labels)
    np.testing.assert_allclose(
        np.array(held.rmse(), dtype=float), np.sqrt(((predicted - labels) ** 2).mean(0))
    )
    assert held.correlation()[0] == pytest.approx(np.corrcoef(labels[:, 0], predicted[:, 0])[0, 1])
    figure = draw(result, tmp_path / "inspect.png")
    assert figure.read_bytes().startswith(b"\x89PNG") and figure.stat().st_size > 20_000
    assert draw(result, tmp_path / "inspect.svg").read_text().lstrip().startswith("<?xml")
    with pytest.raises(InvalidOptionError, match="must end in"):
        draw(result, tmp_path / "inspect.jpg")


def test_inspect_says_when_the_training_set_is_not_among_the_files(
    taught: tuple[list[Session], Session], files: list[LoadedSession]
) -> None:
    _, trained = taught
    assert trained.model is not None
    result = view(trained.model, "m.h5", files)  # trained on both: both are "trained"
    assert result.split_known and [s.size for s in result.sets] == [8, 0]
    unknown = view(trained.model, "m.h5", files[1:])
    assert not unknown.split_known and [s.name for s in unknown.sets] == ["labels"]
    assert "no combination" in unknown.notes[0]


HOSTILE = ['=HYPERLINK("http://x")', "+1+1", "-2", "@SUM(A1)", "'quoted", 'a,b"c\r\nd', "\tTab", "plain"]


def test_labels_export_round_trips_and_never_starts_a_formula(files: list[LoadedSession]) -> None:
    session = files[0].session
    uid = session.trajectories[0].uid
    hostile = session.with_labels(
        Label(
            trajectory=uid,
            vad=VAD(-0.5, 0.25, 1.0),
            source="csv",
            labeller=text,
            text=text,
            text_backend="=x",
        )
        for text in HOSTILE
    )
    loaded = [LoadedSession(hostile, "=evil.h5", "0" * 64), files[1]]
    table = label_table.rows(loaded)
    assert len(table) == len(hostile.labels) + len(files[1].session.labels)
    text = label_table.to_csv(table)
    assert label_table.read_rows(text) == table
    records = list(csv.reader(io.StringIO(text, newline="")))
    assert tuple(records[0]) == label_table.COLUMNS
    assert all(line.endswith("\r") or line == "" for line in text.split("\n"))  # CRLF line ends
    for record in records[1:]:
        cells = dict(zip(label_table.COLUMNS, record, strict=True))
        for column in label_table.TEXT_COLUMNS:
            assert not cells[column].startswith(("=", "+", "-", "@", "\t", "\r")), cells
        float(cells["valence"])
    hostile_rows = [dict(zip(label_table.COLUMNS, r, strict=True)) for r in records[5 : 5 + len(HOSTILE)]]
    assert [r["text"] for r in hostile_rows] == [
        '\'=HYPERLINK("http://x")',
        "'+1+1",
        "'-2",
        "'@SUM(A1)",
        "''quoted",
        'a,b"c\r\nd',
        "'\tTab",
        "plain",
    ]
    assert hostile_rows[0]["valence"] == "-0.5" and hostile_rows[0]["file"] == "'=evil.h5"
