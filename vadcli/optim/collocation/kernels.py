"""Compiled pooling kernels: the style NLP's two per-waypoint derivative blocks as C, compiled once.

The lifted style NLP's Jacobian and Hessian spend most of their evaluation in two small SX functions
``map``-ped over the waypoints (``transcription._pool_derivatives``): one waypoint's rows of the
pooling equalities' Jacobian (about 3,000 instructions for Cassie) and its block of their Hessian
(about 6,500). CasADi's virtual machine runs them at about 4 ns an instruction; the same arithmetic
compiled is three to five times faster, and a trained Cassie style solve about a quarter faster
(``docs/cassie.md`` §4). Unlike a whole NLP (``compiled``), the two blocks are a few thousand lines
of C and compile in about 2 s at ``-O1``.

**Bit for bit.** The C is CasADi's own code generation of the same SX functions, compiled with
``-ffp-contract=off`` (no fused multiply-adds): each operation is the one the virtual machine does,
in the same order, so a solve on the kernels is the solve without them, to the last bit. A loaded
kernel is checked against its SX function at a random point and used only if every output is
identical.

**When they are compiled.** A process that builds a style NLP writes the blocks' C (about 25 ms) and
looks for a library compiled from exactly that source (its name is a hash of the source, the compiler
and the flags). Without one it uses the SX blocks and, by default, starts one detached, niced compile
for later processes (one compile at a time, shared with ``compiled``); with ``VAD_COMPILE=now`` it
compiles in the foreground and uses the result at once; with ``VAD_COMPILE=off`` it compiles nothing
and only loads what is there. ``VAD_NO_COMPILE=1``, or no C compiler, turns kernels
off. The libraries live in the compiled-NLP cache folder (``compiled.cache_dir``) under the
same rules: the folder and every file in it belong to this user and are not group- or world-writable,
and a manifest records each library's SHA-256, checked before it is loaded.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from vadcli.atomic import file_sha256
from vadcli.optim.collocation import compiled

FLAGS = ("-O1", "-ffp-contract=off", "-fPIC", "-shared")
"""-O1 evaluates as fast as -O2 here and compiles in half the time; no contraction into fused
multiply-adds, so every operation rounds as CasADi's virtual machine rounds it."""
FORMAT = 1
PREFIX = "kernel-"


COUNTS = compiled.Counts()
"""What this process did with kernels (read by tests and the benchmark)."""


def _source(blocks: tuple[ca.Function, ca.Function]) -> str:
    generator = ca.CodeGenerator("kernel.c", {"with_header": False})
    for block in blocks:
        generator.add(block)
    return str(generator.dump())


def _key(source: str, tool: tuple[str, str]) -> str:
    keyed = {
        "format": FORMAT,
        "source": hashlib.sha256(source.encode()).hexdigest(),
        "compiler": tool[1],
        "flags": FLAGS,
    }
    return hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:32]


def _paths(folder: Path, key: str) -> tuple[Path, Path, Path, Path]:
    """(library, manifest, source, lock) of one kernel."""
    stem = folder / f"{PREFIX}{key}"
    return (
        stem.with_suffix(".so"),
        stem.with_suffix(".json"),
        stem.with_suffix(".c"),
        stem.with_suffix(".lock"),
    )


Pair = tuple[ca.Function, ca.Function]


def kernels(blocks: Pair, foreground: bool | None = None) -> Pair:
    """``blocks`` as compiled functions when a verified library of exactly their C is in the cache
    (compiled first with ``VAD_COMPILE=now`` or ``foreground``); otherwise ``blocks`` themselves, with
    a compile started for later processes unless kernels are off."""
    chosen = compiled.mode()
    if foreground is None:
        foreground = chosen == "now"
    load_only = chosen == "off" and not foreground
    tool = compiled.compiler() if compiled.enabled() else None
    folder = compiled.cache_dir(create=not load_only) if tool is not None else None
    if tool is None or folder is None:
        return blocks
    source = _source(blocks)
    key = _key(source, tool)
    found = _load(folder, key, blocks)
    if found is not None or load_only:
        return found or blocks
    if _schedule(folder, key, source, foreground=foreground):
        return _load(folder, key, blocks) or blocks
    return blocks


def _load(folder: Path, key: str, blocks: Pair) -> Pair | None:
    """The library's functions if it exists, is safe, has its manifest's SHA-256 and gives ``blocks``'
    outputs bit for bit at a random point; None otherwise (a bad library is deleted)."""
    library, manifest, _, _ = _paths(folder, key)
    if not (library.exists() and manifest.exists()):
        return None
    reason = compiled._insecure(library) or compiled._insecure(manifest)
    if reason is not None:
        compiled._warn(f"not loading a compiled kernel: {reason}")
        return None
    try:
        record = json.loads(manifest.read_text())
        if not isinstance(record, dict):
            raise ValueError("its manifest is not a JSON object")
        if record.get("key") != key or record.get("library_sha256") != file_sha256(library):
            raise ValueError("its SHA-256 does not match the manifest")
        loaded = (ca.external(blocks[0].name(), str(library)), ca.external(blocks[1].name(), str(library)))
        for block, kernel in zip(blocks, loaded, strict=True):
            if not identical(block, kernel, np.random.default_rng()):
                raise ValueError(f"{block.name()} differs from its SX function")
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as error:
        reason = str(error).splitlines()[0]
        compiled._warn(f"compiled kernel {library.name} rejected ({reason}); using CasADi's functions")
        COUNTS.rejected += 1
        compiled._remove(library, manifest)
        return None
    COUNTS.loaded += 1
    return loaded


def identical(block: ca.Function, kernel: ca.Function, rng: np.random.Generator) -> bool:
    """Whether ``kernel`` gives ``block``'s outputs bit for bit at a random point (and has its shape)."""
    if kernel.n_in() != block.n_in() or kernel.n_out() != block.n_out():
        return False
    inputs = []
    for index in range(block.n_in()):
        sparsity = block.sparsity_in(index)
        if kernel.sparsity_in(index) != sparsity:
            return False
        inputs.append(ca.DM(sparsity, rng.uniform(0.5, 1.5, sparsity.nnz())))
    for want, got in zip(block.call(inputs), kernel.call(inputs), strict=True):
        if want.sparsity() != got.sparsity():
            return False
        a, b = np.asarray(want.nonzeros()), np.asarray(got.nonzeros())
        if not (np.all(np.isfinite(a)) and np.array_equal(a, b)):
            return False
    return True


def _schedule(folder: Path, key: str, source: str, foreground: bool) -> bool:
    """Start (or, ``foreground``, run) the compile of ``source`` unless another process compiles it;
    True when a foreground compile installed the library."""
    _, _, source_path, lock = _paths(folder, key)
    if not compiled.take_lock(lock):
        return False  # another process compiles it
    try:
        with tempfile.NamedTemporaryFile("w", dir=folder, prefix="source-", suffix=".c", delete=False) as out:
            out.write(source)
        os.chmod(out.name, 0o600)
        os.replace(out.name, source_path)
    except OSError:
        compiled._remove(lock)
        return False
    if foreground:
        try:
            return compile_kernel(folder, key)
        finally:
            compiled._remove(lock)
    if compiled.start_detached("vadcli.optim.collocation.kernels", str(folder), key):
        COUNTS.scheduled += 1
    else:
        compiled._remove(lock, source_path)
    return False


def compile_kernel(folder: Path, key: str) -> bool:
    """Compile ``folder``'s source of ``key`` (refused unless it is exactly the source the key names)
    and install library + manifest atomically; the source is removed either way."""
    tool = compiled.compiler()
    library, manifest, source_path, _ = _paths(folder, key)
    try:
        if tool is None or compiled._insecure(source_path) is not None:
            return False
        if _key(source_path.read_text(), tool) != key:
            return False
        with tempfile.TemporaryDirectory(dir=folder, prefix="build-") as scratch:
            built = Path(scratch) / "kernel.so"
            start = time.perf_counter()
            result = subprocess.run(
                [tool[0], *FLAGS, "-o", str(built), str(source_path), "-lm"], capture_output=True, text=True
            )
            if result.returncode != 0:
                return False
            os.chmod(built, 0o600)
            record = {
                "key": key,
                "library_sha256": file_sha256(built),
                "source_sha256": file_sha256(source_path),
                "compiler": tool[1],
                "flags": list(FLAGS),
                "compile_s": time.perf_counter() - start,
            }
            written = Path(scratch) / "manifest.json"
            written.write_text(json.dumps(record, indent=1))
            os.chmod(written, 0o600)
            os.replace(built, library)
            os.replace(written, manifest)
    except OSError:
        return False
    finally:
        compiled._remove(source_path)
    COUNTS.compiled += 1
    return True


def main(argv: list[str]) -> int:
    """The background compile: ``python -m vadcli.optim.collocation.kernels FOLDER KEY``."""
    folder, key = Path(argv[0]), argv[1]
    try:
        os.nice(10)
        if compiled.cache_dir() != folder:
            return 1
        with compiled.one_compile_at_a_time(folder):
            return 0 if compile_kernel(folder, key) else 1
    finally:
        compiled._remove(_paths(folder, key)[3])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
