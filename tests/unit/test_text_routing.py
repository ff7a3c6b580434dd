"""Which back end answers a text: one word (punctuation and quotes around it ignored) goes to the
lexicon, a sentence to the sentence model."""

from __future__ import annotations

import pytest

from lexicon.text import single_word, text_to_vad


@pytest.mark.parametrize(
    "given", ["furious!", "furious.", '"Furious!"', "(furious)", "  furious?!  ", "'furious'"]
)
def test_a_word_with_punctuation_around_it_goes_to_the_lexicon(given: str) -> None:
    plain = text_to_vad("furious")
    result = text_to_vad(given)
    assert plain.source == "lexicon" and result.source == "lexicon"
    assert result.vad == plain.vad and result.backend == plain.backend
    assert result.text == " ".join(given.split())  # recorded as given


def test_an_evaluation_emotion_with_punctuation_keeps_its_fixed_target() -> None:
    assert text_to_vad("Joy!").source == "evaluation-emotion"
    assert text_to_vad("Joy!").vad == text_to_vad("joy").vad


@pytest.mark.parametrize(
    ("text", "word"),
    [
        ("furious!", "furious"),
        ("don't", "don't"),
        ("self-aware.", "self-aware"),
        ("I am furious", None),
        ("!!!", None),
        ("furious!angry", None),
        ("3", None),
    ],
)
def test_single_word(text: str, word: str | None) -> None:
    assert single_word(text) == word


def test_a_sentence_still_goes_to_the_sentence_model() -> None:
    pytest.importorskip("torch")
    from lexicon.sentence import load_sentence_model

    model = load_sentence_model()
    result = text_to_vad("I am furious!", sentence_model=lambda: model)
    assert result.source == "sentence-model"
    assert result.vad == model.predict_one("I am furious!")
    assert result.vad.valence < 0  # an angry sentence reads negative
