"""The user's lexicon registry: names for lexicon files kept outside the package.

The index is a small JSON file in the user data directory (``$VAD_DATA_DIR``, else
``$XDG_DATA_HOME/vad``, else ``~/.local/share/vad``), so it survives upgrades. It stores paths only:
nothing of a lexicon (NRC's above all) is ever copied.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from lexicon.loaders import KINDS, Reporter, load_file, load_warriner
from lexicon.words import Lexicon
from vadcli.atomic import replacing
from vadcli.errors import InvalidInputError, InvalidOptionError

DATA_DIR_ENV = "VAD_DATA_DIR"
INDEX_FILE = "lexicons.json"
INDEX_FORMAT = 1
BUILTIN_LEXICONS = ("warriner",)

_NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")


def data_dir() -> Path:
    """Where vad keeps per-user data: $VAD_DATA_DIR, else $XDG_DATA_HOME/vad, else ~/.local/share/vad."""
    explicit = os.environ.get(DATA_DIR_ENV, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME", "").strip()
    if xdg and Path(xdg).is_absolute():  # the XDG spec says to ignore a relative value
        return Path(xdg) / "vad"
    return Path.home() / ".local" / "share" / "vad"


def index_path() -> Path:
    """The registry's JSON index."""
    return data_dir() / INDEX_FILE


@dataclass(frozen=True)
class RegisteredLexicon:
    """One entry of the registry."""

    name: str
    path: Path
    kind: str
    """What was asked for at registration: 'auto', 'warriner', 'nrc' or 'csv'."""
    detected: str
    """The format found: 'warriner', 'nrc-v1', 'nrc-v2.1' or 'csv'."""
    scale: tuple[float, float] | None
    anchor_compatible: bool
    words: int
    added: str
    """ISO 8601 UTC time of registration."""

    def load(self, report: Reporter | None = None) -> Lexicon:
        """Read the file again (cached per process)."""
        return load_file(
            self.path,
            self.kind,
            self.scale,
            anchor_compatible=self.anchor_compatible,
            name=self.name,
            report=report,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "kind": self.kind,
            "detected": self.detected,
            "scale": list(self.scale) if self.scale is not None else None,
            "anchor_compatible": self.anchor_compatible,
            "words": self.words,
            "added": self.added,
        }

    @classmethod
    def from_json(cls, name: str, data: Any, where: Path) -> RegisteredLexicon:
        try:
            scale = data["scale"]
            return cls(
                name=name,
                path=Path(data["path"]),
                kind=str(data["kind"]),
                detected=str(data.get("detected", "")),
                scale=(float(scale[0]), float(scale[1])) if scale is not None else None,
                anchor_compatible=bool(data.get("anchor_compatible", False)),
                words=int(data.get("words", 0)),
                added=str(data.get("added", "")),
            )
        except (KeyError, TypeError, ValueError, IndexError):
            raise InvalidInputError(
                f"{where}: entry {name!r} is malformed; remove it or fix the file"
            ) from None


def _read_index() -> dict[str, RegisteredLexicon]:
    where = index_path()
    if not where.exists():
        return {}
    try:
        data = json.loads(where.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InvalidInputError(f"{where}: the lexicon index is not UTF-8 text; fix or delete it") from None
    except json.JSONDecodeError as error:
        raise InvalidInputError(
            f"{where}, line {error.lineno}: the lexicon index is not JSON ({error.msg}); fix or delete it"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("lexicons"), dict):
        raise InvalidInputError(f"{where}: not a vad lexicon index (no 'lexicons' object)")
    if not isinstance(data.get("format"), int) or data["format"] > INDEX_FORMAT:
        raise InvalidInputError(
            f"{where}: lexicon index format {data.get('format')!r} is not one this vad reads ({INDEX_FORMAT})"
        )
    return {name: RegisteredLexicon.from_json(name, entry, where) for name, entry in data["lexicons"].items()}


def _write_index(entries: dict[str, RegisteredLexicon]) -> None:
    where = index_path()
    payload = {"format": INDEX_FORMAT, "lexicons": {n: e.to_json() for n, e in sorted(entries.items())}}
    with replacing(where, create_folder=True) as temporary:
        temporary.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")


def _clean_name(name: str | None, path: Path) -> str:
    if name is None:
        candidate = re.sub(r"[^a-z0-9._-]+", "-", path.stem.casefold()).strip("-._")
    else:
        candidate = name.strip().casefold()
    if not _NAME.fullmatch(candidate):
        raise InvalidOptionError(
            f"lexicon name {candidate or name!r} must be 1-64 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    if candidate in BUILTIN_LEXICONS:
        raise InvalidOptionError(f"lexicon name {candidate!r} is built in; choose another name")
    return candidate


def registered_lexicons() -> dict[str, RegisteredLexicon]:
    """The user's registered lexicons by name (the built-in 'warriner' is not listed here)."""
    return _read_index()


def register_lexicon(
    path: str | Path,
    name: str | None = None,
    kind: str = "auto",
    scale: tuple[float, float] | None = None,
    *,
    anchor_compatible: bool = False,
    report: Reporter | None = None,
) -> str:
    """Check that a lexicon file loads, then record its absolute path under ``name`` (default: file stem).

    Registering an existing name again replaces its entry. Returns the name used.
    """
    if kind not in KINDS:
        raise InvalidOptionError(f"lexicon kind must be one of {', '.join(KINDS)}, got {kind!r}")
    source = Path(path).expanduser().resolve()
    chosen = _clean_name(name, source)
    lexicon = load_file(source, kind, scale, anchor_compatible=anchor_compatible, name=chosen, report=report)
    entries = _read_index()
    entries[chosen] = RegisteredLexicon(
        name=chosen,
        path=source,
        kind=kind,
        detected=lexicon.kind,
        scale=lexicon.scale if lexicon.kind == "csv" else None,
        anchor_compatible=anchor_compatible,
        words=len(lexicon),
        added=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    _write_index(entries)
    return chosen


def unregister_lexicon(name: str) -> None:
    """Forget a registered name (the file itself is left alone)."""
    entries = _read_index()
    key = name.strip().casefold()
    if key not in entries:
        registered = ", ".join(sorted(entries)) or "none"
        raise InvalidInputError(f"no registered lexicon named {name!r} (registered: {registered})")
    del entries[key]
    _write_index(entries)


def _known(entries: dict[str, RegisteredLexicon]) -> str:
    return ", ".join([*BUILTIN_LEXICONS, *sorted(entries)])


def load_lexicon(spec: str | Path | Lexicon | None = None, *, report: Reporter | None = None) -> Lexicon:
    """Resolve a lexicon: None or 'warriner' (bundled), a registered name, or a file path (auto-detected)."""
    if isinstance(spec, Lexicon):
        return spec
    if spec is None or (isinstance(spec, str) and spec.strip().casefold() in ("", "warriner")):
        return load_warriner()
    if isinstance(spec, Path):
        return load_file(spec, report=report)
    entries = _read_index()
    key = spec.strip().casefold()
    if key in entries:
        return entries[key].load(report)
    path = Path(spec.strip()).expanduser()
    if path.exists():
        return load_file(path, report=report)
    raise InvalidInputError(
        f"unknown lexicon {spec!r}: no such file and no registered name (known: {_known(entries)}); "
        "add one with `vad lexicon add PATH`"
    )
