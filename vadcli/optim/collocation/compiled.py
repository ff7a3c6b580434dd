"""Compiled NLP functions: CasADi's generated C for one transcription, compiled once, cached across processes.

A built solver's five functions (``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``)
are written as C by CasADi's ``CodeGenerator``, compiled by the system C compiler into a shared library
and loaded with ``casadi.external``. The task, alpha, target and network weights are the NLP's
*parameters*, so one library per (robot and its parameters, grid size, network architecture, lifting)
serves every task and every model. A process that finds the library skips the symbolic build of the
derivatives (0.3-0.7 s per NLP) and builds IPOPT on the loaded functions in milliseconds.

**In the background by default.** The generated C of one Cassie NLP is 145,000-155,000 (base, 90-96
intervals) to 360,000-380,000 (style, with the pooling kernels linked in) lines of straight-line
arithmetic; ``cc -O0`` needs about 15 s (base) and 33 s (style) of CPU for it, per grid size
(``docs/cassie.md`` §4). A process that misses the cache builds symbolically as before and starts one
detached, niced compile of that NLP (``python -m vadcli.optim.collocation.compiled JOB``; compiles run
one at a time) for later processes, which then load it instead of building: a cold Cassie batch of
three takes 1.7 s instead of 2.3 s. ``VAD_COMPILE=now`` compiles in the foreground; ``VAD_COMPILE=off``
compiles nothing (a library already in the cache is still loaded); ``VAD_NO_COMPILE=1``, or no C
compiler, turns all of this off, loading included.

**Never trusted blindly.** The cache directory (``$VAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/vad``, else
``~/.cache/vad``; libraries under ``casadi/``) and every file in it must belong to this user and not be
group- or world-writable, or the cache is refused with a one-line warning. Entries are named by a hash
of what the functions depend on (the key below: robot class and parameters, grid size, architecture,
lifting, CasADi version, compiler and flags, and the Python source that writes the C); the manifest
beside each library stores the library's and the generated source's SHA-256, checked before loading.
A loaded library is then checked against the symbolic NLP at a random point (values exactly, derivatives
against central differences); a library that fails any check is deleted and the NLP built symbolically.

The style NLP's two per-waypoint pooling blocks, where most of its function evaluation goes, are
compiled on their own and by default (``kernels``: a few thousand lines, about 2 s, at ``-O1``); a
style library here calls them, compiled from the same C at the kernels' flags and linked into it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import hashlib
import importlib
import inspect
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from vadcli.atomic import file_sha256

if TYPE_CHECKING:
    from vadcli.model.network import Architecture
    from vadcli.optim.collocation.problem import CollocationRobot
    from vadcli.optim.collocation.solver import Stage
    from vadcli.optim.collocation.transcription import Lifting, Transcription

FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
"""The solver functions IPOPT calls, in the library under these names."""
FLAGS = ("-O0", "-fPIC", "-shared")
"""Compiler flags. -O0: the generated functions are one long straight line of arithmetic, which
-O1 compiles 5-10x slower and evaluates no faster than CasADi's virtual machine (docs/cassie.md §4)."""
FORMAT = 2
STALE_LOCK_S = 1800.0
_CASADI_VERSION = str(getattr(ca, "__version__", "unknown"))
"""A compile lock older than this is from a compile that died; it is ignored."""

_SOURCES = (
    "vadcli/optim/collocation/compiled.py",
    "vadcli/optim/collocation/kernels.py",
    "vadcli/optim/collocation/problem.py",
    "vadcli/optim/collocation/solver.py",
    "vadcli/optim/collocation/transcription.py",
    "vadcli/model/casadi_net.py",
    "vadcli/model/network.py",
)
"""The Python source that writes the C (with the robot's own module): part of the key."""


@dataclass
class Counts:
    """What this process did with the cache (read by tests and the benchmark)."""

    loaded: int = 0
    compiled: int = 0
    scheduled: int = 0
    rejected: int = 0
    compile_s: float = 0.0


COUNTS = Counts()
_WARNED: set[str] = set()


def _warn(message: str) -> None:
    """One line on stderr, once per process and message."""
    if message not in _WARNED:
        _WARNED.add(message)
        sys.stderr.write(f"vad: warning: {message}\n")


MODES = ("off", "background", "now")


def mode() -> str:
    """``VAD_COMPILE`` (off, background or now; background by default, off with ``VAD_NO_COMPILE=1``)."""
    if not enabled():
        return "off"
    chosen = os.environ.get("VAD_COMPILE", "background")
    if chosen not in MODES:
        _warn(f"VAD_COMPILE must be one of {', '.join(MODES)}, got {chosen!r}; not compiling")
        return "off"
    return chosen


def enabled() -> bool:
    """Whether compiled NLPs may be used at all (loaded, and compiled if ``mode`` says so)."""
    return os.environ.get("VAD_NO_COMPILE", "") in ("", "0") and compiler() is not None


def active() -> bool:
    """Whether a process should look at the cache at all: compiling is asked for, or a cache folder
    exists to load from (checked before anything slower, such as asking the compiler its version)."""
    if os.environ.get("VAD_NO_COMPILE", "") not in ("", "0"):
        return False
    if os.environ.get("VAD_COMPILE", "background") == "off" and cache_dir(create=False) is None:
        return False
    return enabled()


@functools.cache
def compiler() -> tuple[str, str] | None:
    """(path, first line of ``--version``) of ``$CC`` (default ``cc``), or None without one."""
    path = shutil.which(os.environ.get("CC", "cc"))
    if path is None:
        return None
    try:
        version = subprocess.run(
            [path, "--version"], capture_output=True, text=True, timeout=30, check=True
        ).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return None
    return path, version


def _insecure(path: Path) -> str | None:
    """Why ``path`` (a directory or file) must not be trusted, or None."""
    info = path.lstat()
    if stat.S_ISLNK(info.st_mode):
        return f"{path} is a symbolic link"
    if info.st_uid != os.getuid():
        return f"{path} belongs to another user"
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path} is group- or world-writable"
    return None


def cache_dir(create: bool = True) -> Path | None:
    """The (created, checked) folder of compiled libraries, or None (with a warning) if it is unsafe;
    without ``create``, None also when it does not exist yet."""
    if os.environ.get("VAD_CACHE_DIR"):
        root = Path(os.environ["VAD_CACHE_DIR"])
    elif os.environ.get("XDG_CACHE_HOME"):
        root = Path(os.environ["XDG_CACHE_HOME"]) / "vad"
    else:
        root = Path.home() / ".cache" / "vad"
    folder = root / "casadi"
    if not create and not folder.is_dir():
        return None
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        for path in (root, folder):
            reason = _insecure(path)
            if reason is not None:
                _warn(f"not using the compiled-NLP cache: {reason}; building the NLP symbolically")
                return None
    except OSError as error:
        _warn(f"not using the compiled-NLP cache {folder}: {error.strerror}; building symbolically")
        return None
    return folder


@dataclass(frozen=True)
class Entry:
    """One NLP's library: what it depends on (``description``) and where it lives."""

    description: dict[str, Any]
    """JSON-able: robot class, its parameters, grid, architecture, lifting (rebuilds the NLP)."""
    key: str

    def library(self, folder: Path) -> Path:
        return folder / f"{self.key}.so"

    def manifest(self, folder: Path) -> Path:
        return folder / f"{self.key}.json"

    def lock(self, folder: Path) -> Path:
        return folder / f"{self.key}.lock"


@functools.cache
def _source_hash(robot_file: str) -> str:
    root = Path(__file__).resolve().parents[3]
    digest = hashlib.sha256()
    for name in (*_SOURCES, robot_file):
        path = Path(name) if Path(name).is_absolute() else root / name
        digest.update(path.read_bytes() if path.exists() else name.encode())
    return digest.hexdigest()


def entry(
    robot: CollocationRobot, steps: int, architecture: Architecture | None, lifting: Lifting
) -> Entry | None:
    """The cache entry of a transcription with the exact Hessian, or None when its robot cannot be
    rebuilt in another process (its parameters are not a dataclass) or there is no compiler."""
    parameters = robot.parameters
    found = compiler()
    if found is None or not dataclasses.is_dataclass(parameters) or isinstance(parameters, type):
        return None
    robot_type, parameter_type = type(robot), type(parameters)
    description = {
        "format": FORMAT,
        "robot": [robot_type.__module__, robot_type.__qualname__],
        "parameters_type": [parameter_type.__module__, parameter_type.__qualname__],
        "parameters": dataclasses.asdict(parameters),
        "steps": int(steps),
        "architecture": None if architecture is None else architecture.as_dict(),
        "lifting": lifting if architecture is not None else "none",
    }
    keyed = {
        **description,
        "parameters_repr": repr(parameters),
        "casadi": _CASADI_VERSION,
        "compiler": found[1],
        "flags": FLAGS,
        "source": _source_hash(inspect.getsourcefile(robot_type) or robot_type.__module__),
    }
    key = hashlib.sha256(json.dumps(keyed, sort_keys=True, default=repr).encode()).hexdigest()[:32]
    return Entry(description, key)


def _remove(*paths: Path) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


# ------------------------------------------------------------------------------------ loading
def load(found: Entry, transcription: Transcription) -> dict[str, ca.Function] | None:
    """The library's functions if it exists, is safe, has the recorded SHA-256 and matches
    ``transcription``'s symbolic NLP at a random point; None otherwise (a bad library is deleted)."""
    folder = cache_dir(create=False)
    if folder is None:
        return None
    library, manifest = found.library(folder), found.manifest(folder)
    if not (library.exists() and manifest.exists()):
        return None
    reason = _insecure(library) or _insecure(manifest)
    if reason is not None:
        _warn(f"not loading a compiled NLP: {reason}; building the NLP symbolically")
        return None
    try:
        record = json.loads(manifest.read_text())
        if not isinstance(record, dict):
            raise ValueError("its manifest is not a JSON object")
        if record.get("key") != found.key or record.get("library_sha256") != file_sha256(library):
            raise ValueError("its SHA-256 does not match the manifest")
        functions = {name: ca.external(name, str(library)) for name in FUNCTIONS}
        mismatch = verify(functions, transcription, np.random.default_rng())
        if mismatch is not None:
            raise ValueError(mismatch)
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as error:
        _warn(f"compiled NLP {library.name} rejected ({str(error).splitlines()[0]}); rebuilding it")
        COUNTS.rejected += 1
        _remove(library, manifest)
        return None
    COUNTS.loaded += 1
    return functions


def _close(a: np.ndarray, b: np.ndarray, tolerance: float) -> bool:
    scale = max(float(np.linalg.norm(a)), float(np.linalg.norm(b)), 1.0)
    return (
        bool(np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
        and float(np.linalg.norm(a - b)) <= tolerance * scale
    )


def _values(function: ca.Function, *args: Any) -> list[ca.DM]:
    return list(function.call([ca.DM(a) for a in args]))


def _dense(value: ca.DM) -> np.ndarray:
    return np.asarray(value.full()).reshape(-1)


def _times(matrix: ca.DM, vector: np.ndarray) -> np.ndarray:
    """A sparse matrix times a vector (never densified: the Jacobian has millions of zeros)."""
    return _dense(ca.mtimes(matrix, ca.DM(vector)))


def _lagrangian_gradient(
    functions: dict[str, ca.Function], x: np.ndarray, p: np.ndarray, lam_f: float, lam_g: np.ndarray
) -> np.ndarray:
    gradient = _dense(_values(functions["nlp_grad_f"], x, p)[1])
    jacobian = _values(functions["nlp_jac_g"], x, p)[1]
    return lam_f * gradient + _times(jacobian.T, lam_g)


def verify(
    functions: dict[str, ca.Function], transcription: Transcription, rng: np.random.Generator
) -> str | None:
    """None if the compiled functions are ``transcription``'s NLP at a random point (f and g to 1e-9
    relative; the gradient, the Jacobian and the Lagrangian Hessian times a random direction against
    central differences of the symbolic f and g, and of the compiled gradient of the Lagrangian, to
    1e-5); otherwise what differs. Two points are tried before a derivative mismatch counts (a kink
    of elu or max can fall between the difference points)."""
    nlp = transcription.nlp
    symbolic = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    n, n_p, n_g = transcription.n_decision, int(nlp["p"].numel()), transcription.n_constraints

    problem = "no point tried"
    for _ in range(2):
        x = rng.uniform(0.5, 1.5, n)
        p = rng.uniform(-0.5, 0.5, n_p)
        lam_f, lam_g = rng.uniform(0.5, 1.5), rng.standard_normal(n_g)
        f, g = (_dense(v) for v in _values(symbolic, x, p))
        if not (_close(_dense(_values(functions["nlp_f"], x, p)[0]), f, 1e-9)):
            return "the objective differs from the symbolic NLP"
        if not (_close(_dense(_values(functions["nlp_g"], x, p)[0]), g, 1e-9)):
            return "the constraints differ from the symbolic NLP"
        direction = rng.standard_normal(n)
        direction /= np.linalg.norm(direction)
        step = 1e-6
        f_plus, g_plus = (_dense(v) for v in _values(symbolic, x + step * direction, p))
        f_minus, g_minus = (_dense(v) for v in _values(symbolic, x - step * direction, p))
        gradient = _dense(_values(functions["nlp_grad_f"], x, p)[1])
        jacobian = _values(functions["nlp_jac_g"], x, p)[1]
        upper = _values(functions["nlp_hess_l"], x, p, lam_f, lam_g)[0]
        hessian_times = (
            _times(upper, direction) + _times(upper.T, direction) - _dense(ca.diag(upper)) * direction
        )

        checks = (
            ("gradient", np.atleast_1d(gradient @ direction), (f_plus - f_minus) / (2 * step)),
            ("Jacobian", _times(jacobian, direction), (g_plus - g_minus) / (2 * step)),
            (
                "Hessian",
                hessian_times,
                (
                    _lagrangian_gradient(functions, x + step * direction, p, lam_f, lam_g)
                    - _lagrangian_gradient(functions, x - step * direction, p, lam_f, lam_g)
                )
                / (2 * step),
            ),
        )
        failed = [name for name, exact, estimate in checks if not _close(exact, estimate, 1e-5)]
        if not failed:
            return None
        problem = f"the {', '.join(failed)} differ from central differences"
    return problem


# ---------------------------------------------------------------------------------- compiling
def schedule(found: Entry) -> None:
    """Compile ``found`` for later processes as ``mode`` says: not at all, now, or in a detached, niced
    child process; at most one compile per entry at a time (a lock file)."""
    chosen = mode()
    if chosen == "off":
        return
    folder = cache_dir()
    if folder is None or found.library(folder).exists():
        return
    lock = found.lock(folder)
    if not take_lock(lock):
        return  # another process compiles it
    job = json.dumps({"description": found.description, "key": found.key})
    if chosen == "now":
        try:
            compile_entry(found, folder)
        finally:
            _remove(lock)
        return
    if start_detached("vadcli.optim.collocation.compiled", job):
        COUNTS.scheduled += 1
    else:
        _remove(lock)


def take_lock(lock: Path) -> bool:
    """Create ``lock`` (a compile's claim on its entry) unless another process holds it; a lock older
    than ``STALE_LOCK_S`` is from a compile that died and is taken over."""
    try:
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink()
        descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except OSError:
        return False
    os.close(descriptor)
    return True


def start_detached(module: str, *arguments: str) -> bool:
    """Start ``python -m module arguments`` in a session of its own, silent, from the repository."""
    try:
        subprocess.Popen(
            [sys.executable, "-m", module, *arguments],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            cwd=str(Path(__file__).resolve().parents[3]),
        )
    except OSError:
        return False
    return True


@contextlib.contextmanager
def one_compile_at_a_time(folder: Path) -> Iterator[None]:
    """Hold the cache folder's compile lock (however many background compiles were started)."""
    with (folder / "compile.lock").open("a") as serial:
        fcntl.flock(serial, fcntl.LOCK_EX)
        yield


def _rebuild(description: dict[str, Any]) -> tuple[Any, Transcription]:
    """The robot and the transcription a description names (in the compiling process)."""
    from vadcli.model.network import Architecture
    from vadcli.optim.collocation.transcription import Transcription

    def named(module_and_name: list[str]) -> Any:
        module, name = module_and_name
        found: Any = importlib.import_module(module)
        for part in name.split("."):
            found = getattr(found, part)
        return found

    robot = named(description["robot"])(named(description["parameters_type"])(**description["parameters"]))
    architecture = description["architecture"]
    network = None if architecture is None else Architecture.from_dict(architecture)
    steps, lifting = description["steps"], description["lifting"]
    return robot, Transcription(robot, steps, network, lifting, compiled_kernels="now")


def compile_entry(found: Entry, folder: Path) -> bool:
    """Build the NLP, generate its C, compile it and install library + manifest atomically."""
    from vadcli.optim.collocation.solver import CollocationOptions, IpoptSolver

    tool = compiler()
    if tool is None:
        return False
    start = time.perf_counter()
    robot, transcription = _rebuild(found.description)
    again = entry(robot, found.description["steps"], transcription.architecture, transcription.lifting)
    if again is None or again.key != found.key:
        return False  # this process would build another NLP (changed code); compile nothing
    stage: Stage = "base" if transcription.architecture is None else "style"
    options = CollocationOptions(lifting=transcription.lifting)
    solver = IpoptSolver(transcription, options, stage).solver
    with tempfile.TemporaryDirectory(dir=folder, prefix="build-") as scratch:
        source = Path(scratch) / f"nlp_{found.key}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        for name in FUNCTIONS:
            generator.add(solver.get_function(name))
        generator.generate(scratch + os.sep)
        built = Path(scratch) / f"{found.key}.so"
        compile_start = time.perf_counter()
        objects = []
        if transcription.kernel_blocks is not None:  # the pooling kernels, at their own flags, linked in
            from vadcli.optim.collocation import kernels

            kernel = Path(scratch) / "kernel.c"
            kernel.write_text(kernels._source(transcription.kernel_blocks))
            flags = [flag for flag in kernels.FLAGS if flag != "-shared"]
            objects.append(str(kernel.with_suffix(".o")))
            step = subprocess.run(
                [tool[0], *flags, "-c", "-o", objects[-1], str(kernel)], capture_output=True, text=True
            )
            if step.returncode != 0:
                return False
        result = subprocess.run(
            [tool[0], *FLAGS, "-o", str(built), str(source), *objects, "-lm"], capture_output=True, text=True
        )
        compile_s = time.perf_counter() - compile_start
        if result.returncode != 0:
            return False
        os.chmod(built, 0o600)
        record = {
            "key": found.key,
            "description": found.description,
            "library_sha256": file_sha256(built),
            "source_sha256": file_sha256(source),
            "source_lines": sum(1 for _ in source.open()),
            "casadi": _CASADI_VERSION,
            "compiler": tool[1],
            "flags": list(FLAGS),
            "kernels": transcription.kernel_blocks is not None,
            "compile_s": compile_s,
            "total_s": time.perf_counter() - start,
        }
        os.replace(built, found.library(folder))
        manifest = Path(scratch) / "manifest.json"
        manifest.write_text(json.dumps(record, indent=1))
        os.chmod(manifest, 0o600)
        os.replace(manifest, found.manifest(folder))
    COUNTS.compiled += 1
    COUNTS.compile_s += compile_s
    return True


def main(argv: list[str]) -> int:
    """The background compile: ``python -m vadcli.optim.collocation.compiled JOB_JSON``."""
    job = json.loads(argv[0])
    found = Entry(job["description"], job["key"])
    folder = cache_dir()
    if folder is None:
        return 1
    try:
        os.nice(10)
        with one_compile_at_a_time(folder):
            return 0 if compile_entry(found, folder) else 1
    finally:
        _remove(found.lock(folder))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
