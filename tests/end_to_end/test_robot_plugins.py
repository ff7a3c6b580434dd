"""Bring your own robot: the example package of docs/robots.md, installed without network, used by `vad`.

The package's files are read out of docs/robots.md (each fenced block whose first line is
``# <path>``), so the page and this test cannot drift apart. "Installing" writes the files and the
``.dist-info`` folder that pip would write (``METADATA``, and ``entry_points.txt`` from the page's
``pyproject.toml``) into a temporary folder; `vad` runs in subprocesses with that folder on
``PYTHONPATH``, where ``importlib.metadata`` finds the ``vad.robots`` entry point. Broken plug-ins
are installed beside it and must fail with one line, never a traceback, and without hiding the
working robot.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import vadcli
from tests.helpers import REPOSITORY
from vadcli.registry import BUILT_IN
from vadcli.session.io import read_session

GUIDE = REPOSITORY / "docs" / "robots.md"
CONTRACT = REPOSITORY / "tests" / "integration" / "test_robot_contract.py"
ROBOT = "pointmass"

BROKEN_MODULE = """\
from vadcli.registry import RobotEntry

NOT_AN_ENTRY = 42


def make_entry():
    raise RuntimeError("the robot's settings file is missing")


MISNAMED = RobotEntry(name="someone-else", model="robots.toy:ToyRobot", planner="shooting")
NO_MODEL = RobotEntry(name="nomodel", model="brokenrobots:NoSuchClass", planner="shooting")
"""
BROKEN = {
    # entry point name: (its value, what the one-line error must say)
    "missing": ("brokenrobots_not_installed:ENTRY", "No module named 'brokenrobots_not_installed'"),
    "notentry": ("brokenrobots:NOT_AN_ENTRY", "not a RobotEntry"),
    "raising": ("brokenrobots:make_entry", "the robot's settings file is missing"),
    "misnamed": ("brokenrobots:MISNAMED", "named 'someone-else'"),
    "nomodel": ("brokenrobots:NO_MODEL", "NoSuchClass"),
}


# ------------------------------------------------------------------------------------ installing
def guide_files() -> dict[str, str]:
    """The example package as docs/robots.md prints it: path -> text."""
    text = GUIDE.read_text(encoding="utf-8")
    files = {}
    for body in re.findall(r"^```(?:python|toml)\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL):
        first = body.splitlines()[0]
        if re.fullmatch(r"# [\w/]+\.(py|toml)", first):
            files[first[2:]] = body
    return files


def install(root: Path, files: dict[str, str], name: str, version: str, entry_points: dict[str, str]) -> None:
    """Write a package's files and the dist-info folder pip writes for it."""
    for path, text in files.items():
        target = root / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text, encoding="utf-8")
    info = root / f"{name}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = "".join(f"{point} = {value}\n" for point, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[vad.robots]\n{lines}")


def install_guide_example(root: Path) -> None:
    files = guide_files()
    project = tomllib.loads(files.pop("pyproject.toml"))["project"]
    points = project["entry-points"]["vad.robots"]
    install(root, files, project["name"], project["version"], points)


@pytest.fixture(scope="module")
def roots(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the example package's folder, the broken plug-ins' folder)."""
    example = tmp_path_factory.mktemp("example-robot")
    install_guide_example(example)
    broken = tmp_path_factory.mktemp("broken-robots")
    points = {point: value for point, (value, _) in BROKEN.items()}
    install(broken, {"brokenrobots/__init__.py": BROKEN_MODULE}, "brokenrobots", "0.1.0", points)
    return example, broken


def vad(
    arguments: Sequence[str], paths: Sequence[Path], cwd: Path, *, module: str = "vadcli"
) -> subprocess.CompletedProcess[str]:
    """``python -m vadcli ARGUMENTS`` with ``paths`` (installed packages) first on PYTHONPATH."""
    environment = dict(os.environ)
    inherited = [p for p in environment.get("PYTHONPATH", "").split(os.pathsep) if p]
    source = str(Path(vadcli.__file__).resolve().parents[1])  # the vad these tests import
    environment["PYTHONPATH"] = os.pathsep.join([*map(str, paths), *inherited, source])
    return subprocess.run(
        [sys.executable, "-m", module, *arguments],
        cwd=cwd,
        env=environment,
        capture_output=True,
        text=True,
        timeout=300,
    )


def one_line_error(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode != 0, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.stderr
    return lines[0]


def example_model() -> ModuleType:
    """The page's ``myrobot/model.py`` as a module, imported under a private name (no sys.path change,
    so this process's registry never sees the plug-in)."""
    module = ModuleType("_vad_guide_example_model")
    source = guide_files()["myrobot/model.py"]
    exec(compile(source, f"{GUIDE.name}: myrobot/model.py", "exec"), module.__dict__)
    return module


# ------------------------------------------------------------------------------------- the page
def test_the_guide_prints_a_complete_package() -> None:
    files = guide_files()
    assert sorted(files) == ["myrobot/__init__.py", "myrobot/model.py", "pyproject.toml"]
    project = tomllib.loads(files["pyproject.toml"])["project"]
    assert project["entry-points"] == {"vad.robots": {ROBOT: "myrobot:ENTRY"}}
    # The short snippet of §3 is the example's own entry-point table.
    text = GUIDE.read_text(encoding="utf-8")
    assert f'[project.entry-points."vad.robots"]\n{ROBOT} = "myrobot:ENTRY"\n```' in text
    assert "ENTRY = RobotEntry(" in files["myrobot/__init__.py"]
    assert f'model="myrobot.model:{example_model().PointMass.__name__}"' in files["myrobot/__init__.py"]


# ----------------------------------------------------------------------------- vad on the plug-in
@pytest.fixture(scope="module")
def queried(roots: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``vad query`` for the installed robot (the broken plug-ins installed beside it)."""
    folder = tmp_path_factory.mktemp("query")
    arguments = ["query", "--robot", ROBOT, "--batch", "2", "--base-iterations", "20"]
    arguments += ["--style-iterations", "20", "--quiet", "-o", "out.h5"]
    result = vad(arguments, roots, folder)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    return folder / "out.h5"


def test_vad_query_plans_for_the_installed_robot(queried: Path) -> None:
    model = example_model()
    robot = model.PointMass()
    session = read_session(queried)
    assert session.robot == ROBOT
    assert dict(session.robot_spec) == robot.spec.as_dict()
    assert len(session.trajectories) == 2
    for item in session.trajectories:
        trajectory = item.trajectory
        robot.validate_task(trajectory.task)
        assert trajectory.states.shape == (model.STEPS + 1, 4)
        assert trajectory.controls.shape == (model.STEPS, 2)
        assert item.features.shape == (model.STEPS, len(robot.spec.feature_names))
        np.testing.assert_allclose(item.features, robot.features(trajectory))
        assert item.origin == "query" and item.seed >= 0
        solve = trajectory.solve
        assert solve is not None and solve.status and solve.iterations > 0
        assert solve.success and robot.success_error(trajectory) <= 0.0
        assert trajectory.target is not None
    assert session.trajectories[0].trajectory.task != session.trajectories[1].trajectory.task
    assert [entry["command"] for entry in session.history] == ["query"]


def test_vad_info_reads_the_file(queried: Path, roots: tuple[Path, Path]) -> None:
    result = vad(["info", "--json", queried.name], roots, queried.parent)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["robot"] == ROBOT and summary["trajectories"] == 2
    assert summary["solver"]["success"] == 2 and summary["solver"]["failed"] == 0


def test_an_unknown_robot_lists_the_installed_ones(roots: tuple[Path, Path], tmp_path: Path) -> None:
    line = one_line_error(vad(["query", "--robot", "wall-e", "-o", "out.h5"], roots, tmp_path))
    assert "unknown robot 'wall-e'" in line
    known = line.split("known robots: ", 1)[1].split(", ")
    assert known == sorted([*(entry.name for entry in BUILT_IN), ROBOT, *BROKEN])
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_a_broken_plugin_fails_with_one_line(name: str, roots: tuple[Path, Path], tmp_path: Path) -> None:
    arguments = ["query", "--robot", name, "--batch", "1", "--quiet", "-o", "out.h5"]
    result = vad(arguments, roots, tmp_path)
    line = one_line_error(result)
    assert result.returncode == 2
    assert f"robot {name!r}" in line and BROKEN[name][1] in line, line
    assert not (tmp_path / "out.h5").exists()


def test_the_contract_tests_pass_for_the_installed_robot(roots: tuple[Path, Path]) -> None:
    """docs/robots.md §4: the contract tests pick up an installed robot, selected by its name."""
    example, _ = roots
    arguments = [str(CONTRACT), "-k", ROBOT, "-q", "-p", "no:cacheprovider"]
    result = vad(arguments, [example], REPOSITORY, module="pytest")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    tests = len(re.findall(r"^def test_", CONTRACT.read_text(encoding="utf-8"), flags=re.MULTILINE))
    assert re.search(rf"\b{tests} passed\b", result.stdout), result.stdout[-2000:]
    assert "failed" not in result.stdout and "skipped" not in result.stdout
