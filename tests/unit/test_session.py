"""Session files: round trips, validation of bad files, atomic writes, stdin/stdout."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import REPOSITORY, small_session
from vadcli.errors import InvalidInputError, OutputError, SessionFileError
from vadcli.session import read_session, write_session
from vadcli.session import schema as S
from vadcli.session.experiment_io import read_experiment_results, write_experiment_results
from vadcli.session.model import ExperimentResults, Label, ModelRecord, RunResult, merge_sessions
from vadcli.types import VAD


def test_round_trip_keeps_everything(tmp_path: Path) -> None:
    session = small_session(3)
    model = ModelRecord(
        method="ours",
        robot="vacuumbot",
        architecture={"feature_dim": 8, "waypoint_hidden": 8, "trajectory_hidden": 16, "kind": "vad"},
        networks={"vad": {"waypoint.weight": np.arange(64.0).reshape(8, 8), "waypoint.bias": np.ones(8)}},
        training={"labels": 3},
    )
    session = session.with_model(model).with_evaluation({"summary": {"quality": 5.5}})
    path = tmp_path / "s.h5"
    write_session(session, path)
    back = read_session(path)
    assert back.robot == "vacuumbot" and back.session_id == session.session_id
    assert [t.uid for t in back.trajectories] == [t.uid for t in session.trajectories]
    for a, b in zip(back.trajectories, session.trajectories, strict=True):
        np.testing.assert_array_equal(a.trajectory.states, b.trajectory.states)
        np.testing.assert_array_equal(a.features, b.features)
        assert a.trajectory.target == b.trajectory.target and a.round == 0 and a.seed == 7
    assert [label.vad for label in back.labels] == [label.vad for label in session.labels]
    assert back.model is not None and back.model.sha256 == model.sha256
    np.testing.assert_array_equal(
        back.model.networks["vad"]["waypoint.weight"], np.arange(64.0).reshape(8, 8)
    )
    assert back.evaluation == {"summary": {"quality": 5.5}}
    assert back.history[-1]["command"] == "test"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    values=st.lists(
        st.tuples(*(st.floats(-1, 1, allow_nan=False) for _ in range(3))), min_size=1, max_size=3
    ),
    text=st.text(
        alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=40
    ),
)
def test_labels_round_trip_for_any_valid_values(tmp_path: Path, values: list, text: str) -> None:
    session = small_session(3, labelled=False)
    labels = [
        Label(trajectory=session.trajectories[i].uid, vad=VAD(*v), source="human", labeller="ann", text=text)
        for i, v in enumerate(values)
    ]
    session = session.with_labels(labels)
    path = tmp_path / "h.h5"
    write_session(session, path)
    back = read_session(path)
    assert [(x.vad, x.text, x.labeller) for x in back.labels] == [(x.vad, x.text, x.labeller) for x in labels]


@pytest.mark.parametrize("field", ["text", "labeller"])
def test_a_label_with_a_lone_surrogate_is_refused(field: str) -> None:
    with pytest.raises(InvalidInputError, match=f"label {field} is not valid Unicode"):
        Label(trajectory="t", vad=VAD(0.0, 0.0, 0.0), **{field: "calm \ud800"})


def test_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("hello")
    with pytest.raises(SessionFileError, match=r"not a vad session file \(not HDF5\)"):
        read_session(path)


def test_foreign_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    with pytest.raises(SessionFileError, match="no 'format' attribute"):
        read_session(path)


def test_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SessionFileError, match=r"truncated|missing|unreadable"):
        read_session(path)


def test_newer_major_version(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        f.attrs[S.ATTR_FORMAT_VERSION] = S.FORMAT_VERSION + 1
    with pytest.raises(SessionFileError, match="newer than this vad reads"):
        read_session(path)


def test_missing_group(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        del f[S.TASKS]
    with pytest.raises(SessionFileError, match="missing group /tasks"):
        read_session(path)


def test_nan_and_out_of_range_labels_name_the_row(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        f[S.LABELS][S.LABEL_VAD][1, 0] = np.nan
    with pytest.raises(SessionFileError, match=r"/labels/vad\[1\].*finite"):
        read_session(path)
    with h5py.File(path, "a") as f:
        f[S.LABELS][S.LABEL_VAD][1, 0] = 1.5
    with pytest.raises(SessionFileError, match=r"/labels/vad\[1\].*\[-1, 1\]"):
        read_session(path)


def test_wrong_shape_and_nan_states(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        group = f[S.TRAJECTORIES]["traj_000001"]
        del group[S.STATES]
        group.create_dataset(S.STATES, data=np.zeros((5, 4)))
    with pytest.raises(SessionFileError, match=r"traj_000001/states: shape \(5, 4\)"):
        read_session(path)


def test_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    before = path.read_bytes()
    with pytest.raises(OutputError, match="refusing to overwrite an input"):
        write_session(small_session(), path, inputs=[path])
    assert path.read_bytes() == before


def test_failed_write_leaves_the_old_file_and_no_temp_files(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    before = path.read_bytes()

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OutputError, match="No space left on device"):
        write_session(small_session(4), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]


def test_replacing_is_the_one_atomic_write_every_file_uses(tmp_path: Path) -> None:
    from vadcli.atomic import replacing

    target = tmp_path / "results.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), replacing(target) as temp:
        temp.write_text("half")
        raise RuntimeError("stopped mid-write")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]
    previous = os.umask(0o027)
    try:
        with replacing(target) as temp:
            temp.write_text("new\n")
    finally:
        os.umask(previous)
    assert target.read_text() == "new\n"
    assert target.stat().st_mode & 0o777 == 0o640
    with pytest.raises(OutputError, match=r"folder .* does not exist"), replacing(tmp_path / "no" / "x.json"):
        pass
    with replacing(tmp_path / "made" / "x.json", create_folder=True) as temp:
        temp.write_text("{}")
    assert (tmp_path / "made" / "x.json").read_text() == "{}"


def test_merge_combines_files_and_rejects_mixed_robots() -> None:
    a, b = small_session(2), small_session(3)
    # b holds a's two labels as they are (small_session stamps labels with the time it ran at, which
    # may be another second) and one of its own
    b = replace(b, labels=(*a.labels, *b.labels[2:]))
    merged = merge_sessions([a, b])
    assert len(merged.trajectories) == 3  # two shared trajectories deduplicated by uid
    assert len(merged.labels) == 3  # the same label held by two files counts once
    with pytest.raises(InvalidInputError, match="robots"):
        merge_sessions([a, type(a)(robot="cassie", robot_spec={})])


def test_layout_doc_is_generated_from_the_schema() -> None:
    doc = (REPOSITORY / "docs" / "session-format.md").read_text(encoding="utf-8")
    assert S.layout_markdown() in doc


def test_limits_doc_is_generated_from_the_schema() -> None:
    doc = (REPOSITORY / "docs" / "session-format.md").read_text(encoding="utf-8")
    assert S.limits_markdown() in doc


def test_a_nul_in_label_text_is_refused_before_anything_is_written() -> None:
    session = small_session(1, labelled=False)
    with pytest.raises(InvalidInputError, match="NUL"):
        Label(trajectory=session.trajectories[0].uid, vad=VAD(0, 0, 0), text="a\x00b")


def test_results_layout_doc_is_generated_from_the_schema() -> None:
    doc = (REPOSITORY / "docs" / "session-format.md").read_text(encoding="utf-8")
    assert S.results_layout_markdown() in doc


# ------------------------------------------------------------------------- experiment results files
SETTINGS = {
    "rounds": 1,
    "batch": 4,
    "tasks": 1,
    "reuse": False,
    "plan": {"alpha": 1000.0, "base_iterations": 8, "style_iterations": 8, "plan_with": "first"},
    "restarts": 3,
    "train_iterations": 60,
    "robot": "vacuumbot",
    "combine_batches": True,
}


def _metrics(quality: float | None, top1: float | None, **extra: object) -> dict:
    return {
        "quality": quality,
        "top1": top1,
        "top2": 1.0,
        "quality_se": None,
        "top1_se": None,
        "top2_se": None,
        "likert_count": 1,
        "choice_count": 1,
        **extra,
    }


def _evaluation(quality: float, top1: float) -> dict:
    answer = {
        "index": 0,
        "uid": "0123456789abcdef",
        "emotion": "joy",
        "role": "likert+choice",
        "task_index": 0,
        "task_seed": 11,
        "success": True,
        "pair": ["joy", "sadness"],
        "rating": 2.0,
        "quality": quality,
        "offered": ["sadness", "joy"],
        "choices": ["joy", "sadness"],
        "top1": top1 == 1.0,
        "top2": True,
        "perceived": [0.5, 0.25, -0.125],
    }
    return {
        "emotions": 2,
        "emotion_names": ["joy", "sadness"],
        "tasks_per_emotion": 1,
        "seed": 0,
        "evaluator": "simulated",
        "options": {"reuse": False, "plan": SETTINGS["plan"]},
        "model": {"method": "ours", "sha256": "ab" * 32, "labels": 0},
        "chance": {"quality": 4.0, "top1": 0.5, "top2": 1.0},
        "overall": _metrics(quality, top1, success_rate=1.0),
        "per_emotion": {
            "joy": _metrics(quality, top1, mean_perceived=[0.5, 0.25, -0.125]),
            "sadness": _metrics(None, None),
        },
        "records": [answer],
    }


def run_dict(seed: int = 0) -> dict:
    """A small valid RunResult as JSON (N = 2, one round), shaped as ``run_one`` makes them (a fresh copy)."""
    run = {
        "key": f"ours/n2/s{seed}",
        "method": "ours",
        "emotions": 2,
        "seed": seed,
        "settings": SETTINGS,
        "emotion_names": ["joy", "sadness"],
        "queries": [0, 4],
        "chance": {"quality": 4.0, "top1": 0.5, "top2": 1.0},
        "metrics": {
            "quality": [4.5, 6.0 + seed],
            "top1": [0.5, 1.0],
            "top2": [1.0, 1.0],
            "success_rate": [1.0, 1.0],
        },
        "per_emotion": {
            "quality": {"joy": [4.5, 6.0 + seed], "sadness": [None, None]},
            "top1": {"joy": [0.5, 1.0], "sadness": [None, None]},
            "top2": {"joy": [1.0, 1.0], "sadness": [None, None]},
        },
        "phases": [
            {"round": 0, "queries": 0, "evaluation": _evaluation(4.5, 0.5)},
            {"round": 1, "queries": 4, "evaluation": _evaluation(6.0 + seed, 1.0)},
        ],
        "training": [
            {
                "round": 1,
                "sha256": "cd" * 32,
                "labels": 4,
                "method": "ours",
                "networks": {
                    "vad": {
                        "labels": 4,
                        "iterations": 60,
                        "final_loss": 0.5,
                        "data_loss": 0.25,
                        "seconds": 0.1,
                    }
                },
                "trained_on_sha256": "ef" * 32,
                "trajectories": 4,
                "options": {"method": "ours", "seed": seed, "iterations": 60},
            }
        ],
        "timings": {
            "optimisation_s": 1.0,
            "training_s": 0.5,
            "labelling_s": 0.0,
            "scoring_s": 0.0,
            "total_s": 1.75,
            "other_s": 0.25,
            "plans": [{"phase": 0, "evaluation": 4, "queries": 4, "combined": True, "seconds": 1.0}],
        },
        "worker": {"pid": 123, "host": "here"},
        "tool_version": "0.0.0",
    }
    return copy.deepcopy(run)


def test_a_run_result_round_trips_through_its_dict_unchanged() -> None:
    data = run_dict()
    result = RunResult.from_dict(data)
    assert result.as_dict() == data
    assert result.metrics["quality"] == (4.5, 6.0) and result.per_emotion["top1"]["sadness"] == (None, None)
    assert result.phases[1].evaluation.records[0].perceived == (0.5, 0.25, -0.125)
    assert result.phases[0].evaluation.overall.success_rate == 1.0
    assert result.phases[0].evaluation.per_emotion["sadness"].mean_perceived is None
    assert "mean_perceived" not in result.as_dict()["phases"][0]["evaluation"]["per_emotion"]["sadness"]
    assert result.training[0].networks["vad"].iterations == 60 and result.timings.plans[0].combined


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["phases"][1]["evaluation"]["overall"].update(quality="high"),
            r"phases\[1\]\.evaluation\.overall\.quality: expected a number or null, got str 'high'",
        ),
        (lambda d: d.update(emotions="2"), r"emotions: expected a whole number, got str '2'"),
        (lambda d: d.update(seed=True), r"seed: expected a whole number, got bool True"),
        (lambda d: d["timings"].pop("total_s"), r"timings: missing field 'total_s'"),
        (lambda d: d["worker"].update(gpu=0), r"worker: unknown field 'gpu'"),
        (
            lambda d: d["phases"][0]["evaluation"]["records"][0].update(perceived=[1.0]),
            r"records\[0\]\.perceived: expected a list of 3, got 1 items",
        ),
        (lambda d: d["metrics"]["top1"].append(1.0), r"curve top1 has 3 values, expected 2"),
        (lambda d: d.update(key="ours/n4/s0"), r"does not name method 'ours', N 2, seed 0"),
        (lambda d: d.update(phases="none"), r"phases: expected a list, got str"),
    ],
)
def test_a_wrong_value_in_a_run_is_one_line_naming_the_place(change: object, message: str) -> None:
    data = run_dict()
    change(data)  # type: ignore[operator]
    with pytest.raises(SessionFileError, match=message) as caught:
        RunResult.from_dict(data, "results.h5:/runs/ours__n2__s0")
    text = str(caught.value)
    assert text.startswith("results.h5:/runs/ours__n2__s0: ") and "\n" not in text


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


def _paths(value: object, path: tuple = ()) -> list[tuple]:
    found = [path]
    if isinstance(value, dict):
        for key, inner in value.items():
            found += _paths(inner, (*path, key))
    elif isinstance(value, list):
        for index, inner in enumerate(value):
            found += _paths(inner, (*path, index))
    return found


@settings(max_examples=60, deadline=None)
@given(data=st.data(), replacement=JSON_VALUES)
def test_any_json_put_anywhere_in_a_run_reads_or_is_a_session_file_error(data, replacement) -> None:
    run = run_dict()
    path = data.draw(st.sampled_from(_paths(run)[1:]))
    holder = run
    for step in path[:-1]:
        holder = holder[step]
    holder[path[-1]] = replacement
    try:
        result = RunResult.from_dict(run, "f.h5:/runs/x")
    except SessionFileError as error:
        assert str(error).startswith("f.h5:/runs/x: ") and "\n" not in str(error)
    else:
        assert RunResult.from_dict(result.as_dict()) == result


def _results(*seeds: int) -> ExperimentResults:
    runs = {f"ours/n2/s{seed}": RunResult.from_dict(run_dict(seed)) for seed in seeds}
    return ExperimentResults(settings=SETTINGS, results=runs, sweeps=({"status": "finished"},))


def test_results_file_round_trip_and_layout(tmp_path: Path) -> None:
    path = tmp_path / "results.h5"
    contents = _results(0, 1)
    write_experiment_results(path, contents)
    back = read_experiment_results(path)
    assert back == contents
    with h5py.File(path, "r") as f:
        assert f.attrs[S.ATTR_FORMAT] == S.RESULTS_FORMAT_NAME
        assert f.attrs[S.ATTR_FORMAT_VERSION] == S.RESULTS_FORMAT_VERSION
        run = f[S.RUNS]["ours__n2__s1"]
        np.testing.assert_array_equal(run[S.RUN_QUERIES][()], [0, 4])
        np.testing.assert_array_equal(run["quality"][()], [4.5, 7.0])
        assert run["quality"].dtype == np.float64 and run[S.RUN_QUERIES].dtype == np.int64
        per_emotion = run[S.PER_EMOTION]["quality"][()]
        assert per_emotion.shape == (2, 2) and per_emotion[0, 1] == 7.0 and np.isnan(per_emotion[1, 0])
        assert run[S.RUN_PHASES].shape == (2,) and run[S.RUN_TRAINING].shape == (1,)
        assert int(run.attrs[S.RUN_EMOTIONS]) == 2 and run.attrs[S.RUN_METHOD] == "ours"


def write_version_1(path: Path, runs: list[dict], settings: dict) -> None:
    """A results file exactly as version 1 (``vad experiment`` before the session schema) wrote it."""
    text = h5py.string_dtype("utf-8")
    with h5py.File(path, "w", track_order=True) as handle:
        handle.attrs["format"] = "vad-experiment"
        handle.attrs["format_version"] = 1
        handle.attrs["tool_version"] = "0.9.0"
        handle.attrs["created_at"] = "2026-12-13T22:51:00+00:00"
        handle.attrs["updated_at"] = "2026-12-13T23:10:00+00:00"
        handle.attrs["settings"] = json.dumps(settings, sort_keys=True)
        handle.attrs["sweeps"] = json.dumps([{"status": "finished", "workers": 2}])
        group_runs = handle.create_group("runs")
        for result in sorted(runs, key=lambda r: r["key"]):
            group = group_runs.create_group(result["key"].replace("/", "__"))
            group.attrs["method"] = result["method"]
            group.attrs["emotions"] = int(result["emotions"])
            group.attrs["seed"] = int(result["seed"])
            group.attrs["wall_time_s"] = float(result["timings"]["total_s"])
            group.create_dataset("queries", data=np.asarray(result["queries"], dtype=np.int64))
            for metric in ("quality", "top1", "top2", "success_rate"):
                values = [np.nan if v is None else v for v in result["metrics"][metric]]
                group.create_dataset(metric, data=np.asarray(values, dtype=np.float64))
            group.create_dataset("result", data=json.dumps(result), dtype=text)


def _flat(settings: dict) -> dict:
    """Version 1 settings: alpha and the iteration caps at the top level (and no later setting)."""
    out = {k: v for k, v in settings.items() if k != "plan"}
    return {**out, **{k: v for k, v in settings["plan"].items() if k != "plan_with"}}


def test_a_version_1_file_is_migrated_on_read(tmp_path: Path) -> None:
    path = tmp_path / "old.h5"
    old_runs = [{**run_dict(seed), "settings": _flat(SETTINGS)} for seed in (1, 0)]
    write_version_1(path, old_runs, _flat(SETTINGS))
    back = read_experiment_results(path)
    assert back.settings == SETTINGS and back.created_at == "2026-12-13T22:51:00+00:00"
    assert list(back.results) == ["ours/n2/s0", "ours/n2/s1"]
    assert back.results["ours/n2/s1"] == RunResult.from_dict(run_dict(1))
    assert back.sweeps == ({"status": "finished", "workers": 2},)
    # written again, it is a current file holding the same
    again = tmp_path / "new.h5"
    write_experiment_results(again, back)
    assert read_experiment_results(again) == back
    with h5py.File(again, "r") as f:
        assert f.attrs[S.ATTR_FORMAT_VERSION] == S.RESULTS_FORMAT_VERSION


def test_a_version_1_file_with_a_bad_run_names_it(tmp_path: Path) -> None:
    path = tmp_path / "old.h5"
    broken = {**run_dict(), "settings": _flat(SETTINGS)}
    broken["training"][0]["labels"] = "four"
    write_version_1(path, [broken], _flat(SETTINGS))
    with pytest.raises(
        SessionFileError, match=r"old\.h5:/runs/ours__n2__s0/result: training\[0\]\.labels: expected"
    ):
        read_experiment_results(path)


def _damage(path: Path, edit: Callable[[h5py.File], None]) -> None:
    write_experiment_results(path, _results(0))
    with h5py.File(path, "a") as f:
        edit(f)


def _replace(group: h5py.Group, name: str, data: object, **kwargs: object) -> None:
    del group[name]
    group.create_dataset(name, data=data, **kwargs)


RUN_GROUP = f"{S.RUNS}/ours__n2__s0"


def _soft_link_top2(f: h5py.File) -> None:
    del f[RUN_GROUP]["top2"]
    f[RUN_GROUP]["top2"] = h5py.SoftLink(f"/{RUN_GROUP}/top1")


BAD_FILES: list[tuple[Callable[[h5py.File], None], str]] = [
    (
        lambda f: f.attrs.__setitem__(S.ATTR_FORMAT, S.FORMAT_NAME),
        r"not a vad experiment results file \(format 'vad-session'\)",
    ),
    (
        lambda f: f.attrs.__setitem__(S.ATTR_FORMAT_VERSION, 3),
        "results format version 3 is newer than this vad reads",
    ),
    (lambda f: f.attrs.__setitem__(S.ATTR_FORMAT_VERSION, "two"), r"format_version: expected a whole number"),
    (lambda f: f.attrs.__setitem__(S.ATTR_SETTINGS, "{"), r":/@settings: not valid JSON"),
    (lambda f: f.attrs.__setitem__(S.ATTR_SETTINGS, "[1]"), r":/@settings: expected a JSON object"),
    (lambda f: f.attrs.__setitem__(S.ATTR_SWEEPS, "[1, 2]"), r"@sweeps: expected a JSON list of objects"),
    (
        lambda f: _replace(f[RUN_GROUP], "quality", np.zeros(5)),
        r"ours__n2__s0/quality: shape \(5,\), expected \(2\)",
    ),
    (
        lambda f: _replace(
            f[RUN_GROUP], "top1", np.array(["a", "b"], dtype=object), dtype=h5py.string_dtype()
        ),
        r"ours__n2__s0/top1: dtype object, expected numbers",
    ),
    (
        lambda f: _replace(f[RUN_GROUP], S.RUN_QUERIES, np.zeros(10**4)),
        r"/queries: shape \(10000,\), expected \(R <= 1000\)",
    ),
    (
        lambda f: _replace(f[RUN_GROUP], S.RUN_QUERIES, np.array([0.0, 4.0])),
        r"/queries: dtype float64, expected integers",
    ),
    (
        lambda f: _replace(
            f[RUN_GROUP], S.RUN_PHASES, np.array(["{}", "x"], dtype=object), dtype=h5py.string_dtype()
        ),
        r"ours__n2__s0/phases\[1\]: not valid JSON",
    ),
    (
        lambda f: f[RUN_GROUP][S.RUN_PHASES].__setitem__(
            0, json.dumps({"round": 0, "queries": 0, "evaluation": 1})
        ),
        r"ours__n2__s0: phases\[0\]\.evaluation: expected an object, got int 1",
    ),
    (
        lambda f: f[RUN_GROUP].attrs.__setitem__(S.RUN_SEED, 5),
        r"ours__n2__s0: key 'ours/n2/s0' does not name",
    ),
    (
        lambda f: f[RUN_GROUP].attrs.__setitem__(S.RUN_EMOTIONS, np.arange(3)),
        r"@emotions: expected one value",
    ),
    (lambda f: f[RUN_GROUP].__delitem__(S.PER_EMOTION), r"ours__n2__s0: missing group 'per_emotion'"),
    (_soft_link_top2, r"ours__n2__s0/top2: a soft link"),
    (lambda f: f[S.RUNS].move("ours__n2__s0", "ours__n2__s9"), r"ours__n2__s9: holds run 'ours/n2/s0'"),
]


@pytest.mark.parametrize(("edit", "message"), BAD_FILES)
def test_a_bad_results_file_is_one_line_naming_the_place(tmp_path: Path, edit, message: str) -> None:
    path = tmp_path / "r.h5"
    _damage(path, edit)
    with pytest.raises(SessionFileError, match=message) as caught:
        read_experiment_results(path)
    assert str(caught.value).startswith(str(path)) and "\n" not in str(caught.value)


def test_strangers_files_are_refused_as_results(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    with pytest.raises(SessionFileError, match=r"not a vad experiment results file \(not HDF5\)"):
        read_experiment_results(text)
    foreign = tmp_path / "other.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    with pytest.raises(SessionFileError, match="no 'format' attribute"):
        read_experiment_results(foreign)
    session = tmp_path / "session.h5"
    write_session(small_session(), session)
    with pytest.raises(SessionFileError, match="format 'vad-session'"):
        read_experiment_results(session)
    truncated = tmp_path / "cut.h5"
    write_experiment_results(truncated, _results(0))
    truncated.write_bytes(truncated.read_bytes()[:2000])
    with pytest.raises(SessionFileError, match=r"cut\.h5: (unreadable or truncated|missing)"):
        read_experiment_results(truncated)
    with pytest.raises(SessionFileError, match="no such file"):
        read_experiment_results(tmp_path / "missing.h5")
    with pytest.raises(SessionFileError, match="is a directory"):
        read_experiment_results(tmp_path)
