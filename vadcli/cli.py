"""The ``vad`` command line: parse flags, read files, call a pure command, write a new file.

Nothing heavy is imported at module level (``vad --help`` stays instant); each command imports its
back end when it runs. Every VadError becomes one ``error: ...`` line on stderr and its exit code.
"""

from __future__ import annotations

import os
import sys

# numpy's OpenBLAS starts a thread per core and spins them; for the small products vad asks of it (the
# sentence model's encoder, the adapter merge) one thread is faster, and far faster on a busy machine
# (a short sentence 0.17 s instead of 1.4 s with both cores loaded). Set before numpy is imported; a
# user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from vadcli import defaults
from vadcli.cli_common import (
    Alpha,
    AsJson,
    BaseIterations,
    Cones,
    Dust,
    Goal,
    Output,
    PlanWith,
    Quiet,
    Seed,
    Start,
    StyleIterations,
    TaskValues,
    check_output,
    check_robot,
    emit_json,
    explicit_task,
    load,
    plain_metavars,
    plan_settings,
    reported_errors,
    reporter,
    write,
)

if TYPE_CHECKING:
    from vadcli.console import RichReporter
    from vadcli.session.model import Session

app = typer.Typer(
    name="vad",
    help="Teach robots expressive functional motion in Valence-Arousal-Dominance space.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=True,
    rich_markup_mode=None,
)


def _examples(*lines: str) -> str:
    """A command's help epilog: example command lines, printed as they are (click's \\b)."""
    return "Examples:\n\n\b\n" + "\n".join(f"  {line}" for line in lines)


def _print_version(value: bool) -> None:
    if value:
        from vadcli import __version__
        from vadcli.session.schema import FORMAT_MINOR, FORMAT_VERSION

        typer.echo(f"vad {__version__} (session format {FORMAT_VERSION}.{FORMAT_MINOR})")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_print_version, help="Print the version and exit."
    ),
) -> None:
    pass


# ----------------------------------------------------------------------------------------- query
@app.command(
    epilog=_examples(
        "vad query --batch 20 --seed 1 -o q1.h5",
        "vad query --model m1.h5 --labels l1.h5 --batch 20 -o q2.h5",
        "vad query --robot cassie --batch 3 -o qc.h5",
    )
)
def query(
    output: Output,
    robot: Annotated[
        str | None,
        typer.Option(
            help="Robot: vacuumbot, cassie, toy or an installed one, see `vad robots` "
            "(default: the label/model files', else vacuumbot)."
        ),
    ] = None,
    model: Annotated[
        str | None, typer.Option(help="Model file from `vad train` (default: untrained).")
    ] = None,
    labels: Annotated[
        list[str] | None, typer.Option("--labels", help="Label files so far (repeatable).")
    ] = None,
    batch: Annotated[int, typer.Option(help="Number of queries.")] = 20,
    strategy: Annotated[
        str,
        typer.Option(
            help="uniform | active | kmeans | eval | balanced | disagreement | info-gain "
            "(the last two need a --model trained with --ensemble K > 1)"
        ),
    ] = "active",
    round_index: Annotated[
        int | None, typer.Option("--round", help="Round number (default: from labels).")
    ] = None,
    first_round: Annotated[
        str,
        typer.Option(
            help="With no labels yet: model (the strategy's targets, one untrained network) | diverse "
            "(the most spread-out of --diverse-networks x --batch candidates) | corners (E's corners "
            "and centre)."
        ),
    ] = "model",
    diverse_networks: Annotated[
        int, typer.Option(help="--first-round diverse: untrained networks planning candidates.")
    ] = 8,
    pool: Annotated[
        int,
        typer.Option(
            help="With an ensemble --model: plan pool x --batch candidates, keep the --batch the "
            "members disagree on most."
        ),
    ] = 1,
    alpha: Alpha = defaults.ALPHA,
    style_iterations: StyleIterations = defaults.STYLE_ITERATIONS,
    base_iterations: BaseIterations = defaults.BASE_ITERATIONS,
    plan_with: PlanWith = "first",
    lexicon: Annotated[str | None, typer.Option(help="Lexicon for the emotive distribution.")] = None,
    seed: Seed = 0,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Optimise a batch of query trajectories for chosen target emotions."""
    from vadcli.seeding import check_seed

    check_seed(seed)
    check_robot(robot)
    settings = plan_settings(alpha, base_iterations, style_iterations, plan_with)
    inputs = [*(labels or []), *([model] if model else [])]
    check_output(output, inputs, as_json)
    from vadcli.commands.query import QueryOptions, run
    from vadcli.commands.summary import choose_robot

    report = reporter(quiet)
    label_files = load(labels or [])
    model_files = load([model]) if model else []
    model_record = model_files[0].require_model() if model_files else None
    chosen = choose_robot(robot, [f.session for f in [*label_files, *model_files]])
    options = QueryOptions(
        robot=chosen,
        batch=batch,
        strategy=strategy,
        seed=seed,
        round=round_index,
        plan=settings,
        lexicon=lexicon,
        first_round=first_round,
        diverse_networks=diverse_networks,
        pool=pool,
    )
    session = run([f.session for f in label_files], options, model=model_record, report=report)
    write(session, output, inputs, [*label_files, *model_files])
    _summarise_trajectories(session, report, as_json, title=f"{len(session.trajectories)} queries → {output}")


def _summarise_trajectories(session: Session, report: RichReporter, as_json: bool, title: str) -> None:
    from vadcli.commands.summary import trajectory_rows

    rows = trajectory_rows(session)
    if as_json:
        emit_json({"trajectories": rows})
        return
    from rich.table import Table
    from rich.text import Text

    from vadcli.console import printable

    table = Table(title=Text(printable(title)), title_justify="left")
    for column in ("#", "target", "name", "simulated human sees", "solver", "iters", "duration"):
        table.add_column(column, justify="right" if column in ("#", "iters", "duration") else "left")
    for row in rows:
        target = "-" if row["target"] is None else "(" + ", ".join(f"{v:+.2f}" for v in row["target"]) + ")"
        seen = "(" + ", ".join(f"{v:+.2f}" for v in row["perceived"]) + ")"
        # Names and statuses come from files: control characters escaped, never read as rich markup.
        status = Text(printable(row["status"]))
        if not row["success"]:
            status.append(" ✗ not reached", style="red")
        table.add_row(
            str(row["index"]),
            target,
            Text(printable(row["target_name"])),
            seen,
            status,
            str(row["iterations"]),
            f"{row['duration_s']:.1f} s",
        )
    report.show(table)


# ----------------------------------------------------------------------------------------- label
@app.command(
    epilog=_examples(
        "vad label q1.h5 -o l1.h5                 # you, in the terminal",
        "vad label --simulated q1.h5 -o l1.h5",
        "vad label q1.h5 --from-csv answers.csv -o l1.h5",
    )
)
def label(
    session_file: Annotated[str, typer.Argument(help="Session with queries ('-' for stdin).")],
    output: Output,
    simulated: Annotated[bool, typer.Option("--simulated", help="Label with the simulated human.")] = False,
    teacher: Annotated[
        str | None,
        typer.Option(
            help="With --simulated: which simulated teacher answers, e.g. paper, noisy:sigma=0.5+slider7, "
            "peak-end, coupled:weight=0.4 (docs/teachers.md)."
        ),
    ] = None,
    teacher_seed: Annotated[int, typer.Option(help="Seed of the teacher's noise and lapses.")] = 0,
    from_csv: Annotated[
        Path | None, typer.Option("--from-csv", help="Import labels from a CSV file.")
    ] = None,
    labeller: Annotated[str | None, typer.Option(help="Name recorded with each label.")] = None,
    relabel: Annotated[bool, typer.Option(help="Label already-labelled trajectories again.")] = False,
    add_labeller: Annotated[
        bool,
        typer.Option("--add-labeller", help="Resume an output another labeller started, adding to it."),
    ] = False,
    plain: Annotated[bool, typer.Option("--plain", help="Prompt line by line (no full-screen app).")] = False,
    motion: Annotated[str, typer.Option(help="Plain mode: show motions as gif | strip | none.")] = "gif",
    motion_dir: Annotated[Path | None, typer.Option(help="Plain mode: folder for motion files.")] = None,
    lexicon: Annotated[str | None, typer.Option(help="Word lexicon for typed words.")] = None,
    fps: Annotated[float, typer.Option(help="Animation frames per second in the terminal.")] = 30.0,
    quiet: Quiet = False,
) -> None:
    """Label a session's trajectories: a person in the terminal (default), the simulated human, or a CSV.

    A person watches each motion and answers with sliders or words; every accepted label is saved at
    once, and running the same command again resumes where it stopped.

    CSV rules: columns 'trajectory' (a uid, or a 0-based index in ASCII digits) and
    valence,arousal,dominance (ASCII numbers in [-1, 1]) or text, optionally labeller; one row per
    trajectory (a trajectory named twice is refused, naming both lines); at most 100,000 rows,
    10,000 characters a field and 64 MiB; UTF-8 text. A trajectory labelled before needs --relabel
    (its new label is added to the old). The whole file is imported or nothing: each row is one
    stored label, and `vad train` uses each.
    """
    from vadcli.commands.label import LabelOptions, check_labeller, run_csv, run_simulated
    from vadcli.errors import InvalidOptionError

    if labeller is not None:
        check_labeller(labeller, "--labeller")

    if simulated and from_csv is not None:
        raise InvalidOptionError("choose one labeller: --simulated, --from-csv FILE, or neither (a person)")
    chosen_teacher = None
    if teacher is not None:
        from vadcli.seeding import check_seed
        from vadcli.teachers import parse_teacher

        if not simulated:
            raise InvalidOptionError("--teacher names a simulated teacher: use it with --simulated")
        chosen_teacher = parse_teacher(teacher, check_seed(teacher_seed, "--teacher-seed"))
    check_output(output, [session_file])
    if not simulated and from_csv is None:
        from vadcli.labeller import label_interactive

        added = label_interactive(
            session_file,
            output,
            labeller=labeller,
            plain=plain,
            relabel=relabel,
            motion=motion,
            motion_dir=motion_dir,
            lexicon=lexicon,
            fps=fps,
            argv=["vad", *sys.argv[1:]],
            add_labeller=add_labeller,
        )
        reporter(quiet).info(f"{_count(added, 'label')} this run → {output}")
        return
    report = reporter(quiet)
    loaded = load([session_file])[0]
    if simulated:
        options = LabelOptions(labeller=labeller or "simulated-human", relabel=relabel)
        result = run_simulated(loaded.session, options, teacher=chosen_teacher, report=report)
    else:
        assert from_csv is not None
        options = LabelOptions(labeller=labeller or "csv-import", relabel=relabel)
        result = run_csv(loaded.session, from_csv, options, text_to_vad=_text_to_vad_or_none(), report=report)
    write(result, output, [session_file], [loaded])
    added = len(result.labels) - len(loaded.session.labels)
    report.info(f"{_count(added, 'label')} → {output} ({len(result.labels)} in all)")


def _count(number: int, noun: str) -> str:
    """``1 label``, ``2 labels``."""
    return f"{number} {noun}{'' if number == 1 else 's'}"


def _text_to_vad_or_none() -> Any:
    try:
        from lexicon.text import text_to_vad_for_labels  # type: ignore[import-not-found]
    except ImportError:
        return None
    return text_to_vad_for_labels


# ----------------------------------------------------------------------------------------- train
@app.command(
    epilog=_examples(
        "vad train l1.h5 l2.h5 -o m2.h5",
        "vad train l1.h5 --method sep --emotions 6 -o sep.h5",
        "vad train l1.h5 l2.h5 --ensemble 5 -o m2.h5",
        "vad train mine.h5 --prior population.h5 -o personal.h5",
    )
)
def train(
    label_files: Annotated[list[str], typer.Argument(help="Label files (any number; '-' for stdin).")],
    output: Output,
    method: Annotated[str, typer.Option(help="ours | sep | sep-all")] = "ours",
    iterations: Annotated[int, typer.Option(help="Iteration cap (full-batch Adam).")] = 3000,
    learning_rate: Annotated[float, typer.Option(help="Adam learning rate.")] = 1e-2,
    l1: Annotated[float, typer.Option(help="L1 weight regularisation.")] = 2e-4,
    emotions: Annotated[int, typer.Option(help="Evaluation emotions for SEP (2, 4 or 6).")] = 6,
    ensemble: Annotated[
        int, typer.Option(help="Members of an ensemble (ours): K > 1 gives `vad predict` a spread.")
    ] = 1,
    prior: Annotated[
        list[str] | None,
        typer.Option(
            "--prior",
            help="A population model (a model file), or other people's label files (repeatable, pooled; "
            "a population model is trained on them first), to adapt to these labels.",
        ),
    ] = None,
    adapt: Annotated[
        str, typer.Option(help="With --prior: finetune (all weights, pulled to the prior) | head.")
    ] = "finetune",
    prior_weight: Annotated[
        float, typer.Option(help="With --prior and --adapt finetune: weight of the pull to the prior.")
    ] = 0.1,
    augment: Annotated[
        list[str] | None,
        typer.Option(
            help="A symmetry of the robot's world: mirror or shift (VacuumBot), mirror (Cassie). Also "
            "train on each labelled motion's transformed copies, with its label (repeatable; assumes "
            "people read them alike)."
        ),
    ] = None,
    sequential: Annotated[
        bool, typer.Option(help="Train SEP networks / ensemble members one at a time, not batched.")
    ] = False,
    seed: Seed = 0,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Fit the style model to every label in the given files."""
    from vadcli.commands.train import TrainOptions, run
    from vadcli.seeding import check_seed

    check_seed(seed)
    check_output(output, [*label_files, *(prior or [])], as_json)
    options = TrainOptions(
        method=method,
        iterations=iterations,
        learning_rate=learning_rate,
        l1=l1,
        seed=seed,
        evaluation_emotions=emotions,
        ensemble=ensemble,
        batched=not sequential,
        adapt=adapt,
        prior_weight=prior_weight,
        augment=tuple(augment or ()),
    )
    report = reporter(quiet)
    loaded = load(label_files)
    prior_files = load(prior or [])
    prior_model = None
    if prior_files:
        from vadcli.commands.train import population_prior

        prior_model = population_prior([(f.path, f.session) for f in prior_files], options, report=report)
    session = run([f.session for f in loaded], options, report=report, prior=prior_model)
    write(session, output, [*label_files, *(prior or [])], [*loaded, *prior_files])
    assert session.model is not None
    training = dict(session.model.training)
    if as_json:
        emit_json({"model": session.model.sha256, "training": training})
    else:
        nets = training["networks"]
        parts = ", ".join(
            f"{name}: {n.get('labels', 0)} labels, {n.get('iterations', 0)} it, "
            f"loss {n.get('data_loss', float('nan')):.4f}"
            for name, n in nets.items()  # type: ignore[union-attr]
        )
        grown = ""
        if training.get("augment"):
            grown = f" and their {', '.join(training['augment'])} copies ({training['examples']} motions)"  # type: ignore[arg-type]
        report.info(f"trained {method} on {training['labels']} labels{grown} → {output} ({parts})")


# -------------------------------------------------------------------------------------- generate
@app.command(
    epilog=_examples(
        "vad generate --model m2.h5 --emotion joy -o joy.h5 --gif joy.gif",
        "vad generate --model m2.h5 --vad -0.8,-0.6,-0.9 --start 100 --dust 700 -o sad.csv",
    )
)
def generate(
    model: Annotated[str, typer.Option(help="Model file from `vad train`.")],
    output: Output,
    emotion: Annotated[str | None, typer.Option(help="Emotion word (e.g. joy).")] = None,
    vad: Annotated[str | None, typer.Option(help="Target V,A,D in [-1, 1].")] = None,
    task_seed: Annotated[int, typer.Option(help="Seed of the random task(s).")] = 0,
    tasks: Annotated[int, typer.Option(help="Number of random tasks.")] = 1,
    start: Start = None,
    dust: Dust = None,
    goal: Goal = None,
    cones: Cones = None,
    task_values: TaskValues = None,
    alpha: Alpha = defaults.ALPHA,
    base_iterations: BaseIterations = defaults.BASE_ITERATIONS,
    style_iterations: StyleIterations = defaults.STYLE_ITERATIONS,
    plan_with: PlanWith = "first",
    gif: Annotated[
        Path | None, typer.Option(help="Also write an animated GIF of the first trajectory.")
    ] = None,
    png: Annotated[
        Path | None, typer.Option(help="Also write a PNG frame strip of the first trajectory.")
    ] = None,
    lexicon: Annotated[str | None, typer.Option(help="Lexicon for --emotion words.")] = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Optimise trajectories for a target emotion with a trained style model."""
    settings = plan_settings(alpha, base_iterations, style_iterations, plan_with)
    check_output(output, [model], as_json)
    from vadcli.commands.generate import GenerateOptions, resolve_target, run

    options = GenerateOptions(plan=settings, task_seed=task_seed, tasks=tasks)
    report = reporter(quiet)
    loaded = load([model])[0]
    record = loaded.require_model()
    target = resolve_target(emotion, vad, lexicon)
    task = explicit_task(record.robot, task_values, start=start, dust=dust, goal=goal, cones=cones)
    session = run(record, [target], options, tasks=[task] if task else None, report=report)
    from vadcli.exports import write_output

    write_output(
        session,
        output,
        inputs=[model],
        caption=f"{emotion or vad}",
        session_writer=lambda s, o: write(s, o, [model], [loaded]),
    )
    _export_pictures(session, gif, png, caption=f"{emotion or vad}")
    _summarise_trajectories(session, report, as_json, title=f"generated for {emotion or vad} → {output}")


def _export_pictures(session: Session, gif: Path | None, png: Path | None, caption: str) -> None:
    if gif is None and png is None:
        return
    from vadcli.exports import write_gif_for, write_strip_for

    first = session.trajectories[0].trajectory
    if gif is not None:
        write_gif_for(session.robot, first, gif, caption=caption)
    if png is not None:
        write_strip_for(session.robot, first, png, caption=caption)


# ------------------------------------------------------------------------------------------ info
@app.command(
    epilog=_examples(
        "vad info q1.h5",
        "vad info m2.h5 --json",
    )
)
def info(
    session_file: Annotated[str, typer.Argument(help="Any vad session file ('-' for stdin).")],
    as_json: AsJson = False,
) -> None:
    """Print a readable summary of a session file."""
    from vadcli.commands.info import render, summary

    loaded = load([session_file])[0]
    data = summary(loaded)
    if as_json:
        emit_json(data)
        return
    from rich.console import Console

    Console(highlight=False).print(render(data, loaded.session))


# ----------------------------------------------------------------------------------------- demo
@app.command(
    epilog=_examples(
        "vad demo -o demo-output",
    )
)
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the demo's files.")] = Path(
        "demo-output"
    ),
    rounds: Annotated[int, typer.Option(help="Teaching rounds.")] = 4,
    batch: Annotated[int, typer.Option(help="Queries per round.")] = 20,
    seed: Seed = 0,
    quiet: Quiet = False,
) -> None:
    """The whole teaching loop with the simulated human as teacher, then emotive trajectories and GIFs."""
    from vadcli.commands.demo import DemoOptions, run

    report = reporter(quiet)
    run(DemoOptions(out=out, rounds=rounds, batch=batch, seed=seed), report=report)


def _read_text(text: str) -> str:
    """The TEXT argument: '-' reads stdin; bytes that are not UTF-8 are a clear error."""
    from lexicon.text import decode_text

    if text == "-":
        return decode_text(sys.stdin.buffer.read(), "standard input")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise decode_error() from None
    return text


def decode_error() -> Exception:
    from vadcli.errors import InvalidInputError

    return InvalidInputError("TEXT is not UTF-8 (the shell passed undecodable bytes)")


@app.command(
    "vad",
    epilog=_examples(
        "vad vad furious",
        'vad vad "Great weather today!" --json',
    ),
)
def vad_command(
    text: Annotated[str, typer.Argument(help="A word or a sentence ('-' reads stdin).")],
    lexicon: Annotated[str | None, typer.Option(help="Lexicon for single words.")] = None,
    as_json: AsJson = False,
) -> None:
    """Map a word or sentence to Valence-Arousal-Dominance, and say which back end did it."""
    from lexicon.text import text_to_vad

    result = text_to_vad(_read_text(text), lexicon=lexicon)
    if as_json:
        emit_json(result.to_dict())
        return
    for warning in result.warnings:
        sys.stderr.write(f"warning: {warning}\n")
    v, a, d = result.vad.as_array()
    sys.stdout.write(
        f"V {v:+.3f}  A {a:+.3f}  D {d:+.3f}   ({result.source}: {result.backend} {result.detail})\n"
    )


@app.command(
    epilog=_examples(
        'vad say "Great weather today!" -o weather.gif -o weather.h5',
        'vad say "I am so tired" --robot cassie -o tired.csv',
    )
)
def say(
    text: Annotated[str, typer.Argument(help="What the motion should express ('-' reads stdin).")],
    output: Annotated[
        list[str] | None,
        typer.Option(
            "--output",
            "-o",
            metavar="FILE",
            help="Export(s), by suffix: .h5 session ('-' for stdout), .csv, .json, .gif, .png, .mp4 "
            "(repeatable; see docs/exports.md).",
        ),
    ] = None,
    robot: Annotated[str | None, typer.Option(help="Robot (default: the model's, else vacuumbot).")] = None,
    model: Annotated[
        str | None, typer.Option(help="Model file (default: the shipped default model).")
    ] = None,
    task_seed: Annotated[int, typer.Option(help="Seed of the random task.")] = 0,
    start: Start = None,
    dust: Dust = None,
    goal: Goal = None,
    cones: Cones = None,
    task_values: TaskValues = None,
    lexicon: Annotated[str | None, typer.Option(help="Lexicon for single words.")] = None,
    plan_with: PlanWith = "first",
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Text -> VAD -> an emotive trajectory (works without a model: a default one is shipped)."""
    check_robot(robot)
    plan = plan_settings(defaults.ALPHA, defaults.BASE_ITERATIONS, defaults.STYLE_ITERATIONS, plan_with)
    outputs = list(output or [])
    for path in outputs:
        check_output(path, [model] if model else [], as_json)
    message = _read_text(text)
    from vadcli.commands.say import SayOptions, describe, run
    from vadcli.commands.summary import choose_robot
    from vadcli.exports import output_format, write_output

    report = reporter(quiet)
    parents = load([model]) if model is not None else []
    record = parents[0].require_model() if parents else None
    chosen = choose_robot(robot, [p.session for p in parents])
    for path in outputs:
        output_format(path, None, chosen)
    task = explicit_task(chosen, task_values, start=start, dust=dust, goal=goal, cones=cones)
    options = SayOptions(robot=chosen, task_seed=task_seed, lexicon=lexicon, plan=plan)
    session, mapped = run(message, options, model=record, task=task, report=report)
    summary = describe(session, mapped)
    v, a, d = mapped.vad.as_array()
    caption = f'"{mapped.text[:40]}" V{v:+.2f} A{a:+.2f} D{d:+.2f}'
    inputs = [model] if model else []
    for path in outputs:
        write_output(
            session,
            path,
            inputs=inputs,
            caption=caption,
            summary=summary,
            session_writer=lambda s, o: write(s, o, inputs, parents),
        )
    if as_json:
        emit_json(summary)
        return
    v, a, d = mapped.vad.as_array()
    pv, pa, pd = summary["perceived"]
    solver = summary["solver"]
    ok = "[green]reached the goal[/green]" if solver["success"] else "[red]did NOT reach the goal[/red]"
    from rich.markup import escape

    from vadcli.console import printable

    report.info(f'text      "{escape(printable(mapped.text))}"')
    report.info(f"VAD       V {v:+.2f}  A {a:+.2f}  D {d:+.2f}   from {mapped.source} ({mapped.backend})")
    report.info(
        f"perceived V {pv:+.2f}  A {pa:+.2f}  D {pd:+.2f}   (the simulated human's reading of the motion)"
    )
    report.info(
        f"solver    {solver['status']}, {solver['iterations']} iterations, {ok}; "
        f"{summary['duration_s']:.1f} s motion"
    )
    for path in outputs:
        report.info(f"wrote     {escape(printable(path))}")
    if not outputs:
        report.info("[dim]nothing written: add -o FILE (.h5, .csv, .json, .gif, .png, .mp4) to keep it[/dim]")


@app.command(
    epilog=_examples(
        "vad robots",
        "vad robots --json",
    )
)
def robots(as_json: AsJson = False) -> None:
    """List the registered robots (built in and installed): planner, task options, what they are."""
    from vadcli.registry import entry_for, robot_names

    rows: list[dict[str, Any]] = []
    for name in robot_names():
        entry = entry_for(name)
        rows.append(
            {
                "name": name,
                "planner": entry.planner,
                "alpha_unit": entry.alpha_unit,
                "task_options": [
                    {"name": o.flag, "kind": o.kind, "help": o.help} for o in entry.task_options
                ],
                "renderer": entry.renderer is not None,
                "world": entry.world is not None,
                "exporters": sorted(entry.exporters),
                "description": entry.description,
            }
        )
    if as_json:
        emit_json({"robots": rows})
        return
    for row in rows:
        options = " ".join(f"--task {o['name']}=…" for o in row["task_options"]) or "none"
        sys.stdout.write(f"{row['name']:<12} {row['planner']:<12} {row['description']}\n")
        sys.stdout.write(f"{'':<12} task options: {options}\n")


@app.command()
def version() -> None:
    """Print vad's version (the same line as ``vad --version``)."""
    _print_version(True)


def _mount_sub_apps() -> None:
    """The commands that live in their own CLI modules (each imports only light modules at load)."""
    from vadcli import cli_eval, cli_export, cli_model
    from vadcli.cli_lexicon import lexicon_app
    from vadcli.cli_lm import lm_app
    from vadcli.cli_study import study_app

    app.add_typer(lexicon_app, name="lexicon", help="Word lexicons: look up words, add NRC or CSV files.")
    cli_eval.register(app)
    cli_export.register(app)
    cli_model.register(app)
    app.add_typer(study_app, name="study", help="Browser studies with many participants (docs/study.md).")
    plain_metavars(app)
    app.add_typer(lm_app, name="lm", help="The EmoBank-tuned sentence model: train, evaluate, baselines.")


_mount_sub_apps()


def _click_exceptions() -> tuple[Any, ...]:
    """Click's exception modules: typer >= 0.29 bundles its own copy of click, older ones use click."""
    import importlib

    names = ("typer._click.exceptions", "typer.exceptions", "click.exceptions")
    return tuple(importlib.import_module(n) for n in names if _module_exists(n))


def _module_exists(name: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


def _classes(modules: tuple[Any, ...], name: str) -> tuple[type[BaseException], ...]:
    return tuple(getattr(m, name) for m in modules if isinstance(getattr(m, name, None), type))


def _check_robot_first(argv: Sequence[str]) -> None:
    """Answer an unknown ``--robot NAME`` before typer converts the other options (which imports
    pydantic) and before the command imports its back end: a usage error must come at once."""
    for index, word in enumerate(argv):
        if word == "--":
            return
        if word.startswith("--robot="):
            check_robot(word.split("=", 1)[1])
        elif word == "--robot" and index + 1 < len(argv):
            check_robot(argv[index + 1])


def main(argv: Sequence[str] | None = None) -> None:
    arguments = list(sys.argv[1:] if argv is None else argv)
    with reported_errors():
        _check_robot_first(arguments)
    modules = _click_exceptions()
    aborts = _classes(modules, "Abort")
    usage = _classes(modules, "ClickException")
    exits = _classes(modules, "Exit")
    help_requests = _classes(modules, "NoArgsIsHelpError")
    with reported_errors():
        try:
            code = app(args=arguments, prog_name="vad", standalone_mode=False)
        except aborts:
            raise KeyboardInterrupt from None
        except help_requests as error:
            error.show()  # type: ignore[attr-defined]
            raise SystemExit(0) from None
        except usage as error:
            text = error.format_message()  # type: ignore[attr-defined]
            message = text.splitlines()[0] if text else str(error)
            hint = ""
            ctx = getattr(error, "ctx", None)
            if ctx is not None:
                hint = f" (see '{ctx.command_path} --help')"
            sys.stderr.write(f"error: {message}{hint}\n")
            raise SystemExit(getattr(error, "exit_code", 2)) from None
        except exits as error:
            raise SystemExit(getattr(error, "exit_code", 0)) from None
        if isinstance(code, int) and code != 0:
            raise SystemExit(code)


def run() -> None:
    """The ``vad`` command: ``main``, then a quick exit. Once a command has finished (every output
    written, closed and renamed into place; the standard streams flushed) the process ends at once
    instead of tearing down its modules, which took about 60 ms (CasADi, h5py, numpy). If flushing
    fails (a closed pipe), or ``main`` ends in anything but success or ``SystemExit``, Python ends
    the process as usual."""
    try:
        main()
        code: object = 0
    except SystemExit as stop:
        code = stop.code
    if code is None:
        code = 0
    if not isinstance(code, int):
        sys.stderr.write(f"{code}\n")
        code = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BaseException:
        raise SystemExit(code) from None
    os._exit(code)
