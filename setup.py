"""Builds the one compiled part of vad: VacuumBot's kernel (plain C, loaded with ctypes): its rollout
with the adjoint, and the shooting planner's whole projected-Adam loop with the style network.

Everything else is in pyproject.toml. The extension is optional: without a C compiler the install
still succeeds and the optimiser runs its loop in torch around the numpy implementation of the same
rollout (the same results, far slower).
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
        )
    ]
)
