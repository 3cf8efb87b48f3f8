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
    call ``func`` with the rule's files; returns what it returns."""
    if snakemake.log:
        sys.stderr = open(snakemake.log[0], "w", buffering=1)  # noqa: SIM115 (the job's log)
        os.dup2(sys.stderr.fileno(), 2)
    return func(**rule_arguments(func, snakemake))
