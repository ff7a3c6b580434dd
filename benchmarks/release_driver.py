"""Plan N query trajectories with the authors' release, in one cold process; `release_compare.py` times it.

Run it with the *release's* Python (see the set-up in `release_compare.py`), never ours: it imports only the
standard library here and the release's own modules from ``--release DIR`` at run time. None of the
release's code is copied; this file calls its classes in the order its entry points do.

    python benchmarks/release_driver.py --release /tmp/release/src --robot vacuumbot --count 6 --json out.json

What one run does, as the release does it for a first round of queries (untrained network, uniform-random
target VADs, the work of `vad query --batch N`):

* ``vacuumbot``: ``Interface(CartEnv(config), config)`` as ``cart/cart_interface.py`` builds it (seeded
  by ``--seed``), the first-round curriculum of ``--count`` targets, then ``generate_trajectory`` for each:
  the base and the style optimisation of ``traj_opt.py``.
* ``cassie``: the same interface as ``full_cassie/full_cassie_interface.py`` builds it (external
  optimiser, local transport), the model exported as the release does before its first order, then for
  each target the optimiser's order handling of ``emotive_cassie_opti/dynamics/SLIP_opti.py``'s main
  block, in this process instead of a second one polling files: base solve, style cost from the exported
  network, style solve, whole-body motion, ``motion.csv`` and ``traj.pkl``.

What stands in for what the release cannot do here (as the anchor study §8.1 / Cassie §6.1 did):

* ``wandb`` and ``boxsdk`` are empty stub modules (logging and cloud transport only);
* ``nltk.pos_tag`` tags every word ``JJ`` (the tagger's data cannot be downloaded). This only widens the
  lexicon the release scans for the names it shows beside each query; it makes the release's start-up a
  little slower, never its optimisation;
* ``input()`` answers ``LFSYS`` (``SLIP_opti.py`` asks for the transport when imported);
* torch runs on one thread, as ``vad`` does.

The release reads and writes files relative to its working directory (sprites, ``../../shared``,
``data_<name>``). The driver builds a scratch tree in a temporary directory, with symbolic links to the
checkout's read-only parts, so the checkout is never written to.

On CasADi >= 3.7 the release's Cassie solves stop at IPOPT's first iteration (a NaN gradient) and it
silently returns its initial guess; the JSON counts each solve's IPOPT return status so a reader can see
whether the release really optimised.
"""

from __future__ import annotations

import argparse
import builtins
import contextlib
import importlib
import json
import os
import pickle
import sys
import tempfile
import time
import types
from pathlib import Path
from typing import Any


def _install_stubs() -> None:
    for name in ("wandb", "boxsdk"):
        stub = types.ModuleType(name)
        if name == "boxsdk":

            class DevelopmentClient:  # the release only reaches it with cloud transport
                def __init__(self, *args: object, **kwargs: object) -> None:
                    raise RuntimeError("boxsdk is a stub in this benchmark")

            stub.DevelopmentClient = DevelopmentClient  # type: ignore[attr-defined]
        sys.modules[name] = stub
    nltk = importlib.import_module("nltk")
    nltk.pos_tag = lambda words, *args, **kwargs: [(word, "JJ") for word in words]  # type: ignore[attr-defined]
    builtins.input = lambda prompt="": "LFSYS"


def _scratch_tree(release: Path, root: Path) -> Path:
    """Mirror the directories the release resolves relative paths in; only ``shared`` is writable."""
    (root / "shared").mkdir()
    for name in ("vad_ref.pkl", "actionables.pkl"):
        (root / "shared" / name).symlink_to(release / "shared" / name)
    for part in ("cart", "full_cassie"):
        (root / "robot_style_cost" / part).mkdir(parents=True)
    (root / "robot_style_cost" / "cart" / "resources").symlink_to(release / "robot_style_cost/cart/resources")
    (root / "emotive_cassie_opti" / "dynamics").mkdir(parents=True)
    for part in ("model", "motions"):
        (root / "emotive_cassie_opti" / part).symlink_to(release / "emotive_cassie_opti" / part)
    return root


def _interface(robot: str, count: int, seed: int) -> Any:
    """The release's ``Interface`` for ``robot``, as its entry point builds it; cwd is the robot's folder."""
    style_net = importlib.import_module("style_net")
    interface = importlib.import_module("interface")
    if robot == "vacuumbot":
        env_module = importlib.import_module("cart_env")
        config = style_net.StyleNetConfig(STATE_DIM=7, LM=[1e4, 1e4])
        environment_class = env_module.CartEnv
        extra: list[str] = []
    else:
        env_module = importlib.import_module("full_cassie_env")
        config = style_net.StyleNetConfig(STATE_DIM=13, LM=[])
        config.EXT_OPT = True
        config.CM_WAYPT_HID_DIMS = [16]
        config.CM_TRAJ_HID_DIMS = [32]
        environment_class = env_module.FullCassieEnv
        extra = ["--ext_opt_local"]
    config.FDBK_BATCH_SIZE = count  # the first-round curriculum's size
    sys.argv = [
        "driver",
        "0",
        "bench",
        "--retrain",
        "--clear_buffer",
        "--silent",
        "--seed",
        str(seed),
        *extra,
    ]
    return interface.Interface(environment_class(config), config)


def _vacuumbot(count: int, seed: int, scratch: Path, timings: dict[str, Any]) -> None:
    os.chdir(scratch / "robot_style_cost" / "cart")
    start, cpu = time.perf_counter(), time.process_time()
    ui = _interface("vacuumbot", count, seed)
    curriculum = ui.style_net.get_style_curriculum(ui.data_buffer, train=True)
    timings["setup_s"] = time.perf_counter() - start
    timings["setup_cpu_s"] = time.process_time() - cpu
    torch = importlib.import_module("torch")
    for target, _names in curriculum:
        start, cpu = time.perf_counter(), time.process_time()
        trajectory = ui.generate_trajectory(style_latent=torch.tensor(target, dtype=torch.float32))
        timings["trajectories"].append(
            {
                "seconds": time.perf_counter() - start,
                "cpu_seconds": time.process_time() - cpu,
                "waypoints": int(trajectory.N),
                "target": [float(v) for v in target],
            }
        )


def _cassie(count: int, seed: int, scratch: Path, timings: dict[str, Any]) -> None:
    import numpy as np

    os.chdir(scratch / "robot_style_cost" / "full_cassie")
    start, cpu = time.perf_counter(), time.process_time()
    ui = _interface("cassie", count, seed)
    ui.export_model()  # what generate_trajectory does before its first order (shared/params.pkl)
    curriculum = ui.style_net.get_style_curriculum(ui.data_buffer, train=True)
    os.chdir(scratch / "emotive_cassie_opti" / "dynamics")
    slip_module = importlib.import_module("SLIP_opti")
    style_cost_gen = importlib.import_module("kinematics.style_cost_gen")
    wholebody = importlib.import_module("kinematics.walking_wholebody_motion")
    optimiser = slip_module.SLIPOpti()
    timings["setup_s"] = time.perf_counter() - start
    timings["setup_cpu_s"] = time.process_time() - cpu
    shared = scratch / "shared"
    for target, _names in curriculum:
        start, cpu = time.perf_counter(), time.process_time()
        task = ui.env.get_task(None)
        order = {"task_dict": ui.env.np_task_dict(task.att_dict), "target_style": np.asarray(target)}
        cones = np.asarray(order["task_dict"]["cones"])
        obstacles = np.concatenate((cones, 0.125 * np.ones([len(cones), 2])), axis=1)
        goal = [float(v) for v in order["task_dict"]["target"]]
        initial = np.array([0.0, 0.0, 0.98] + 9 * [0.0])
        final = np.array([*goal, 0.98, *(5 * [0.0]), float(np.arctan2(goal[1], goal[0])), *(3 * [0.0])])
        base = optimiser.solve(initial, final, obstacles)
        base_status = optimiser.opti.stats()["return_status"]
        base_states, _ = optimiser.get_style_traj(base["states"], base["total_time"])
        optimiser.style_cost_fn = style_cost_gen.get_cost_fn(order["target_style"], N=base_states.shape[1])
        style = optimiser.solve(initial, final, obstacles, base)
        style_status = optimiser.opti.stats()["return_status"]
        motion = wholebody.WalkingMotionGenerator()
        motion.generate_wholebody_motion_from_opti(style)
        motion.export_motion_to_csv(str(shared / "motion.csv"))
        result = {}
        for kind, solution in (("base", base), ("style", style)):
            states, steps = optimiser.get_style_traj(solution["states"], solution["total_time"])
            result[kind] = {"states": states.T, "dTs": steps.T}
        with open(shared / "traj.pkl", "wb") as handle:
            pickle.dump(result, handle)
        timings["trajectories"].append(
            {
                "seconds": time.perf_counter() - start,
                "cpu_seconds": time.process_time() - cpu,
                "knots": int(optimiser.grid_num + 1),
                "base_status": base_status,
                "style_status": style_status,
                "base_time_s": float(base["total_time"]),
                "style_time_s": float(style["total_time"]),
                "style_moved": bool(np.max(np.abs(style["states"] - base["states"])) > 1e-6),
                "target": [float(v) for v in target],
            }
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--release", type=Path, required=True, help="checkout of robot_emotive_space")
    parser.add_argument("--robot", choices=["vacuumbot", "cassie"], required=True)
    parser.add_argument("--count", type=int, required=True, help="number of query trajectories")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", type=Path, required=True, help="where to write the timings")
    args = parser.parse_args()
    release = args.release.resolve()
    sys.dont_write_bytecode = True  # no __pycache__ in the checkout (its few modules compile in milliseconds)
    started = time.perf_counter()
    timings: dict[str, Any] = {"robot": args.robot, "count": args.count, "trajectories": []}
    os.environ.setdefault("MPLBACKEND", "Agg")
    code = release / "robot_style_cost"
    cassie = release / "emotive_cassie_opti"
    sys.path[:0] = [
        str(code),
        str(code / "cart"),
        str(code / "full_cassie"),
        str(cassie),
        str(cassie / "dynamics"),
    ]
    with tempfile.TemporaryDirectory(prefix="release-run-") as temporary:
        scratch = _scratch_tree(release, Path(temporary))
        # The release prints progress on stdout; keep it on stderr so stdout stays clean.
        with contextlib.redirect_stdout(sys.stderr):
            import_start, import_cpu = time.perf_counter(), time.process_time()
            _install_stubs()
            torch = importlib.import_module("torch")
            torch.set_num_threads(1)
            timings["import_s"] = time.perf_counter() - import_start
            timings["import_cpu_s"] = time.process_time() - import_cpu
            if args.robot == "vacuumbot":
                _vacuumbot(args.count, args.seed, scratch, timings)
            else:
                _cassie(args.count, args.seed, scratch, timings)
        os.chdir("/")
    timings["in_process_s"] = time.perf_counter() - started
    timings["casadi"] = sys.modules["casadi"].__version__ if "casadi" in sys.modules else None
    args.json.write_text(json.dumps(timings, indent=1))


if __name__ == "__main__":
    main()
