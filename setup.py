"""Builds the one compiled part of vad: VacuumBot's rollout kernel (plain C, loaded with ctypes).

Everything else is in pyproject.toml. The extension is optional: without a C compiler the install
still succeeds and the optimiser uses the numpy implementation of the same rollout (slower).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "robots.vacuumbot._rollout",
            sources=["robots/vacuumbot/_rollout.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
