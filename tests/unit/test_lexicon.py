"""The word-lexicon layer: the bundled Warriner norms, NRC v1/v2.1 and csv loaders, lookup, registry, CLI.

NRC files here are tiny synthetic stand-ins with invented rows: the real NRC VAD Lexicon is never
committed or shipped.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import lexicon
from lexicon import (
    EVALUATION_EMOTIONS,
    EVALUATION_PAIRS,
    NRC_ATTRIBUTION,
    NRC_V1_ANCHOR_MEAN,
    NRC_V1_ANCHOR_STD,
    Lexicon,
    detect_kind,
    emotion_vad,
    emotive_points,
    emotive_words,
    evaluation_emotions,
    load_csv,
    load_file,
    load_lexicon,
    load_nrc,
    load_warriner,
    register_lexicon,
    registered_lexicons,
    unregister_lexicon,
)
from lexicon.registry import data_dir, index_path
from tests.helpers import REPOSITORY
from vadcli.cli_lexicon import lexicon_app, parse_scale
from vadcli.errors import InvalidInputError, InvalidOptionError, UnknownWordError
from vadcli.types import VAD

pytestmark = pytest.mark.filterwarnings("error")

ROOT = REPOSITORY

NRC_V1_ROWS = [  # invented words; the 'joy'-like row uses the anchor example of the brief
    ("glimmerjoy", 0.980, 0.824, 0.794),
    ("dullmoor", 0.120, 0.210, 0.180),
    ("quietude", 0.650, 0.100, 0.420),
    ("rageful", 0.080, 0.950, 0.700),
    ("cat", 0.600, 0.400, 0.350),
]
NRC_V21_ROWS = [
    ("glimmerjoy", 0.960, 0.648, 0.588),
    ("dullmoor", -0.760, -0.580, -0.640),
    ("quietude", 0.300, -0.800, -0.160),
    ("slow walk", 0.100, -0.500, 0.020),
]


def _write_nrc(path: Path, rows: list[tuple[str, float, float, float]], header: str | None) -> Path:
    lines = [header] if header is not None else []
    lines += [f"{w}\t{v:.3f}\t{a:.3f}\t{d:.3f}" for w, v, a, d in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def nrc_v1(tmp_path: Path) -> Path:
    return _write_nrc(tmp_path / "NRC-VAD-Lexicon.txt", NRC_V1_ROWS, "Word\tValence\tArousal\tDominance")


@pytest.fixture
def nrc_v21(tmp_path: Path) -> Path:
    return _write_nrc(
        tmp_path / "NRC-VAD-Lexicon-v2.1.txt", NRC_V21_ROWS, "term\tvalence\tarousal\tdominance"
    )


@pytest.fixture
def user_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    directory = tmp_path / "vad-data"
    monkeypatch.setenv("VAD_DATA_DIR", str(directory))
    return directory


def _expected_map(rows: list[tuple[str, float, float, float]]) -> np.ndarray:
    raw = np.array([r[1:] for r in rows])
    return np.tanh((raw - raw.mean(axis=0)) / raw.std(axis=0))


# --- the bundled Warriner norms -------------------------------------------------------------------------


def test_warriner_loads_every_lemma() -> None:
    warriner = load_warriner()
    assert len(warriner) == 13915
    assert warriner.kind == "warriner" and warriner.name == "warriner" and warriner.scale == (1.0, 9.0)
    assert warriner.raw.shape == warriner.vad.shape == (13915, 3)
    assert warriner.words[0] == "aardvark" and warriner.words[-1] == "zucchini"
    assert tuple(warriner.raw[0]) == (6.26, 2.41, 4.27)
    assert warriner.attribution is not None and "Warriner" in warriner.attribution
    assert len(warriner.sha256) == 64
    assert load_warriner() is warriner  # cached per process


def test_warriner_mapping_is_tanh_of_population_zscores() -> None:
    warriner = load_warriner()
    np.testing.assert_allclose(warriner.mean, [5.0638, 4.2106, 5.1848], atol=1e-4)
    np.testing.assert_allclose(warriner.std, warriner.raw.std(axis=0, ddof=0))
    z = warriner.zscores
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(warriner.vad, np.tanh(z))
    assert not warriner.vad.flags.writeable


def test_emotional_words_land_where_expected() -> None:
    warriner = load_warriner()
    assert warriner.lookup("happy").vad.valence > 0.5
    for word in ("furious", "angry"):
        vad = warriner.lookup(word).vad
        assert vad.valence < 0 and vad.arousal > 0, word


@pytest.mark.parametrize(
    ("query", "matched", "rule"),
    [
        ("happy", "happy", "exact"),
        ("  happy\t", "happy", "exact"),
        ("HAPPY", "happy", "lowercase"),
        ("dogs", "dog", "plural"),
        ("babies", "baby", "plural"),
        ("boxes", "box", "plural"),
        ("wolves", "wolf", "plural"),
        ("alarm  clocks", "alarm clock", "plural"),
        ("walked", "walk", "-ed"),
        ("stopped", "stop", "-ed"),
        ("hoped", "hope", "-ed"),
        ("cried", "cry", "-ed"),
        ("hoping", "hope", "-ing"),
        ("dying", "die", "-ing"),
        ("happily", "happy", "-ly"),
        ("sadly", "sad", "-ly"),
        ("terribly", "terrible", "-ly"),
        ("happier", "happy", "-er"),
        ("biggest", "big", "-est"),
        ("haikus", "haiku", "plural"),
    ],
)
def test_lookup_rules(query: str, matched: str, rule: str) -> None:
    warriner = load_warriner()
    found = warriner.lookup(query)
    assert (found.matched_word, found.rule, found.lexicon) == (matched, rule, "warriner")
    row = warriner.index(matched)
    assert found.raw == tuple(warriner.raw[row])
    assert found.vad == VAD.from_array(warriner.vad[row])


def test_case_collisions_prefer_exact_then_lowercase_entry() -> None:
    warriner = load_warriner()
    assert (warriner.lookup("AIDS").matched_word, warriner.lookup("AIDS").rule) == ("AIDS", "exact")
    assert warriner.lookup("Aids").matched_word == "aids"
    assert warriner.lookup("AIDS").vad != warriner.lookup("aids").vad


def test_unknown_word_is_one_line_with_suggestions() -> None:
    warriner = load_warriner()
    with pytest.raises(UnknownWordError) as caught:
        warriner.lookup("happpy")
    message = str(caught.value)
    assert "\n" not in message and "'happpy'" in message and "'happy'" in message
    with pytest.raises(UnknownWordError):
        warriner.lookup("qzxqzxqzx")
    with pytest.raises(UnknownWordError):
        warriner.lookup("only")  # not an adverb of 'one'
    assert warriner.get("qzxqzxqzx") is None
    assert "qzxqzxqzx" not in warriner and "Happy" in warriner
    with pytest.raises(InvalidInputError, match="non-empty"):
        warriner.lookup("   ")


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=16))
def test_lookup_of_any_text_answers_or_raises_invalid_input(text: str) -> None:
    warriner = load_warriner()
    try:
        found = warriner.lookup(text)
    except InvalidInputError as error:
        assert "\n" not in str(error)
    else:
        assert found.matched_word in warriner.words


def test_emotive_points_of_warriner() -> None:
    warriner = load_warriner()
    points = emotive_points(warriner, 0.7)
    assert 0 < points.shape[0] < 13915 and points.shape[1] == 3
    assert points.shape[0] == 11879  # a regression pin: the mapping of SPEC §7 at threshold 0.7
    assert np.all(np.linalg.norm(points, axis=1) > 0.7)
    words = emotive_words(warriner, 0.7)
    assert len(words) == points.shape[0]
    np.testing.assert_array_equal(warriner.lookup(words[0]).vad.as_array(), points[0])
    assert emotive_points(warriner, 1.5).shape[0] < points.shape[0]
    for bad in (-0.1, 2.0, float("nan")):
        with pytest.raises(InvalidOptionError):
            emotive_points(warriner, bad)


# --- evaluation emotions ---------------------------------------------------------------------------------


def test_evaluation_emotions_are_the_fixed_paper_targets() -> None:
    assert list(EVALUATION_EMOTIONS) == ["sadness", "joy", "fear", "confidence", "anger", "patience"]
    assert EVALUATION_EMOTIONS["anger"] == VAD(-0.918, 0.974, 0.727)
    assert EVALUATION_PAIRS == [("sadness", "joy"), ("fear", "confidence"), ("anger", "patience")]
    for first, second in EVALUATION_PAIRS:  # diametric opposites: every axis changes sign
        assert np.all(EVALUATION_EMOTIONS[first].as_array() * EVALUATION_EMOTIONS[second].as_array() < 0)
    assert list(evaluation_emotions(4)) == ["sadness", "joy", "fear", "confidence"]
    with pytest.raises(InvalidOptionError):
        evaluation_emotions(3)


def test_emotion_vad_uses_fixed_targets_then_the_lexicon(nrc_v1: Path) -> None:
    assert emotion_vad(" Patience ") == VAD(0.858, -0.975, -0.588)  # Warriner would give D > 0
    assert load_warriner().lookup("patience").vad.dominance > 0
    assert emotion_vad("happily") == load_warriner().lookup("happy").vad
    assert emotion_vad("glimmerjoy", nrc_v1) == load_nrc(nrc_v1).lookup("glimmerjoy").vad
    with pytest.raises(UnknownWordError):
        emotion_vad("qzxqzxqzx")


# --- NRC files (synthetic) -------------------------------------------------------------------------------


def test_nrc_v1_with_header(nrc_v1: Path) -> None:
    told: list[str] = []
    nrc = load_nrc(nrc_v1, report=told.append)
    assert detect_kind(nrc_v1) == "nrc-v1"
    assert (nrc.kind, nrc.version, nrc.scale, nrc.name) == ("nrc-v1", "v1", (0.0, 1.0), "NRC-VAD-Lexicon")
    assert nrc.words == tuple(r[0] for r in NRC_V1_ROWS)
    np.testing.assert_allclose(nrc.vad, _expected_map(NRC_V1_ROWS), atol=1e-12)
    assert nrc.attribution == NRC_ATTRIBUTION
    assert told == [NRC_ATTRIBUTION]
    assert "Saif M. Mohammad" in NRC_ATTRIBUTION and "National Research Council Canada" in NRC_ATTRIBUTION
    assert nrc.lookup("cats").matched_word == "cat"


def test_nrc_v1_without_header(tmp_path: Path, nrc_v1: Path) -> None:
    bare = _write_nrc(tmp_path / "NRC-VAD-Lexicon-2018.txt", NRC_V1_ROWS, None)
    assert detect_kind(bare) == "nrc-v1"
    nrc = load_file(bare)
    assert nrc.kind == "nrc-v1" and len(nrc) == len(NRC_V1_ROWS)  # the first row is data, not a header
    np.testing.assert_allclose(nrc.vad, load_nrc(nrc_v1).vad)


def test_nrc_v21(nrc_v21: Path) -> None:
    nrc = load_file(nrc_v21)
    assert (nrc.kind, nrc.version, nrc.scale) == ("nrc-v2.1", "v2.1", (-1.0, 1.0))
    assert nrc.attribution == NRC_ATTRIBUTION
    np.testing.assert_allclose(nrc.vad, _expected_map(NRC_V21_ROWS), atol=1e-12)
    assert nrc.lookup("Slow Walk").matched_word == "slow walk"
    with pytest.raises(InvalidOptionError, match="only for NRC v1"):
        load_nrc(nrc_v21, anchor_compatible=True)


def test_nrc_v1_anchor_compatible_constants(nrc_v1: Path) -> None:
    nrc = load_nrc(nrc_v1, anchor_compatible=True)
    assert nrc.anchor_compatible
    np.testing.assert_array_equal(nrc.mean, NRC_V1_ANCHOR_MEAN)
    np.testing.assert_array_equal(nrc.std, NRC_V1_ANCHOR_STD)
    joy = nrc.lookup("glimmerjoy")
    assert joy.raw == (0.980, 0.824, 0.794)
    np.testing.assert_allclose(joy.vad.as_array(), [0.979, 0.958, 0.939], atol=1e-3)
    assert not np.allclose(load_nrc(nrc_v1).vad, nrc.vad)  # the file's own statistics differ


def test_nrc_v1_value_outside_scale_names_line(tmp_path: Path) -> None:
    path = _write_nrc(
        tmp_path / "nrc.txt",
        [("calm", 0.5, 0.2, 0.4), ("odd", -0.3, 0.5, 0.5)],
        "Word\tValence\tArousal\tDominance",
    )
    with pytest.raises(InvalidInputError, match=r"line 3: valence -0\.3 is outside the NRC v1 scale 0\.\.1"):
        load_nrc(path)


def test_nrc_kind_refuses_other_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="not an NRC VAD Lexicon"):
        load_nrc(lexicon.WARRINER_PATH)


# --- plain tables with a declared scale -------------------------------------------------------------------

CSV_ROWS = [
    ("sunny", 4.5, 3.0, 3.5),
    ("gloomy", 1.5, 2.0, 2.0),
    ("tense", 2.0, 4.8, 2.5),
    ("ok", 3.0, 2.5, 3.0),
]


def _write_csv(path: Path, rows: list[tuple[str, float, float, float]], delimiter: str = ",") -> Path:
    lines = [delimiter.join(("word", "valence", "arousal", "dominance"))]
    lines += [delimiter.join((w, str(v), str(a), str(d))) for w, v, a, d in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_csv_with_scale_one_to_five(tmp_path: Path) -> None:
    table = load_csv(_write_csv(tmp_path / "mine.csv", CSV_ROWS), (1, 5))
    assert (table.kind, table.scale, table.name, table.attribution) == ("csv", (1.0, 5.0), "mine", None)
    np.testing.assert_allclose(table.vad, _expected_map(CSV_ROWS), atol=1e-12)
    assert table.lookup("Sunny").raw == (4.5, 3.0, 3.5)
    tabbed = load_csv(_write_csv(tmp_path / "mine.tsv", CSV_ROWS, "\t"), (1, 5))
    np.testing.assert_allclose(tabbed.vad, table.vad)
    assert detect_kind(tmp_path / "mine.csv") == "csv"


def test_csv_scale_is_required_and_enforced(tmp_path: Path) -> None:
    path = _write_csv(tmp_path / "mine.csv", [*CSV_ROWS, ("wild", 6.0, 3.0, 3.0)])
    with pytest.raises(InvalidOptionError, match="scale"):
        load_file(path)
    with pytest.raises(InvalidInputError, match=r"line 6: valence 6 is outside the declared scale 1\.\.5"):
        load_csv(path, (1, 5))
    with pytest.raises(InvalidOptionError):
        load_csv(path, (5, 1))


# --- malformed files -------------------------------------------------------------------------------------


def _error_for(path: Path, **options: object) -> str:
    with pytest.raises(InvalidInputError) as caught:
        load_file(path, **options)  # type: ignore[arg-type]
    message = str(caught.value)
    assert "\n" not in message and str(path) in message
    return message


def test_non_utf8_file_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.txt"
    path.write_bytes(b"Word\tValence\tArousal\tDominance\ncaf\xe9\t0.5\t0.5\t0.5\n")
    message = _error_for(path)
    assert "line 2" in message and "UTF-8" in message and "0xe9" in message


def test_wrong_header_names_line_one(tmp_path: Path) -> None:
    path = tmp_path / "wrong.txt"
    path.write_text("lemma;pleasure;excitement;control\nsun;1;2;3\n", encoding="utf-8")
    message = _error_for(path)
    assert "line 1" in message and "header" in message
    csv_path = tmp_path / "wrong.csv"
    csv_path.write_text("word,pleasure,arousal,dominance\nsun,1,2,3\n", encoding="utf-8")
    assert "line 1" in _error_for(csv_path, kind="csv", scale=(1, 9))


def test_non_number_names_line_three(tmp_path: Path) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(
        "Word\tValence\tArousal\tDominance\nsun\t0.9\t0.5\t0.6\nrain\t0.2\thigh\t0.4\n", encoding="utf-8"
    )
    message = _error_for(path)
    assert "line 3" in message and "arousal 'high' is not a number" in message
    csv_path = _write_csv(tmp_path / "bad.csv", CSV_ROWS)
    csv_path.write_text(csv_path.read_text().replace("1.5", "nan"), encoding="utf-8")
    assert "line 3: valence 'nan' is not a finite number" in _error_for(csv_path, kind="csv", scale=(1, 5))


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("", "empty"),
        ("\n\n", "empty"),
        ("Word\tValence\tArousal\tDominance\n", "no entries"),
        ("Word\tValence\tArousal\tDominance\nsun\t0.9\t0.5\n", "line 2: expected 4 tab-separated fields"),
        ("Word\tValence\tArousal\tDominance\nsun\t0.9\t0.5\t0.5\nsun\t0.1\t0.5\t0.5\n", "first on line 2"),
        ("Word\tValence\tArousal\tDominance\nsun\t0.9\t0.5\t0.5\nrain\t0.9\t0.5\t0.5\n", "no spread"),
    ],
)
def test_other_malformed_files(tmp_path: Path, content: str, expected: str) -> None:
    path = tmp_path / "lexicon.txt"
    path.write_text(content, encoding="utf-8")
    assert expected in _error_for(path)


def test_missing_file_and_identical_duplicates(tmp_path: Path) -> None:
    assert "not found" in _error_for(tmp_path / "absent.txt")
    assert "not a file" in _error_for(tmp_path)
    path = tmp_path / "dup.txt"
    path.write_text(
        "Word\tValence\tArousal\tDominance\nsun\t0.9\t0.5\t0.5\nsun\t0.9\t0.5\t0.5\nrain\t0.1\t0.3\t0.2\n",
        encoding="utf-8",
    )
    assert load_file(path).words == ("sun", "rain")


# --- mapping property ------------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(*(st.floats(min_value=1.0, max_value=9.0, allow_nan=False) for _ in range(3))),
        min_size=2,
        max_size=60,
    )
)
def test_mapped_values_lie_strictly_inside_the_cube(rows: list[tuple[float, float, float]]) -> None:
    raw = np.array(rows)
    assume(np.all(raw.std(axis=0) > 1e-6))
    table = Lexicon.from_raw("prop", [f"w{i}" for i in range(len(rows))], raw, scale=(1, 9))
    # |z| <= sqrt(M - 1) < 8 for M <= 60, so tanh stays strictly inside (-1, 1).
    assert np.all(np.abs(table.vad) < 1.0)
    np.testing.assert_allclose(table.zscores.mean(axis=0), 0.0, atol=1e-6)
    assert np.array_equal(np.sign(table.vad), np.sign(table.zscores))


# --- the registry ----------------------------------------------------------------------------------------


def test_data_dir_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VAD_DATA_DIR", raising=False)
    monkeypatch.delenv("XDG_DATA_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert data_dir() == tmp_path / "home" / ".local" / "share" / "vad"
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert data_dir() == tmp_path / "xdg" / "vad"
    monkeypatch.setenv("VAD_DATA_DIR", str(tmp_path / "mine"))
    assert data_dir() == tmp_path / "mine"


def test_registry_round_trip(user_dir: Path, nrc_v1: Path, tmp_path: Path) -> None:
    assert registered_lexicons() == {}
    told: list[str] = []
    name = register_lexicon(nrc_v1, report=told.append)
    assert name == "nrc-vad-lexicon" and told == [NRC_ATTRIBUTION]
    entry = registered_lexicons()[name]
    assert (entry.path, entry.detected, entry.words, entry.scale) == (nrc_v1.resolve(), "nrc-v1", 5, None)
    on_disk = json.loads(index_path().read_text(encoding="utf-8"))
    assert index_path().parent == user_dir and on_disk["format"] == 1
    assert on_disk["lexicons"][name]["path"] == str(nrc_v1.resolve())
    assert not any(user_dir.glob("*.txt"))  # the index holds a path, never a copy of the data

    loaded = load_lexicon(name)
    assert loaded.name == name and loaded.kind == "nrc-v1" and loaded.attribution == NRC_ATTRIBUTION
    assert load_lexicon(name.upper()).name == name

    csv_name = register_lexicon(_write_csv(tmp_path / "Mine Words.csv", CSV_ROWS), "Mine", "csv", (1, 5))
    assert csv_name == "mine" and registered_lexicons()[csv_name].scale == (1.0, 5.0)
    assert load_lexicon("mine").lookup("gloomy").raw == (1.5, 2.0, 2.0)
    register_lexicon(nrc_v1, "mine", anchor_compatible=True)  # same name again: replaced
    assert load_lexicon("mine").anchor_compatible and sorted(registered_lexicons()) == ["mine", name]

    unregister_lexicon("mine")
    assert list(registered_lexicons()) == [name]
    with pytest.raises(InvalidInputError, match="no registered lexicon"):
        unregister_lexicon("mine")


def test_registry_rejects_bad_names_and_files(user_dir: Path, nrc_v1: Path, tmp_path: Path) -> None:
    for bad in ("warriner", "has space", "", "-dash"):
        with pytest.raises(InvalidOptionError):
            register_lexicon(nrc_v1, bad)
    with pytest.raises(InvalidInputError, match="not found"):
        register_lexicon(tmp_path / "absent.txt")
    with pytest.raises(InvalidOptionError):
        register_lexicon(nrc_v1, kind="xml")
    assert not index_path().exists()


def test_corrupt_index_is_reported(user_dir: Path) -> None:
    user_dir.mkdir(parents=True)
    index_path().write_text('{"format": 1,\n "lexicons": {\n', encoding="utf-8")
    with pytest.raises(InvalidInputError, match=r"lexicons\.json, line 3: the lexicon index is not JSON"):
        registered_lexicons()


def test_load_lexicon_dispatch(user_dir: Path, nrc_v21: Path) -> None:
    assert load_lexicon() is load_warriner() and load_lexicon("Warriner") is load_warriner()
    assert load_lexicon(nrc_v21).kind == "nrc-v2.1"
    assert load_lexicon(str(nrc_v21)).kind == "nrc-v2.1"
    table = load_warriner()
    assert load_lexicon(table) is table
    with pytest.raises(InvalidInputError, match=r"unknown lexicon 'nrc'.*known: warriner"):
        load_lexicon("nrc")


# --- import hygiene and the command line -----------------------------------------------------------------


def test_imports_stay_light() -> None:
    code = (
        "import sys, lexicon, vadcli.cli_lexicon\n"
        "heavy = [m for m in ('torch', 'transformers', 'casadi', 'h5py') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
    cli_only = "import sys, vadcli.cli_lexicon; assert 'numpy' not in sys.modules; print('ok')"
    done = subprocess.run(
        [sys.executable, "-c", cli_only], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_cli_lookup_human_and_json(user_dir: Path) -> None:
    runner = CliRunner()
    human = runner.invoke(lexicon_app, ["lookup", "Happily"])
    assert human.exit_code == 0, human.output
    assert human.stdout == "" and "happy" in human.stderr and "-ly" in human.stderr and "1..9" in human.stderr
    as_json = runner.invoke(lexicon_app, ["lookup", "anger", "--json"])
    assert as_json.exit_code == 0
    payload = json.loads(as_json.stdout)
    assert payload["matched_word"] == "anger" and payload["rule"] == "exact"
    assert payload["evaluation_target"] == [-0.918, 0.974, 0.727]
    assert math.isclose(payload["vad"]["valence"], load_warriner().lookup("anger").vad.valence)


def test_cli_unknown_word_is_one_line_error() -> None:
    result = CliRunner().invoke(lexicon_app, ["lookup", "qzxqzxqzx"])
    assert result.exit_code == UnknownWordError.exit_code != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "qzxqzxqzx" in lines[0]
    assert result.stdout == ""


def test_cli_add_list_lookup_remove(user_dir: Path, nrc_v1: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    added = runner.invoke(lexicon_app, ["add", str(nrc_v1), "--name", "nrc", "--anchor-compatible"])
    assert added.exit_code == 0, added.output
    assert "Saif M. Mohammad" in " ".join(added.stderr.split())
    listed = json.loads(runner.invoke(lexicon_app, ["list", "--json"]).stdout)
    assert [row["name"] for row in listed] == ["warriner", "nrc"] and listed[1]["anchor_compatible"]
    found = json.loads(runner.invoke(lexicon_app, ["lookup", "glimmerjoy", "-l", "nrc", "--json"]).stdout)
    assert found["attribution"] == NRC_ATTRIBUTION
    assert "Saif M. Mohammad" in runner.invoke(lexicon_app, ["lookup", "cat", "-l", "nrc", "--json"]).stderr
    np.testing.assert_allclose(list(found["vad"].values()), [0.979, 0.958, 0.939], atol=1e-3)
    assert "nrc" in runner.invoke(lexicon_app, ["list"]).stderr

    table = _write_csv(tmp_path / "five.csv", CSV_ROWS)
    no_scale = runner.invoke(lexicon_app, ["add", str(table)])
    assert no_scale.exit_code == InvalidOptionError.exit_code and "--scale" in no_scale.stderr
    bad_scale = runner.invoke(lexicon_app, ["add", str(table), "--scale", "5,1"])
    assert bad_scale.exit_code != 0 and bad_scale.stderr.startswith("error: ")
    assert runner.invoke(lexicon_app, ["add", str(table), "--scale", "1,5"]).exit_code == 0
    assert runner.invoke(lexicon_app, ["remove", "nrc"]).exit_code == 0
    assert sorted(registered_lexicons()) == ["five"]


def test_parse_scale() -> None:
    assert parse_scale("1,5") == parse_scale("1..5") == parse_scale(" 1 5 ") == (1.0, 5.0)
    for bad in ("1", "a,b", "5,1", "1,2,3"):
        with pytest.raises(InvalidOptionError):
            parse_scale(bad)


def test_public_api_is_exported() -> None:
    for name in lexicon.__all__:
        assert hasattr(lexicon, name), name
