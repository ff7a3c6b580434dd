"""Reading (validated, bounded) and atomic writing of ``vad experiment`` results files.

The layout is ``schema.RESULTS_LAYOUT`` (format ``vad-experiment`` version 2): per run, the metric curves
as datasets and the rest of its ``RunResult`` as JSON attributes and string datasets. Reading a file
checks what a stranger's file can get wrong and makes each problem one SessionFileError line naming the
file and the HDF5 path: not HDF5, a foreign or session file, a newer version, a missing group, attribute
or dataset, a link out of the file, a dataset of the wrong type or shape or beyond the limits below
(checked before it is read), invalid JSON, and a value of the wrong type anywhere in a run (the typed
records of ``vadcli.session.model`` check every field). Version 1 files (each run one JSON dataset, the
planner settings flat) are migrated on read; files are always written in the current version.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vadcli import __version__
from vadcli.atomic import replace_with_bytes
from vadcli.errors import SessionFileError
from vadcli.session import schema as S
from vadcli.session.model import ExperimentResults, RunResult, now_iso

MAX_RUNS = 10_000
MAX_PHASES = 1_000
"""Rounds + 1 of a run (and its trainings)."""
MAX_EMOTIONS = 64
MAX_JSON_CHARS = 16 * 2**20
"""Per JSON string; a whole version-1 run of the paper's sweep is about 0.1 MB."""

_STR = h5py.string_dtype("utf-8")
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


# ------------------------------------------------------------------------------------- reading
def read_experiment_results(path: str | Path) -> ExperimentResults:
    """An experiment results file, validated (and migrated from version 1); see the module docstring."""
    name = str(path)
    file = Path(name)
    if not file.exists():
        raise SessionFileError(f"{name}: no such file")
    if file.is_dir():
        raise SessionFileError(f"{name}: is a directory, expected an experiment results file")
    try:
        with file.open("rb") as handle:
            signature = handle.read(len(_HDF5_SIGNATURE))
    except OSError as error:
        raise SessionFileError(f"{name}: cannot read ({error.strerror})") from None
    if signature != _HDF5_SIGNATURE:
        raise SessionFileError(f"{name}: not a vad experiment results file (not HDF5)")
    try:
        with h5py.File(file, "r") as handle:
            from vadcli.session.io import audit_file

            audit_file(handle, name)
            return _read(handle, name)
    except SessionFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RecursionError) as error:
        raise SessionFileError(f"{name}: unreadable or truncated HDF5 file ({_first_line(error)})") from None


def _first_line(error: Exception) -> str:
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def _read(handle: h5py.File, label: str) -> ExperimentResults:
    where = f"{label}:/"
    if S.ATTR_FORMAT not in handle.attrs:
        raise SessionFileError(f"{label}: not a vad experiment results file (no '{S.ATTR_FORMAT}' attribute)")
    found = _attr_str(handle, S.ATTR_FORMAT, where)
    if found != S.RESULTS_FORMAT_NAME:
        raise SessionFileError(f"{label}: not a vad experiment results file (format {found[:40]!r})")
    version = _attr_int(handle, S.ATTR_FORMAT_VERSION, where)
    if version > S.RESULTS_FORMAT_VERSION:
        raise SessionFileError(
            f"{label}: results format version {version} is newer than this vad reads "
            f"({S.RESULTS_FORMAT_VERSION}); upgrade vad"
        )
    if version < 1:
        raise SessionFileError(f"{label}: results format version {version} is not supported")
    settings = migrate_settings(_attr_json(handle, S.ATTR_SETTINGS, where), f"{where}@{S.ATTR_SETTINGS}")
    sweeps = _attr_json(handle, S.ATTR_SWEEPS, where, default=[])
    if not isinstance(sweeps, list) or not all(isinstance(s, dict) for s in sweeps):
        raise SessionFileError(f"{where}@{S.ATTR_SWEEPS}: expected a JSON list of objects")
    created = _attr_str(handle, S.ATTR_CREATED_AT, where, default=now_iso())
    read_run = _read_run_v1 if version == 1 else _read_run
    results: dict[str, RunResult] = {}
    runs = _member(handle, S.RUNS, where, h5py.Group, required=False)
    if runs is not None:
        if len(runs) > MAX_RUNS:
            raise SessionFileError(f"{label}:/{S.RUNS}: {len(runs)} runs, more than the {MAX_RUNS} read")
        for group_name in runs:
            run_where = f"{label}:/{S.RUNS}/{group_name}"
            group = _member(runs, group_name, run_where, h5py.Group)
            result = read_run(group, run_where)
            if S.run_group(result.key) != group_name:
                raise SessionFileError(
                    f"{run_where}: holds run {result.key!r} (expected in group {S.run_group(result.key)!r})"
                )
            results[result.key] = result
    return ExperimentResults(
        settings=settings,
        results={key: results[key] for key in sorted(results)},
        sweeps=tuple(sweeps),
        created_at=created,
    )


def migrate_settings(settings: Any, where: str) -> dict[str, Any]:
    """The sweep's settings in the current layout: version 1 kept α and the iteration caps at the top
    level (``schema.V1_PLAN_SETTINGS``); they now live under ``plan``, with ``plan_with`` "first" (an
    ensemble's member 0 planned alone: the only way there was then)."""
    if not isinstance(settings, dict):
        raise SessionFileError(f"{where}: expected a JSON object of settings")
    values = dict(settings)
    flat = {name: values.pop(name) for name in S.V1_PLAN_SETTINGS if name in values}
    if flat:
        if "plan" in values:
            raise SessionFileError(f"{where}: holds {sorted(flat)} both at the top level and under 'plan'")
        values["plan"] = {**flat, "plan_with": "first"}
    return values


def _read_run(group: h5py.Group, where: str) -> RunResult:
    emotion_names = _attr_json(group, S.RUN_EMOTION_NAMES, where)
    if not isinstance(emotion_names, list) or not 0 < len(emotion_names) <= MAX_EMOTIONS:
        raise SessionFileError(f"{where}@{S.RUN_EMOTION_NAMES}: expected a list of 1 to {MAX_EMOTIONS} names")
    queries = _dataset(group, S.RUN_QUERIES, where, "i", (None,))
    phases = len(queries)
    per_emotion = _member(group, S.PER_EMOTION, where, h5py.Group)
    data = {
        "key": _attr_str(group, S.RUN_KEY, where),
        "method": _attr_str(group, S.RUN_METHOD, where),
        "emotions": _attr_int(group, S.RUN_EMOTIONS, where),
        "seed": _attr_int(group, S.RUN_SEED, where),
        "settings": migrate_settings(_attr_json(group, S.RUN_SETTINGS, where), f"{where}@{S.RUN_SETTINGS}"),
        "emotion_names": emotion_names,
        "queries": [int(q) for q in queries],
        "chance": _attr_json(group, S.RUN_CHANCE, where),
        "metrics": {m: _curve(_dataset(group, m, where, "f", (phases,))) for m in S.CURVE_METRICS},
        "per_emotion": {
            metric: dict(
                zip(
                    (str(n) for n in emotion_names),
                    (
                        _curve(row)
                        for row in _dataset(
                            per_emotion, metric, f"{where}/{S.PER_EMOTION}", "f", (len(emotion_names), phases)
                        )
                    ),
                    strict=True,
                )
            )
            for metric in S.EMOTION_METRICS
        },
        "phases": _json_rows(group, S.RUN_PHASES, where, phases),
        "training": _json_rows(group, S.RUN_TRAINING, where, None),
        "timings": _attr_json(group, S.RUN_TIMINGS, where),
        "worker": _attr_json(group, S.RUN_WORKER, where),
        "tool_version": _attr_str(group, S.RUN_TOOL_VERSION, where),
    }
    return RunResult.from_dict(data, where)


def _read_run_v1(group: h5py.Group, where: str) -> RunResult:
    """Version 1: the whole run is the JSON string dataset ``result`` (the datasets beside it are copies)."""
    dataset = _member(group, S.V1_RESULT, where, h5py.Dataset)
    if dataset.shape != () or dataset.dtype.kind not in "OSU":
        raise SessionFileError(f"{where}/{S.V1_RESULT}: expected one string")
    data = _parse_json(dataset[()], f"{where}/{S.V1_RESULT}")
    if isinstance(data, dict) and "settings" in data:
        data["settings"] = migrate_settings(data["settings"], f"{where}/{S.V1_RESULT}: settings")
    return RunResult.from_dict(data, f"{where}/{S.V1_RESULT}")


# ---------------------------------------------------------------------------- bounded accessors
def _member(group: h5py.Group, name: str, where: str, kind: type, *, required: bool = True) -> Any:
    """``group[name]`` if it is a ``kind`` stored in this file (no soft or external links)."""
    link = group.get(name, getlink=True)
    if link is None:
        if not required:
            return None
        noun = "group" if kind is h5py.Group else "dataset"
        raise SessionFileError(f"{where}: missing {noun} {name!r}")
    if not isinstance(link, h5py.HardLink):
        raise SessionFileError(f"{where}/{name}: a link, not stored in this file")
    member = group[name]
    if not isinstance(member, kind):
        raise SessionFileError(f"{where}/{name}: expected a {'group' if kind is h5py.Group else 'dataset'}")
    return member


def _dataset(
    group: h5py.Group, name: str, where: str, kind: str, shape: tuple[int | None, ...]
) -> np.ndarray:
    """A numeric dataset (``kind`` "i": integers, "f": numbers) of ``shape`` (None: up to MAX_PHASES)."""
    dataset = _member(group, name, where, h5py.Dataset)
    found = dataset.shape
    fits = len(found) == len(shape) and all(
        (n == want) if want is not None else (0 < n <= MAX_PHASES)
        for n, want in zip(found, shape, strict=True)
    )
    if not fits:
        expected = ", ".join(f"R <= {MAX_PHASES}" if n is None else str(n) for n in shape)
        raise SessionFileError(f"{where}/{name}: shape {found}, expected ({expected})")
    allowed = "iu" if kind == "i" else "iuf"
    if dataset.dtype.kind not in allowed:
        noun = "integers" if kind == "i" else "numbers"
        raise SessionFileError(f"{where}/{name}: dtype {dataset.dtype}, expected {noun}")
    return np.asarray(dataset[()])


def _curve(values: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(values, dtype=np.float64)]


def _json_rows(group: h5py.Group, name: str, where: str, rows: int | None) -> list[Any]:
    dataset = _member(group, name, where, h5py.Dataset)
    count = dataset.shape[0] if len(dataset.shape) == 1 else -1
    if count < 0 or count > MAX_PHASES or (rows is not None and count != rows):
        expected = f"({rows},)" if rows is not None else f"(K,) with K <= {MAX_PHASES}"
        raise SessionFileError(f"{where}/{name}: shape {dataset.shape}, expected {expected}")
    if dataset.dtype.kind not in "OSU":
        raise SessionFileError(f"{where}/{name}: dtype {dataset.dtype}, expected strings")
    return [_parse_json(text, f"{where}/{name}[{i}]") for i, text in enumerate(dataset[()])]


def _attr(obj: h5py.HLObject, name: str, where: str) -> Any:
    if name not in obj.attrs:
        raise SessionFileError(f"{where}: missing attribute {name!r}")
    if obj.attrs.get_id(name).shape not in ((), None):
        raise SessionFileError(f"{where}@{name}: expected one value, found an array")
    return obj.attrs[name]


def _attr_str(obj: h5py.HLObject, name: str, where: str, default: str | None = None) -> str:
    if default is not None and name not in obj.attrs:
        return default
    value = _attr(obj, name, where)
    return _text(value, f"{where}@{name}", f"a string, got {type(value).__name__}")


def _text(raw: Any, where: str, expected: str) -> str:
    """``raw`` (str or UTF-8 bytes) as text of at most MAX_JSON_CHARS characters; else one line."""
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise SessionFileError(f"{where}: not UTF-8 text") from None
    if not isinstance(raw, str):
        raise SessionFileError(f"{where}: expected {expected}")
    if len(raw) > MAX_JSON_CHARS:
        raise SessionFileError(f"{where}: longer than {MAX_JSON_CHARS} characters")
    return raw


def _attr_int(obj: h5py.HLObject, name: str, where: str) -> int:
    value = _attr(obj, name, where)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SessionFileError(f"{where}@{name}: expected a whole number, got {str(value)[:40]!r}")
    return int(value)


def _attr_json(obj: h5py.HLObject, name: str, where: str, default: Any = None) -> Any:
    if default is not None and name not in obj.attrs:
        return default
    return _parse_json(_attr_str(obj, name, where), f"{where}@{name}")


def _parse_json(raw: Any, where: str) -> Any:
    text = _text(raw, where, "a JSON string")
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise SessionFileError(f"{where}: not valid JSON ({error.msg} at character {error.pos})") from None
    except RecursionError:
        raise SessionFileError(f"{where}: JSON nested too deeply") from None


# ------------------------------------------------------------------------------------- writing
def write_experiment_results(path: str | Path, contents: ExperimentResults) -> None:
    """Write the whole results file atomically (temp file + rename), in the current format version.

    The HDF5 file is built in memory and then written as bytes, so a full disk is one plain error and
    the earlier file stays whole (HDF5 failing inside its own writes could crash the process)."""
    buffer = io.BytesIO()
    with h5py.File(buffer, "w", track_order=True) as handle:
        handle.attrs[S.ATTR_FORMAT] = S.RESULTS_FORMAT_NAME
        handle.attrs[S.ATTR_FORMAT_VERSION] = S.RESULTS_FORMAT_VERSION
        handle.attrs[S.ATTR_FORMAT_MINOR] = S.RESULTS_FORMAT_MINOR
        handle.attrs[S.ATTR_TOOL_VERSION] = __version__
        handle.attrs[S.ATTR_CREATED_AT] = contents.created_at
        handle.attrs[S.ATTR_UPDATED_AT] = now_iso()
        handle.attrs[S.ATTR_SETTINGS] = json.dumps(dict(contents.settings), sort_keys=True)
        handle.attrs[S.ATTR_SWEEPS] = json.dumps([dict(s) for s in contents.sweeps])
        runs = handle.create_group(S.RUNS)
        for key in sorted(contents.results):
            _write_run(runs.create_group(S.run_group(key)), contents.results[key])
    replace_with_bytes(path, buffer.getvalue())


def _write_run(group: h5py.Group, result: RunResult) -> None:
    data = result.as_dict()
    attrs = group.attrs
    attrs[S.RUN_KEY] = result.key
    attrs[S.RUN_METHOD] = result.method
    attrs[S.RUN_EMOTIONS] = result.emotions
    attrs[S.RUN_SEED] = result.seed
    attrs[S.RUN_TOOL_VERSION] = result.tool_version
    attrs[S.RUN_WALL_TIME] = float(result.timings.total_s)
    for name in (S.RUN_SETTINGS, S.RUN_EMOTION_NAMES, S.RUN_CHANCE, S.RUN_TIMINGS, S.RUN_WORKER):
        attrs[name] = json.dumps(data[name], sort_keys=name == S.RUN_SETTINGS)
    group.create_dataset(S.RUN_QUERIES, data=np.asarray(result.queries, dtype=np.int64))
    for metric in S.CURVE_METRICS:
        group.create_dataset(metric, data=_values(result.metrics[metric]))
    per_emotion = group.create_group(S.PER_EMOTION)
    for metric in S.EMOTION_METRICS:
        rows = [_values(result.per_emotion[metric][name]) for name in result.emotion_names]
        per_emotion.create_dataset(metric, data=np.stack(rows))
    for name in (S.RUN_PHASES, S.RUN_TRAINING):
        group.create_dataset(
            name, data=np.array([json.dumps(r) for r in data[name]], dtype=object), dtype=_STR
        )


def _values(curve: Sequence[float | None]) -> np.ndarray:
    return np.asarray([np.nan if v is None else v for v in curve], dtype=np.float64)
