"""Reading lexicon files: the bundled Warriner norms, a user's NRC VAD Lexicon (v1 or v2.1), plain tables.

Files are read as they are (the Warriner CSV ships unmodified; NRC data is never copied anywhere) and
mapped at load time. Every problem with a file is one InvalidInputError naming the file and the line.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import math
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from lexicon.words import Lexicon, normalise_word
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.types import VAD_AXES

Reporter = Callable[[str], None]
"""Receives one line of text for the user (e.g. an attribution); the CLI prints it to stderr."""

NRC_ATTRIBUTION = (
    "This application/product/tool makes use of the NRC VAD Lexicon, created by Saif M. Mohammad "
    "at the National Research Council Canada."
)
WARRINER_ATTRIBUTION = (
    "Warriner, A.B., Kuperman, V., & Brysbaert, M. (2013). Norms of valence, arousal, and dominance "
    "for 13,915 English lemmas. Behavior Research Methods, 45, 1191-1207. CC BY-NC-ND 3.0, unmodified."
)
NRC_V1_ANCHOR_MEAN = (0.49946, 0.49643, 0.50110)
"""μ of the paper's NRC v1 word set (research/data_models_deps.md §2.3); 3 summary statistics."""
NRC_V1_ANCHOR_STD = (0.21095, 0.17025, 0.16912)
"""σ (population) of the paper's NRC v1 word set."""

WARRINER_PATH = Path(__file__).resolve().parent / "data" / "Ratings_Warriner_et_al.csv"
WARRINER_SCALE = (1.0, 9.0)
WARRINER_COLUMNS = ("Word", "V.Mean.Sum", "A.Mean.Sum", "D.Mean.Sum")
NRC_SCALES = {"nrc-v1": (0.0, 1.0), "nrc-v2.1": (-1.0, 1.0)}
NRC_HEADERS = {
    "nrc-v1": ("word", "valence", "arousal", "dominance"),
    "nrc-v2.1": ("term", "valence", "arousal", "dominance"),
}
KINDS = ("auto", "warriner", "nrc", "csv")
"""What a caller may ask for; detection resolves 'auto' and 'nrc' to a concrete kind."""
DETECTED_KINDS = ("warriner", "nrc-v1", "nrc-v2.1", "csv")

_CSV_NAMES = (("word", "term"), ("valence",), ("arousal",), ("dominance",))
_FIELD_NAMES = ("word", *VAD_AXES)


def _fail(path: Path, line: int | None, message: str) -> InvalidInputError:
    where = f"{path}, line {line}" if line is not None else str(path)
    return InvalidInputError(f"{where}: {message}")


def _read_text(path: Path) -> tuple[str, str]:
    """The file's text (UTF-8, optional BOM) and the sha256 of its bytes."""
    if not path.exists():
        raise InvalidInputError(f"{path}: lexicon file not found")
    if not path.is_file():
        raise InvalidInputError(f"{path}: not a file (expected a lexicon table)")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InvalidInputError(f"{path}: cannot read the lexicon ({error.strerror})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        column = error.start - (data.rfind(b"\n", 0, error.start) + 1) + 1
        raise _fail(
            path,
            line,
            f"not UTF-8 text (byte 0x{data[error.start]:02x} at column {column}); save it as UTF-8",
        ) from None
    return text, hashlib.sha256(data).hexdigest()


def _lines(text: str) -> list[str]:
    """Split on newlines only (str.splitlines also splits on rarer separators, shifting line numbers)."""
    return [line.rstrip("\r") for line in text.split("\n")]


def _first_line(lines: list[str]) -> tuple[int, str]:
    for number, line in enumerate(lines, start=1):
        if line.strip():
            return number, line
    return 0, ""


def _looks_like_nrc_row(line: str) -> bool:
    fields = line.split("\t")
    if len(fields) != 4 or not fields[0].strip():
        return False
    try:
        return all(math.isfinite(float(value)) for value in fields[1:])
    except ValueError:
        return False


def _header_kind(line: str) -> str | None:
    if "V.Mean.Sum" in line and "Word" in line:
        return "warriner"
    tab_fields = tuple(field.strip().lower() for field in line.split("\t"))
    for kind, header in NRC_HEADERS.items():
        if tab_fields == header:
            return kind
    delimiter = "\t" if "\t" in line else ","
    try:
        names = [field.strip().lower() for field in next(csv.reader([line], delimiter=delimiter))]
    except csv.Error:
        return None  # not a header a lexicon has (e.g. a field over csv's limit); the caller says so
    if len(names) >= 4 and all(name in allowed for name, allowed in zip(names, _CSV_NAMES, strict=False)):
        return "csv"
    return None


def _detect(path: Path, lines: list[str]) -> str:
    number, line = _first_line(lines)
    if not line:
        raise _fail(path, None, "the lexicon file is empty")
    kind = _header_kind(line)
    if kind is not None:
        return kind
    if _looks_like_nrc_row(line):
        return "nrc-v1"  # the 2018 NRC v1 file has no header line
    raise _fail(
        path,
        number,
        f"unrecognised lexicon header {line[:60]!r}; expected 'Word<TAB>Valence<TAB>Arousal<TAB>Dominance' "
        "(NRC v1), 'term<TAB>valence<TAB>arousal<TAB>dominance' (NRC v2.1), 'word,valence,arousal,dominance' "
        "(a table with a declared scale) or the Warriner CSV",
    )


def detect_kind(path: str | Path) -> str:
    """Which format a lexicon file has: 'warriner', 'nrc-v1', 'nrc-v2.1' or 'csv'."""
    source = Path(path).expanduser()
    text, _ = _read_text(source)
    return _detect(source, _lines(text))


def _numbers(path: Path, line: int, fields: Iterable[str]) -> list[float]:
    values = []
    for axis, text in zip(VAD_AXES, fields, strict=True):
        try:
            value = float(text)
        except ValueError:
            raise _fail(path, line, f"{axis} {text.strip()[:30]!r} is not a number") from None
        if not math.isfinite(value):
            raise _fail(path, line, f"{axis} {text.strip()!r} is not a finite number")
        values.append(value)
    return values


class _Table:
    """Rows gathered from a file: words, raw values and the line each came from."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.words: list[str] = []
        self.values: list[list[float]] = []
        self.lines: list[int] = []
        self._seen: dict[str, int] = {}

    def add(self, line: int, word: str, fields: Iterable[str]) -> None:
        word = normalise_word(word)
        if not word:
            raise _fail(self.path, line, "the word is empty")
        if len(word) > MAX_WORD_CHARS:
            raise _fail(self.path, line, f"the word is longer than {MAX_WORD_CHARS} characters")
        if not all(ch.isprintable() for ch in word):
            raise _fail(self.path, line, f"the word {word[:40]!r} holds control characters")
        values = _numbers(self.path, line, fields)
        earlier = self._seen.get(word)
        if earlier is not None:
            if self.values[earlier] == values:
                return  # a repeated identical row is harmless
            raise _fail(
                self.path,
                line,
                f"{word!r} appears again with other values (first on line {self.lines[earlier]})",
            )
        self._seen[word] = len(self.words)
        self.words.append(word)
        self.values.append(values)
        self.lines.append(line)

    def array(self, scale: tuple[float, float], scale_name: str, hint: str = "") -> np.ndarray:
        if not self.words:
            raise _fail(self.path, None, "the lexicon has no entries")
        raw = np.array(self.values, dtype=np.float64)
        low, high = scale
        outside = (raw < low - 1e-9) | (raw > high + 1e-9)
        if outside.any():
            row, column = (int(i) for i in np.argwhere(outside)[0])
            raise _fail(
                self.path,
                self.lines[row],
                f"{VAD_AXES[column]} {raw[row, column]:g} is outside the {scale_name} scale "
                f"{low:g}..{high:g}{hint}",
            )
        return raw


def _check_scale(scale: Iterable[float]) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in scale)
    except (TypeError, ValueError):
        raise InvalidOptionError(f"a scale is two numbers (low, high), got {scale!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise InvalidOptionError(f"a scale needs finite low < high, got {low:g}..{high:g}")
    return low, high


MAX_FIELD_CHARS = 10_000
"""Characters in one field of a lexicon CSV (csv's own limit, 131,072, would end in a traceback)."""
MAX_WORD_CHARS = 200
"""Characters in one lexicon word or phrase."""


def _csv_rows(path: Path, reader: Any, offset: int) -> Iterator[tuple[int, list[str]]]:
    """(line, fields) of ``reader`` (line numbers ``offset`` on), refusing fields longer than
    ``MAX_FIELD_CHARS`` and malformed CSV with the file and line instead of a ``csv.Error``."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as error:
            problem = (
                f"a field is longer than {MAX_FIELD_CHARS:,} characters"
                if "field larger than field limit" in str(error)
                else f"not valid CSV ({error})"
            )
            raise _fail(path, offset + reader.line_num, problem) from None
        line = offset + reader.line_num
        if any(len(field) > MAX_FIELD_CHARS for field in row):
            raise _fail(path, line, f"a field is longer than {MAX_FIELD_CHARS:,} characters")
        yield line, row


def _parse_warriner(path: Path, lines: list[str], text: str) -> _Table:
    number, header_line = _first_line(lines)
    header = next(_csv_rows(path, csv.reader([header_line]), number - 1))[1] if header_line else []
    missing = [column for column in WARRINER_COLUMNS if column not in header]
    if missing:
        raise _fail(path, number or None, f"not the Warriner CSV: no column {', '.join(missing)}")
    columns = [header.index(column) for column in WARRINER_COLUMNS]
    needed = max(columns) + 1
    table = _Table(path)
    rows: Iterator[tuple[int, list[str]]]
    if '"' in text:  # quoted fields: let csv handle them
        rows = _csv_rows(path, csv.reader(io.StringIO("\n".join(lines[number:]))), number)
    else:  # the shipped file: plain split is several times faster
        rows = ((i, line.split(",", needed)) for i, line in enumerate(lines[number:], start=number + 1))
    for line, row in rows:
        if not row or not "".join(row).strip():
            continue
        if len(row) < needed:
            raise _fail(path, line, f"expected at least {needed} comma-separated fields, found {len(row)}")
        table.add(line, row[columns[0]], (row[c] for c in columns[1:]))
    return table


@functools.lru_cache(maxsize=16)
def _load_cached(
    path: Path,
    size: int,
    mtime_ns: int,
    kind: str,
    scale: tuple[float, float] | None,
    anchor: bool,
    name: str,
) -> Lexicon:
    text, digest = _read_text(path)
    lines = _lines(text)
    detected = _detect(path, lines)
    if kind == "nrc" and detected not in NRC_SCALES:
        raise _fail(
            path, _first_line(lines)[0] or None, f"not an NRC VAD Lexicon file (it looks like {detected})"
        )
    if kind == "warriner" and detected != "warriner":
        raise _fail(path, _first_line(lines)[0] or None, f"not the Warriner CSV (it looks like {detected})")
    if kind == "csv":
        number, first = _first_line(lines)
        if _header_kind(first) not in ("csv", *NRC_SCALES):
            raise _fail(
                path, number, f"expected the header 'word,valence,arousal,dominance', found {first[:60]!r}"
            )
        detected = "csv"  # an NRC-shaped table may be read as a plain table with a declared scale
    if anchor and detected != "nrc-v1":
        raise InvalidOptionError(
            f"{path}: anchor-compatible constants exist only for NRC v1 (this is {detected})"
        )
    if detected == "warriner":
        table = _parse_warriner(path, lines, text)
        raw = table.array(WARRINER_SCALE, "Warriner")
        return Lexicon.from_raw(
            name,
            table.words,
            raw,
            kind="warriner",
            scale=WARRINER_SCALE,
            source=path,
            attribution=WARRINER_ATTRIBUTION,
            version="2013",
            sha256=digest,
        )
    if detected in NRC_SCALES:
        table = _parse_nrc(path, lines)
        version = "v1" if detected == "nrc-v1" else "v2.1"
        hint = (
            "; NRC v2.1 files start with the header 'term valence arousal dominance'"
            if version == "v1"
            else ""
        )
        hint += "; read a table on another scale as kind csv with a declared scale"
        raw = table.array(NRC_SCALES[detected], f"NRC {version}", hint)
        return Lexicon.from_raw(
            name,
            table.words,
            raw,
            kind=detected,
            scale=NRC_SCALES[detected],
            source=path,
            mean=NRC_V1_ANCHOR_MEAN if anchor else None,
            std=NRC_V1_ANCHOR_STD if anchor else None,
            attribution=NRC_ATTRIBUTION,
            version=version,
            sha256=digest,
            anchor_compatible=anchor,
        )
    if scale is None:
        raise InvalidOptionError(
            f"{path}: a word,valence,arousal,dominance table needs its rating scale "
            "(scale=(low, high); on the command line --scale LOW,HIGH)"
        )
    table = _parse_csv(path, lines)
    raw = table.array(scale, "declared")
    return Lexicon.from_raw(
        name, table.words, raw, kind="csv", scale=scale, source=path, version="user", sha256=digest
    )


def _parse_nrc(path: Path, lines: list[str]) -> _Table:
    number, first = _first_line(lines)
    start = number if _header_kind(first) in NRC_SCALES else number - 1
    table = _Table(path)
    for line, text in enumerate(lines[start:], start=start + 1):
        if not text.strip():
            continue
        fields = text.split("\t")
        if len(fields) != 4:
            fields = text.rsplit(None, 3)  # a copy saved with spaces instead of tabs
        if len(fields) != 4:
            raise _fail(
                path,
                line,
                f"expected 4 tab-separated fields (word, valence, arousal, dominance), found {len(fields)}",
            )
        table.add(line, fields[0], fields[1:])
    return table


def _parse_csv(path: Path, lines: list[str]) -> _Table:
    number, first = _first_line(lines)
    delimiter = "\t" if "\t" in first else ","
    table = _Table(path)
    reader = csv.reader(io.StringIO("\n".join(lines[number:])), delimiter=delimiter)
    for line, row in _csv_rows(path, reader, number):
        if not row or not "".join(row).strip():
            continue
        if len(row) < 4:
            raise _fail(
                path, line, f"expected 4 fields (word, valence, arousal, dominance), found {len(row)}"
            )
        table.add(line, row[0], row[1:4])
    return table


def load_file(
    path: str | Path,
    kind: str = "auto",
    scale: tuple[float, float] | None = None,
    *,
    anchor_compatible: bool = False,
    name: str | None = None,
    report: Reporter | None = None,
) -> Lexicon:
    """Load any supported lexicon file; ``kind`` is 'auto', 'warriner', 'nrc' or 'csv'.

    Loads are cached per process (keyed by path, size and modification time). ``report`` receives
    the NRC attribution whenever an NRC file is loaded.
    """
    if kind not in KINDS:
        raise InvalidOptionError(f"lexicon kind must be one of {', '.join(KINDS)}, got {kind!r}")
    source = Path(path).expanduser()
    try:
        stat = source.resolve().stat()
    except OSError:
        raise InvalidInputError(f"{source}: lexicon file not found") from None
    checked = _check_scale(scale) if scale is not None else None
    lexicon = _load_cached(
        source.resolve(),
        stat.st_size,
        stat.st_mtime_ns,
        kind,
        checked,
        anchor_compatible,
        name or source.stem,
    )
    if checked is not None and lexicon.kind != "csv" and checked != lexicon.scale:
        raise InvalidOptionError(
            f"{source}: {lexicon.kind} has the fixed scale {lexicon.scale_text}; "
            "a declared scale is only for csv tables"
        )
    if report is not None and lexicon.kind in NRC_SCALES and lexicon.attribution:
        report(lexicon.attribution)
    return lexicon


def load_warriner(path: str | Path | None = None) -> Lexicon:
    """The Warriner et al. (2013) norms: the bundled CSV by default (13,915 lemmas, 1..9)."""
    return load_file(WARRINER_PATH if path is None else path, "warriner", name="warriner")


def load_nrc(
    path: str | Path,
    anchor_compatible: bool = False,
    *,
    name: str | None = None,
    report: Reporter | None = None,
) -> Lexicon:
    """A user's copy of the NRC VAD Lexicon, v1 (0..1, with or without header) or v2.1 (-1..1).

    ``anchor_compatible`` (v1 only) uses the paper's fixed μ and σ instead of the file's own.
    """
    return load_file(path, "nrc", anchor_compatible=anchor_compatible, name=name, report=report)


def load_csv(path: str | Path, scale: tuple[float, float], *, name: str | None = None) -> Lexicon:
    """A table with header ``word,valence,arousal,dominance`` (comma or tab) rated on ``scale``."""
    return load_file(path, "csv", scale, name=name)
