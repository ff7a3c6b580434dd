"""``vad evaluate`` and ``vad experiment``: added to the main typer app by ``register(app)``.

Conventions of ``vadcli.cli``: heavy imports inside the commands (``vad --help`` stays instant),
``-o/--output``, ``--json`` on stdout, human output and progress on stderr (``--quiet`` silences it),
``--seed``; errors are ``vadcli.errors`` exceptions, which the main wrapper prints as one line.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from vadcli import defaults
from vadcli.cli_common import (
    Alpha,
    AsJson,
    BaseIterations,
    PlanWith,
    Quiet,
    Seed,
    StyleIterations,
    check_output,
    check_robot,
    emit_json,
    load,
    plan_settings,
    reporter,
    write,
)

if TYPE_CHECKING:
    from vadcli.evaluation import EvaluationResult

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def register(app: typer.Typer) -> None:
    """Add ``evaluate`` and ``experiment`` to ``app``."""
    app.command("evaluate")(evaluate)
    app.command("experiment")(experiment)


def _format(value: float | None, se: float | None = None, digits: int = 2) -> str:
    if value is None:
        return "-"
    text = f"{value:.{digits}f}"
    return text if se is None else f"{text} ± {se:.{digits}f}"


# -------------------------------------------------------------------------------------- evaluate
def evaluate(
    model: Annotated[str, typer.Option("--model", help="Model file from `vad train` ('-' for stdin).")],
    output: Annotated[str, typer.Option("--output", "-o", help="Output session file ('-' for stdout).")],
    emotions: Annotated[int, typer.Option("--emotions", "-N", help="Evaluation emotions N (2, 4 or 6).")] = 6,
    tasks: Annotated[int, typer.Option("--tasks", "-M", help="Random tasks per emotion M.")] = 6,
    evaluator: Annotated[
        str, typer.Option(help="Who answers: simulated (the robot's simulated human) or human (you).")
    ] = "simulated",
    plain: Annotated[bool, typer.Option("--plain", help="Human evaluator: prompt line by line.")] = False,
    answers: Annotated[
        Path | None, typer.Option(help="Human evaluator: answers file (default: OUTPUT.answers.jsonl).")
    ] = None,
    labeller: Annotated[str | None, typer.Option(help="Human evaluator: your name.")] = None,
    reuse: Annotated[
        bool, typer.Option("--reuse", help="Ask the choice question of the Likert trajectories (M, not 2M).")
    ] = False,
    alpha: Alpha = defaults.ALPHA,
    base_iterations: BaseIterations = defaults.BASE_ITERATIONS,
    style_iterations: StyleIterations = defaults.STYLE_ITERATIONS,
    plan_with: PlanWith = "first",
    seed: Seed = 0,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Score a model: Quality, Top-1 and Top-2 on fresh random tasks, with chance levels."""
    settings = plan_settings(alpha, base_iterations, style_iterations, plan_with)
    check_output(output, [model], as_json)
    from vadcli.commands.evaluate import EvaluateOptions, run_result
    from vadcli.errors import InvalidOptionError

    options = EvaluateOptions(
        emotions=emotions, tasks=tasks, seed=seed, evaluator=evaluator, reuse=reuse, plan=settings
    )
    report = reporter(quiet)
    loaded = load([model])[0]
    record = loaded.require_model()
    if evaluator == "human":
        from vadcli.labeller import HumanEvaluator
        from vadcli.labeller.entry import default_labeller

        if model == "-":
            raise InvalidOptionError("--evaluator human needs --model as a file")
        if answers is None:
            if output == "-":
                raise InvalidOptionError("--evaluator human with -o - needs --answers FILE")
            answers = Path(output + ".answers.jsonl")
        human = HumanEvaluator(
            plain=True if plain else None,
            answers_path=answers,
            evaluator=f"human:{labeller or default_labeller()}",
            seed=seed,
        )
        session, result = human.run(
            lambda chosen: run_result(record, options, evaluator=chosen, report=human.reporter(report))
        )
    else:
        session, result = run_result(record, options, report=report)
    write(session, output, [model], [loaded])
    if as_json:
        summary = dict(result.summary)
        summary["output"] = output
        emit_json(summary)
    else:
        report.show(_evaluation_table(result, title=f"evaluation of {model} ({record.method}) → {output}"))


def _evaluation_table(result: EvaluationResult, title: str) -> Any:
    from rich.table import Table
    from rich.text import Text

    from vadcli.console import printable

    summary = result.summary
    chance = summary["chance"]
    table = Table(title=Text(printable(title)), title_justify="left")
    table.add_column("emotion")
    for column in ("Quality", "Top-1", "Top-2", "Likert n", "choice n"):
        table.add_column(column, justify="right")
    for name, metrics in summary["per_emotion"].items():
        table.add_row(
            name,
            _format(metrics["quality"], metrics["quality_se"]),
            _format(metrics["top1"], metrics["top1_se"]),
            _format(metrics["top2"], metrics["top2_se"]),
            str(metrics["likert_count"]),
            str(metrics["choice_count"]),
        )
    overall = summary["overall"]
    table.add_section()
    table.add_row(
        "[bold]overall[/bold]",
        _format(overall["quality"], overall["quality_se"]),
        _format(overall["top1"], overall["top1_se"]),
        _format(overall["top2"], overall["top2_se"]),
        str(overall["likert_count"]),
        str(overall["choice_count"]),
    )
    table.add_row(
        "[dim]chance[/dim]",
        f"[dim]{chance['quality']:.2f}[/dim]",
        f"[dim]{chance['top1']:.2f}[/dim]",
        f"[dim]{chance['top2']:.2f}[/dim]",
        "",
        "",
    )
    table.caption = (
        f"N = {summary['emotions']}, M = {summary['tasks_per_emotion']}, seed {summary['seed']}, "
        f"evaluator {summary['evaluator']}; ± is the standard error over trajectories; "
        f"{overall['success_rate']:.0%} of the trajectories reach the goal"
    )
    return table


# ------------------------------------------------------------------------------------ experiment
def _parse_list(text: str, option: str, convert: type) -> tuple[Any, ...]:
    from vadcli.errors import InvalidOptionError

    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    try:
        values = tuple(convert(p) for p in parts)
    except ValueError:
        raise InvalidOptionError(f"{option} needs a comma-separated list, got {text!r}") from None
    if not values:
        raise InvalidOptionError(f"{option} needs at least one value")
    return values


def experiment(
    output: Annotated[
        str, typer.Option("--output", "-o", help="Results file (.h5); with --plot, the figure to draw.")
    ],
    plot: Annotated[
        str | None,
        typer.Option(
            "--plot",
            help="Redraw the figure of this results file (runs nothing); several, comma-separated: "
            "one figure comparing them (their teachers, strategies, ...).",
        ),
    ] = None,
    methods: Annotated[str, typer.Option(help="Methods, comma-separated.")] = "ours,sep,sep-all",
    emotions: Annotated[str, typer.Option(help="Values of N, comma-separated (2, 4, 6).")] = "2,4,6",
    seeds: Annotated[int, typer.Option(help="Seeds per (method, N): --seed, --seed + 1, ...")] = 6,
    rounds: Annotated[int, typer.Option(help="Rounds K of queries.")] = 4,
    batch: Annotated[int, typer.Option(help="Queries B per round.")] = 20,
    tasks: Annotated[int, typer.Option("--tasks", "-M", help="Evaluation tasks per emotion M.")] = 6,
    reuse: Annotated[
        bool, typer.Option("--reuse", help="Evaluation: choice question on the Likert trajectories.")
    ] = False,
    alpha: Alpha = defaults.ALPHA,
    base_iterations: BaseIterations = defaults.BASE_ITERATIONS,
    style_iterations: StyleIterations = defaults.STYLE_ITERATIONS,
    train_iterations: Annotated[int, typer.Option(help="Training iteration cap per network.")] = 3000,
    l1: Annotated[
        float, typer.Option(help="L1 weight regularisation of every training (vad train --l1).")
    ] = 2e-4,
    augment: Annotated[
        list[str] | None,
        typer.Option(help="A symmetry of the robot's world to train with (vad train --augment; repeatable)."),
    ] = None,
    robot: Annotated[str, typer.Option(help="Robot name (vacuumbot, cassie).")] = "vacuumbot",
    teacher: Annotated[
        str,
        typer.Option(
            help="Simulated teacher who labels the queries, e.g. paper, noisy:sigma=0.5+slider7, "
            "peak-end+coupled (docs/teachers.md); scored against its noiseless perception."
        ),
    ] = "paper",
    strategy: Annotated[
        str, typer.Option(help="How query targets are chosen (eval: the N emotions, as the paper).")
    ] = "eval",
    ensemble: Annotated[int, typer.Option(help="Style networks K trained together (ours).")] = 1,
    plan_with: PlanWith = "first",
    pool: Annotated[
        int,
        typer.Option(
            help="With --ensemble K > 1: plan pool x --batch candidates a round, label the --batch "
            "the members disagree on most."
        ),
    ] = 1,
    first_round: Annotated[
        str,
        typer.Option(
            help="Round 1's queries: model (as every round) | diverse (most spread-out of "
            "--diverse-networks x batch candidates) | corners (E's corners and centre); ours only."
        ),
    ] = "model",
    first_batch: Annotated[int, typer.Option(help="Queries in round 1 (0: --batch).")] = 0,
    diverse_networks: Annotated[
        int, typer.Option(help="--first-round diverse: untrained networks planning candidates.")
    ] = 8,
    personal: Annotated[
        bool,
        typer.Option(
            "--personal",
            help="Start every run from a population prior trained on five other teachers' labels.",
        ),
    ] = False,
    population: Annotated[
        list[str] | None,
        typer.Option(help="A population teacher (repeat the option); implies --personal."),
    ] = None,
    population_queries: Annotated[
        int, typer.Option(help="Trajectories each population teacher labels.")
    ] = 60,
    adapt: Annotated[str, typer.Option(help="How the prior adapts: finetune | head.")] = "finetune",
    prior_weight: Annotated[
        float, typer.Option(help="With --adapt finetune: the pull towards the prior (as vad train).")
    ] = 0.1,
    executor: Annotated[str, typer.Option(help="process | serial | ray")] = "process",
    workers: Annotated[int, typer.Option(help="Worker processes (0: every local core).")] = 0,
    address: Annotated[
        str | None, typer.Option(help="Ray cluster address (with --executor ray); none: a local Ray.")
    ] = None,
    figure: Annotated[Path | None, typer.Option(help="Figure file (default: next to -o, .png).")] = None,
    csv_path: Annotated[
        Path | None, typer.Option("--csv", help="Tidy CSV (default: next to -o, .csv).")
    ] = None,
    fresh: Annotated[
        bool, typer.Option("--fresh", help="Start over, discarding the runs already in -o.")
    ] = False,
    seed: Seed = 0,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """The paper's simulated trials: methods × N × seeds, K rounds of B queries, with the figure."""
    from vadcli.errors import InvalidOptionError

    check_robot(robot)
    report = reporter(quiet)
    if output == "-":
        raise InvalidOptionError("-o - is not possible here: the experiment writes (and resumes) a file")
    if plot is not None:
        _redraw(plot, Path(output), report, as_json)
        return
    from vadcli.commands.experiment import ExperimentConfig, RunSettings
    from vadcli.seeding import check_seed
    from vadcli.teachers import DEFAULT_POPULATION

    check_seed(seed)
    if seeds <= 0:
        raise InvalidOptionError(f"--seeds must be positive, got {seeds}")
    config = ExperimentConfig(
        methods=_parse_list(methods, "--methods", str),
        emotion_counts=_parse_list(emotions, "--emotions", int),
        seeds=tuple(range(seed, seed + seeds)),
        settings=RunSettings(
            robot=robot,
            rounds=rounds,
            batch=batch,
            tasks=tasks,
            reuse=reuse,
            plan=plan_settings(alpha, base_iterations, style_iterations, plan_with),
            train_iterations=train_iterations,
            train_l1=l1,
            augment=tuple(augment or ()),
            teacher=teacher,
            strategy=strategy,
            ensemble=ensemble,
            pool=pool,
            first_round=first_round,
            first_batch=first_batch,
            diverse_networks=diverse_networks,
            population=tuple(population or (DEFAULT_POPULATION if personal else ())),
            population_queries=population_queries,
            adapt=adapt,
            prior_weight=prior_weight,
        ),
    )
    target = Path(output)
    figure_path = figure or target.with_suffix(".png")
    csv_file = csv_path or target.with_suffix(".csv")
    if figure_path.suffix.lower() not in FIGURE_SUFFIXES:
        raise InvalidOptionError(f"{figure_path}: the figure must be one of {', '.join(FIGURE_SUFFIXES)}")
    outcome = run_experiment(config, target, csv_file, executor, workers, address, fresh, report)
    if outcome is None:
        return
    from vadcli.commands.experiment import final_table, timing_summary
    from vadcli.experiment_plot import draw_figure

    results = list(outcome.results.values())
    draw_figure(results, figure_path)
    report.info(f"{len(results)} runs → {output}, {csv_file}, {figure_path}")
    final = final_table(results)
    timings = timing_summary(results)
    if as_json:
        emit_json(
            {
                "results": output,
                "csv": str(csv_file),
                "figure": str(figure_path),
                "computed": list(outcome.computed),
                "skipped": list(outcome.skipped),
                "wall_time_s": outcome.wall_time_s,
                "final": final,
                "timings_summed_over_runs": timings,
            }
        )
        return
    report.show(_final_table(final, f"final metrics ({len(results)} runs)"))
    report.info(
        f"wall time {outcome.wall_time_s:.0f} s for {len(outcome.computed)} new runs; summed over runs: "
        f"optimisation {timings['optimisation_s']:.0f} s, training {timings['training_s']:.0f} s, "
        f"scoring {timings['scoring_s']:.1f} s"
    )


def run_experiment(
    config: Any,
    target: Path,
    csv_file: Path,
    executor_name: str,
    workers: int,
    address: str | None,
    fresh: bool,
    report: Any,
) -> Any:
    """Resume or start the sweep, saving the results file (and CSV) after every finished run."""
    import time

    from vadcli.commands.experiment import (
        machine_load,
        read_results,
        run_sweep,
        settings_difference,
        write_csv,
        write_results,
    )
    from vadcli.errors import Interrupted, InvalidOptionError, OutputError
    from vadcli.executors import RayExecutor, make_executor
    from vadcli.session.model import ExperimentResults, RunResult, now_iso

    if target.is_dir():
        raise OutputError(f"{target}: is a directory")
    if not (target.parent if str(target.parent) else Path(".")).exists():
        raise OutputError(f"{target}: folder {target.parent} does not exist")
    previous = None
    if target.exists() and not fresh:
        previous = read_results(target)
        differences = settings_difference(previous.settings, config.settings)
        if differences:
            raise InvalidOptionError(
                f"{target} holds runs made with other settings ({'; '.join(differences)}); "
                "use another -o, or --fresh to start over"
            )
    contents = ExperimentResults(
        settings=config.settings.as_dict(),
        results=dict(previous.results) if previous else {},
        sweeps=previous.sweeps if previous else (),
        **({"created_at": previous.created_at} if previous else {}),
    )
    executor = make_executor(executor_name, workers or None, address)
    record: dict[str, Any] = {
        "started_at": now_iso(),
        "executor": executor.name,
        "workers": executor.workers,
        "host_load_at_start": machine_load(),
        "methods": list(config.methods),
        "emotions": list(config.emotion_counts),
        "seeds": list(config.seeds),
    }
    started = time.perf_counter()

    def save(results: dict[str, RunResult], status: str) -> None:
        sweep = {
            **record,
            "status": status,
            "wall_time_s": time.perf_counter() - started,
            "runs_done": len(results),
            "host_load_now": machine_load(),
        }
        write_results(target, replace(contents, results=dict(results), sweeps=(*contents.sweeps, sweep)))
        write_csv(csv_file, results.values())

    latest: dict[str, RunResult] = dict(contents.results)

    def on_result(_result: RunResult, results: dict[str, RunResult]) -> None:
        latest.update(results)
        save(latest, "running")

    try:
        outcome = run_sweep(config, executor, finished=contents.results, on_result=on_result, report=report)
    except KeyboardInterrupt:
        save(latest, "interrupted")
        raise Interrupted(
            f"interrupted: {len(latest)} finished runs are saved in {target}; "
            "run the same command again to resume"
        ) from None
    finally:
        if isinstance(executor, RayExecutor):
            executor.shutdown()
    save({**contents.results, **outcome.results}, "finished")
    if not outcome.results:
        report.warn("no runs finished")
        return None
    return outcome


def _redraw(results_path: str, figure_path: Path, report: Any, as_json: bool) -> None:
    from vadcli.commands.experiment import final_table, read_results
    from vadcli.errors import InvalidOptionError
    from vadcli.experiment_plot import draw_comparison, draw_figure

    if figure_path.suffix.lower() not in FIGURE_SUFFIXES:
        raise InvalidOptionError(
            f"{figure_path}: with --plot, -o is the figure ({', '.join(FIGURE_SUFFIXES)})"
        )
    paths = _parse_list(results_path, "--plot", str) if "," in results_path else (results_path,)
    if len(paths) > 1:
        files = [(path, read_results(path)) for path in paths]
        lines = draw_comparison(files, figure_path)
        if as_json:
            emit_json({"figure": str(figure_path), "lines": lines})
            return
        report.info(f"{len(paths)} results files → {figure_path}")
        report.show(_comparison_table(lines))
        return
    contents = read_results(results_path)
    results = list(contents.results.values())
    draw_figure(results, figure_path)
    if as_json:
        emit_json({"figure": str(figure_path), "runs": len(results), "final": final_table(results)})
        return
    report.info(f"{len(results)} runs of {results_path} → {figure_path}")
    report.show(_final_table(final_table(results), f"final metrics of {results_path}"))


def _final_table(rows: list[dict[str, Any]], title: str) -> Any:
    from rich.table import Table
    from rich.text import Text

    from vadcli.console import printable
    from vadcli.experiment_plot import METHOD_LABELS

    table = Table(title=Text(printable(title)), title_justify="left")
    for column in ("N", "method", "Quality", "Top-1", "Top-2", "reached"):
        table.add_column(column, justify="left" if column == "method" else "right")
    ordered = sorted(rows, key=lambda r: (r["emotions"], list(METHOD_LABELS).index(r["method"])))
    for index, row in enumerate(ordered):
        table.add_row(
            str(row["emotions"]),
            METHOD_LABELS.get(row["method"], row["method"]),
            _format(row.get("quality"), row.get("quality_se")),
            _format(row.get("top1"), row.get("top1_se")),
            _format(row.get("top2"), row.get("top2_se")),
            _format(row.get("success_rate"), None),
        )
        last_of_n = index == len(ordered) - 1 or ordered[index + 1]["emotions"] != row["emotions"]
        if last_of_n:
            table.add_row(
                "",
                "[dim]chance[/dim]",
                f"[dim]{row['quality_chance']:.2f}[/dim]",
                f"[dim]{row['top1_chance']:.2f}[/dim]",
                f"[dim]{row['top2_chance']:.2f}[/dim]",
                "",
                end_section=index < len(ordered) - 1,
            )
    queries = sorted({row["queries"] for row in rows})
    seeds = sorted({row["seeds"] for row in rows})
    table.caption = (
        f"after {'/'.join(map(str, queries))} queries; mean ± standard error over "
        f"{'/'.join(map(str, seeds))} seeds; reached: fraction of trajectories that reach the goal"
    )
    return table


def _comparison_table(lines: list[dict[str, Any]]) -> Any:
    from rich.table import Table
    from rich.text import Text

    from vadcli.console import printable

    table = Table(title="final metrics", title_justify="left")
    for column in ("N", "line", "labels", "Quality", "Top-1", "Top-2", "seeds"):
        table.add_column(column, justify="left" if column == "line" else "right")
    for row in lines:
        table.add_row(
            str(row["emotions"]),
            Text(printable(row["label"])),
            str(row["queries"]),
            _format(row.get("quality"), row.get("quality_se")),
            _format(row.get("top1"), row.get("top1_se")),
            _format(row.get("top2"), row.get("top2_se")),
            str(row["seeds"]),
        )
    return table
