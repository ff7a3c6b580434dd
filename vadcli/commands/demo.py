"""``vad demo``: the whole teaching loop with the simulated human as the teacher.

K rounds of B queries (active learning), simulated labels and training; the model's error on held-out
trajectories after each round; then trajectories for the six evaluation emotions, executed in the pymunk
world, drawn as GIFs and PNG strips, and a table of what the simulated human perceives in each.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vadcli.commands import generate, label, query, train
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import OutputError
from vadcli.exports import write_json
from vadcli.model.records import predict, untrained_model
from vadcli.queries import QueryTarget
from vadcli.registry import load_robot, robot_entry
from vadcli.session.io import write_session
from vadcli.session.model import ModelRecord, Session, StoredTrajectory
from vadcli.types import VAD


@dataclass(frozen=True)
class DemoOptions:
    out: Path = Path("demo-output")
    rounds: int = 4
    batch: int = 20
    seed: int = 0
    held_out: int = 100
    tasks_per_emotion: int = 2
    robot: str = "vacuumbot"


def pair_side_score(perceived: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """Where a perceived VAD lies on the segment from emotion A (0) to its opposite B (1)."""
    direction = high - low
    return float(np.dot(direction, perceived - low) / np.dot(direction, direction))


def emotion_caption(name: str, target: VAD | None, perceived: np.ndarray) -> str:
    """The caption of an emotion's GIF and strip: what the trajectory was planned for and what the
    simulated human reads in it, e.g. ``joy: target V+0.98 A+0.96 D+0.94 · simulated human reads
    V+0.61 A+0.72 D+0.40`` (a narrow band keeps the part before the `` · ``). ``target``: a ``VAD``
    or None (then only the reading is shown)."""

    def vad(values: np.ndarray) -> str:
        v, a, d = (float(x) for x in values)
        return f"V{v:+.2f} A{a:+.2f} D{d:+.2f}"

    reading = f"simulated human reads {vad(perceived)}"
    if target is None:
        return f"{name}: {reading}"
    return f"{name}: target {vad(target.as_array())} · {reading}"


def held_out_set(robot_name: str, count: int, seed: int, report: Reporter) -> Session:
    """Trajectories for uniform random targets, each batch optimised with a different untrained net."""
    robot = load_robot(robot_name)
    session = Session(robot=robot_name, robot_spec=robot.spec.as_dict())
    per_batch = 20
    made = 0
    batch_index = 0
    while made < count:
        size = min(per_batch, count - made)
        options = query.QueryOptions(
            robot=robot_name, batch=size, strategy="uniform", seed=seed + 10_000, round=100 + batch_index
        )
        net = untrained_model(robot, seed + 20_000 + batch_index)
        part = query.run([], options, model=net, report=report)
        session = session.with_trajectories(part.trajectories)
        made += size
        batch_index += 1
    return label.run_simulated(session, label.LabelOptions(labeller="simulated-human"), report=NULL_REPORTER)


def model_error(model: ModelRecord, held_out: Session) -> float:
    pairs = held_out.labelled()
    predicted = predict(model, [item.features for item, _ in pairs])
    truth = np.array([lab.vad.as_array() for _, lab in pairs])
    return float(((predicted - truth) ** 2).mean())


def _save(session: Session, path: Path) -> None:
    write_session(session, path)


def run(options: DemoOptions, *, report: Reporter = NULL_REPORTER) -> dict[str, Any]:
    from rich.table import Table

    from lexicon import EVALUATION_EMOTIONS, EVALUATION_PAIRS

    out = options.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{out}: cannot create the demo folder ({error.strerror})") from None
    robot = load_robot(options.robot)
    started = time.perf_counter()
    report.info(
        f"[bold]vad demo[/bold]: teaching {options.robot} with the simulated human — "
        f"{options.rounds} rounds × {options.batch} queries, seed {options.seed}; files in {out}/"
    )
    report.info(f"building {options.held_out} held-out trajectories (uniform targets, untrained nets)…")
    held = held_out_set(options.robot, options.held_out, options.seed, report)
    _save(held, out / "held_out.h5")
    untrained = untrained_model(robot, options.seed)
    errors = [{"labels": 0, "held_out_mse": model_error(untrained, held)}]
    label_sessions: list[Session] = []
    model: ModelRecord | None = None
    timings: dict[str, float] = {"query": 0.0, "train": 0.0}
    for round_index in range(options.rounds):
        t0 = time.perf_counter()
        q_options = query.QueryOptions(
            robot=options.robot, batch=options.batch, strategy="active", seed=options.seed, round=round_index
        )
        queries = query.run(label_sessions, q_options, model=model, report=NULL_REPORTER)
        timings["query"] += time.perf_counter() - t0
        labelled = label.run_simulated(queries, label.LabelOptions(), report=NULL_REPORTER)
        label_sessions.append(labelled)
        _save(queries, out / f"round{round_index + 1}_queries.h5")
        _save(labelled, out / f"round{round_index + 1}_labels.h5")
        t0 = time.perf_counter()
        trained = train.run(label_sessions, train.TrainOptions(seed=options.seed), report=NULL_REPORTER)
        timings["train"] += time.perf_counter() - t0
        _save(trained, out / f"round{round_index + 1}_model.h5")
        model = trained.model
        assert model is not None
        n_labels = sum(len(s.labels) for s in label_sessions)
        mse = model_error(model, held)
        errors.append({"labels": n_labels, "held_out_mse": mse})
        reached = sum(1 for t in queries.trajectories if t.trajectory.solve and t.trajectory.solve.success)
        report.info(
            f"round {round_index + 1}/{options.rounds}: {options.batch} queries ({reached} reach the dust), "
            f"{n_labels} labels, held-out MSE {mse:.3f} (untrained {errors[0]['held_out_mse']:.3f})"
        )
    assert model is not None
    report.info("generating trajectories for the six evaluation emotions…")
    t0 = time.perf_counter()
    tasks = generate.random_tasks(options.robot, options.seed, options.tasks_per_emotion, "demo-task")
    targets = [QueryTarget(vad=vad, name=name) for name, vad in EVALUATION_EMOTIONS.items()]
    generated = generate.run(model, targets, generate.GenerateOptions(), tasks=tasks, report=NULL_REPORTER)
    timings["generate"] = time.perf_counter() - t0
    _save(generated, out / "generated.h5")
    rows = _emotion_rows(generated.trajectories, robot, out, report)
    perceived = {
        name: np.mean([r["perceived"] for r in rows if r["emotion"] == name], axis=0)
        for name in EVALUATION_EMOTIONS
    }
    pairs: list[dict[str, Any]] = []
    for low_name, high_name in EVALUATION_PAIRS:
        low, high = EVALUATION_EMOTIONS[low_name].as_array(), EVALUATION_EMOTIONS[high_name].as_array()
        s_low = pair_side_score(perceived[low_name], low, high)
        s_high = pair_side_score(perceived[high_name], low, high)
        pairs.append(
            {
                "pair": f"{low_name} / {high_name}",
                "score_low": s_low,
                "score_high": s_high,
                "correct": s_low < 0.5 < s_high,
            }
        )
    table = Table(title="What the simulated human perceives (mean over tasks)", title_justify="left")
    for column in ("emotion", "target V A D", "perceived V A D", "reached (plan / pymunk)", "GIF"):
        table.add_column(column)
    for name, vad in EVALUATION_EMOTIONS.items():
        mine = [r for r in rows if r["emotion"] == name]
        table.add_row(
            name,
            " ".join(f"{v:+.2f}" for v in vad.as_array()),
            " ".join(f"{v:+.2f}" for v in perceived[name]),
            f"{sum(r['planned_success'] for r in mine)}/{len(mine)} / "
            f"{sum(r['executed_success'] for r in mine)}/{len(mine)}",
            mine[0]["gif"],
        )
    report.show(table)
    pair_table = Table(title="Opposite pairs: position from A (0) to B (1)", title_justify="left")
    for column in ("pair", "A-trajectories", "B-trajectories", "correct side"):
        pair_table.add_column(column)
    for p in pairs:
        pair_table.add_row(
            p["pair"], f"{p['score_low']:.2f}", f"{p['score_high']:.2f}", "yes" if p["correct"] else "NO"
        )
    report.show(pair_table)
    total = time.perf_counter() - started
    summary = {
        "options": {k: str(v) for k, v in options.__dict__.items()},
        "held_out_mse": errors,
        "emotions": [
            {k: v for k, v in r.items() if k != "perceived"} | {"perceived": list(r["perceived"])}
            for r in rows
        ],
        "pairs": pairs,
        "timings_s": timings | {"total": total},
    }
    write_json(summary, out / "summary.json")
    report.info(
        f"held-out MSE: untrained {errors[0]['held_out_mse']:.3f} → after {errors[-1]['labels']} labels "
        f"{errors[-1]['held_out_mse']:.3f}; pairs on the correct side: {sum(p['correct'] for p in pairs)}/3"
    )
    report.info(f"done in {total:.0f} s; GIFs, PNG strips, session files and summary.json are in {out}/")
    return summary


def _emotion_rows(items: Any, robot: Any, out: Path, report: Reporter) -> list[dict[str, Any]]:
    from lexicon import EVALUATION_EMOTIONS
    from vadcli.exports import write_gif_for, write_strip_for

    rows: list[dict[str, Any]] = []
    seen: set[str] = set()
    for item in items:
        assert isinstance(item, StoredTrajectory)
        traj = item.trajectory
        perceived = robot.perceive(traj).as_array()
        executed = robot_entry(robot).executes(traj)
        gif = ""
        if item.target_name not in seen:
            seen.add(item.target_name)
            caption = emotion_caption(item.target_name, EVALUATION_EMOTIONS.get(item.target_name), perceived)
            gif = f"{item.target_name}.gif"
            write_gif_for(robot.spec.name, traj, out / gif, caption=caption)
            write_strip_for(robot.spec.name, traj, out / f"{item.target_name}.png", caption=caption)
        rows.append(
            {
                "emotion": item.target_name,
                "perceived": perceived,
                "planned_success": bool(traj.solve and traj.solve.success),
                "executed_success": bool(executed) if executed is not None else None,
                "gif": gif,
            }
        )
    return rows
