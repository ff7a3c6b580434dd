"""Session files: the HDF5 format every command reads and writes (see ``schema`` for the layout), and
the results files of ``vad experiment`` (``experiment_io``, records ``RunResult`` ...)."""

from vadcli.session.experiment_io import read_experiment_results, write_experiment_results
from vadcli.session.io import read_session, read_sessions, write_session
from vadcli.session.model import (
    ExperimentResults,
    Label,
    ModelRecord,
    RunResult,
    Session,
    StoredTrajectory,
    trajectory_uid,
)

__all__ = [
    "ExperimentResults",
    "Label",
    "ModelRecord",
    "RunResult",
    "Session",
    "StoredTrajectory",
    "read_experiment_results",
    "read_session",
    "read_sessions",
    "trajectory_uid",
    "write_experiment_results",
    "write_session",
]
