"""Tasks from command-line values, through each robot's registry entry (real solves, real files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPOSITORY, one_line_error, vad
from vadcli.registry import entry_for
from vadcli.session.io import read_session

CASSIE_MODEL = str(REPOSITORY / "vadcli" / "data" / "default_models" / "cassie.h5")
VACUUMBOT_MODEL = CASSIE_MODEL.replace("cassie.h5", "vacuumbot.h5")


def test_cassie_goal_and_cones_make_the_task_that_is_solved(tmp_path: Path) -> None:
    out = tmp_path / "joy.h5"
    result = vad(
        "generate", "--model", CASSIE_MODEL, "--emotion", "joy", "--goal", "2,1",
        "--cones", "0.7,0.2 1.4,1.6", "-o", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr.decode()
    item = read_session(out).trajectories[0]
    params = item.trajectory.task.params
    assert params["goal"] == [2.0, 1.0] and params["cones"] == [[0.7, 0.2], [1.4, 1.6]]
    assert item.trajectory.solve is not None and item.trajectory.solve.success
    assert np.linalg.norm(item.trajectory.states[-1, :2] - np.array([2.0, 1.0])) <= 0.05 + 1e-9


def test_vacuumbot_start_and_dust_make_the_task(tmp_path: Path) -> None:
    out = tmp_path / "said.h5"
    result = vad("say", "calm", "--start", "150", "--dust", "650", "-o", str(out), "--quiet")
    assert result.returncode == 0, result.stderr.decode()
    params = read_session(out).trajectories[0].trajectory.task.params
    assert params == {"start_x": 150.0, "dust_x": 650.0}


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("say", "hi", "--robot", "cassie", "--start", "1", "--dust", "2"), ("--start", "cassie", "--goal")),
        (("generate", "--model", CASSIE_MODEL, "--emotion", "joy", "--start", "1", "--dust", "5",
          "-o", "x.h5"), ("not a task option of robot cassie",)),
        (("say", "hi", "--start", "100"), ("missing --dust",)),
        (("say", "hi", "--robot", "cassie", "--goal", "2,1,3", "--cones", "1,1"), ("--goal needs X,Y",)),
        (("say", "hi", "--robot", "cassie", "--goal", "2,x", "--cones", "1,1"), ("--goal needs numbers",)),
        (("say", "hi", "--robot", "cassie", "--model", VACUUMBOT_MODEL), ("contradicts the model",)),
        (("query", "--robot", "wall-e", "-o", "x.h5"), ("unknown robot 'wall-e'", "vacuumbot")),
    ],
)  # fmt: skip
def test_task_option_mistakes_are_one_line_errors(args: tuple[str, ...], fragments: tuple[str, ...]) -> None:
    one_line_error(vad(*args), *fragments)


def test_task_options_are_declared_by_the_registry_entries() -> None:
    assert [o.flag for o in entry_for("vacuumbot").task_options] == ["start", "dust"]
    assert [o.flag for o in entry_for("cassie").task_options] == ["goal", "cones"]
    assert entry_for("toy").task_options == ()
    assert entry_for("toy").make_task({}) is None
    task = entry_for("cassie").make_task({"goal": "2,1", "cones": "0.7,0.2,1.4,1.6"}, seed=5)
    assert task is not None and task.seed == 5 and task.params["cones"][1] == [1.4, 1.6]


def test_any_task_option_can_be_typed_as_name_equals_value(tmp_path: Path) -> None:
    out = tmp_path / "said.h5"
    result = vad("say", "calm", "--task", "start=150", "--task", "dust=650", "-o", str(out), "--quiet")
    assert result.returncode == 0, result.stderr.decode()
    assert read_session(out).trajectories[0].trajectory.task.params == {"start_x": 150.0, "dust_x": 650.0}
    one_line_error(vad("say", "calm", "--task", "start150"), "--task needs NAME=VALUE")
    one_line_error(vad("say", "calm", "--start", "1", "--task", "start=2"), "given twice")
    one_line_error(vad("say", "calm", "--task", "speed=3"), "--speed: not a task option of robot vacuumbot")


def test_vad_robots_lists_each_registered_robot_with_its_parts() -> None:
    import json

    result = vad("robots", "--json")
    assert result.returncode == 0
    rows = {row["name"]: row for row in json.loads(result.stdout)["robots"]}
    assert {"vacuumbot", "cassie", "toy"} <= set(rows)
    assert rows["cassie"]["planner"] == "collocation" and rows["cassie"]["alpha_unit"] == 100.0
    assert [o["name"] for o in rows["vacuumbot"]["task_options"]] == ["start", "dust"]
    assert rows["vacuumbot"]["world"] and not rows["cassie"]["world"]
    assert rows["cassie"]["exporters"] == ["motion-csv", "pelvis-csv"]
