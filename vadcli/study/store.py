"""Where a study keeps its data: the participants' registry, their tokens and one folder per participant.

Layout of a study folder (every file written atomically; nothing is ever named from request data)::

    study.toml                 the settings (``config``)
    dashboard.secret           the researcher's dashboard secret (mode 0600)
    participants.json          the registry: id, SHA-256 of the token, consent, Prolific ids (mode 0600)
    common.h5                  the practice motion and the attention-check motions, the same for everyone
    participants/p0001/
        session.h5             the participant's session file: the motions they labelled and every
                               label (labeller = the participant's id, source ``human`` or ``language``)
        round-1.h5 ...         each round's queries as planned in the background (``vad query``'s output)
        model-1.h5 ...         the model trained on the labels of rounds 1..k (``vad train``'s output)
        evaluation.h5          the evaluation motions made with the final model (+ results when done)
        answers.jsonl          the evaluation answers, in the format ``vad evaluate --answers`` reads

Tokens: ``secrets.token_urlsafe(24)`` (192 bits). Only their SHA-256 is kept; a presented token is
hashed and looked up, and the stored digest compared with ``hmac.compare_digest``.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import secrets
import threading
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from vadcli.errors import InvalidInputError, PreconditionError, SessionFileError

REGISTRY = "participants.json"
SECRET = "dashboard.secret"
COMMON = "common.h5"
PARTICIPANTS = "participants"
ID_PATTERN = re.compile(r"^p[0-9]{4,6}$")
TOKEN_PATTERN = re.compile(r"^[A-Za-z0-9_-]{16,64}$")
PROLIFIC_KEYS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
PROLIFIC_VALUE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Participant:
    """One participant's registry entry."""

    id: str
    number: int
    token_sha256: str
    seed: int
    created: str
    consented: str = ""
    practiced: str = ""
    prolific: dict[str, str] = field(default_factory=dict)

    def folder(self, study: Path) -> Path:
        if not ID_PATTERN.match(self.id):  # the id is made here; refuse a registry edited by hand
            raise SessionFileError(f"{study / REGISTRY}: participant id {self.id!r} is not of the form p0001")
        return study / PARTICIPANTS / self.id


def write_private(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically, readable by its owner only (mode 0600)."""
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(descriptor, data)
        os.fsync(descriptor)
    finally:
        os.close(descriptor)
    os.replace(temporary, path)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def dashboard_secret(study: Path, *, create: bool = True) -> str:
    """The dashboard's secret, made on first use and kept in ``dashboard.secret`` (mode 0600)."""
    path = study / SECRET
    if path.exists():
        text = path.read_text(encoding="utf-8").strip()
        if TOKEN_PATTERN.match(text):
            return text
        raise SessionFileError(f"{path}: not a dashboard secret; delete it to make a new one")
    if not create:
        raise PreconditionError(f"{study}: no dashboard secret yet (start the study with `vad study serve`)")
    secret = secrets.token_urlsafe(24)
    write_private(path, (secret + "\n").encode())
    return secret


class Registry:
    """The participants of a study (``participants.json``), thread-safe; every change written at once."""

    def __init__(self, study: Path) -> None:
        self.study = study
        self.path = study / REGISTRY
        self._lock = threading.Lock()
        """Guards the in-memory tables; held only for lookups and changes, never while writing the file
        (a token lookup runs on the server's event loop and must not wait for another's fsync)."""
        self._save_lock = threading.Lock()
        """Serialises writes of ``participants.json``; each writes the tables as they are then."""
        self._by_id: dict[str, Participant] = {}
        self._by_digest: dict[str, str] = {}
        self._by_prolific: dict[str, str] = {}
        if self.path.exists():
            self._read()

    def _read(self) -> None:
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            entries = data["participants"]
            if not isinstance(entries, list):
                raise TypeError
            for entry in entries:
                participant = Participant(**entry)
                self._add(participant)
        except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError):
            raise SessionFileError(f"{self.path}: not a study's participant registry") from None

    def _add(self, participant: Participant) -> None:
        if not ID_PATTERN.match(participant.id):
            raise SessionFileError(f"{self.path}: participant id {participant.id!r} is not of the form p0001")
        self._by_id[participant.id] = participant
        self._by_digest[participant.token_sha256] = participant.id
        pid = participant.prolific.get("PROLIFIC_PID")
        if pid:
            self._by_prolific[pid] = participant.id

    def _save(self) -> None:
        """Write the registry as it is now (call without ``_lock``); returns once it is on disk."""
        with self._save_lock:
            with self._lock:
                entries = [asdict(p) for p in sorted(self._by_id.values(), key=lambda p: p.number)]
            text = json.dumps({"participants": entries}, indent=1)
            write_private(self.path, text.encode("utf-8"))

    # ------------------------------------------------------------------------------ queries
    def all(self) -> list[Participant]:
        with self._lock:
            return sorted(self._by_id.values(), key=lambda p: p.number)

    def get(self, participant_id: str) -> Participant:
        with self._lock:
            return self._by_id[participant_id]

    def by_token(self, token: str) -> Participant | None:
        """The participant holding ``token``, or None (the token is checked in constant time)."""
        if not TOKEN_PATTERN.match(token):
            return None
        digest = token_digest(token)
        with self._lock:
            found = self._by_digest.get(digest)
            participant = self._by_id.get(found) if found is not None else None
        if participant is None or not hmac.compare_digest(participant.token_sha256, digest):
            return None
        return participant

    # ------------------------------------------------------------------------------ changes
    def join(
        self, seed_of: Any, limit: int, prolific: dict[str, str] | None = None
    ) -> tuple[Participant, str]:
        """A new participant and their token, or — for a Prolific id seen before — that participant
        and a fresh token for them (the old link stops working). ``seed_of(number)`` gives the seed."""
        prolific = dict(prolific or {})
        for key, value in prolific.items():
            if key not in PROLIFIC_KEYS or not PROLIFIC_VALUE.match(value):
                raise InvalidInputError(f"{key}: not a Prolific id (letters, digits, '-' and '_')")
        token = secrets.token_urlsafe(24)
        with self._lock:
            known = self._by_prolific.get(prolific.get("PROLIFIC_PID", ""))
            if known is not None:
                old = self._by_id[known]
                del self._by_digest[old.token_sha256]
                participant = replace(old, token_sha256=token_digest(token))
            else:
                if len(self._by_id) >= limit:
                    raise PreconditionError(f"the study is full ({limit} participants)")
                number = 1 + max((p.number for p in self._by_id.values()), default=0)
                from vadcli.session.model import now_iso

                participant = Participant(
                    id=f"p{number:04d}",
                    number=number,
                    token_sha256=token_digest(token),
                    seed=int(seed_of(number)),
                    created=now_iso(),
                    prolific=prolific,
                )
            self._add(participant)
        self._save()
        participant.folder(self.study).mkdir(parents=True, exist_ok=True)
        return participant, token

    def update(self, participant_id: str, **changes: Any) -> Participant:
        with self._lock:
            participant = replace(self._by_id[participant_id], **changes)
            self._by_id[participant_id] = participant
        self._save()
        return participant
