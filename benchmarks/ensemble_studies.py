"""The measurements behind the ensemble and prior defaults (docs/results.md, "Uncertainty" sections).

    python -m benchmarks.ensemble_studies prior          # how a population prior should adapt
    python -m benchmarks.ensemble_studies calibration    # ensemble spread against held-out error

Both use VacuumBot, the project's simulated teachers and trajectories planned for uniform random
targets (each batch of 20 with a different untrained network). ``prior``: five population teachers
(``vadcli.teachers.DEFAULT_POPULATION``) label 60 trajectories each; the target teacher
``peak-end+coupled`` labels 10 others; the held-out error is the MSE of member 0's prediction against
the target's noiseless perception on 100 more, for three seeds. ``calibration``: K = 5 trained on 20,
40 and 80 of the paper's simulated-human labels, with and without bootstrap resamples; writes the table
and the reliability figure (``--figure``).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
import torch

HELD_OUT_SEEDS = range(200, 205)
POOL_SEEDS = range(100, 103)
PERSONAL_SEEDS = range(300, 302)


def _batches(seeds: range) -> list[Any]:
    from vadcli.commands import query

    return [
        query.run([], query.QueryOptions(batch=20, strategy="uniform", seed=seed, round=0)) for seed in seeds
    ]


def _labelled(robot: Any, sessions: list[Any], teacher: Any, uids: set[str] | None = None) -> list[Any]:
    from vadcli.session.model import Label

    out = []
    for session in sessions:
        items = [t for t in session.trajectories if uids is None or t.uid in uids]
        if items:
            answers = [
                Label(trajectory=t.uid, vad=teacher.answer(robot, t.trajectory), labeller=teacher.labeller)
                for t in items
            ]
            out.append(session.with_labels(answers))
    return out


def prior_study() -> dict[str, list[float]]:
    from robots.vacuumbot import VacuumBot
    from vadcli.commands import train
    from vadcli.model.records import predict
    from vadcli.teachers import DEFAULT_POPULATION, parse_teacher

    robot = VacuumBot()
    pool, personal, held = _batches(POOL_SEEDS), _batches(PERSONAL_SEEDS), _batches(HELD_OUT_SEEDS)
    held_items = [t for s in held for t in s.trajectories]
    features = [t.features for t in held_items]
    rows: dict[str, list[float]] = {}
    for seed in range(3):
        population = []
        for k, name in enumerate(DEFAULT_POPULATION):
            population += _labelled(robot, pool, parse_teacher(name, seed * 10 + k))
        prior = train.run(population, train.TrainOptions(seed=seed)).model
        assert prior is not None
        target = parse_teacher("peak-end+coupled", seed)
        truth = np.array([target.perceive(robot, t.trajectory).as_array() for t in held_items])
        uids = [t.uid for s in personal for t in s.trajectories]
        few = set(np.random.default_rng(seed).choice(uids, 10, replace=False).tolist())
        mine = _labelled(robot, personal, target, few)
        cases: dict[str, Any] = {
            "prior only": prior,
            "scratch": train.run(mine, train.TrainOptions(seed=seed)).model,
        }
        for name, options in (
            ("finetune, pull 0.01", {"prior_weight": 1e-2}),
            ("finetune, pull 0.03", {"prior_weight": 3e-2}),
            ("finetune, pull 0.1", {"prior_weight": 1e-1}),
            ("personal head", {"adapt": "head"}),
        ):
            cases[name] = train.run(mine, train.TrainOptions(seed=seed, **options), prior=prior).model
        for name, model in cases.items():
            rows.setdefault(name, []).append(float(((predict(model, features) - truth) ** 2).mean()))
        print(seed, {name: round(values[-1], 4) for name, values in rows.items()}, flush=True)
    print("| adaptation (10 labels) | held-out MSE, mean ± SE | per seed |\n|---|---|---|")
    for name, values in rows.items():
        v = np.array(values)
        per_seed = " / ".join(f"{x:.3f}" for x in v)
        print(f"| {name} | {v.mean():.3f} ± {v.std(ddof=1) / np.sqrt(len(v)):.3f} | {per_seed} |")
    return rows


def _rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def calibration_study(figure: str | None) -> dict[str, Any]:
    from robots.vacuumbot import VacuumBot
    from vadcli.commands import train
    from vadcli.model.records import predict, predict_with_spread
    from vadcli.teachers import parse_teacher

    robot = VacuumBot()
    pool = _batches(POOL_SEEDS) + _batches(PERSONAL_SEEDS)
    held_items = [t for s in _batches(HELD_OUT_SEEDS) for t in s.trajectories]
    features = [t.features for t in held_items]
    paper = parse_teacher("paper", 0)
    truth = np.array([paper.perceive(robot, t.trajectory).as_array() for t in held_items])
    human = _labelled(robot, pool, paper)
    results: dict[str, Any] = {}
    print(
        "| labels | members | RMS spread | RMSE | RMSE / spread | Spearman ρ (per dimension) | "
        "within ±1.96 spread | MSE of the mean | MSE of member 0 |\n|---|---|---|---|---|---|---|---|---|"
    )
    for bootstrap in (True, False):
        for count in (20, 40, 80):
            options = train.TrainOptions(seed=0, ensemble=5, bootstrap=bootstrap)
            model = train.run(human[: count // 20], options).model
            assert model is not None
            mean, spread = predict_with_spread(model, features)
            error = mean - truth
            std, err = spread.ravel(), np.abs(error).ravel()
            rms_spread, rmse = float(np.sqrt((std**2).mean())), float(np.sqrt((err**2).mean()))
            member0 = float(((predict(model, features) - truth) ** 2).mean())
            kind = "bootstrap" if bootstrap else "all labels"
            results[f"{count} {kind}"] = {"spread": spread.tolist(), "error": error.tolist()}
            print(
                f"| {count} | {kind} | {rms_spread:.3f} | {rmse:.3f} | {rmse / rms_spread:.2f} | "
                f"{_rank_correlation(std, err):.2f} | {(err <= 1.96 * std).mean():.0%} | "
                f"{(error**2).mean():.4f} | {member0:.4f} |",
                flush=True,
            )
    if figure:
        _draw(results, figure)
    return results


def _draw(results: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    largest = 0.5
    for key, data in results.items():
        if not key.endswith("bootstrap"):
            continue
        spread, error = np.array(data["spread"]), np.array(data["error"])
        std, err = spread.ravel(), np.abs(error).ravel()
        bins = np.array_split(np.argsort(std), 8)
        x = [std[b].mean() for b in bins]
        y = [np.sqrt((err[b] ** 2).mean()) for b in bins]
        largest = max(largest, *x, *y)
        labels = key.split()[0]
        axes[0].plot(x, y, "o-", label=f"{labels} labels")
        axes[1].scatter(
            np.sqrt((spread**2).sum(1)),
            np.linalg.norm(error, axis=1),
            s=10,
            alpha=0.6,
            label=f"{labels} labels",
        )
    axes[0].plot([0, largest], [0, largest], "k--", lw=1, label="perfect calibration")
    axes[0].set_xlabel("predicted spread (ensemble std), bin mean")
    axes[0].set_ylabel("actual RMSE in the bin")
    axes[0].set_title("Reliability: per dimension, 8 bins of equal count")
    axes[1].set_xlabel("predicted spread ||std|| per trajectory")
    axes[1].set_ylabel("actual error ||mean - label||")
    axes[1].set_title("Per held-out trajectory")
    for axis in axes:
        axis.legend(fontsize=8)
    fig.suptitle(
        "Ensemble of K = 5, members 1-4 on bootstrap resamples "
        "(VacuumBot, simulated human, 100 held-out trajectories)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("study", choices=("prior", "calibration"))
    parser.add_argument("--figure", default=None, help="calibration: the reliability figure (.png)")
    parser.add_argument("--json", default=None, help="write the raw numbers here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with open("/proc/loadavg") as handle:
        print(f"load at start: {handle.read().split()[0]}")
    result = prior_study() if args.study == "prior" else calibration_study(args.figure)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(result, handle)


if __name__ == "__main__":
    main()
