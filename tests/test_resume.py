"""A run killed in the middle of a stage resumes where it stopped.

The integration clip runs once uninterrupted (conftest's ``integration``) and once, on that
run's template sets (``templates_dir``), killed while dense is running (the job frozen,
SIGTERM to Snakemake, SIGKILL to the job), then restarted with ``--rerun-incomplete``: the
jobs that had finished must not run again, and the burial depth must be the uninterrupted
run's (within 1 mm).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from conftest import INTEGRATION_CONFIG, REPO, workflow_command


def depth(out: Path) -> float:
    (burial,) = out.glob("itest/*/burial.json")
    doc = json.loads(burial.read_text())
    assert doc["status"] == "ok", doc["status"]
    return doc["burial_depth_m"]


def _jobs_running(proc: subprocess.Popen, script: str) -> list[psutil.Process]:
    """Processes under Snakemake whose command line names ``script``."""
    found = []
    for child in psutil.Process(proc.pid).children(recursive=True):
        try:
            if any(script in part for part in child.cmdline()):
                found.append(child)
        except psutil.NoSuchProcess:
            continue
    return found


def _kill_during(proc: subprocess.Popen, script: str, timeout: float = 900) -> None:
    """Freeze the job running ``script`` once seen, SIGTERM Snakemake, then SIGKILL the job.

    The job is stopped (SIGSTOP) the moment it is seen so that a stage shorter than the
    signalling cannot finish first on a fast machine: the kill always lands mid-stage.
    """
    deadline = time.monotonic() + timeout
    jobs: list[psutil.Process] = []
    while not jobs and time.monotonic() < deadline and proc.poll() is None:
        jobs = _jobs_running(proc, script)
        if not jobs:
            time.sleep(0.02)
    assert jobs, f"no {script} job was seen running"
    for job in jobs:
        for member in [job, *job.children(recursive=True)]:
            try:
                member.suspend()
            except psutil.NoSuchProcess:
                pass
    proc.send_signal(signal.SIGTERM)
    for job in jobs:
        for member in [*job.children(recursive=True), job]:
            try:
                member.kill()
            except psutil.NoSuchProcess:
                pass
    try:
        proc.wait(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.slow
def test_killed_run_resumes_with_only_the_unfinished_jobs(integration, tmp_path):
    dive, done = integration
    shared = str(done / "templates")  # the uninterrupted run's sets: not built again
    cmd, out = workflow_command(tmp_path, [dive], **INTEGRATION_CONFIG, templates_dir=shared)
    cmd.append("--rerun-incomplete")
    with open(tmp_path / "first.log", "w+") as log:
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
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    resumed = set(re.findall(r"^(?:local)?rule (\w+):$", proc.stdout + proc.stderr, re.M))
    assert "dense" in resumed and not (resumed & finished), (resumed, finished)
    difference = abs(depth(out) - depth(done))
    print(f"resumed run against the uninterrupted one: {difference * 1000:.3f} mm")
    assert difference <= 1e-3
