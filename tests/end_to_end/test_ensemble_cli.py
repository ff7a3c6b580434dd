"""``vad train --ensemble / --prior``, ``vad predict``'s spread and the uncertainty strategies, through
the real command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import one_line_error, small_session, vad
from vadcli.model.records import ensemble_members, predict_with_spread
from vadcli.session import read_session, write_session

pytestmark = pytest.mark.slow  # eleven cold `vad` processes: about a minute on an idle machine


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ensemble")
    write_session(small_session(3), path / "l1.h5")
    write_session(small_session(2), path / "mine.h5")
    return path


def test_an_ensemble_is_trained_stored_and_predicts_a_spread(folder: Path) -> None:
    trained = vad(
        "train",
        str(folder / "l1.h5"),
        "--ensemble",
        "3",
        "--iterations",
        "300",
        "-o",
        str(folder / "m3.h5"),
        "--json",
    )
    assert trained.returncode == 0, trained.stderr.decode()
    assert sorted(json.loads(trained.stdout)["training"]["networks"]) == ["vad", "vad.1", "vad.2"]
    model = read_session(folder / "m3.h5").model
    assert model is not None and len(ensemble_members(model)) == 3
    predicted = vad(
        "predict", "--model", str(folder / "m3.h5"), str(folder / "l1.h5"), "--json", "--words", "0"
    )
    assert predicted.returncode == 0, predicted.stderr.decode()
    result = json.loads(predicted.stdout)
    assert result["model"]["ensemble"] == 3
    features = [t.features for t in read_session(folder / "l1.h5").trajectories]
    mean, spread = predict_with_spread(model, features)
    for row, centre, std in zip(result["trajectories"], mean, spread, strict=True):
        np.testing.assert_allclose(row["ensemble_mean"], centre, atol=1e-12)
        np.testing.assert_allclose(row["spread"], std, atol=1e-12)
    assert max(max(row["spread"]) for row in result["trajectories"]) > 0


def test_a_prior_from_pooled_label_files_or_a_model_file(folder: Path) -> None:
    pooled = vad(
        "train",
        str(folder / "mine.h5"),
        "--prior",
        str(folder / "l1.h5"),
        "--adapt",
        "head",
        "--iterations",
        "200",
        "-o",
        str(folder / "p1.h5"),
        "--json",
    )
    assert pooled.returncode == 0, pooled.stderr.decode()
    prior_info = json.loads(pooled.stdout)["training"]["prior"]
    assert prior_info["labels"] == 3 and prior_info["adapt"] == "head"
    population = vad("train", str(folder / "l1.h5"), "--iterations", "200", "-o", str(folder / "pop.h5"))
    assert population.returncode == 0
    personal = vad(
        "train",
        str(folder / "mine.h5"),
        "--prior",
        str(folder / "pop.h5"),
        "--iterations",
        "200",
        "-o",
        str(folder / "p2.h5"),
        "--json",
    )
    assert personal.returncode == 0, personal.stderr.decode()
    pop = read_session(folder / "pop.h5").model
    assert pop is not None
    assert json.loads(personal.stdout)["training"]["prior"]["sha256"] == pop.sha256
    # Bad input: one line each, naming the problem.
    one_line_error(
        vad("train", str(folder / "mine.h5"), "--ensemble", "0", "-o", str(folder / "x.h5")), "--ensemble"
    )
    one_line_error(
        vad(
            "train",
            str(folder / "mine.h5"),
            "--prior",
            str(folder / "pop.h5"),
            "--prior",
            str(folder / "l1.h5"),
            "-o",
            str(folder / "x.h5"),
        ),
        "--prior",
    )
    assert not (folder / "x.h5").exists()


def test_uncertainty_strategy_without_an_ensemble_falls_back_and_says_so(folder: Path) -> None:
    single = folder / "single.h5"
    assert vad("train", str(folder / "l1.h5"), "--iterations", "100", "-o", str(single)).returncode == 0
    result = vad(
        "query",
        "--model",
        str(single),
        "--labels",
        str(folder / "l1.h5"),
        "--strategy",
        "info-gain",
        "--batch",
        "2",
        "--base-iterations",
        "5",
        "--style-iterations",
        "5",
        "-o",
        str(folder / "q.h5"),
    )
    assert result.returncode == 0, result.stderr.decode()
    assert "no ensemble" in result.stderr.decode()
    assert len(read_session(folder / "q.h5").trajectories) == 2


def test_generate_plans_with_the_ensemble_mean_when_asked(folder: Path) -> None:
    model_path = folder / "m3.h5"
    if not model_path.exists():  # the first test of this module trains it
        trained = vad(
            "train", str(folder / "l1.h5"), "--ensemble", "3", "--iterations", "300", "-o", str(model_path)
        )
        assert trained.returncode == 0, trained.stderr.decode()
    common = ["generate", "--model", str(model_path), "--vad", "-0.8,0.7,-0.6", "--task-seed", "4"]
    common += ["--base-iterations", "60", "--style-iterations", "150"]
    first = vad(*common, "-o", str(folder / "first.h5"))
    mean = vad(*common, "--plan-with", "mean", "-o", str(folder / "mean.h5"))
    assert first.returncode == 0 and mean.returncode == 0, mean.stderr.decode()
    [alone] = read_session(folder / "first.h5").trajectories
    [together] = read_session(folder / "mean.h5").trajectories
    assert "plan_with" not in alone.trajectory.meta
    assert (
        together.trajectory.meta["plan_with"] == "mean" and together.trajectory.meta["ensemble_members"] == 3
    )
    assert np.abs(together.trajectory.controls - alone.trajectory.controls).max() > 1e-3
    # its recorded style cost is the members' mean prediction's squared distance to the target
    model = read_session(model_path).model
    assert model is not None
    mean_vad = predict_with_spread(model, [together.features])[0][0]  # the members' mean VAD
    target = np.array([-0.8, 0.7, -0.6])
    assert together.trajectory.solve is not None
    assert together.trajectory.solve.style_cost == pytest.approx(((mean_vad - target) ** 2).mean(), rel=1e-9)
    one_line_error(vad(*common, "--plan-with", "median", "-o", str(folder / "x.h5")), "--plan-with", "median")
    assert not (folder / "x.h5").exists()
