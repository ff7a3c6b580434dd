"""Language at the command line, through real subprocesses and the real MiniLM: `vad vad`, `vad say` and
its exports, and phrase labels imported with `vad label --from-csv`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from robots.vacuumbot import VacuumBot
from tests.helpers import one_line_error, small_session, vad
from vadcli.session import read_session, write_session


def test_words_go_to_the_lexicon_and_sentences_to_the_sentence_model() -> None:
    word = vad("vad", "Calm", "--json")
    assert word.returncode == 0, word.stderr.decode()
    calm = json.loads(word.stdout)
    assert calm["source"] == "lexicon" and calm["backend"].startswith("warriner:")
    assert calm["vad"][0] > 0.5 and calm["vad"][1] < -0.5
    sentence = vad("vad", "I am furious with you!", "--json")
    assert sentence.returncode == 0, sentence.stderr.decode()
    furious = json.loads(sentence.stdout)
    assert furious["source"] == "sentence-model"
    assert furious["backend"].startswith("minilm-emobank-lora:")
    assert furious["vad"][0] < 0 < furious["vad"][1]
    assert all(-1.0 < x < 1.0 for x in furious["vad"])


NO_DATA = ("--emobank", "nowhere.csv", "-o", "m.safetensors")


@pytest.mark.parametrize(
    ("args", "stdin", "fragment"),
    [
        (("vad", "   "), None, "empty"),
        (("vad", "-"), b"caf\xe9 au lait\n", "UTF-8"),
        (("say", "", "-o", "never.h5"), None, "empty"),
        (("say", "happy", "--robot", "roomba", "-o", "never.h5"), None, "roomba"),
        (("say", "happy", "-o", "motion.txt"), None, "motion.txt"),
        # Option mistakes are found before EmoBank is read (the path given here does not exist).
        (("lm", "train", *NO_DATA, "--teacher-seeds", "a,b"), None, "teacher seeds"),
        (("lm", "train", *NO_DATA, "--teacher-seeds", "1,1"), None, "distinct"),
        (("lm", "train", *NO_DATA, "--teachers", "gone.safetensors"), None, "gone.safetensors"),
        (("lm", "train", *NO_DATA, "--no-distil", "--teachers", "t.safetensors"), None, "--no-distil"),
        (("lm", "train", *NO_DATA, "--no-distil", "--teacher-weight", "0.3"), None, "--no-distil"),
        (("lm", "train", *NO_DATA, "--teachers", "t.safetensors", "--teacher-seeds", "1"), None, "not both"),
        (("lm", "train", "--emobank", "nowhere.csv", "-o", "m.h5"), None, ".safetensors"),
    ],
)
def test_bad_language_input_is_one_line(
    tmp_path: Path, args: tuple[str, ...], stdin: bytes | None, fragment: str
) -> None:
    result = vad(*args, stdin=stdin, cwd=tmp_path)
    line = one_line_error(result)
    assert fragment.lower() in line.lower()
    assert not (tmp_path / "never.h5").exists() and not (tmp_path / "motion.txt").exists()


def test_say_exports_a_session_waypoints_json_and_a_strip(tmp_path: Path) -> None:
    outputs = ["say.h5", "say.csv", "say.json", "say.png"]
    result = vad(
        "say",
        "Great weather today!",
        "--task-seed",
        "3",
        *[part for o in outputs for part in ("-o", o)],
        "--json",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr.decode()
    printed = json.loads(result.stdout)
    assert printed["text"]["source"] == "sentence-model"
    assert printed["text"]["vad"][0] > 0.3  # a pleasant sentence
    assert printed["solver"]["success"] is True and printed["solver"]["constraint_violation"] == 0.0

    session = read_session(tmp_path / "say.h5")
    assert len(session.trajectories) == 1
    traj = session.trajectories[0].trajectory
    assert traj.meta["text"] == "Great weather today!" and traj.meta["text_source"] == "sentence-model"
    assert traj.solve is not None and traj.solve.success
    np.testing.assert_allclose(traj.target.as_array(), printed["text"]["vad"])  # type: ignore[union-attr]
    # What the command printed is what the simulated human sees in the stored motion.
    np.testing.assert_allclose(VacuumBot().perceive(traj).as_array(), printed["perceived"])
    assert printed["uid"] == session.trajectories[0].uid

    with (tmp_path / "say.csv").open(newline="") as handle:
        rows = list(csv.reader(handle))
    units = ["x_px", "theta_rad", "y_px", "dx_px_s", "dtheta_rad_s", "dy_px_s", "u_x", "u_theta", "u_y"]
    assert rows[0][-10:] == ["time_s", *units]
    assert rows[0][:2] == ["trajectory", "robot"] and "model_hash" in rows[0]
    assert len(rows) == traj.steps + 2
    body = [row[-10:] for row in rows[1:]]
    assert {row[1] for row in rows[1:]} == {"vacuumbot"}
    np.testing.assert_allclose([[float(v) for v in r[1:7]] for r in body], traj.states, atol=1e-9)
    np.testing.assert_allclose([[float(v) for v in r[7:]] for r in body[:-1]], traj.controls, atol=1e-9)
    np.testing.assert_allclose([float(r[0]) for r in body], traj.times, atol=1e-9)
    assert body[-1][7:] == ["", "", ""]

    exported = json.loads((tmp_path / "say.json").read_text())
    assert exported["summary"]["uid"] == printed["uid"] == exported["trajectories"][0]["uid"]
    exported_columns = exported["trajectories"][0]["columns"]
    np.testing.assert_allclose(np.array([exported_columns[name] for name in units[:6]]).T, traj.states)

    with Image.open(tmp_path / "say.png") as strip:
        assert strip.width >= 320 and strip.height > strip.width  # a vertical strip of frames


def test_phrase_labels_from_csv_keep_the_text_and_the_backend(tmp_path: Path) -> None:
    queries = tmp_path / "queries.h5"
    write_session(small_session(3, labelled=False), queries)
    table = tmp_path / "answers.csv"
    table.write_text(
        "trajectory,valence,arousal,dominance,text\n"
        "0,0.5,-0.2,0.1,\n"
        "1,,,,I am absolutely terrified\n"
        "2,,,,joyful\n",
        encoding="utf-8",
    )
    result = vad("label", str(queries), "--from-csv", str(table), "-o", str(tmp_path / "labels.h5"))
    assert result.returncode == 0, result.stderr.decode()
    labels = read_session(tmp_path / "labels.h5").labels
    assert len(labels) == 3
    numeric, sentence, word = labels
    np.testing.assert_allclose(numeric.vad.as_array(), [0.5, -0.2, 0.1])
    assert numeric.text == "" and numeric.text_backend == ""
    assert sentence.text == "I am absolutely terrified"
    assert sentence.text_backend.startswith("sentence-model:minilm-emobank-lora:")
    assert sentence.vad.valence < 0 < sentence.vad.arousal
    assert word.text == "joyful" and word.text_backend.startswith("lexicon:warriner:")
    assert word.vad.valence > 0.5

    bad = tmp_path / "bad.csv"
    bad.write_text("trajectory,text\n0,\n", encoding="utf-8")
    line = one_line_error(vad("label", str(queries), "--from-csv", str(bad), "-o", str(tmp_path / "x.h5")))
    assert "line 2" in line
    assert not (tmp_path / "x.h5").exists()
