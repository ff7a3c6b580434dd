"""The single source of truth for the HDF5 layouts: session files (format version 1) and the results
files of ``vad experiment`` (``RESULTS_LAYOUT``, format version 2).

``docs/session-format.md`` embeds the tables generated from ``LAYOUT`` and ``RESULTS_LAYOUT``
(``python -m vadcli.session.schema``, ``--results`` and ``--limits``) and a test holds them equal.
Every name used by the readers and writers is a constant here.
"""

from __future__ import annotations

FORMAT_NAME = "vad-session"
FORMAT_VERSION = 1
"""Major version. A reader accepts files of its own major version and older ones it can migrate."""
FORMAT_MINOR = 0

# Root attributes
ATTR_FORMAT = "format"
ATTR_FORMAT_VERSION = "format_version"
ATTR_FORMAT_MINOR = "format_minor"
ATTR_TOOL_VERSION = "tool_version"
ATTR_CREATED_AT = "created_at"
ATTR_SESSION_ID = "session_id"
ATTR_ROBOT = "robot"
ATTR_ROBOT_SPEC = "robot_spec"

# Groups and datasets
TASKS = "tasks"
TRAJECTORIES = "trajectories"
LABELS = "labels"
MODEL = "model"
MODEL_NETWORKS = "networks"
EVALUATION = "evaluation"
PROVENANCE = "provenance"
HISTORY = "history"

TASK_PREFIX = "task_"
TRAJECTORY_PREFIX = "traj_"
KEY_DIGITS = 6

# Trajectory datasets and attributes
STATES = "states"
CONTROLS = "controls"
DTS = "dts"
FEATURES = "features"
TRAJ_UID = "uid"
TRAJ_TASK = "task"
TRAJ_ORIGIN = "origin"
TRAJ_TARGET = "target_vad"
TRAJ_TARGET_NAME = "target_name"
TRAJ_ROUND = "round"
TRAJ_SEED = "seed"
TRAJ_METHOD = "method"
TRAJ_MODEL_HASH = "model_hash"
TRAJ_SOLVER_STATUS = "solver_status"
TRAJ_SOLVER_ITERATIONS = "solver_iterations"
TRAJ_CONSTRAINT_VIOLATION = "constraint_violation"
TRAJ_WALL_TIME = "wall_time_s"
TRAJ_SUCCESS = "success"
TRAJ_OBJECTIVE = "objective"
TRAJ_STYLE_COST = "style_cost"
TRAJ_META = "meta"

# Label columns
LABEL_TRAJECTORY = "trajectory"
LABEL_VAD = "vad"
LABEL_SOURCE = "source"
LABEL_LABELLER = "labeller"
LABEL_TIME = "time"
LABEL_TEXT = "text"
LABEL_BACKEND = "text_backend"
LABEL_SOURCES = ("simulated", "human", "csv", "language")

# Model attributes
MODEL_METHOD = "method"
MODEL_ARCHITECTURE = "architecture"
MODEL_ROBOT = "robot"
MODEL_HASH = "sha256"
MODEL_TRAINING = "training"
MODEL_EMOTIONS = "emotions"

ORIGINS = ("query", "generate", "say", "evaluate", "import")

# ------------------------------------------------------------------ limits of what a reader accepts
# A session file may come from anyone. The reader checks every dataset's shape, dtype and size against
# these limits (and the robot spec in the file) before it reads any data, so memory stays bounded for
# any input; anything beyond them is one SessionFileError line naming the file and the HDF5 path.
MAX_FILE_BYTES = 2 * 2**30
"""A session file (or standard input, spooled to a temporary file) larger than this is refused unread."""
MAX_DATA_BYTES = 1 * 2**30
"""All the datasets of one file together, as float64 (the largest sizes a reader allocates)."""
MAX_CHUNK_BYTES = 64 * 2**20
"""One chunk of a chunked dataset (HDF5 decompresses whole chunks)."""
MAX_WAYPOINTS = 100_000
"""States per trajectory (T + 1): VacuumBot plans about 40, a 100 Hz minute of Cassie is 6,000."""
MAX_DIMENSION = 1_000
"""States, controls or features per waypoint (robot_spec), and each width of a network."""
MAX_TRAJECTORIES = 100_000
MAX_TASKS = 100_000
MAX_LABELS = 1_000_000
MAX_HISTORY = 10_000
"""Entries of /provenance/history (one per command that shaped the file)."""
MAX_NETWORKS = 64
"""Networks of a model (one per evaluation emotion for SEP)."""
MAX_NETWORK_VALUES = 10_000_000
"""Values of one network parameter."""
MAX_JSON_BYTES = 16 * 2**20
"""One JSON attribute or string (meta, params, robot_spec, training, a history entry, evaluation)."""
MAX_STRING_CHARS = 4_096
"""One plain string attribute or label cell (uid, labeller, the text of a label, ...)."""
MAX_DEPTH = 6
"""Group nesting (the layout's deepest dataset, /model/networks/<name>/<parameter>, is at depth 4)."""
MAX_MEMBERS = 1_000_000
"""Groups and datasets of one file."""

LIMITS: list[tuple[str, int, str]] = [
    ("MAX_FILE_BYTES", MAX_FILE_BYTES, "bytes of a session file or of standard input"),
    ("MAX_DATA_BYTES", MAX_DATA_BYTES, "bytes of all datasets of one file together (as float64)"),
    ("MAX_CHUNK_BYTES", MAX_CHUNK_BYTES, "bytes of one chunk of a chunked dataset"),
    ("MAX_WAYPOINTS", MAX_WAYPOINTS, "states per trajectory (T + 1)"),
    ("MAX_DIMENSION", MAX_DIMENSION, "states, controls or features per waypoint; each network width"),
    ("MAX_TRAJECTORIES", MAX_TRAJECTORIES, "trajectories per file"),
    ("MAX_TASKS", MAX_TASKS, "tasks per file"),
    ("MAX_LABELS", MAX_LABELS, "labels per file"),
    ("MAX_HISTORY", MAX_HISTORY, "entries of /provenance/history"),
    ("MAX_NETWORKS", MAX_NETWORKS, "networks of a model"),
    ("MAX_NETWORK_VALUES", MAX_NETWORK_VALUES, "values of one network parameter"),
    ("MAX_JSON_BYTES", MAX_JSON_BYTES, "bytes of one JSON attribute or string"),
    ("MAX_STRING_CHARS", MAX_STRING_CHARS, "characters of one plain string attribute or label cell"),
    ("MAX_DEPTH", MAX_DEPTH, "group nesting"),
    ("MAX_MEMBERS", MAX_MEMBERS, "groups and datasets of one file"),
]

LAYOUT: list[tuple[str, str, str, str]] = [
    (
        "/",
        "attrs",
        f"{ATTR_FORMAT}='{FORMAT_NAME}', {ATTR_FORMAT_VERSION}={FORMAT_VERSION} (int), "
        f"{ATTR_FORMAT_MINOR} (int), {ATTR_TOOL_VERSION}, {ATTR_CREATED_AT} (ISO 8601 UTC), "
        f"{ATTR_SESSION_ID} (uuid4), {ATTR_ROBOT}, {ATTR_ROBOT_SPEC} (JSON)",
        "identity: the file describes itself",
    ),
    (
        f"/{PROVENANCE}/{HISTORY}",
        "dataset (K,) UTF-8 str",
        "one JSON object per command that shaped the "
        "file: command, argv, options, seed, tool_version, time, parents [{path, sha256, session_id}]",
        "lineage",
    ),
    (
        f"/{TASKS}/{TASK_PREFIX}NNNNNN",
        "group, attrs",
        "params (JSON), seed (int, -1 if none)",
        "everything needed to rebuild the task",
    ),
    (
        f"/{TRAJECTORIES}/{TRAJECTORY_PREFIX}NNNNNN/{STATES}",
        "dataset (T+1, S) float64",
        "robot state per waypoint, the initial state first",
        "",
    ),
    (
        f"/{TRAJECTORIES}/{TRAJECTORY_PREFIX}NNNNNN/{CONTROLS}",
        "dataset (T, U) float64",
        "control k is held for dts[k] seconds",
        "",
    ),
    (f"/{TRAJECTORIES}/{TRAJECTORY_PREFIX}NNNNNN/{DTS}", "dataset (T,) float64", "seconds per interval", ""),
    (
        f"/{TRAJECTORIES}/{TRAJECTORY_PREFIX}NNNNNN/{FEATURES}",
        "dataset (T, F) float64",
        "the style network's input per waypoint 1..T (so training needs no robot back end)",
        "",
    ),
    (
        f"/{TRAJECTORIES}/{TRAJECTORY_PREFIX}NNNNNN",
        "attrs",
        f"{TRAJ_UID} (content hash), {TRAJ_TASK}, {TRAJ_ORIGIN} ({'|'.join(ORIGINS)}), {TRAJ_TARGET} (3,) "
        f"optional, {TRAJ_TARGET_NAME} optional, {TRAJ_ROUND}, {TRAJ_SEED}, {TRAJ_METHOD}, "
        f"{TRAJ_MODEL_HASH}, "
        f"{TRAJ_SOLVER_STATUS}, {TRAJ_SOLVER_ITERATIONS}, {TRAJ_CONSTRAINT_VIOLATION}, {TRAJ_WALL_TIME}, "
        f"{TRAJ_SUCCESS}, {TRAJ_OBJECTIVE}, {TRAJ_STYLE_COST}, {TRAJ_META} (JSON: the base solve's record, "
        "alpha, solver notes; plan_with and ensemble_members where an ensemble's members planned together)",
        "provenance and solver record of each trajectory",
    ),
    (
        f"/{LABELS}/{LABEL_TRAJECTORY}",
        "dataset (N,) UTF-8 str",
        "uid of the labelled trajectory",
        "labels are a columnar table",
    ),
    (f"/{LABELS}/{LABEL_VAD}", "dataset (N, 3) float64", "the label in [-1, 1]^3", ""),
    (f"/{LABELS}/{LABEL_SOURCE}", "dataset (N,) UTF-8 str", "|".join(LABEL_SOURCES), ""),
    (f"/{LABELS}/{LABEL_LABELLER}", "dataset (N,) UTF-8 str", "who gave the label", ""),
    (f"/{LABELS}/{LABEL_TIME}", "dataset (N,) UTF-8 str", "ISO 8601 UTC time of the label", ""),
    (f"/{LABELS}/{LABEL_TEXT}", "dataset (N,) UTF-8 str", "the word or sentence given, '' if numbers", ""),
    (
        f"/{LABELS}/{LABEL_BACKEND}",
        "dataset (N,) UTF-8 str",
        "what mapped the text to VAD, and its version",
        "",
    ),
    (
        f"/{MODEL}",
        "group, attrs",
        f"{MODEL_METHOD} (ours|sep|sep-all), {MODEL_ARCHITECTURE} (JSON), "
        f"{MODEL_ROBOT}, {MODEL_HASH}, {MODEL_TRAINING} (JSON summary), {MODEL_EMOTIONS} (JSON, SEP only)",
        "the trained style model",
    ),
    (
        f"/{MODEL}/{MODEL_NETWORKS}/<name>/<parameter>",
        "dataset float64",
        "network weights; <name> is 'vad' (ours; an ensemble adds members 'vad.1' ... 'vad.K-1') "
        "or an evaluation emotion (SEP); parameters "
        "waypoint.weight, waypoint.bias, hidden.weight, hidden.bias, head.weight, head.bias",
        "no pickles",
    ),
    (
        f"/{EVALUATION}",
        "group",
        "per-trajectory answers and metrics (JSON attrs and tables)",
        "written by `vad evaluate`",
    ),
]


# ------------------------------------------------------------------ experiment results files
RESULTS_FORMAT_NAME = "vad-experiment"
RESULTS_FORMAT_VERSION = 2
"""Major version. Version 1 kept each run as one JSON dataset (``V1_RESULT``); the reader migrates it."""
RESULTS_FORMAT_MINOR = 0

# Root attributes (besides format, format_version, format_minor, tool_version, created_at)
ATTR_UPDATED_AT = "updated_at"
ATTR_SETTINGS = "settings"
ATTR_SWEEPS = "sweeps"

RUNS = "runs"
"""One group per run, named ``run_group(key)``: ``ours/n6/s0`` is ``/runs/ours__n6__s0``."""

# Run attributes
RUN_KEY = "key"
RUN_METHOD = "method"
RUN_EMOTIONS = "emotions"
RUN_SEED = "seed"
RUN_TOOL_VERSION = "tool_version"
RUN_WALL_TIME = "wall_time_s"
RUN_SETTINGS = "settings"
RUN_EMOTION_NAMES = "emotion_names"
RUN_CHANCE = "chance"
RUN_TIMINGS = "timings"
RUN_WORKER = "worker"

# Run datasets
RUN_QUERIES = "queries"
CURVE_METRICS = ("quality", "top1", "top2", "success_rate")
"""The overall metric curves, one dataset each."""
PER_EMOTION = "per_emotion"
EMOTION_METRICS = ("quality", "top1", "top2")
"""The per-emotion metric curves, one (E, R) dataset each under ``per_emotion``."""
RUN_PHASES = "phases"
RUN_TRAINING = "training"

V1_RESULT = "result"
"""Version 1: the whole run as one JSON string dataset per run group."""
V1_PLAN_SETTINGS = ("alpha", "base_iterations", "style_iterations")
"""Version 1 settings held these at the top level; they now live under ``plan`` (``PlanSettings``)."""

RUN = f"/{RUNS}/<method>__n<N>__s<seed>"

RESULTS_LAYOUT: list[tuple[str, str, str, str]] = [
    (
        "/",
        "attrs",
        f"{ATTR_FORMAT}='{RESULTS_FORMAT_NAME}', {ATTR_FORMAT_VERSION}={RESULTS_FORMAT_VERSION} (int), "
        f"{ATTR_FORMAT_MINOR} (int), {ATTR_TOOL_VERSION}, {ATTR_CREATED_AT}, {ATTR_UPDATED_AT} "
        f"(ISO 8601 UTC), {ATTR_SETTINGS} (JSON: the RunSettings every run shares: rounds, batch, tasks, "
        "reuse, plan {alpha, base_iterations, style_iterations, plan_with}, restarts, train_iterations, "
        "robot, combine_batches, teacher, strategy, ensemble, population, population_queries, adapt; "
        f"missing ones take their defaults), {ATTR_SWEEPS} (JSON list: one object per `vad experiment` "
        "call: started_at, executor, workers, methods, emotions, seeds, status, wall_time_s, runs_done, "
        "host load)",
        "one file holds runs of one RunSettings",
    ),
    (
        RUN,
        "group, attrs",
        f"{RUN_KEY} (method/nN/sseed), {RUN_METHOD} (ours, sep or sep-all), {RUN_EMOTIONS} (int N), "
        f"{RUN_SEED} (int), {RUN_TOOL_VERSION}, {RUN_WALL_TIME} (float), {RUN_SETTINGS} (JSON), "
        f"{RUN_EMOTION_NAMES} (JSON list of N), {RUN_CHANCE} (JSON {{quality, top1, top2}}), "
        f"{RUN_TIMINGS} (JSON RunTimings: seconds per activity and per phase's optimisation), "
        f"{RUN_WORKER} (JSON {{pid, host}})",
        "one (method, N, seed) run: a RunResult",
    ),
    (
        f"{RUN}/{RUN_QUERIES}",
        "dataset (R,) int64",
        "labels the model had seen at each phase: 0, B, 2B, ... (R = rounds + 1)",
        "the curves' x axis",
    ),
    (
        f"{RUN}/<metric>",
        "dataset (R,) float64",
        f"the overall metric at each phase; <metric> is each of {', '.join(CURVE_METRICS)}; NaN where "
        "undefined",
        "the metric curves",
    ),
    (
        f"{RUN}/{PER_EMOTION}/<metric>",
        "dataset (N, R) float64",
        f"the metric per emotion (rows in {RUN_EMOTION_NAMES} order) at each phase; <metric> is each of "
        f"{', '.join(EMOTION_METRICS)}; NaN where undefined",
        "",
    ),
    (
        f"{RUN}/{RUN_PHASES}",
        "dataset (R,) UTF-8 str",
        "one JSON PhaseResult per phase: round, queries, evaluation (EvaluationSummary: settings, chance, "
        "overall and per-emotion metrics, every answer)",
        "typed and validated on read",
    ),
    (
        f"{RUN}/{RUN_TRAINING}",
        "dataset (K,) UTF-8 str",
        "one JSON TrainingSummary per round: round, sha256, labels, method, networks, trained_on_sha256, "
        "trajectories, options",
        "",
    ),
    (
        f"{RUN}/{V1_RESULT}",
        "dataset () UTF-8 str",
        "format version 1 only: the whole RunResult as JSON (settings with alpha and the iteration caps "
        "at the top level)",
        "read by migration, never written",
    ),
]


def layout_markdown(layout: list[tuple[str, str, str, str]] = LAYOUT) -> str:
    """A layout table as Markdown (docs/session-format.md embeds ``LAYOUT``'s and ``RESULTS_LAYOUT``'s)."""
    lines = ["| path | kind | contents | note |", "|---|---|---|---|"]
    for path, kind, contents, note in layout:
        lines.append(f"| `{path}` | {kind} | {contents} | {note} |")
    return "\n".join(lines) + "\n"


def results_layout_markdown() -> str:
    return layout_markdown(RESULTS_LAYOUT)


def limits_markdown() -> str:
    """The reader's limits (``LIMITS``) as Markdown; docs/session-format.md embeds it."""
    lines = ["| limit | value | what |", "|---|---|---|"]
    for name, value, what in LIMITS:
        lines.append(f"| `{name}` | {value:,} | {what} |")
    return "\n".join(lines) + "\n"


def key(prefix: str, index: int) -> str:
    return f"{prefix}{index:0{KEY_DIGITS}d}"


def run_key(method: str, emotions: int, seed: int) -> str:
    """The name of one experiment run, e.g. ``ours/n6/s0``."""
    return f"{method}/n{emotions}/s{seed}"


def run_group(run: str) -> str:
    """The group under ``/runs`` that holds run ``run`` (HDF5 names cannot hold '/')."""
    return run.replace("/", "__")


if __name__ == "__main__":
    import sys

    if "--results" in sys.argv[1:]:
        print(results_layout_markdown(), end="")
    elif "--limits" in sys.argv[1:]:
        print(limits_markdown(), end="")
    else:
        print(layout_markdown(), end="")
