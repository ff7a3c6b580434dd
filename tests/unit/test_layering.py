"""The layering of the code, held by reading every import (module level and inside functions).

Layers, lowest first; a module may import its own layer and the ones below, never one above:

0. base: ``vadcli`` itself, ``errors``, ``types``, ``defaults``, ``seeding``, ``atomic``, ``console``
1. data and mathematics: ``vadcli.session``, ``robots``, ``lexicon``, ``vadcli.queries``
2. engines: ``vadcli.model``, ``vadcli.optim``, ``vadcli.sim``, ``vadcli.render``, ``vadcli.registry``,
   ``vadcli.executors``
3. seams: ``vadcli.planning``, ``vadcli.evaluation``, ``vadcli.exports``, ``vadcli.labeller``,
   ``vadcli.teachers``
4. commands: ``vadcli.commands``, ``vadcli.default_models``, ``vadcli.experiment_plot``
5. interfaces: ``vadcli.api``, the CLI modules (``vadcli.cli*``, ``vadcli.__main__``)

Stricter rules on top: robots import nothing from vadcli but ``types`` and ``errors``; the session layer
and the types import only numpy, h5py and the standard library from outside vadcli; commands never
import the CLI; and importing the CLI imports nothing heavy (torch, casadi, h5py, numpy, transformers).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPOSITORY

ROOT = REPOSITORY
PACKAGES = ("vadcli", "robots", "lexicon")
LAYERS: tuple[tuple[str, ...], ...] = (
    ("vadcli", "vadcli.errors", "vadcli.types", "vadcli.defaults", "vadcli.seeding", "vadcli.atomic",
     "vadcli.console"),
    ("vadcli.session", "robots", "lexicon", "vadcli.queries"),
    ("vadcli.model", "vadcli.optim", "vadcli.sim", "vadcli.render", "vadcli.registry", "vadcli.executors"),
    ("vadcli.planning", "vadcli.evaluation", "vadcli.exports", "vadcli.labeller", "vadcli.teachers"),
    ("vadcli.commands", "vadcli.default_models", "vadcli.experiment_plot", "vadcli.study"),
    ("vadcli.api", "vadcli.cli", "vadcli.cli_common", "vadcli.cli_eval", "vadcli.cli_lexicon",
     "vadcli.cli_lm", "vadcli.cli_export", "vadcli.cli_model", "vadcli.cli_study", "vadcli.__main__"),
)  # fmt: skip


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports() -> list[tuple[str, str, int]]:
    """(importing module, imported module, line) for every import of a project module."""
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            source = module_name(path)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    targets = [node.module]
                elif isinstance(node, ast.Import):
                    targets = [alias.name for alias in node.names]
                else:
                    continue
                found.extend((source, t, node.lineno) for t in targets)
    return found


def layer(module: str) -> int | None:
    """The layer of a project module (the longest matching prefix wins); None for other modules."""
    best: tuple[int, int] | None = None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            matches = module == prefix or module.startswith(prefix + ".")
            if matches and (best is None or len(prefix) > best[0]):
                best = (len(prefix), index)
    return None if best is None else best[1]


def test_every_project_module_has_a_layer() -> None:
    modules = {source for source, _, _ in imports()}
    assert len(modules) > 60
    assert sorted(m for m in modules if layer(m) is None) == []


def test_nothing_imports_upwards() -> None:
    upward = []
    for source, target, line in imports():
        low, high = layer(source), layer(target)
        if high is not None and low is not None and high > low:
            upward.append(f"{source}:{line} imports {target} (layer {low} -> {high})")
    assert upward == []


def test_robots_import_only_types_and_errors_from_vadcli() -> None:
    bad = [
        f"{source}:{line} imports {target}"
        for source, target, line in imports()
        if source.startswith("robots")
        and target.startswith("vadcli")
        and target not in ("vadcli.types", "vadcli.errors")
    ]
    assert bad == []


def test_the_session_layer_and_types_import_only_numpy_h5py_and_the_standard_library() -> None:
    allowed_outside = {"numpy", "h5py"}
    bad = []
    for source, target, line in imports():
        if not (source.startswith("vadcli.session") or source == "vadcli.types"):
            continue
        top = target.split(".")[0]
        if top in PACKAGES:
            if layer(target) not in (0, 1) or target.startswith(("robots", "lexicon")):
                bad.append(f"{source}:{line} imports {target}")
        elif top not in allowed_outside and top not in sys.stdlib_module_names and top != "__future__":
            bad.append(f"{source}:{line} imports {target}")
    assert bad == []


def test_commands_never_import_the_cli() -> None:
    bad = [
        f"{source}:{line} imports {target}"
        for source, target, line in imports()
        if source.startswith("vadcli.commands")
        and (target.startswith("vadcli.cli") or target == "vadcli.api")
    ]
    assert bad == []


def test_the_rules_catch_an_upward_import() -> None:
    """The checker itself: a planner importing a command, or a robot importing the registry, is caught."""
    assert layer("vadcli.planning") == 3 and layer("vadcli.commands.query") == 4
    assert layer("vadcli.commands.query") > layer("vadcli.planning")  # type: ignore[operator]
    assert layer("robots.vacuumbot.model") == 1 and layer("vadcli.registry") == 2
    assert layer("vadcli.cli_eval") == 5 and layer("vadcli.cli") == 5


HEAVY = ("torch", "casadi", "h5py", "numpy", "transformers", "pymunk", "matplotlib", "textual")


@pytest.mark.parametrize(
    "argv",
    [
        ["query", "--robot", "wall-e", "-o", "x.h5"],
        ["say", "hello", "--robot=wall-e"],
        ["experiment", "-o", "x.h5", "--robot", "wall-e"],
        ["train", "--bogus"],
        ["--help"],
    ],
)
def test_usage_errors_and_help_come_before_any_heavy_import(argv: list[str], tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from vadcli.cli import main\n"
        "code = 0\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit as exit:\n"
        "    code = exit.code\n"
        f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "print('HEAVY', ','.join(heavy), 'CODE', code)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    line = next(line for line in result.stdout.splitlines() if line.startswith("HEAVY"))
    heavy, exit_code = line.split()[1], line.split()[-1]
    assert heavy == "CODE" or heavy == "", f"{argv}: imported {heavy}"
    expected = "0" if argv == ["--help"] else "2"
    assert exit_code == expected, (argv, result.stderr)
    if argv != ["--help"]:
        errors = [x for x in result.stderr.splitlines() if x.startswith("error:")]
        assert len(errors) == 1 and "Traceback" not in result.stderr
