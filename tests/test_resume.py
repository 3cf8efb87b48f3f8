"""A run killed in the middle of a stage resumes where it stopped, and runs repeat themselves.

The integration clip runs once uninterrupted, once more from scratch (determinism: burial
depths within 1 mm), and once killed while dense is running (SIGTERM to Snakemake, SIGKILL to
the job), then restarted with ``--rerun-incomplete``: the jobs that had finished must not run
again, and the burial depth must be the uninterrupted run's.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from conftest import REPO
from poseidon.synth import generate_dive

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
OVERRIDES = {
    "evaluate": {"vsd": False},
    "templates": {"n_viewpoints": 24, "n_inplane": 8, "n_words": 64},
    "refine_pose": {"icp_samples": 1500, "icp_max_points": 5000},
}


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("resume")
    return generate_dive(
        root / "dive", seed=3, n_objects=1, difficulty="easy", n_frames=14, width=480,
        height=270, models=["barrel"], name="itest",
    )  # fmt: skip


def command(dive: Path, out: Path) -> list[str]:
    cfg = out.parent / f"{out.name}.yaml"
    cfg.write_text(yaml.safe_dump({"dives": [str(dive)], "results_dir": str(out), **OVERRIDES}))
    return [SNAKEMAKE, "--cores", "2", "--nolock", "--configfile", str(cfg), "--rerun-incomplete"]


def depth(out: Path) -> float:
    (burial,) = out.glob("itest/*/burial.json")
    doc = json.loads(burial.read_text())
    assert doc["status"] == "ok", doc["status"]
    return doc["burial_depth_m"]


def rules_run(log: str) -> list[str]:
    return re.findall(r"^(?:local)?rule (\w+):$", log, re.M)


@pytest.fixture(scope="module")
def uninterrupted(clip) -> float:
    out = clip.parent / "run_a"
    proc = subprocess.run(command(clip, out), cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return depth(out)


@pytest.mark.slow
def test_two_runs_from_scratch_give_the_same_depth(clip, uninterrupted):
    out = clip.parent / "run_b"
    proc = subprocess.run(command(clip, out), cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    difference = abs(depth(out) - uninterrupted)
    print(f"burial depth of two runs from scratch: {difference * 1000:.3f} mm apart")
    assert difference < 0.001


def _kill_during(proc: subprocess.Popen, script: str, timeout: float = 900) -> None:
    """SIGTERM to Snakemake while a job runs ``script``, then SIGKILL to that job."""
    deadline = time.monotonic() + timeout
    job = None
    while job is None and time.monotonic() < deadline and proc.poll() is None:
        for child in psutil.Process(proc.pid).children(recursive=True):
            try:
                if any(script in part for part in child.cmdline()):
                    job = child
                    break
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.2)
    assert job is not None, f"no {script} job was seen running"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    try:
        job.kill()
    except psutil.NoSuchProcess:
        pass
    try:
        proc.wait(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.slow
def test_killed_run_resumes_with_only_the_unfinished_jobs(clip, uninterrupted):
    out = clip.parent / "run_c"
    cmd = command(clip, out)
    with open(clip.parent / "run_c_first.log", "w+") as log:
        proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        _kill_during(proc, "dense.py")
        log.seek(0)
        first = log.read()
    assert proc.returncode != 0, "the killed run must not report success"
    finished = set(re.findall(r"Finished jobid: \d+ \(Rule: (\w+)\)", first))
    assert {"sfm", "undistort"} <= finished and "dense" not in finished, finished
    assert not list(out.glob("itest/*/dense.ply")), "no half-written dense.ply"
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    resumed = set(rules_run(proc.stdout + proc.stderr))
    assert "dense" in resumed and not (resumed & finished), (resumed, finished)
    assert abs(depth(out) - uninterrupted) < 0.001
