"""`vad label --from-csv`'s rules (vadcli.commands.label.CSV_RULES) and the hostile-input guards of the
lexicon and EmoBank readers: every refusal is one InvalidInputError naming the line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.helpers import REPOSITORY, small_session
from vadcli.commands import label, train
from vadcli.commands.label import CSV_RULES, MAX_CSV_FIELD, LabelOptions, read_label_csv, run_csv
from vadcli.errors import InvalidInputError

HEADER = "trajectory,valence,arousal,dominance\n"


def read(text: str, count: int = 3) -> list:  # type: ignore[type-arg]
    return read_label_csv(text, small_session(count, labelled=False), source_name="t.csv", labeller="x")


def refused(text: str, *fragments: str, count: int = 3) -> str:
    with pytest.raises(InvalidInputError) as caught:
        read(text, count)
    message = str(caught.value)
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_a_trajectory_named_twice_is_refused_naming_both_lines() -> None:
    session = small_session(3, labelled=False)
    uid = session.trajectories[1].uid
    refused(
        HEADER + "0,0.1,0.1,0.1\n1,0.5,0.5,0.5\n" + f"{uid},-0.5,-0.5,-0.5\n", "line 4", "first on line 3"
    )
    refused(HEADER + "0,0.1,0.1,0.1\n0,0.1,0.1,0.1\n", "line 3", "first on line 2")


def test_only_ascii_digits_are_indices() -> None:
    assert "²".isdigit()
    refused(HEADER + "²,0.1,0.1,0.1\n", "line 2", "no trajectory '²'")
    refused(HEADER + "١,0.1,0.1,0.1\n", "line 2")  # Arabic-Indic one
    refused(HEADER + "9" * 5000 + ",0.1,0.1,0.1\n", "line 2", "out of range")
    refused(HEADER + "0,١,0.1,0.1\n", "line 2", "must be numbers")
    refused(HEADER + "3,0.1,0.1,0.1\n", "line 2", "out of range", "0 to 2")


def test_fields_rows_and_columns_are_capped() -> None:
    refused(HEADER + "0,0.1,0.1,0.1,x\n", "line 2", "5 fields")
    refused(f"trajectory,text\n0,{'x' * (MAX_CSV_FIELD + 1)}\n", "line 2", "longer than 10,000")
    refused(f"trajectory,text\n0,{'x' * 140_000}\n", "line 2", "longer than 10,000")  # csv's own limit
    refused("trajectory,trajectory,text\n0,1,hi\n", "line 1", "given twice")
    refused(HEADER + "0,nan,0.1,0.1\n", "line 2", "finite")
    refused("trajectory,valence,arousal,dominance,labeller\n0,0.1,0.1,0.1,a\x1b[2Jb\n", "control characters")


def test_a_labelled_trajectory_needs_relabel() -> None:
    session = small_session(2, labelled=True)
    text = HEADER + "0,0.1,0.1,0.1\n"
    with pytest.raises(InvalidInputError, match="already labelled"):
        read_label_csv(text, session, source_name="t.csv", labeller="x")
    labels = read_label_csv(text, session, source_name="t.csv", labeller="x", relabel=True)
    assert len(labels) == 1


def test_files_that_are_not_csv_text_are_refused(tmp_path: Path) -> None:
    session = small_session(2, labelled=False)
    options = LabelOptions(labeller="x")
    with pytest.raises(InvalidInputError, match="is a directory"):
        run_csv(session, tmp_path, options)
    latin = tmp_path / "latin.csv"
    latin.write_bytes(HEADER.encode() + b"0,0.1,0.1,0.1\n\xff\n")
    with pytest.raises(InvalidInputError, match="not UTF-8"):
        run_csv(session, latin, options)
    with pytest.raises(InvalidInputError, match="no such file"):
        run_csv(session, tmp_path / "missing.csv", options)


def test_each_row_is_one_stored_label_and_train_uses_each(tmp_path: Path) -> None:
    session = small_session(5, labelled=False)
    table = tmp_path / "labels.csv"
    rows = [f"{i},0.{i},-0.{i},0.1" for i in range(5)]
    table.write_text(HEADER + "\n".join(rows) + "\n\n", encoding="utf-8")
    result = run_csv(session, table, LabelOptions(labeller="ann"))
    assert len(result.labels) == 5
    trained = train.run([result], train.TrainOptions(iterations=5))
    assert trained.model is not None and trained.model.training["labels"] == 5


def test_100000_identical_rows_are_refused_at_the_second() -> None:
    message = refused(HEADER + "0,0.1,0.1,0.1\n" * 100_000, "line 3", "first on line 2")
    assert "labelled again" in message


def test_labeller_names_must_be_text() -> None:
    with pytest.raises(InvalidInputError, match="not UTF-8"):
        LabelOptions(labeller="\udcff\udcfe")
    with pytest.raises(InvalidInputError, match="control characters"):
        label.check_labeller("a\x1b]0;x\x07", "--labeller")


def _words(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def test_the_rules_are_documented_in_the_help_and_in_docs() -> None:
    from vadcli import cli

    assert _words(CSV_RULES) in _words(cli.label.__doc__ or "")
    assert _words(CSV_RULES) in _words((REPOSITORY / "docs" / "labelling.md").read_text(encoding="utf-8"))


# ---------------------------------------------------------------------------- lexicon and EmoBank
def test_lexicon_csv_with_a_huge_field_is_one_error(tmp_path: Path) -> None:
    from lexicon.loaders import load_csv

    big = tmp_path / "big.csv"
    big.write_text("word,valence,arousal,dominance\n" + '"' + "x" * 140_000 + '",1,2,3\n', encoding="utf-8")
    with pytest.raises(InvalidInputError, match="line 2: a field is longer than 10,000"):
        load_csv(big, (0.0, 9.0))
    control = tmp_path / "control.csv"
    control.write_text("word,valence,arousal,dominance\nbad\x1b[2J,1,2,3\n", encoding="utf-8")
    with pytest.raises(InvalidInputError, match="control characters"):
        load_csv(control, (0.0, 9.0))


def test_warriner_csv_with_a_huge_field_is_one_error(tmp_path: Path) -> None:
    from lexicon.loaders import load_file

    big = tmp_path / "w.csv"
    big.write_text(
        ",Word,V.Mean.Sum,A.Mean.Sum,D.Mean.Sum\n" + '1,"' + "x" * 140_000 + '",5,5,5\n', encoding="utf-8"
    )
    with pytest.raises(InvalidInputError, match="line 2: a field is longer than 10,000"):
        load_file(big, kind="warriner")


EMOBANK_HEADER = "id,split,V,A,D,text\n"
EMOBANK_ROWS = "a,train,3,3,3,hello\nb,dev,3,3,3,hi\nc,test,3,3,3,hey\n"


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        (EMOBANK_ROWS + "d,train,nan,3,3,x\n", ":5: V, A, D must be finite"),
        (EMOBANK_ROWS + "d,train,inf,3,3,x\n", ":5: V, A, D must be finite"),
        (EMOBANK_ROWS + "d,train,3,3,3," + "x" * 140_000 + "\n", ":5: a field is longer than 10,000"),
    ],
)
def test_emobank_refuses_bad_rows(tmp_path: Path, body: str, fragment: str) -> None:
    from lexicon.sentence_train import read_emobank

    path = tmp_path / "emobank.csv"
    path.write_text(EMOBANK_HEADER + body, encoding="utf-8")
    with pytest.raises(InvalidInputError, match=re.escape(fragment)):
        read_emobank(path)


def test_emobank_refuses_non_utf8(tmp_path: Path) -> None:
    from lexicon.sentence_train import read_emobank

    path = tmp_path / "emobank.csv"
    path.write_bytes((EMOBANK_HEADER + EMOBANK_ROWS).encode() + b"d,train,3,3,3,caf\xe9\n")
    with pytest.raises(InvalidInputError, match="not UTF-8"):
        read_emobank(path)
    path.write_text(EMOBANK_HEADER + EMOBANK_ROWS, encoding="utf-8")
    assert len(read_emobank(path).ids) == 3
