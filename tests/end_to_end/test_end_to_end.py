"""The whole teaching loop at the paper's scale (slow: run by `make test-all` and CI)."""

from __future__ import annotations

import pytest

from vadcli.commands.demo import DemoOptions, run


@pytest.mark.slow
def test_four_rounds_of_twenty_labels_learn_the_simulated_human(tmp_path) -> None:  # type: ignore[no-untyped-def]
    summary = run(DemoOptions(out=tmp_path, rounds=4, batch=20, seed=0, held_out=100, tasks_per_emotion=2))
    errors = summary["held_out_mse"]
    assert errors[-1]["labels"] == 80
    # The trained model's error on 100 held-out trajectories is far below the untrained model's.
    assert errors[-1]["held_out_mse"] < 0.3 * errors[0]["held_out_mse"]
    # Generated motions for opposite emotions are perceived on the correct side of each pair.
    assert all(pair["correct"] for pair in summary["pairs"])
    assert all(row["planned_success"] for row in summary["emotions"])
    assert sum(bool(row["executed_success"]) for row in summary["emotions"]) >= 0.9 * len(summary["emotions"])
    assert (tmp_path / "joy.gif").stat().st_size > 10_000
