"""The rule-script helper: arguments by name, the job's thread budget, profiles on request."""

import pstats
from types import SimpleNamespace

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from poseidon.core.snake import run_rule


class Files(dict):
    """What a rule's input, output and params look like to a script: named, with items()."""


def fake_job(tmp_path, threads=1, **inputs):
    return SimpleNamespace(
        input=Files(inputs),
        output=Files(report=str(tmp_path / "out.json")),
        params=Files(conf={"k": 2}),
        threads=threads,
        log=[],  # a log would take over the test session's file descriptor 2
        wildcards=["dive_a", "barrel_01"],
        rule="stage",
    )


def blas_threads(*, cloud, report, conf, threads):
    """A stage function: what it was given and the BLAS pools' threads while it runs."""
    np.ones((64, 64)) @ np.ones((64, 64))
    return {
        "cloud": cloud,
        "report": report,
        "conf": conf,
        "threads": threads,
        "blas": sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}),
    }


def test_a_one_thread_job_runs_numpy_on_one_thread_with_its_files_by_name(tmp_path):
    with threadpool_limits(limits=2):
        got = run_rule(blas_threads, fake_job(tmp_path, threads=1, cloud="c.ply", other="x"))
    assert got["blas"] == [1]
    assert got["cloud"] == "c.ply" and got["conf"] == {"k": 2} and got["threads"] == 1
    assert got["report"].endswith("out.json")


def test_a_missing_input_is_named(tmp_path):
    with pytest.raises(TypeError, match="cloud"):
        run_rule(blas_threads, fake_job(tmp_path))


def test_profile_folder_gets_the_jobs_statistics(tmp_path, monkeypatch):
    monkeypatch.setenv("POSEIDON_PROFILE", str(tmp_path / "prof"))
    run_rule(blas_threads, fake_job(tmp_path, cloud="c.ply"))
    stats = pstats.Stats(str(tmp_path / "prof" / "stage-dive_a-barrel_01.prof"))
    assert any(name == "blas_threads" for _, _, name in stats.stats)
