"""The six evaluation emotions (SPEC §6) with the paper's fixed target VADs, and emotion-by-name lookup.

The targets are fixed facts from the paper, not lexicon entries: Warriner's dominance disagrees with
NRC's (anger and patience change sign), so evaluation never looks them up.
"""

from __future__ import annotations

from pathlib import Path

from lexicon.words import Lexicon, fold_word
from vadcli.errors import InvalidOptionError
from vadcli.types import VAD

EVALUATION_EMOTIONS: dict[str, VAD] = {
    "sadness": VAD(-0.972, -0.841, -0.964),
    "joy": VAD(0.979, 0.958, 0.939),
    "fear": VAD(-0.966, 0.965, -0.843),
    "confidence": VAD(0.975, -0.860, 0.989),
    "anger": VAD(-0.918, 0.974, 0.727),
    "patience": VAD(0.858, -0.975, -0.588),
}
"""In the paper's order; consecutive pairs are diametric opposites. Treat as read-only."""

EVALUATION_PAIRS: list[tuple[str, str]] = [("sadness", "joy"), ("fear", "confidence"), ("anger", "patience")]


def evaluation_emotions(count: int = 6) -> dict[str, VAD]:
    """The first ``count`` evaluation emotions (N ∈ {2, 4, 6}: whole opposite pairs)."""
    if count not in (2, 4, 6):
        raise InvalidOptionError(f"the number of evaluation emotions must be 2, 4 or 6, got {count!r}")
    return dict(list(EVALUATION_EMOTIONS.items())[:count])


def emotion_vad(name_or_word: str, lexicon: str | Path | Lexicon | None = None) -> VAD:
    """The fixed target of an evaluation emotion, else the word's VAD in ``lexicon`` (default Warriner)."""
    key = fold_word(name_or_word)
    if key in EVALUATION_EMOTIONS:
        return EVALUATION_EMOTIONS[key]
    from lexicon.registry import load_lexicon

    return load_lexicon(lexicon).lookup(name_or_word).vad
