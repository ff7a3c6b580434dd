"""The Python API (vadcli.api): docs/api.md's worked example is executed here, then its results checked.

Real components throughout (the VacuumBot planner, the simulated human, training, HDF5 files), with
the small iteration caps the example uses.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lexicon import EVALUATION_EMOTIONS
from tests.helpers import REPOSITORY
from vadcli import api as vad
from vadcli.errors import (
    InvalidInputError,
    InvalidOptionError,
    OutputError,
    PreconditionError,
    SessionFileError,
    UnknownRobotError,
)
from vadcli.model.records import predict as network_predict
from vadcli.planning import PlanSettings
from vadcli.registry import load_robot
from vadcli.types import VAD, Trajectory

DOC = REPOSITORY / "docs" / "api.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.DOTALL | re.MULTILINE)


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, Any], Path]]:
    """The namespace after running every python block of docs/api.md in order, and its folder."""
    folder = tmp_path_factory.mktemp("api-example")
    blocks = python_blocks(DOC.read_text(encoding="utf-8"))
    namespace: dict[str, Any] = {"__name__": "api_example"}
    previous = os.getcwd()
    backend = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "Agg"
    os.chdir(folder)
    try:
        for number, block in enumerate(blocks, start=1):
            exec(compile(block, f"docs/api.md (python block {number})", "exec"), namespace)
    finally:
        os.chdir(previous)
        if backend is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = backend
    yield namespace, folder


def test_the_docs_have_a_worked_example_to_run() -> None:
    blocks = python_blocks(DOC.read_text(encoding="utf-8"))
    code = "\n".join(blocks)
    assert len(blocks) >= 5
    for step in (
        "vad.query(",
        "vad.label(",
        "vad.train(",
        "vad.generate(",
        "vad.labels(",
        "vad.trajectories(",
    ):
        assert step in code


def test_labels_are_the_simulated_humans_answers_in_the_vad_cube(
    example: tuple[dict[str, Any], Path],
) -> None:
    ns, _ = example
    table, l1 = ns["table"], ns["l1"]
    assert table.vad.shape == (10, 3)
    assert table.vad.dtype == np.float64
    assert np.all(np.isfinite(table.vad)) and np.all(np.abs(table.vad) <= 1.0)
    assert len(table) == 10 and sorted(table.index.tolist()) == list(range(10))
    robot = load_robot("vacuumbot")
    for row, index in enumerate(table.index):
        item = l1.trajectories[index]
        assert table.trajectory[row] == item.uid
        assert np.array_equal(table.vad[row], robot.perceive(item.trajectory).as_array())
    assert set(table.source.tolist()) == {"simulated"}
    assert set(table.labeller.tolist()) == {"simulated-human"}


def test_trajectory_arrays_have_the_documented_shapes(example: tuple[dict[str, Any], Path]) -> None:
    ns, _ = example
    arrays = vad.trajectories(ns["q1"])
    assert len(arrays) == 10
    for index, item in enumerate(arrays):
        steps = item.controls.shape[0]
        assert item.index == index
        assert item.states.shape == (steps + 1, len(item.state_names)) == (steps + 1, 6)
        assert item.controls.shape == (steps, len(item.control_names))
        assert item.dts.shape == (steps,) and np.all(item.dts > 0)
        assert item.times.shape == (steps + 1,) and item.times[0] == 0.0
        assert np.isclose(item.times[-1], item.dts.sum())
        assert item.features.shape == (steps, len(item.feature_names))
        assert item.target is not None and item.target.shape == (3,)
        assert item.origin == "query" and item.round == 0
        assert item.status != "" and item.success is not None
    # The arrays are copies: changing one changes no session.
    arrays[0].states[:] = 0.0
    assert not np.array_equal(vad.trajectories(ns["q1"])[0].states, arrays[0].states)


def test_the_trained_model_beats_the_untrained_network_on_its_labels(
    example: tuple[dict[str, Any], Path],
) -> None:
    ns, folder = example
    q1, l1, m1, table = ns["q1"], ns["l1"], ns["m1"], ns["table"]
    untrained = vad.untrained(seed=1)
    # untrained(seed=1) is the very network query(seed=1) optimised round 1 with.
    assert {item.model_hash for item in q1.trajectories} == {vad.model(untrained).sha256}
    trained = vad.predict(m1, l1)[table.index]
    before = vad.predict(untrained, l1)[table.index]
    trained_error = float(np.mean((trained - table.vad) ** 2))
    untrained_error = float(np.mean((before - table.vad) ** 2))
    assert trained_error < 0.5 * untrained_error
    assert ns["trained_error"] == pytest.approx(trained_error)
    assert ns["untrained_error"] == pytest.approx(untrained_error)
    # predict is the network's own prediction, whether given a session or its arrays.
    features = [item.features for item in l1.trajectories]
    assert np.array_equal(vad.predict(m1, l1), network_predict(m1.model, features))
    assert np.array_equal(vad.predict(m1, vad.trajectories(l1)), vad.predict(m1, folder / "l1.h5"))
    assert np.all(np.abs(trained) <= 1.0)


def test_model_arrays_are_the_stored_weights(example: tuple[dict[str, Any], Path]) -> None:
    ns, folder = example
    weights = ns["weights"]
    record = ns["m1"].model
    assert weights.method == "ours" and weights.robot == "vacuumbot"
    assert weights.sha256 == record.sha256
    assert set(weights.networks["vad"]) == set(record.networks["vad"])
    for name, array in weights.networks["vad"].items():
        assert np.array_equal(array, record.networks["vad"][name])
    assert weights.training["labels"] == 10
    assert vad.model(folder / "m1.h5").sha256 == record.sha256


def test_round_two_queries_come_from_the_files_of_round_one(example: tuple[dict[str, Any], Path]) -> None:
    ns, folder = example
    q2, m1 = ns["q2"], ns["m1"]
    assert len(q2.trajectories) == 10
    assert {item.round for item in q2.trajectories} == {1}
    assert {item.model_hash for item in q2.trajectories} == {m1.model.sha256}
    entry = q2.history[-1]
    assert entry["command"] == "query" and entry["argv"] == ["vadcli.api.query"]
    parents = entry["parents"]
    assert [p["path"] for p in parents] == ["l1.h5", "m1.h5"]
    for parent in parents:
        digest = hashlib.sha256((folder / parent["path"]).read_bytes()).hexdigest()
        assert parent["sha256"] == digest
        assert parent["session_id"] == vad.load(folder / parent["path"]).session_id
    assert ns["m2"].model.training["labels"] == 20


def test_generated_motions_are_for_the_emotion_and_task_asked_for(
    example: tuple[dict[str, Any], Path],
) -> None:
    ns, _ = example
    m2 = ns["m2"]
    (joy,) = vad.trajectories(ns["joy"])
    (sad,) = vad.trajectories(ns["sad"])
    assert joy.target is not None and sad.target is not None
    assert np.array_equal(joy.target, EVALUATION_EMOTIONS["joy"].as_array())
    assert joy.target_name == "joy" and joy.origin == "generate"
    assert np.array_equal(sad.target, [-0.8, -0.6, -0.9])
    assert sad.task == {"start_x": 100.0, "dust_x": 700.0} and sad.seed == -1
    assert {item.model_hash for item in (*ns["joy"].trajectories, *ns["sad"].trajectories)} == {
        m2.model.sha256
    }
    assert ns["joy"].history[-1]["parents"] == [{"path": "", "sha256": "", "session_id": m2.session_id}]


def test_saved_and_loaded_sessions_are_equal_bit_for_bit(example: tuple[dict[str, Any], Path]) -> None:
    ns, folder = example
    for name in ("q1", "l1", "m1"):
        memory, disk = ns[name], vad.load(folder / f"{name}.h5")
        assert disk.session_id == memory.session_id
        assert len(disk.trajectories) == len(memory.trajectories)
        for a, b in zip(vad.trajectories(memory), vad.trajectories(disk), strict=True):
            assert a.uid == b.uid and a.task == b.task and a.status == b.status
            for field in ("states", "controls", "dts", "times", "features", "target"):
                x, y = getattr(a, field), getattr(b, field)
                assert x.dtype == y.dtype == np.float64
                assert x.tobytes() == y.tobytes()
        la, lb = vad.labels(memory), vad.labels(disk)
        assert la.vad.tobytes() == lb.vad.tobytes()
        assert np.array_equal(la.trajectory, lb.trajectory) and np.array_equal(la.time, lb.time)
        if memory.model is not None:
            ma, mb = vad.model(memory), vad.model(disk)
            assert ma.sha256 == mb.sha256
            for key, array in ma.networks["vad"].items():
                assert array.tobytes() == mb.networks["vad"][key].tobytes()


def test_history_names_each_call_and_its_inputs(example: tuple[dict[str, Any], Path]) -> None:
    ns, folder = example
    labelled = vad.load(folder / "l1.h5")
    assert [entry["command"] for entry in labelled.history] == ["query", "label"]
    query_entry, label_entry = labelled.history
    assert query_entry["argv"] == ["vadcli.api.query"] and query_entry["parents"] == []
    assert query_entry["seed"] == 1 and query_entry["options"]["batch"] == 10
    assert label_entry["argv"] == ["vadcli.api.label"]
    assert label_entry["parents"] == [{"path": "", "sha256": "", "session_id": ns["q1"].session_id}]


def test_save_never_writes_over_a_file_the_session_was_made_from(
    example: tuple[dict[str, Any], Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    ns, folder = example
    monkeypatch.chdir(folder)
    before = (folder / "l1.h5").read_bytes()
    with pytest.raises(OutputError, match=re.escape("l1.h5: refusing to overwrite")):
        vad.save(ns["q2"], "l1.h5")
    assert (folder / "l1.h5").read_bytes() == before
    assert (
        vad.save(ns["q2"], "q2.h5") == Path("q2.h5") and vad.load("q2.h5").session_id == ns["q2"].session_id
    )


def test_csv_labels_from_a_file_path(example: tuple[dict[str, Any], Path], tmp_path: Path) -> None:
    ns, folder = example
    sheet = tmp_path / "answers.csv"
    sheet.write_text("trajectory,valence,arousal,dominance\n0,0.5,-0.25,1\n3,-1,0,0.125\n", encoding="utf-8")
    labelled = vad.label(folder / "q1.h5", csv=sheet, labeller="alice", quiet=True)
    table = vad.labels(labelled)
    assert np.array_equal(table.vad, [[0.5, -0.25, 1.0], [-1.0, 0.0, 0.125]])
    assert table.index.tolist() == [0, 3]
    assert set(table.source.tolist()) == {"csv"} and set(table.labeller.tolist()) == {"alice"}
    (parent,) = labelled.history[-1]["parents"]
    assert parent["path"] == str(folder / "q1.h5")
    assert parent["sha256"] == hashlib.sha256((folder / "q1.h5").read_bytes()).hexdigest()
    with pytest.raises(InvalidInputError, match="line 2"):
        sheet.write_text("trajectory,valence,arousal,dominance\n0,2,0,0\n", encoding="utf-8")
        vad.label(ns["q1"], csv=sheet, quiet=True)


def test_a_python_function_can_be_the_labeller(example: tuple[dict[str, Any], Path]) -> None:
    ns, _ = example
    seen: list[float] = []

    def by_duration(trajectory: Trajectory) -> VAD:
        seen.append(trajectory.duration_s)
        return VAD(0.5, min(1.0, trajectory.duration_s / 10.0), -0.5)

    labelled = vad.label(ns["q1"], answer=by_duration, labeller="bob", quiet=True)
    table = vad.labels(labelled)
    assert len(seen) == len(ns["q1"].trajectories) == len(table.vad)
    assert np.allclose(table.vad[:, 1], np.minimum(1.0, np.array(seen) / 10.0))
    assert set(table.source.tolist()) == {"human"} and set(table.labeller.tolist()) == {"bob"}
    with pytest.raises(InvalidInputError, match="not a VAD"):
        vad.label(ns["q1"], answer=lambda trajectory: (0.1, 0.2, 0.3), quiet=True)  # type: ignore[arg-type,return-value]
    with pytest.raises(InvalidOptionError, match="not both"):
        vad.label(ns["q1"], answer=by_duration, csv="x.csv", quiet=True)


def test_labels_frame_without_pandas_says_what_is_missing(
    example: tuple[dict[str, Any], Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails, as when not installed
    with pytest.raises(PreconditionError, match=r"needs pandas.*pip install pandas"):
        vad.labels_frame(example[0]["l1"])


def test_labels_frame_with_pandas(example: tuple[dict[str, Any], Path]) -> None:
    pytest.importorskip("pandas")
    table = vad.labels(example[0]["l1"])
    frame = vad.labels_frame(example[0]["l1"])
    assert len(frame) == 10
    assert np.array_equal(frame[["valence", "arousal", "dominance"]].to_numpy(), table.vad)
    assert frame["trajectory"].tolist() == table.trajectory.tolist()


def test_evaluate_and_evaluation_metrics(example: tuple[dict[str, Any], Path]) -> None:
    result = vad.evaluate(
        example[0]["m2"], emotions=2, tasks=1, base_iterations=10, style_iterations=10, quiet=True
    )
    metrics = vad.evaluation(result)
    assert set(metrics) >= {"chance", "overall", "per_emotion"}
    assert set(metrics["per_emotion"]) == {"sadness", "joy"}
    assert 1.0 <= metrics["overall"]["quality"] <= 7.0
    assert 0.0 <= metrics["overall"]["top1"] <= metrics["overall"]["top2"] <= 1.0
    assert len(result.trajectories) == 4  # 2 emotions x (1 Likert + 1 choice trajectory)
    assert result.model is not None and result.model.sha256 == example[0]["m2"].model.sha256


def test_say_maps_the_text_and_uses_the_shipped_model() -> None:
    from vadcli.default_models import load_default_model

    said = vad.say("joy", task_seed=2, base_iterations=10, style_iterations=10, quiet=True)
    (motion,) = vad.trajectories(said)
    assert motion.origin == "say" and motion.target is not None
    assert np.array_equal(motion.target, EVALUATION_EMOTIONS["joy"].as_array())
    assert said.trajectories[0].trajectory.meta["text"] == "joy"
    assert said.trajectories[0].model_hash == load_default_model("vacuumbot").sha256
    assert said.history[-1]["command"] == "say" and said.history[-1]["parents"] == []


def test_robots_lists_the_registry() -> None:
    names = vad.robots()
    assert {"vacuumbot", "cassie", "toy"} <= set(names) and list(names) == sorted(names)


def test_bad_input_raises_the_projects_errors(example: tuple[dict[str, Any], Path], tmp_path: Path) -> None:
    ns, _ = example
    q1, l1, m1 = ns["q1"], ns["l1"], ns["m1"]
    with pytest.raises(UnknownRobotError, match="known robots"):
        vad.query(robot="nope", quiet=True)
    with pytest.raises(InvalidOptionError, match="--batch must be between 1 and"):
        vad.query(batch=0, quiet=True)
    with pytest.raises(InvalidOptionError, match="not both"):
        vad.query(plan=PlanSettings(), alpha=10.0, quiet=True)
    with pytest.raises(InvalidOptionError, match="--style-iterations"):
        vad.generate(m1, emotion="joy", style_iterations=-1, quiet=True)
    with pytest.raises(PreconditionError, match="holds no model"):
        vad.generate(q1, emotion="joy", quiet=True)
    with pytest.raises(InvalidOptionError, match="exactly one"):
        vad.generate(m1, quiet=True)
    with pytest.raises(InvalidOptionError, match="exactly one"):
        vad.generate(m1, emotion="joy", vad=(0, 0, 0), quiet=True)
    with pytest.raises(InvalidInputError, match="valence must lie in"):
        vad.generate(m1, vad=(2, 0, 0), quiet=True)
    with pytest.raises(InvalidOptionError, match="--goal: not a task option of robot vacuumbot"):
        vad.generate(m1, emotion="joy", task={"goal": (1, 2)}, quiet=True)
    with pytest.raises(InvalidOptionError, match="contradicts the model"):
        vad.say("joy", model=m1, robot="cassie", quiet=True)
    with pytest.raises(PreconditionError, match="already labelled"):
        vad.label(l1, quiet=True)
    with pytest.raises(PreconditionError, match="no labels"):
        vad.train([q1], quiet=True)
    with pytest.raises(SessionFileError, match="no such file"):
        vad.load(tmp_path / "missing.h5")
    not_a_session = tmp_path / "notes.h5"
    not_a_session.write_text("hello", encoding="utf-8")
    with pytest.raises(SessionFileError, match="not HDF5"):
        vad.labels(not_a_session)
    with pytest.raises(InvalidInputError, match="got int"):
        vad.labels(42)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="save needs a Session"):
        vad.save("q1.h5", tmp_path / "x.h5")  # type: ignore[arg-type]
    with pytest.raises(PreconditionError, match="holds no evaluation"):
        vad.evaluation(q1)
    with pytest.raises(PreconditionError, match="holds no model"):
        vad.model(l1)
    with pytest.raises(InvalidInputError, match="for robot 'vacuumbot', the trajectories for 'toy'"):
        vad.predict(m1, vad.untrained("toy"))
    wrong = dataclasses.replace(vad.trajectories(l1)[0], features=np.zeros((5, 2)))
    with pytest.raises(InvalidInputError, match=r"features of shape \(5, 2\)"):
        vad.predict(m1, [wrong])
    with pytest.raises(PreconditionError, match="no trajectories"):
        vad.predict(m1, m1)


def test_the_docs_name_every_public_function_and_type() -> None:
    text = DOC.read_text(encoding="utf-8")
    for name in vad.__all__:
        value = getattr(vad, name)
        if isinstance(value, type):
            if dataclasses.is_dataclass(value):
                assert f"`{name}`" in text, name
        elif callable(value):
            assert f"`{name}(" in text, name
