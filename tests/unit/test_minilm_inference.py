"""The numpy MiniLM (lexicon/minilm.py, what `vad vad` and `vad say` run) against transformers'
BertModel (what training runs): same word pieces, same predictions to 1e-5, and neither transformers nor
torch imported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lexicon.sentence import ARTEFACT_PATH, SentenceModel, build_sentence_model, minilm_dir
from tests.helpers import REPOSITORY
from vadcli.errors import PreconditionError

EMOBANK = REPOSITORY.parent / "shared" / "data" / "emobank" / "emobank.csv"
EDGE_CASES = [
    "a",
    ".",
    "?!",
    "😀",
    "Great weather today! 🌞🌧️👍🏽",
    "Café naïve résumé, Zürich — “quoted” ‘text’…",
    "日本語のテキストです",
    "Ελληνικά και русский текст",
    "\u200bzero\u00a0width and no-break spaces",
    "tabs\tand\nnew lines",
    "happy " * 300,  # 302 word pieces: cut to 256
    "x" * 2000,  # one very long word: a single [UNK]-free run of pieces
    "I feel great. " * 80,  # 322 word pieces
]


@pytest.fixture(scope="module")
def models() -> tuple[SentenceModel, SentenceModel]:
    pytest.importorskip("transformers")
    plain = build_sentence_model(ARTEFACT_PATH)
    reference = build_sentence_model(ARTEFACT_PATH, implementation="transformers")
    return plain, reference


def _emobank_test() -> list[str]:
    if not EMOBANK.is_file():
        pytest.skip(f"EmoBank not at {EMOBANK}")
    from lexicon.sentence_train import read_emobank

    data = read_emobank(EMOBANK)
    return [data.texts[i] for i in data.indices("test")]


def test_the_edge_cases_reach_truncation(models: tuple[SentenceModel, SentenceModel]) -> None:
    plain, _ = models
    assert plain.max_tokens == 256
    truncated = plain.truncated(EDGE_CASES)
    assert truncated[EDGE_CASES.index("happy " * 300)] and truncated[-1] and not truncated[0]


@pytest.mark.parametrize("texts", ["edge", "emobank-test"])
def test_both_tokenizers_give_the_same_word_pieces(
    models: tuple[SentenceModel, SentenceModel], texts: str
) -> None:
    plain, reference = models
    given = EDGE_CASES if texts == "edge" else _emobank_test()
    for max_tokens in (None, plain.max_tokens, 8):
        ids = plain._tokenizer.token_ids(given, max_tokens)
        assert ids == reference._tokenizer.token_ids(given, max_tokens)
        assert all(row[0] == 101 and row[-1] == 102 for row in ids)  # [CLS] ... [SEP]
        if max_tokens is not None:
            assert max(len(row) for row in ids) <= max_tokens


@pytest.mark.parametrize(
    "texts", ["edge", "emobank-sample", pytest.param("emobank-test", marks=pytest.mark.slow)]
)
def test_numpy_predicts_what_transformers_predicts(
    models: tuple[SentenceModel, SentenceModel], texts: str
) -> None:
    plain, reference = models
    given = EDGE_CASES if texts == "edge" else _emobank_test()
    if texts == "emobank-sample":
        given = given[::8]  # every eighth of EmoBank test (125 texts); all 1,000 run in CI
    # padded batches (all of ``given``), and single texts (no mask; the first 100, 25 of the sample)
    singles = given[:25] if texts == "emobank-sample" else given[:100]
    for batch_size, subset in ((32, given), (1, singles)):
        ours = plain.predict_z(subset, batch_size=batch_size)
        theirs = reference.predict_z(subset, batch_size=batch_size)
        assert np.abs(ours - theirs).max() <= 1e-5
    np.testing.assert_allclose(
        plain.predict_one(given[0]).as_array(), reference.predict_one(given[0]).as_array(), atol=1e-5
    )


def test_both_merge_the_adapter_into_the_same_weights(models: tuple[SentenceModel, SentenceModel]) -> None:
    plain, reference = models
    for layer in (0, 5):
        for path in ("attention.self.query", "output.dense"):
            ours = plain._encoder.linear_weight(layer, path)
            theirs = reference._encoder.linear_weight(layer, path)
            assert ours.dtype == theirs.dtype and bool((ours == theirs).all())


def test_text_to_vad_imports_neither_transformers_nor_torch() -> None:
    code = (
        "from lexicon.text import text_to_vad; r = text_to_vad('Great weather today!'); "
        "import sys, json; "
        "print(json.dumps([r.source, 'transformers' in sys.modules, 'torch' in sys.modules]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPOSITORY, capture_output=True, text=True, check=False, timeout=120
    )
    assert done.returncode == 0, done.stderr[-500:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == ["sentence-model", False, False]


def test_the_error_function_is_accurate_in_float32() -> None:
    import math

    from lexicon.minilm import _erf, _gelu

    x = np.linspace(-7.0, 7.0, 20001, dtype=np.float32)
    exact = np.array([math.erf(v) for v in x.astype(np.float64)])
    assert np.abs(_erf(x.copy()).astype(np.float64) - exact).max() < 1e-6
    assert _erf(np.array([0.0], dtype=np.float32))[0] == 0.0
    wide = x.astype(np.float64)
    gelu_exact = 0.5 * wide * (1.0 + np.array([math.erf(v / math.sqrt(2.0)) for v in wide]))
    assert np.abs(_gelu(x).astype(np.float64) - gelu_exact).max() < 5e-6


def test_an_encoder_config_it_does_not_implement_is_refused(tmp_path: Path) -> None:
    from lexicon.minilm import BertShape

    config = json.loads((minilm_dir() / "config.json").read_text(encoding="utf-8"))
    assert BertShape.from_config(minilm_dir() / "config.json").head_size == 32
    (tmp_path / "config.json").write_text(json.dumps(config | {"hidden_act": "relu"}), encoding="utf-8")
    with pytest.raises(PreconditionError, match="gelu"):
        BertShape.from_config(tmp_path / "config.json")
    with pytest.raises(PreconditionError, match="unknown encoder implementation"):
        build_sentence_model(ARTEFACT_PATH, implementation="onnx")  # type: ignore[arg-type]
