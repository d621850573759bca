"""Experiment sweeps: a spec file (configs/experiments/*.yaml) -> cells -> jobs on an executor -> results.

    spec.py       the spec format (cells as cw2-style grid / list blocks, steps, shared steps, resources,
                  metrics, tables, figures, the smoke size), read and checked
    plan.py       the spec expanded into units (shared steps, then cells) with their commands and hashes;
                  every spec error is found here, before anything runs
    job.py        one unit's steps run as `mpil` subprocesses, its state in files (done / failed markers)
    executors.py  a local process pool (jobs pinned to cores), submitit's local executor, SLURM job arrays
    runner.py     `mpil sweep run` and `mpil sweep status`
    report.py     `mpil sweep report`: results.json, results.md, figures

The sweep stands above `mpil.il` and `mpil.rl`: it calls the `mpil` command line (the CLI's entry points), never
the trainers' insides. docs/guides/sweeps.md is the user's guide.
"""

from mpil.sweep.plan import Plan, build_plan, default_out
from mpil.sweep.spec import Spec, load_spec

__all__ = ["Plan", "Spec", "build_plan", "default_out", "load_spec"]
