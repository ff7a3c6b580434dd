"""The error hierarchy. Each class maps to a process exit code; messages are one line and say where."""

from __future__ import annotations


class VadError(Exception):
    """Base class for errors reported to the user as one line (no traceback)."""

    exit_code = 1


class InvalidInputError(VadError):
    """A value given by the user (flag, VAD triple, text, word) is wrong."""

    exit_code = 2


class InvalidOptionError(InvalidInputError):
    """An option is out of its allowed range."""


class UnknownRobotError(InvalidInputError):
    """No robot of that name is registered."""


class UnknownWordError(InvalidInputError):
    """A word is in no lexicon and no sentence model is available."""


class SessionFileError(VadError):
    """A session file is missing, not HDF5, truncated, foreign, of a newer version or inconsistent."""

    exit_code = 3


class OutputError(VadError):
    """An output cannot be written (it is the input, it exists, or the disk is full)."""

    exit_code = 4


class OutputBusyError(OutputError):
    """Another process holds the output's lock (another labeller, ``vad train``, ...)."""


class PreconditionError(VadError):
    """The inputs are valid but do not hold what the command needs (no labels, no model ...)."""

    exit_code = 5


class SolverError(VadError):
    """An optimisation failed and the caller asked for success."""

    exit_code = 6


class Interrupted(VadError):
    """The user pressed Ctrl-C; everything accepted so far is on disk."""

    exit_code = 130
