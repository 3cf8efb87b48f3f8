"""The integration clip through a real one-node SLURM cluster (tests/slurm_cluster.py) with the
cluster profile: every rule runs as a SLURM job, and the burial depth is the local run's.

The run is submitted by the first test of the session and checked by the last (conftest orders
them): it spends most of its time waiting on the scheduler, so the other tests run meanwhile.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

import slurm_cluster
from conftest import INTEGRATION_CLIP, INTEGRATION_CONFIG, REPO, SNAKEMAKE


@dataclass
class ClusterRun:
    proc: subprocess.Popen
    out: Path
    log: Path
    started: float


@pytest.fixture(scope="session")
def cluster_run(tmp_path_factory):
    """The one-node cluster up and the integration clip submitted to it, running in the
    background; the daemons are stopped by pid at the end of the session."""
    from poseidon.synth import generate_dive

    try:
        slurm_cluster.check_host()
    except slurm_cluster.ClusterUnavailable as exc:
        pytest.skip(str(exc))
    state = tmp_path_factory.mktemp("slurm")
    pids = slurm_cluster.up(state)
    try:
        work = tmp_path_factory.mktemp("slurm_run")
        dive = generate_dive(work / "dive", name="itest", **INTEGRATION_CLIP)
        cmd, out = slurm_command(work, dive)
        log = work / "snakemake.log"
        with open(log, "w") as sink:
            proc = subprocess.Popen(
                ["timeout", "-k", "30", "1800", *cmd], cwd=REPO, stdout=sink, stderr=sink
            )
        yield ClusterRun(proc, out, log, time.monotonic())
        if proc.poll() is None:
            proc.terminate()
            proc.wait(60)
    finally:
        slurm_cluster.down(state, pids)


def slurm_command(workdir: Path, dive: Path) -> tuple[list[str], Path]:
    """``snakemake --profile profiles/slurm`` on ``dive`` as the README gives it, with what a
    cluster without accounting needs (squeue for job states) and quick status checks."""
    out = workdir / "out"
    cfg = workdir / "config.yaml"
    cfg.write_text(
        yaml.safe_dump({"dives": [str(dive)], "results_dir": str(out), **INTEGRATION_CONFIG})
    )
    cmd = [SNAKEMAKE, "--configfile", str(cfg), "--nolock"]
    cmd += slurm_cluster.snakemake_args(workdir / "slurm_logs")
    return cmd, out


def submitted(log: str) -> dict[str, list[str]]:
    """SLURM job ids by rule, from Snakemake's log of a cluster run."""
    rules: dict[str, str] = {}
    current = None
    for line in log.splitlines():
        if m := re.match(r"^(?:local)?rule (\w+):", line):
            current = m.group(1)
        elif (m := re.match(r"^\s+jobid: (\d+)", line)) and current:
            rules[m.group(1)] = current
    ids: dict[str, list[str]] = {}
    for job, slurm_id in re.findall(r"Job (\d+) has been submitted with SLURM jobid (\d+)", log):
        ids.setdefault(rules[job], []).append(slurm_id)
    return ids


def test_cluster_run_is_submitted(cluster_run):
    # First of the session: the run is under way (or done) before the other tests start.
    assert cluster_run.proc.poll() in (None, 0), cluster_run.log.read_text()[-3000:]


def test_integration_dive_on_slurm(cluster_run, integration):
    dive, local = integration
    returncode = cluster_run.proc.wait(timeout=1800)
    wall = time.monotonic() - cluster_run.started
    log = cluster_run.log.read_text()
    assert returncode == 0, log[-4000:]
    out = cluster_run.out
    # Every rule the local run ran (one benchmark file each) ran here as a SLURM job.
    local_rules = {re.sub(r"-[0-9a-f]{12}$", "", p.stem) for p in local.rglob("benchmarks/*.tsv")}
    ids = submitted(log)
    assert len(local_rules) >= 15 and local_rules <= set(ids), (local_rules - set(ids), log[-3000:])
    assert not re.search(r"^localrule (?!all:)", log, re.M), "a rule ran on the submit host"
    # slurmctld knows each of them as a job that completed on the node.
    states = subprocess.run(
        ["squeue", "-h", "--states=all", "-o", "%i %T %N"], capture_output=True, text=True
    ).stdout
    known = {i: (s, n) for i, s, n in (line.split() for line in states.splitlines())}
    every = [i for v in ids.values() for i in v]
    assert all(known.get(i, ("?", "?")) == ("COMPLETED", "localhost") for i in every), states
    # ... and each wrote its SLURM log, named by its job id, under its rule.
    logs = out.parent / "slurm_logs"
    for rule, rule_ids in ids.items():
        assert all(list(logs.glob(f"rule_{rule}/**/{i}.log")) for i in rule_ids), rule
    span = f"{min(every, key=int)}-{max(every, key=int)}"
    print(f"\n{len(every)} SLURM jobs (ids {span}), done {wall:.0f} s after submission")

    name = next(local.rglob("burial.json")).relative_to(local)
    here, there = (json.loads((root / name).read_text()) for root in (out, local))
    assert here["status"] == "ok"
    assert abs(here["burial_depth_m"] - there["burial_depth_m"]) <= 1e-3
    # Nothing refers to a job's scratch space: no hand-off through node-local folders.
    for path in out.rglob("*.json"):
        text = path.read_text()
        assert ".snakemake/" not in text and "/tmp/tmp" not in text, path
