"""The shipped sentence-to-VAD model: real MiniLM + the shipped adapter (SPEC §7)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from lexicon.sentence import ARTEFACT_PATH, SentenceModel, load_sentence_model, meta_path_for
from tests.helpers import REPOSITORY
from vadcli.errors import InvalidInputError
from vadcli.types import VAD

EMOBANK = REPOSITORY.parent / "shared" / "data" / "emobank" / "emobank.csv"


@pytest.fixture(scope="module")
def model() -> SentenceModel:
    return load_sentence_model()


def test_obvious_sentences_have_the_expected_signs(model: SentenceModel) -> None:
    furious, wonderful, calm, terrified = model.predict(
        ["I am furious", "What a wonderful, happy day", "I feel calm and relaxed", "I am terrified"]
    )
    assert furious[0] < 0 and furious[1] > 0
    assert wonderful[0] > 0.3
    assert calm[1] < furious[1]
    assert terrified[0] < 0


def test_predictions_are_deterministic_bounded_and_batch_independent(model: SentenceModel) -> None:
    texts = ["The cat sat on the mat.", "We lost everything in the fire and nobody came to help.", "Yes!"]
    first = model.predict(texts)
    second = model.predict(list(reversed(texts)))[::-1]
    assert first.shape == (3, 3)
    np.testing.assert_allclose(first, second, atol=1e-5)
    np.testing.assert_array_equal(first, model.predict(texts))
    assert np.all(np.abs(first) < 1.0)
    single = model.predict_one(texts[1])
    assert isinstance(single, VAD)
    np.testing.assert_allclose(single.as_array(), first[1], atol=1e-5)


def test_empty_list_and_bad_inputs(model: SentenceModel) -> None:
    assert model.predict([]).shape == (0, 3)
    with pytest.raises(InvalidInputError):
        model.predict(["fine", "   "])
    with pytest.raises(InvalidInputError):
        model.predict("a bare string")  # type: ignore[arg-type]


def test_long_texts_are_truncated_and_reported(model: SentenceModel) -> None:
    long_text = "happy " * (model.max_tokens + 10)
    assert model.truncated(["short text", long_text]) == [False, True]
    assert np.all(np.isfinite(model.predict([long_text])))


def test_model_identity(model: SentenceModel) -> None:
    assert model.backend_name == "minilm-emobank-lora"
    assert len(model.version) == 16
    assert load_sentence_model() is model


def test_artefact_is_small_safetensors_with_metrics() -> None:
    raw = ARTEFACT_PATH.read_bytes()
    assert len(raw) < 5_000_000
    (header_size,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + header_size])  # safetensors: a JSON header, then raw tensor bytes
    assert "head.weight" in header and header["head.weight"]["dtype"] == "F32"
    assert not raw.startswith(b"\x80")  # not a pickle stream
    meta = json.loads(meta_path_for(ARTEFACT_PATH).read_text(encoding="utf-8"))
    test = meta["metrics"]["test"]["pearson_r"]
    # the shipped artefact scores .732 / .524 / .421; these floors catch a worse artefact being shipped
    assert test["V"] >= 0.72 and test["A"] >= 0.51 and test["D"] >= 0.41
    assert meta["config"]["train_std"][0] > 0
    assert "CC BY-SA 4.0" in meta["licence"]


def test_cli_reports_a_missing_emobank(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from vadcli.cli_lm import lm_app

    result = CliRunner().invoke(lm_app, ["evaluate", "--emobank", str(tmp_path / "nope.csv")])
    assert result.exit_code == 5
    assert "EmoBank CSV not found" in result.output


def test_lexicon_baseline_reads_the_loaders_warriner_but_keeps_its_own_suffix_rules() -> None:
    from lexicon.loaders import load_warriner
    from lexicon.sentence_train import _lookup, _ratings_by_lowercase

    lexicon = load_warriner()
    table = _ratings_by_lowercase(lexicon)
    # Ten words are rated twice, differing in case; the baseline takes the later ('TV', not 'tv').
    assert len(table) == len(lexicon) - 10
    assert table["tv"] == tuple(lexicon.raw[lexicon.index("TV")].tolist()) != lexicon.lookup("tv").raw
    # Its suffix rules, not Lexicon.lookup's (which would move the published baseline).
    assert _lookup("states", table) == table["stat"] and lexicon.lookup("states").matched_word == "state"
    assert _lookup("going", table) is None and lexicon.lookup("going").matched_word == "go"
    assert _lookup("babies", table) == table["baby"] and _lookup("zzzzing", table) is None


def test_lexicon_baseline_reproduces_the_published_numbers() -> None:
    from lexicon.sentence_train import lexicon_baseline

    if not EMOBANK.is_file():
        pytest.skip(f"EmoBank not at {EMOBANK}")
    result = lexicon_baseline(EMOBANK)
    # docs/language.md: test .470 / .266 / .187, dev .400 / .177 / .116
    assert result["test"]["pearson_r"] == {"V": 0.4698, "A": 0.2664, "D": 0.1869}
    assert result["dev"]["pearson_r"] == {"V": 0.3996, "A": 0.1773, "D": 0.116}
    assert result["word_coverage"] == 0.43 and result["sentences_without_known_word"] == 383


@pytest.mark.slow
def test_training_smoke_run_writes_a_loadable_artefact(tmp_path: Path) -> None:
    from lexicon.sentence import build_sentence_model
    from lexicon.sentence_train import TrainOptions, train_sentence_model

    if not EMOBANK.is_file():
        pytest.skip(f"EmoBank not at {EMOBANK}")
    out = tmp_path / "smoke.safetensors"
    options = TrainOptions(epochs=1, lora_layers=(5,), train_limit=96, eval_limit=48, max_steps=3, seed=1)
    events: list[str] = []
    meta = train_sentence_model(EMOBANK, out, options, report=lambda e: events.append(e.stage))
    assert "epoch" in events and events[-1] == "done"
    assert set(meta["metrics"]["test"]["pearson_r"]) == {"V", "A", "D"}
    again = train_sentence_model(EMOBANK, tmp_path / "again.safetensors", options)
    assert (tmp_path / "again.safetensors").read_bytes() == out.read_bytes()
    assert again["metrics"]["test"] == meta["metrics"]["test"]
    predictions = build_sentence_model(out).predict(["I am furious"])
    assert predictions.shape == (1, 3)


@pytest.mark.slow
def test_distillation_trains_teachers_reuses_them_and_mixes_their_mean_into_the_targets(
    tmp_path: Path,
) -> None:
    from dataclasses import replace

    from lexicon.sentence import build_sentence_model, file_sha256
    from lexicon.sentence_train import (
        TrainOptions,
        _teacher_predictions,
        read_emobank,
        teacher_path,
        train_distilled,
        train_sentence_model,
    )

    if not EMOBANK.is_file():
        pytest.skip(f"EmoBank not at {EMOBANK}")
    small = TrainOptions(epochs=1, lora_layers=(5,), train_limit=64, eval_limit=32, max_steps=2, seed=3)
    student = tmp_path / "student.safetensors"
    messages: list[str] = []
    meta = train_distilled(EMOBANK, student, small, (1, 2), report=lambda e: messages.append(e.message))
    teachers = [teacher_path(student, 1), teacher_path(student, 2)]
    assert [t.name for t in teachers] == [f"student.teacher-seed{i}.safetensors" for i in (1, 2)]
    assert meta["teachers"] == [{"file": t.name, "sha256": file_sha256(t)} for t in teachers]
    assert meta["options"]["teachers"] == [t.name for t in teachers] and meta["options"]["seed"] == 3
    assert sum("training seed" in m for m in messages) == 2

    texts = list(read_emobank(EMOBANK).texts[:5])
    mean, _ = _teacher_predictions([str(t) for t in teachers], texts, 1, lambda _: None)
    expected = np.mean([build_sentence_model(t).predict_z(texts) for t in teachers], axis=0)
    np.testing.assert_allclose(mean, expected, atol=1e-6)
    assert mean.std() > 0.01  # the teachers do not predict a constant

    # A second run reuses the intact teachers and retrains the same student, byte for byte.
    before = student.read_bytes()
    stamps = [t.stat().st_mtime_ns for t in teachers]
    messages.clear()
    train_distilled(EMOBANK, student, small, (1, 2), report=lambda e: messages.append(e.message))
    assert sum("reusing" in m for m in messages) == 2 and [t.stat().st_mtime_ns for t in teachers] == stamps
    assert student.read_bytes() == before

    # Weight 0 trains exactly the teacher-free model; weight 1 a different one.
    plain = tmp_path / "plain.safetensors"
    train_sentence_model(EMOBANK, plain, small)
    for weight, same in ((0.0, True), (1.0, False)):
        out = tmp_path / f"w{weight}.safetensors"
        train_sentence_model(
            EMOBANK, out, replace(small, teachers=(str(teachers[0]),), teacher_weight=weight)
        )
        assert (out.read_bytes() == plain.read_bytes()) is same
    # Other data (one train rating changed): the teachers are retrained, not reused, and a teacher
    # made on other data is refused as a teacher here, since its z-scores mean something else.
    lines = EMOBANK.read_text(encoding="utf-8").splitlines(keepends=True)
    row = next(i for i, line in enumerate(lines) if ",train," in line)
    fields = lines[row].split(",")
    fields[2] = "1.0" if fields[2] != "1.0" else "5.0"
    other = tmp_path / "other.csv"
    other.write_text("".join([*lines[:row], ",".join(fields), *lines[row + 1 :]]), encoding="utf-8")
    messages.clear()
    train_distilled(other, student, small, (1, 2), report=lambda e: messages.append(e.message))
    assert sum("training seed" in m for m in messages) == 2 and not any("reusing" in m for m in messages)
    with pytest.raises(Exception, match="trained on other data"):
        train_sentence_model(
            EMOBANK, tmp_path / "mixed.safetensors", replace(small, teachers=(str(teachers[0]),))
        )
    with pytest.raises(Exception, match="teacher artefact not found"):
        TrainOptions(teachers=(str(tmp_path / "missing.safetensors"),)).validate()
    with pytest.raises(Exception, match="teacher weight"):
        TrainOptions(teacher_weight=1.5).validate()


@pytest.mark.slow
def test_evaluate_command_on_emobank_test() -> None:
    from typer.testing import CliRunner

    from vadcli.cli_lm import lm_app

    if not EMOBANK.is_file():
        pytest.skip(f"EmoBank not at {EMOBANK}")
    result = CliRunner().invoke(lm_app, ["evaluate", "--emobank", str(EMOBANK), "--json"])
    assert result.exit_code == 0, result.output
    metrics = json.loads(result.output)
    r = metrics["pearson_r"]
    assert metrics["n"] == 1000
    assert (
        (r["V"], r["A"], r["D"]) >= (0.72, 0.0, 0.0) and r["A"] >= 0.53 and r["D"] >= 0.41
    )  # the targets


def test_correlation_loss_is_one_minus_the_batch_pearson_r() -> None:
    import torch

    from lexicon.sentence_train import TrainOptions, _correlation_loss

    rng = np.random.default_rng(3)
    target = torch.tensor(rng.normal(size=(32, 3)))
    assert float(_correlation_loss(2.0 * target + 1.0, target)) == pytest.approx(0.0, abs=1e-9)
    assert float(_correlation_loss(-target, target)) == pytest.approx(2.0, abs=1e-9)
    noisy = target + torch.tensor(rng.normal(size=(32, 3)))
    expected = np.mean([1.0 - np.corrcoef(noisy[:, d], target[:, d])[0, 1] for d in range(3)])
    assert float(_correlation_loss(noisy, target)) == pytest.approx(expected, rel=1e-6)
    with pytest.raises(Exception, match="correlation weight"):
        TrainOptions(correlation_weight=-1.0).validate()


def _training_events() -> list:
    from lexicon.sentence_train import TrainProgress

    metrics = {"pearson_r": {"V": 0.7, "A": 0.5, "D": 0.4}}
    events = [TrainProgress("teach", message="teacher 1/2: training seed 0 into /tmp/[bold]t0.safetensors")]
    for teacher in range(2):
        if teacher:
            events.append(TrainProgress("teach", message="teacher 2/2: training seed 1 into t1.safetensors"))
        caching = "caching frozen layers"
        events += [TrainProgress("cache", step=s, total_steps=40, message=caching) for s in (20, 40)]
        for epoch in (1, 2):
            events += [
                TrainProgress("train", step=s, total_steps=50, epoch=epoch, loss=1.0 / s)
                for s in range(25 * epoch - 24, 25 * epoch + 1)
            ]
            events.append(TrainProgress("epoch", epoch=epoch, metrics=metrics))
    return [*events, TrainProgress("done", message="wrote s.safetensors")]


@pytest.mark.parametrize("terminal", [False, True])
def test_training_display_prints_lines_in_a_log_and_bars_on_a_terminal(terminal: bool) -> None:
    import io

    from vadcli.cli_lm import _TrainDisplay

    buffer = io.StringIO()
    display = _TrainDisplay(file=buffer, force_terminal=terminal, width=40)
    bars = 0
    for event in _training_events():
        before = display._progress
        display(event)
        bars += display._progress is not None and display._progress is not before
    display.close()
    text = buffer.getvalue()
    assert text.count("epoch 1: dev r V 0.700 A 0.500 D 0.400") == 2
    assert "teacher 2/2: training seed 1" in text and "wrote s.safetensors" in text
    # Printed as they are: no rich markup, no wrapping at the console's width (40 here).
    assert "teacher 1/2: training seed 0 into /tmp/[bold]t0.safetensors" in text
    if terminal:
        # One bar per caching pass and per training pass (epochs print above it), none left open.
        assert bars == 2 * (1 + 1) and display._progress is None
        assert "step 25/50" not in text
    else:
        assert bars == 0
        steps = [line.strip() for line in text.splitlines() if line.strip().startswith("step ")]
        # A log gets every 25th step and the last, not every step.
        assert steps == [f"step {s}/50  epoch {1 + (s > 25)}  loss {1 / s:.4f}" for s in (25, 50)] * 2
        assert text.count("caching") == text.count("caching frozen layers") == 2  # once a pass
