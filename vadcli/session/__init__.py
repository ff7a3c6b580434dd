"""Session files: the HDF5 format every command reads and writes (see ``schema`` for the layout)."""

from vadcli.session.io import read_session, read_sessions, write_session
from vadcli.session.model import Label, ModelRecord, Session, StoredTrajectory, trajectory_uid

__all__ = [
    "Label",
    "ModelRecord",
    "Session",
    "StoredTrajectory",
    "read_session",
    "read_sessions",
    "trajectory_uid",
    "write_session",
]
