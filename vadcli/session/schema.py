"""The single source of truth for the session-file layout (HDF5), format version 1.

``docs/session-format.md`` is generated from ``LAYOUT`` (``python -m vadcli.session.schema``) and a test
holds the two equal. Every name used by the reader and writer is a constant here.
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
        f"{TRAJ_SUCCESS}, {TRAJ_OBJECTIVE}, {TRAJ_STYLE_COST}, {TRAJ_META} (JSON)",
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
        "network weights; <name> is 'vad' (ours) or an evaluation emotion (SEP); parameters "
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


def layout_markdown() -> str:
    """The layout table as Markdown (docs/session-format.md embeds it)."""
    lines = ["| path | kind | contents | note |", "|---|---|---|---|"]
    for path, kind, contents, note in LAYOUT:
        lines.append(f"| `{path}` | {kind} | {contents} | {note} |")
    return "\n".join(lines) + "\n"


def key(prefix: str, index: int) -> str:
    return f"{prefix}{index:0{KEY_DIGITS}d}"


if __name__ == "__main__":
    print(layout_markdown(), end="")
