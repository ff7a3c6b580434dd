"""Words and sentences to VAD for labellers, through one injectable function ``text -> (VAD, backend)``.

``default_text_to_vad`` uses ``lexicon.text`` (words and sentences, with the sentence model) when that
module exists, else the word lexicon for single words: a sentence then gets a clear error asking for
one word or numbers.
"""

from __future__ import annotations

import string
import threading
from collections.abc import Callable
from pathlib import Path

from vadcli.errors import InvalidInputError, UnknownWordError
from vadcli.types import VAD

TextToVad = Callable[[str], tuple[VAD, str]]
"""text -> (VAD, description of what mapped it, e.g. 'lexicon:warriner (happy, exact)')."""

_EDGE_PUNCTUATION = string.punctuation + "“”‘’«»…"


class WordLexiconTextToVad:
    """Single words through a word lexicon (loaded on first use, thread-safe)."""

    def __init__(self, lexicon: str | Path | None = None) -> None:
        self._spec = lexicon
        self._lexicon: object | None = None
        self._lock = threading.Lock()

    def _load(self) -> object:
        with self._lock:
            if self._lexicon is None:
                from lexicon import load_lexicon

                self._lexicon = load_lexicon(self._spec)
            return self._lexicon

    def __call__(self, text: str) -> tuple[VAD, str]:
        word = text.strip().strip(_EDGE_PUNCTUATION).strip()
        if not word:
            raise InvalidInputError("type a word or a sentence (or give V, A, D numbers)")
        if len(word.split()) > 1:
            raise UnknownWordError(
                f"{text.strip()!r} is a phrase, and no sentence model is installed here; "
                "type one word, or give V, A, D numbers"
            )
        from lexicon.words import Lexicon

        lexicon = self._load()
        assert isinstance(lexicon, Lexicon)
        found = lexicon.lookup(word)
        return found.vad, f"lexicon:{found.lexicon} ({found.matched_word}, {found.rule})"


def default_text_to_vad(lexicon: str | Path | None = None) -> TextToVad:
    """The best mapping available: ``lexicon.text`` (words, then the sentence model) if it exists,
    else single words via the word lexicon. ``lexicon`` picks the word lexicon (default Warriner)."""
    try:
        from lexicon import text as text_module
    except ImportError:
        return WordLexiconTextToVad(lexicon)
    full = getattr(text_module, "text_to_vad", None)
    if callable(full) and lexicon is not None:

        def with_lexicon(text: str) -> tuple[VAD, str]:
            result = full(text, lexicon=lexicon)
            return result.vad, f"{result.source}:{result.backend}"

        return with_lexicon
    for name in ("text_to_vad_for_labels", "text_to_vad"):
        function = getattr(text_module, name, None)
        if callable(function):
            return _adapt(function)
    return WordLexiconTextToVad(lexicon)


def _adapt(function: Callable[..., object]) -> TextToVad:
    """Accept a function returning ``(VAD, backend)`` or a result object with ``.vad`` and a backend."""

    def mapped(text: str) -> tuple[VAD, str]:
        result = function(text)
        if isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], VAD):
            return result[0], str(result[1])
        if isinstance(result, VAD):
            return result, "lexicon.text"
        vad = getattr(result, "vad", None)
        if isinstance(vad, VAD):
            backend = getattr(result, "backend", None) or getattr(result, "source", None) or "lexicon.text"
            return vad, str(backend)
        raise InvalidInputError(f"the text model returned {type(result).__name__}, not a VAD")

    return mapped
