"""Builds the compiled parts of vad (plain C, loaded with ctypes): VacuumBot's kernel (its rollout with
the adjoint, and the shooting planner's whole projected-Adam loop with the style network), and the
style networks' trainer (forward, backward and Adam for stacked networks, vadcli/model/_train.c).

Everything else is in pyproject.toml. Both extensions are optional: without a C compiler the install
still succeeds, the optimiser runs its loop in torch around the numpy implementation of the same
rollout, and training runs in torch (the same results to rounding, far slower).

-ffp-contract=off: no fused multiply-adds, so results do not depend on the compiler's choices. The
trainer also takes -fno-trapping-math, which changes no result (IEEE arithmetic as written; nothing
here traps) but lets GCC turn its branch-free per-unit loops, exp included, into vector code.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "robots.vacuumbot._rollout",
            sources=["robots/vacuumbot/_rollout.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
            libraries=["m"],
            optional=True,
        ),
        Extension(
            "vadcli.model._train",
            sources=["vadcli/model/_train.c"],
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-trapping-math"],
            libraries=["m"],
            optional=True,
        ),
    ]
)
