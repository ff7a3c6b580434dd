"""A word lexicon in emotion space, and word lookup with simple lemma fallbacks.

The mapping of SPEC §7: z-score each dimension over the lexicon's own entries (population std,
ddof = 0), then ``tanh``, so every mapped value lies in [-1, 1]. Imports only numpy and vadcli's
small shared modules.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from vadcli.errors import InvalidInputError, InvalidOptionError, UnknownWordError
from vadcli.types import VAD, VAD_AXES

FloatArray = npt.NDArray[np.float64]

LEMMA_RULES = ("exact", "lowercase", "plural", "-ed", "-ing", "-ly", "-ness", "-er", "-est")
"""Every value ``WordLookup.rule`` can take, in the order they are tried."""

_SPACES = re.compile(r"\s+")
_VOWELS = frozenset("aeiou")
_NOT_INFLECTED = frozenset(
    (  # noqa: SIM905 (a word list reads better as text)
        "only early this thus plus always perhaps after ever never over under other either neither whether "
        "rather together however during morning evening nothing something anything everything honest modest "
        "forest interest"
    ).split()
)
"""Words that end like an inflection but are not one (only -> one, early -> ear)."""


def normalise_word(text: str) -> str:
    """Trim the text and collapse inner runs of whitespace to one space (case is kept)."""
    return _SPACES.sub(" ", text).strip()


def fold_word(text: str) -> str:
    """The case-insensitive key of a word: normalised, then case-folded."""
    return normalise_word(text).casefold()


@dataclass(frozen=True)
class WordLookup:
    """The result of looking a word up: which entry matched, by which rule, and its values."""

    query: str
    matched_word: str
    vad: VAD
    """The mapped value, tanh of the z-score."""
    raw: tuple[float, float, float]
    """The entry's ratings on the lexicon's own scale (``scale``)."""
    rule: str
    """One of ``LEMMA_RULES``: 'exact', 'lowercase', 'plural', '-ed', '-ing', '-ly', ..."""
    lexicon: str
    scale: tuple[float, float]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable view."""
        return {
            "query": self.query,
            "matched_word": self.matched_word,
            "rule": self.rule,
            "lexicon": self.lexicon,
            "raw": dict(zip(VAD_AXES, self.raw, strict=True)),
            "scale": list(self.scale),
            "vad": {axis: getattr(self.vad, axis) for axis in VAD_AXES},
        }


def map_to_vad(raw: FloatArray, mean: FloatArray, std: FloatArray) -> FloatArray:
    """``tanh((raw - mean) / std)`` per dimension; raw has shape (M, 3), the result too."""
    return np.tanh((raw - mean) / std)


@dataclass(frozen=True, eq=False, repr=False)
class Lexicon:
    """A table of words with VAD ratings, mapped into E = [-1, 1]^3.

    words: M entries, in file order. raw: shape (M, 3), ratings on ``scale`` (V, A, D columns).
    vad: shape (M, 3), ``tanh((raw - mean) / std)``. mean, std: shape (3,), population statistics
    over the entries (or the paper's fixed constants when ``anchor_compatible``).
    Arrays are read-only; build one with ``Lexicon.from_raw`` or a loader in ``lexicon.loaders``.
    """

    name: str
    kind: str
    """'warriner', 'nrc-v1', 'nrc-v2.1' or 'csv'."""
    source: Path | None
    scale: tuple[float, float]
    words: tuple[str, ...]
    raw: FloatArray
    vad: FloatArray
    mean: FloatArray
    std: FloatArray
    attribution: str | None = None
    """Credit the lexicon's authors ask for; show it whenever the lexicon is used."""
    version: str = ""
    """The lexicon's edition, e.g. '2013' (Warriner), 'v1' or 'v2.1' (NRC)."""
    sha256: str = ""
    """Hash of the source file's bytes, for provenance ('' when built in memory)."""
    anchor_compatible: bool = False
    _exact: dict[str, int] = field(init=False, repr=False)
    _folded: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        count = len(self.words)
        for label in ("raw", "vad"):
            array = np.array(getattr(self, label), dtype=np.float64)
            if array.shape != (count, 3):
                raise InvalidInputError(f"lexicon {self.name!r}: {label} must have shape ({count}, 3)")
            array.setflags(write=False)
            object.__setattr__(self, label, array)
        for label in ("mean", "std"):
            array = np.array(getattr(self, label), dtype=np.float64).reshape(-1)
            if array.shape != (3,):
                raise InvalidInputError(f"lexicon {self.name!r}: {label} must hold 3 values")
            array.setflags(write=False)
            object.__setattr__(self, label, array)
        exact: dict[str, int] = {}
        folded: dict[str, int] = {}
        for index, word in enumerate(self.words):
            exact.setdefault(word, index)
            key = word.casefold()
            current = folded.get(key)
            # On a case collision ('AIDS' / 'aids') the lower-case entry answers case-insensitive queries.
            if current is None or (word == key and self.words[current] != key):
                folded[key] = index
        object.__setattr__(self, "_exact", exact)
        object.__setattr__(self, "_folded", folded)

    @classmethod
    def from_raw(
        cls,
        name: str,
        words: Sequence[str],
        raw: npt.ArrayLike,
        *,
        kind: str = "csv",
        scale: tuple[float, float],
        source: Path | None = None,
        mean: npt.ArrayLike | None = None,
        std: npt.ArrayLike | None = None,
        attribution: str | None = None,
        version: str = "",
        sha256: str = "",
        anchor_compatible: bool = False,
    ) -> Lexicon:
        """Build a lexicon from raw ratings; mean and std default to the entries' own (ddof = 0)."""
        where = str(source) if source is not None else f"lexicon {name!r}"
        values = np.asarray(raw, dtype=np.float64).reshape(-1, 3) if len(words) else np.zeros((0, 3))
        if len(words) == 0:
            raise InvalidInputError(f"{where}: the lexicon has no entries")
        if values.shape[0] != len(words):
            raise InvalidInputError(f"{where}: {len(words)} words but {values.shape[0]} rows of values")
        if not np.all(np.isfinite(values)):
            raise InvalidInputError(f"{where}: values must be finite numbers")
        centre = values.mean(axis=0) if mean is None else np.asarray(mean, dtype=np.float64).reshape(3)
        spread = values.std(axis=0) if std is None else np.asarray(std, dtype=np.float64).reshape(3)
        for axis, value in zip(VAD_AXES, spread, strict=True):
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(
                    f"{where}: {axis} has no spread over its {len(words)} entries; "
                    "z-scoring needs at least two different values"
                )
        return cls(
            name=name,
            kind=kind,
            source=source,
            scale=(float(scale[0]), float(scale[1])),
            words=tuple(words),
            raw=values,
            vad=map_to_vad(values, centre, spread),
            mean=centre,
            std=spread,
            attribution=attribution,
            version=version,
            sha256=sha256,
            anchor_compatible=anchor_compatible,
        )

    def __len__(self) -> int:
        return len(self.words)

    def __contains__(self, word: object) -> bool:
        return isinstance(word, str) and self._find(word) is not None

    def __repr__(self) -> str:
        return f"Lexicon(name={self.name!r}, kind={self.kind!r}, words={len(self)}, source={self.source})"

    @property
    def scale_text(self) -> str:
        """The raw scale as text, e.g. '1..9'."""
        return f"{self.scale[0]:g}..{self.scale[1]:g}"

    @property
    def description(self) -> str:
        """One line: name, kind, size and scale."""
        kind = "" if self.kind == self.name else f"{self.kind}, "
        anchor = ", paper-compatible constants" if self.anchor_compatible else ""
        return f"{self.name} ({kind}{len(self):,} words, raw scale {self.scale_text}{anchor})"

    @property
    def zscores(self) -> FloatArray:
        """Shape (M, 3): ``(raw - mean) / std``, the values before tanh."""
        return (self.raw - self.mean) / self.std

    def index(self, word: str) -> int:
        """The row of an entry spelled exactly ``word`` (after trimming); KeyError if absent."""
        return self._exact[normalise_word(word)]

    def lookup(self, word: str) -> WordLookup:
        """Find a word: exact, then case-insensitive, then simple lemma fallbacks; else UnknownWordError."""
        if not isinstance(word, str) or not normalise_word(word):
            raise InvalidInputError(f"a word to look up must be non-empty text, got {word!r}")
        found = self._find(word)
        if found is None:
            raise UnknownWordError(self._unknown_message(word))
        index, rule = found
        row = self.raw[index]
        return WordLookup(
            query=word,
            matched_word=self.words[index],
            vad=VAD.from_array(self.vad[index]),
            raw=(float(row[0]), float(row[1]), float(row[2])),
            rule=rule,
            lexicon=self.name,
            scale=self.scale,
        )

    def get(self, word: str) -> WordLookup | None:
        """Like ``lookup`` but None for an unknown or empty word."""
        try:
            return self.lookup(word)
        except InvalidInputError:
            return None

    def suggestions(self, word: str, count: int = 3) -> list[str]:
        """Up to ``count`` entries spelled like ``word`` (difflib), best first."""
        key = fold_word(word)
        folded = list(self._folded)
        return [
            self.words[self._folded[k]] for k in difflib.get_close_matches(key, folded, n=count, cutoff=0.75)
        ]

    def _find(self, word: str) -> tuple[int, str] | None:
        text = normalise_word(word)
        if text in self._exact:
            return self._exact[text], "exact"
        key = text.casefold()
        if key in self._folded:
            return self._folded[key], "lowercase"
        for candidate, rule in lemma_candidates(key):
            if candidate in self._folded:
                return self._folded[candidate], rule
        return None

    def _unknown_message(self, word: str) -> str:
        close = self.suggestions(word)
        hint = f"; did you mean {', '.join(repr(w) for w in close)}?" if close else ""
        return (
            f"{normalise_word(word)!r} is not in the {self.name} lexicon ({len(self):,} words), "
            f"not even as a plural or -ed/-ing/-ly form{hint}"
        )


def _is_cvc(stem: str) -> bool:
    """Ends consonant-vowel-consonant (hop, lov): English adds a silent e or doubles the consonant."""
    return (
        len(stem) >= 3
        and stem[-1] not in _VOWELS
        and stem[-1] not in "wxy"
        and stem[-2] in _VOWELS
        and stem[-3] not in _VOWELS
    )


def _stems(stem: str) -> Iterator[str]:
    """Bases of a word whose -ed/-ing/-er/-est ending was cut off: stopp -> stop, hop -> hope, walk."""
    if _is_cvc(stem):
        yield stem + "e"
        yield stem
    else:
        yield stem
        if len(stem) >= 2 and stem[-1] == stem[-2] and stem[-1] not in _VOWELS:
            yield stem[:-1]
        yield stem + "e"


def lemma_candidates(key: str) -> Iterator[tuple[str, str]]:
    """Possible base forms of a case-folded word, each with the rule that produced it, likeliest first."""
    if len(key) < 4 or key in _NOT_INFLECTED:
        return

    def keep(candidates: Iterator[str] | Sequence[str], rule: str) -> Iterator[tuple[str, str]]:
        for candidate in candidates:
            if len(candidate) >= 2:
                yield candidate, rule

    # plural nouns and third-person verbs: babies, boxes, wolves, knives, dogs
    if key.endswith("s") and not key.endswith("ss"):
        plural: list[str] = []
        if key.endswith("ies"):
            plural.append(key[:-3] + "y")
        if key.endswith("ves"):
            plural += [key[:-3] + "f", key[:-3] + "fe"]
        if key.endswith("es") and key[:-2].endswith(("s", "x", "z", "ch", "sh", "o")):
            plural += [key[:-2], key[:-1]]
        else:
            plural += [key[:-1], key[:-2]] if key.endswith("es") else [key[:-1]]
        yield from keep(plural, "plural")
    # past tense: cried, stopped, hoped, walked, tied
    if key.endswith("ed"):
        past = [key[:-3] + "y"] if key.endswith("ied") else []
        past += [*_stems(key[:-2]), key[:-1]]
        yield from keep(past, "-ed")
    # present participle: dying, running, hoping, walking
    if key.endswith("ing") and len(key) >= 5:
        participle = [key[:-4] + "ie"] if key.endswith("ying") and len(key) == 5 else []
        participle += list(_stems(key[:-3]))
        yield from keep(participle, "-ing")
    # adverbs: happily, basically, terribly, sadly, truly
    if key.endswith("ly"):
        adverb = [key[:-3] + "y"] if key.endswith("ily") else []
        if key.endswith("ically"):
            adverb.append(key[:-4])
        adverb += [key[:-2], key[:-1] + "e", key[:-2] + "e"]
        yield from keep(adverb, "-ly")
    # abstract nouns: happiness, sadness
    if key.endswith("ness") and len(key) >= 6:
        noun = [key[:-5] + "y"] if key.endswith("iness") else []
        noun.append(key[:-4])
        yield from keep(noun, "-ness")
    # comparatives and superlatives: happier, bigger, nicer; happiest, biggest, nicest
    for suffix, rule in (("er", "-er"), ("est", "-est")):
        if key.endswith(suffix) and len(key) >= len(suffix) + 3:
            stem = key[: -len(suffix)]
            graded = [stem[:-1] + "y"] if stem.endswith("i") else []
            graded += list(_stems(stem))
            yield from keep(graded, rule)


def emotive_mask(lexicon: Lexicon, threshold: float = 0.7) -> npt.NDArray[np.bool_]:
    """Shape (M,): entries whose mapped VAD has Euclidean norm strictly above ``threshold``."""
    if not (
        isinstance(threshold, (int, float)) and math.isfinite(threshold) and 0 <= threshold < math.sqrt(3)
    ):
        raise InvalidOptionError(f"the emotive threshold must be a number in [0, sqrt(3)), got {threshold!r}")
    norms: FloatArray = np.linalg.norm(lexicon.vad, axis=1)
    return norms > threshold


def emotive_points(lexicon: Lexicon, threshold: float = 0.7) -> FloatArray:
    """Shape (K, 3): the emotive distribution of SPEC §5, mapped VADs with norm > threshold."""
    return np.array(lexicon.vad[emotive_mask(lexicon, threshold)], dtype=np.float64)


def emotive_words(lexicon: Lexicon, threshold: float = 0.7) -> tuple[str, ...]:
    """The K words behind ``emotive_points``, in the same order."""
    mask = emotive_mask(lexicon, threshold)
    return tuple(word for word, keep in zip(lexicon.words, mask.tolist(), strict=True) if keep)
