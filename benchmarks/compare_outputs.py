"""Before/after check: the same commands from two source trees, every HDF5 dataset and attribute compared.

    python benchmarks/compare_outputs.py --before /tmp/base --after . [--keep DIR]

Runs ``vad say``, ``vad query`` (untrained network, 3 restarts a query), ``vad generate`` (the shipped
default model, several targets and tasks) and ``vad label --simulated`` with each tree on PYTHONPATH, in
an empty folder each, then compares the files: ``np.array_equal`` on every dataset (NaN equal to NaN),
equality on every attribute; JSON texts (in attributes or string datasets) are compared as JSON
without the keys that change from run to run (``VOLATILE``: timestamps, wall times, session ids,
versions). Prints one line per file and each difference with its size; exits 1 when any file differs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np

VOLATILE = {"created_at", "session_id", "tool_version", "time", "wall_time_s", "git_commit"}
"""Attributes and JSON keys (at any depth of a JSON text) that change from run to run: not compared."""

COMMANDS: list[tuple[str, list[str]]] = [
    ("say.h5", ["say", "Great weather today!", "-q", "-o", "say.h5", "--task-seed", "3"]),
    (
        "say_sad.h5",
        ["say", "I lost my keys again.", "-q", "-o", "say_sad.h5", "--start", "900", "--dust", "200"],
    ),
    ("query.h5", ["query", "--batch", "6", "-q", "-o", "query.h5", "--seed", "1"]),
    ("query_small.h5", ["query", "--batch", "2", "-q", "-o", "query_small.h5", "--seed", "0"]),
    ("labels.h5", ["label", "query.h5", "--simulated", "-q", "-o", "labels.h5"]),
    (
        "generate.h5",
        ["generate", "--model", "{model}", "--emotion", "joy", "--tasks", "3", "-q", "-o", "generate.h5"],
    ),
    (
        "generate_vad.h5",
        [
            *("generate", "--model", "{model}", "--vad", "-0.8,0.6,-0.4", "--task-seed", "5"),
            *("--tasks", "4", "-q", "-o", "generate_vad.h5"),
        ],
    ),
]


def run_all(tree: Path, folder: Path) -> dict[str, str]:
    """Run every command with ``tree`` on PYTHONPATH in ``folder``; file name -> error text ('' if ok)."""
    folder.mkdir(parents=True, exist_ok=True)
    model = "model.h5"
    shutil.copyfile(tree / "vadcli" / "data" / "default_models" / "vacuumbot.h5", folder / model)
    env = dict(os.environ, PYTHONPATH=str(tree))
    errors = {}
    for name, arguments in COMMANDS:
        argv = [sys.executable, "-m", "vadcli", *[a.replace("{model}", model) for a in arguments]]
        done = subprocess.run(argv, cwd=folder, env=env, capture_output=True, text=True, check=False)
        errors[name] = "" if done.returncode == 0 else f"exit {done.returncode}: {done.stderr.strip()[-300:]}"
    return errors


def _without_volatile(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_volatile(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_without_volatile(v) for v in value]
    return value


def _as_json(value: Any) -> Any:
    """The JSON text(s) in ``value`` without volatile keys, or None if it is not JSON."""
    texts = np.asarray(value)
    if texts.dtype.kind not in "SUO":
        return None
    try:
        items = [t.decode() if isinstance(t, bytes) else str(t) for t in texts.ravel().tolist()]
        return [_without_volatile(json.loads(t)) for t in items]
    except (ValueError, UnicodeDecodeError):
        return None


def _equal(a: Any, b: Any) -> bool:
    json_a, json_b = _as_json(a), _as_json(b)
    if json_a is not None and json_b is not None:
        return bool(json_a == json_b)
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _describe(a: Any, b: Any) -> str:
    json_a, json_b = _as_json(a), _as_json(b)
    if json_a is not None and json_b is not None:
        return _json_difference(json_a, json_b)
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype.kind not in "fiu" or b.dtype.kind not in "fiu":
        text_a, text_b = repr(a.tolist())[:120], repr(b.tolist())[:120]
        return f"{text_a} != {text_b}"
    differ = ~((a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a == b)
    gap = np.abs(a.astype(np.float64) - b.astype(np.float64))
    scale = np.maximum(np.abs(a.astype(np.float64)), 1e-300)
    return (
        f"{int(differ.sum())} of {a.size} values differ, max |diff| {np.nanmax(gap):.3g}, "
        f"max relative {np.nanmax(gap / scale):.3g}"
    )


def _json_difference(a: Any, b: Any, where: str = "") -> str:
    """The first place where two JSON values differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return _json_difference(a.get(key), b.get(key), f"{where}.{key}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                return _json_difference(x, y, f"{where}[{index}]")
    return f"JSON {where or '.'}: {repr(a)[:80]} != {repr(b)[:80]}"


def compare_files(before: Path, after: Path) -> list[str]:
    """Every difference between two HDF5 files (datasets, attributes, layout), one line each."""
    differences: list[str] = []
    with h5py.File(before, "r") as a, h5py.File(after, "r") as b:
        names_a: list[str] = []
        names_b: list[str] = []
        a.visit(names_a.append)
        b.visit(names_b.append)
        if sorted(names_a) != sorted(names_b):
            differences.append(f"layout: {sorted(set(names_a) ^ set(names_b))[:10]}")
        for name in ["/", *sorted(set(names_a) & set(names_b))]:
            node_a, node_b = a[name], b[name]
            datasets = isinstance(node_a, h5py.Dataset) and isinstance(node_b, h5py.Dataset)
            datasets = datasets and name.rsplit("/", 1)[-1] not in VOLATILE
            if datasets and not _equal(node_a[()], node_b[()]):
                differences.append(f"dataset {name}: {_describe(node_a[()], node_b[()])}")
            for key in sorted(set(node_a.attrs) | set(node_b.attrs)):
                if key in VOLATILE:
                    continue
                if key not in node_a.attrs or key not in node_b.attrs:
                    differences.append(f"attribute {name}@{key}: only in one file")
                elif not _equal(node_a.attrs[key], node_b.attrs[key]):
                    differences.append(
                        f"attribute {name}@{key}: {_describe(node_a.attrs[key], node_b.attrs[key])}"
                    )
    return differences


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, default=Path("/tmp/base"))
    parser.add_argument("--after", type=Path, default=Path(__file__).resolve().parent.parent)
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the files in")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        root = arguments.keep or Path(scratch)
        folders = {"before": root / "before", "after": root / "after"}
        errors = {
            side: run_all(tree.resolve(), folders[side])
            for side, tree in (("before", arguments.before), ("after", arguments.after))
        }
        failed = False
        for name, _ in COMMANDS:
            problems = [f"{side}: {errors[side][name]}" for side in folders if errors[side][name]]
            if not problems:
                problems = compare_files(folders["before"] / name, folders["after"] / name)
            failed |= bool(problems)
            print(f"{name}: {'identical' if not problems else f'{len(problems)} differences'}")
            for line in problems[:40]:
                print(f"    {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
