"""The one helper rule scripts use: call a stage function with the rule's files.

A stage function takes its inputs, outputs and params as keyword arguments named as the rule
names them (``conf`` for the stage's settings, ``threads`` where it runs threads), so a rule
script is three lines and the names in the rule and in the function are the same.
"""

from __future__ import annotations

import inspect
import os
import sys
from collections.abc import Callable


def rule_arguments(func: Callable, snakemake) -> dict:
    """The keyword arguments of ``func`` that the rule provides: named inputs, outputs and
    params, and ``threads``. A list with one file (an input function's optional file) is
    passed as that file, an empty one as None."""
    given = {}
    for group in (snakemake.input, snakemake.output, snakemake.params):
        for name, value in group.items():
            given[name] = value
    given["threads"] = snakemake.threads
    wanted = inspect.signature(func).parameters
    missing = [
        n
        for n, p in wanted.items()
        if n not in given and p.default is inspect.Parameter.empty and p.kind == p.KEYWORD_ONLY
    ]
    if missing:
        raise TypeError(f"{func.__module__}.{func.__name__}: the rule gives no {missing}")
    return {n: given[n] for n in wanted if n in given}


def run_rule(func: Callable, snakemake):
    """Send stderr, the C++ libraries' file descriptor 2 included, to the rule's log, then
    call ``func`` with the rule's files; returns what it returns.

    The BLAS and OpenMP pools get the job's threads: Snakemake sets ``OMP_NUM_THREADS`` for
    shell jobs only, and a script job's numpy would otherwise start a thread per core beside
    the jobs running next to it (a 1-thread job's skinny products then ran 2x slower on a
    2-core machine). With ``POSEIDON_PROFILE`` set to a folder, the call runs under cProfile
    and its statistics go to ``<folder>/<rule>-<wildcards>.prof`` (``python -m pstats``)."""
    from threadpoolctl import threadpool_limits

    if snakemake.log:
        sys.stderr = open(snakemake.log[0], "w", buffering=1)  # noqa: SIM115 (the job's log)
        os.dup2(sys.stderr.fileno(), 2)
    kwargs = rule_arguments(func, snakemake)
    folder = os.environ.get("POSEIDON_PROFILE")
    with threadpool_limits(limits=max(1, int(snakemake.threads))):
        if not folder:
            return func(**kwargs)
        return _profiled(func, kwargs, folder, snakemake)


def _profiled(func: Callable, kwargs: dict, folder: str, snakemake):
    import cProfile

    wildcards = "-".join(str(v) for v in snakemake.wildcards)
    name = "-".join(p for p in (snakemake.rule, wildcards) if p)
    os.makedirs(folder, exist_ok=True)
    with cProfile.Profile() as profile:
        try:
            return func(**kwargs)
        finally:
            profile.dump_stats(os.path.join(folder, f"{name}.prof"))
