"""The collocation NLP's build: what is (not) built, and that the faster builds give the same answers.

The style NLP's Jacobian and Hessian are MX graphs over small SX functions (the pooling blocks mapped
over the waypoints, the style head over [m, q] alone); their values against CasADi's own automatic
derivatives are held in ``test_cassie.py``. Here: the solver builds no parameter gradient, and a
solve does not depend on whether its NLP was built for it, reused from the cache, or built with the
parameter gradient as before.
"""

from __future__ import annotations

from itertools import combinations

import casadi as ca
import numpy as np
import torch

from robots.cassie import Cassie, CassieParameters
from robots.cassie.model import HULL_A, HULL_B, HULL_VERTICES
from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
from vadcli.optim.collocation import CollocationOptions, NLPCache, plan_collocation
from vadcli.optim.collocation import solver as solver_module
from vadcli.optim.collocation.solver import IpoptSolver
from vadcli.types import Task, Trajectory

ROBOT = Cassie(CassieParameters(phases=2))
"""12 intervals for every task: a small NLP, quick to build."""
ARCHITECTURE = Architecture(feature_dim=12, waypoint_hidden=16, trajectory_hidden=32, kind="vad")


def _styles(count: int) -> list[StyleTerm | None]:
    torch.manual_seed(3)
    weights = StyleNet(ARCHITECTURE).weights()
    targets = ([0.9, 0.8, 0.7], [-0.9, -0.8, -0.9], [0.5, -0.9, 0.2])
    return [StyleTerm(ARCHITECTURE, weights, np.array(targets[i % 3]), 1e5) for i in range(count)]


def _outputs(trajectories: list[Trajectory]) -> list[tuple]:
    """Everything a solve returns but its wall times."""
    out = []
    for t in trajectories:
        assert t.solve is not None
        record = {k: v for k, v in vars(t.solve).items() if k != "wall_time_s"}
        base = {k: v for k, v in t.meta["base_solve"].items() if k != "wall_time_s"}
        out.append((t.states.tobytes(), t.controls.tobytes(), t.dts.tobytes(), record, base))
    return out


def test_no_parameter_gradient_is_built() -> None:
    cache = NLPCache()
    task = ROBOT.sample_task(np.random.default_rng(0))
    plan_collocation(ROBOT, [task], _styles(1), CollocationOptions(), cache=cache)
    assert {key.stage for key in cache.solvers} == {"base", "style"}
    for solver in cache.solvers.values():
        functions = solver.solver.get_function()
        assert "nlp_grad" not in functions
        assert {"nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l"} <= set(functions)


def test_solves_are_bitwise_equal_built_cached_or_with_the_parameter_gradient(monkeypatch) -> None:
    rng = np.random.default_rng(4)
    tasks = [ROBOT.sample_task(rng) for _ in range(2)]
    styles = _styles(2)
    options = CollocationOptions()
    cache = NLPCache()
    first = _outputs(plan_collocation(ROBOT, tasks, styles, options, cache=cache))
    builds = cache.builds
    again = _outputs(plan_collocation(ROBOT, tasks, styles, options, cache=cache))
    assert cache.builds == builds  # the second batch re-solved the cached NLPs
    assert again == first
    # The former build: nlpsol's default, with the parameter gradient and lam_p.
    original = solver_module._ipopt_options

    def with_gradient(options: CollocationOptions, stage: solver_module.Stage) -> dict:
        built = original(options, stage)
        del built["calc_lam_p"], built["no_nlp_grad"]
        return built

    monkeypatch.setattr(solver_module, "_ipopt_options", with_gradient)
    other = NLPCache()
    before = _outputs(plan_collocation(ROBOT, tasks, styles, options, cache=other))
    assert any("nlp_grad" in s.solver.get_function() for s in other.solvers.values())
    assert before == first
    for states, _, _, record, base in first:
        assert record["status"] == "converged" and base["status"] == "converged"
        assert np.all(np.isfinite(np.frombuffer(states)))


def test_the_style_hessian_is_small_to_build() -> None:
    """The style Hessian is no longer one inlined expression per waypoint: its top-level function is
    a handful of calls, whatever the grid (it was ~750k SX instructions on 102 intervals)."""
    task = ROBOT.sample_task(np.random.default_rng(0))
    cache = NLPCache()
    solver = cache.get(ROBOT, ROBOT.intervals(task), ARCHITECTURE, CollocationOptions(), "style")
    assert isinstance(solver, IpoptSolver)
    hessian = solver.solver.get_function("nlp_hess_l")
    assert hessian.class_name() == "MXFunction"
    assert hessian.n_instructions() < 100
    n = solver.transcription.n_decision
    assert hessian.sparsity_out(0).size() == (n, n)
    assert hessian.sparsity_out(0).is_triu()


def test_hull_facets_are_the_planes_through_three_vertices_with_all_on_one_side() -> None:
    """The vectorised facet search at import gives exactly the facets of the plain definition."""
    facets = []
    for i, j, k in combinations(range(len(HULL_VERTICES)), 3):
        a, b, c = HULL_VERTICES[i], HULL_VERTICES[j], HULL_VERTICES[k]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal)
        if length < 1e-12:
            continue
        normal = normal / length
        offset = normal @ a
        side = HULL_VERTICES @ normal - offset
        if np.all(side <= 1e-9):
            facets.append(np.append(normal, offset))
        elif np.all(side >= -1e-9):
            facets.append(np.append(-normal, -offset))
    unique = np.unique(np.round(np.array(facets), 12) + 0.0, axis=0)
    assert np.array_equal(HULL_A, unique[:, :3]) and np.array_equal(HULL_B, unique[:, 3])
    assert HULL_A.shape == (21, 3)


def test_casadi_serialisation_round_trips_a_built_solver() -> None:
    """What a cross-process NLP cache would store: a serialised solver that loads and solves to
    the same iterate (docs/cassie.md measures why vad builds instead: loading is not faster)."""
    task = ROBOT.sample_task(np.random.default_rng(0))
    cache = NLPCache()
    solver = cache.get(ROBOT, ROBOT.intervals(task), None, CollocationOptions(), "base")
    loaded = ca.Function.deserialize(solver.solver.serialize())
    transcription = solver.transcription
    low, high = transcription.bounds(ROBOT.time_bounds(task))
    x0 = np.clip(transcription.pack(ROBOT.initial_guess(task)), low, high)
    parameters = transcription.parameters(ROBOT.task_vector(task), 0.0, np.zeros(3), np.zeros(0), np.zeros(0))
    arguments = {"x0": x0, "p": parameters, "lbx": low, "ubx": high}
    arguments |= {"lbg": transcription.lbg, "ubg": transcription.ubg}
    built, reloaded = solver.solver(**arguments), loaded(**arguments)
    assert np.array_equal(np.asarray(built["x"]), np.asarray(reloaded["x"]))
    assert loaded.stats()["return_status"] == "Solve_Succeeded"


def _scaled_task(scale: float) -> Task:
    """A sampled task with its goal and cones pulled towards the start: a shorter walk, a smaller grid."""
    task = Cassie(CassieParameters()).sample_task(np.random.default_rng(0))
    params = dict(task.params)
    params["goal"] = [g * scale for g in params["goal"]]
    params["cones"] = [[c * scale for c in cone] for cone in params["cones"]]
    return Task(robot="cassie", params=params, seed=None)


def test_a_batch_split_over_forked_processes_is_the_one_process_batch_bit_for_bit() -> None:
    robot = Cassie(CassieParameters())
    tasks = [_scaled_task(0.1), _scaled_task(0.2), _scaled_task(0.1)]
    assert [robot.intervals(t) for t in tasks] == [30, 36, 30]  # two grids: two children
    styles = _styles(3)
    options = CollocationOptions()
    here = plan_collocation(robot, tasks, styles, options, cache=NLPCache(), processes=1)
    seen: list[tuple[int, int]] = []
    split = plan_collocation(
        robot, tasks, styles, options, processes=2, progress=lambda done, total: seen.append((done, total))
    )
    assert _outputs(split) == _outputs(here)
    assert [t.task for t in split] == tasks
    assert seen[-1] == (3, 3) and len(seen) == 2  # one report per child, the parent counts


def test_only_a_cold_batch_of_several_grids_outside_a_daemon_is_split(monkeypatch) -> None:
    from vadcli.optim.collocation import plan as plan_module

    robot = Cassie(CassieParameters())
    tasks = [_scaled_task(0.1), _scaled_task(0.2)]
    monkeypatch.setattr(plan_module.os, "sched_getaffinity", lambda _: {0, 1, 2, 3})
    monkeypatch.setattr(plan_module.DEFAULT_CACHE, "solvers", {})  # cold, whatever ran before
    assert plan_module.parallel_processes(robot, tasks, None) == 2
    assert plan_module.parallel_processes(robot, tasks[:1] * 2, None) == 1  # one grid
    assert plan_module.parallel_processes(robot, tasks, NLPCache()) == 1  # a cache of the caller's own
    monkeypatch.setenv("VAD_PROCESSES", "1")
    assert plan_module.parallel_processes(robot, tasks, None) == 1
    monkeypatch.delenv("VAD_PROCESSES")
    monkeypatch.setattr(plan_module.os, "sched_getaffinity", lambda _: {0})
    assert plan_module.parallel_processes(robot, tasks, None) == 1  # one core
    monkeypatch.setattr(plan_module.os, "sched_getaffinity", lambda _: {0, 1})
    monkeypatch.setattr(plan_module.DEFAULT_CACHE, "solvers", {"built": None})
    assert plan_module.parallel_processes(robot, tasks, None) == 1  # warm: this process keeps its builds


def test_with_nlps_cheap_to_make_a_batch_is_split_by_task_and_is_still_the_one_process_batch(
    monkeypatch,
) -> None:
    """Where the compiled-NLP cache holds every NLP (here: build costs said to be cheap), tasks rather
    than grids go to processes; the trajectories are still those of one process, bit for bit."""
    from vadcli.optim.collocation import plan as plan_module

    robot = Cassie(CassieParameters())

    def moved(dx: float) -> Task:  # another task on the same grid: its cones moved a little
        params = dict(_scaled_task(0.1).params)
        params["cones"] = [[x + dx, y] for x, y in params["cones"]]
        return Task(robot="cassie", params=params, seed=None)

    tasks = [_scaled_task(0.1), moved(0.05), moved(-0.05)]
    grids = [robot.intervals(t) for t in tasks]
    assert len(set(grids)) == 1
    cheap = {grids[0]: plan_module.COMPILED_BUILD_COST_IN_SOLVES}
    # one grid's three tasks go to two processes once the NLPs cost next to nothing to make ...
    assert plan_module._split_by_task(robot, tasks, 2, cheap) == [[0, 2], [1]]
    assert plan_module._split_by_grid({grids[0]: [0, 1, 2]}, 2) == [[0, 1, 2]]  # ... not when they cost
    # the queries of one task stay together: they share its base solve
    assert plan_module._split_by_task(robot, [tasks[0], tasks[1], tasks[0]], 2, cheap) == [[0, 2], [1]]
    styles = _styles(3)
    options = CollocationOptions()
    here = plan_collocation(robot, tasks, styles, options, cache=NLPCache(), processes=1)
    monkeypatch.setattr(plan_module, "build_costs", lambda *args: cheap)
    split = plan_collocation(robot, tasks, styles, options, processes=2)
    assert _outputs(split) == _outputs(here)
    # three equal tasks on two cores end sooner in three processes sharing them (1.5 tasks' time, not 2)
    assert plan_module._task_processes(robot, tasks, 2, 4, cheap) == 3
    assert plan_module._task_processes(robot, tasks, 2, 2, cheap) == 2  # VAD_PROCESSES=2
    assert plan_module._task_processes(robot, [*tasks, moved(0.1)], 2, 4, cheap) == 2  # 2 + 2: even
    three = plan_collocation(robot, tasks, styles, options, processes=3)
    assert _outputs(three) == _outputs(here)


def test_build_costs_are_cheap_only_where_the_compiled_cache_holds_every_nlp(tmp_path, monkeypatch) -> None:
    from vadcli.optim.collocation import compiled
    from vadcli.optim.collocation import plan as plan_module

    robot = Cassie(CassieParameters())
    tasks = [_scaled_task(0.1), _scaled_task(0.2)]
    styles = _styles(2)
    options = CollocationOptions()
    monkeypatch.setenv("VAD_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("VAD_COMPILE", "background")
    expensive = plan_module.BUILD_COST_IN_SOLVES
    if compiled.compiler() is None:
        assert set(plan_module.build_costs(robot, tasks, styles, options).values()) == {expensive}
        return
    assert set(plan_module.build_costs(robot, tasks, styles, options).values()) == {expensive}  # empty cache
    steps = robot.intervals(tasks[0])
    folder = compiled.cache_dir(create=True)
    assert folder is not None
    for architecture in (None, ARCHITECTURE):  # pretend the first grid's two libraries were compiled
        found = compiled.entry(robot, steps, architecture, options.lifting)
        assert found is not None
        found.library(folder).write_bytes(b"")
        found.manifest(folder).write_text("{}")
    costs = plan_module.build_costs(robot, tasks, styles, options)
    assert costs == {steps: plan_module.COMPILED_BUILD_COST_IN_SOLVES, robot.intervals(tasks[1]): expensive}
    monkeypatch.setenv("VAD_NO_COMPILE", "1")
    assert set(plan_module.build_costs(robot, tasks, styles, options).values()) == {expensive}
