"""The Snakemake DAG: dry runs over hand-made dives, one broken object, two dives at once."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from conftest import REPO, write_dive

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


def dry_run(tmp_path: Path, dives: list[Path], *extra: str) -> subprocess.CompletedProcess:
    cfg = tmp_path / "survey.yaml"
    cfg.write_text(
        yaml.safe_dump({"dives": [str(d) for d in dives], "results_dir": str(tmp_path / "out")})
    )
    cmd = [SNAKEMAKE, "-n", "--nolock", "--quiet", "rules", "--configfile", str(cfg), *extra]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)


def scheduled(proc: subprocess.CompletedProcess) -> dict[str, int]:
    """Job counts per rule from the dry run's summary table."""
    counts = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"^(\w+)\s+(\d+)$", line.strip())
        if m and m.group(1) != "total":
            counts[m.group(1)] = int(m.group(2))
    return counts


def test_two_dives_schedule_every_object(tmp_path):
    d1 = write_dive(tmp_path / "a", name="dive_a", objects=("o1", "o2"))
    d2 = write_dive(tmp_path / "b", name="dive_b", objects=("o3", "o4", "o5"))
    proc = dry_run(tmp_path, [d1, d2])
    assert proc.returncode == 0, proc.stderr
    counts = scheduled(proc)
    assert counts.get("check_dive") == 2
    assert counts.get("check_object") == 5
    assert counts.get("all") == 1


def test_broken_object_is_reported_and_others_scheduled(tmp_path):
    d1 = write_dive(tmp_path / "a", name="dive_a", objects=("o1", "o2", "o3"))
    (d1 / "o2" / "frames" / "000001.png").write_bytes(b"")
    proc = dry_run(tmp_path, [d1])
    assert proc.returncode == 0, proc.stderr
    assert "skipping object o2" in proc.stderr and "zero-byte" in proc.stderr
    assert scheduled(proc).get("check_object") == 2


def test_unreadable_dive_stops_before_any_job(tmp_path):
    d1 = write_dive(tmp_path / "a", name="dive_a")
    (d1 / "objects.csv").write_text("object_id,cad_model,lat\nx,barrel,1\n")
    proc = dry_run(tmp_path, [d1])
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "objects.csv" in out and "'lon'" in out


@pytest.mark.parametrize("mistake", ["duplicate object_id", "overlay mask size", "crop"])
def test_dive_level_mistakes_stop_the_dry_run(tmp_path, mistake):
    """A mistake that every object of the dive would share stops the run before any job,
    naming the file and what was expected."""
    d1 = write_dive(tmp_path / "a", name="dive_a")
    settings = yaml.safe_load((d1 / "dive.yaml").read_text())
    if mistake == "duplicate object_id":
        csv = d1 / "objects.csv"
        csv.write_text(csv.read_text() + "obj_a,barrel,33.7,-118.4,890,\n")
        expected = "object_id 'obj_a' appears on lines 2, 4"
    elif mistake == "overlay mask size":
        Image.fromarray(np.zeros((12, 16), np.uint8)).save(d1 / "overlay.png")
        settings["overlay_mask"] = "overlay.png"
        expected = "the mask must have the size of the uncropped frames"
    else:
        settings["crop"] = [0, 0, 64, 24]
        expected = "reaches past the 32x24 frames"
    (d1 / "dive.yaml").write_text(yaml.safe_dump(settings))
    proc = dry_run(tmp_path, [d1])
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0 and expected in out and str(d1) in out, out


def test_duplicate_dive_names_refused(tmp_path):
    d1 = write_dive(tmp_path / "a", name="same")
    d2 = write_dive(tmp_path / "b", name="same")
    proc = dry_run(tmp_path, [d1, d2])
    assert proc.returncode != 0 and "share the name 'same'" in proc.stdout + proc.stderr


def test_bad_config_refused(tmp_path):
    d1 = write_dive(tmp_path / "a")
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump({"dives": [str(d1)], "results_dir": 3}))
    cmd = [SNAKEMAKE, "-n", "--nolock", "--configfile", str(cfg)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "results_dir" in proc.stdout + proc.stderr


def test_real_run_writes_checked_manifests(tmp_path):
    d1 = write_dive(tmp_path / "a", name="dive_a", objects=("o1", "o2"))
    (d1 / "o2" / "gt.json").write_text("{not json")
    cfg = tmp_path / "survey.yaml"
    out = tmp_path / "out"
    cfg.write_text(yaml.safe_dump({"dives": [str(d1)], "results_dir": str(out)}))
    targets = [str(out / "dive_a" / "input_report.json"), str(out / "dive_a" / "o1" / "input.json")]
    cmd = [SNAKEMAKE, *targets, "--cores", "1", "--nolock", "--configfile", str(cfg)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = yaml.safe_load((out / "dive_a" / "input_report.json").read_text())
    assert report["objects"] == ["o1"]
    assert "gt.json" in report["skipped"]["o2"] and "not valid JSON" in report["skipped"]["o2"]
    manifest = yaml.safe_load((out / "dive_a" / "o1" / "input.json").read_text())
    assert len(manifest["frames"]) == 3 and manifest["cad_model"] == "barrel"
    assert not (out / "dive_a" / "o2").exists()


def test_every_rule_runs_its_own_script_and_stage_function():
    """rule X -> workflow/scripts/X.py -> poseidon.<phase>.X.run, as docs/RULES.md says; the
    rule's named inputs, outputs and params are the function's keyword arguments."""
    import importlib
    import inspect

    sys.path.insert(0, str(REPO / "docs"))
    from rules_table import rules, table

    assert (REPO / "docs" / "RULES.md").read_text() == table(), "run python docs/rules_table.py"
    rows = rules()
    assert len(rows) >= 20
    for name, _, script, call in rows:
        assert script == f"workflow/scripts/{name}.py", (name, script)
        module, _, func = call.rpartition(".")
        assert module.startswith("poseidon.") and module.endswith(f".{name}") and func == "run"
        run = importlib.import_module(module).run
        params = inspect.signature(run).parameters.values()
        assert all(p.kind == p.KEYWORD_ONLY for p in params), (name, "takes keywords only")


def test_bad_backend_settings_stop_the_dag_naming_the_key(tmp_path):
    """Backend blocks are checked against each backend's declared options when the DAG is
    built: a misspelt key and a value of the wrong type are named."""
    dive = write_dive(tmp_path / "dive")
    cfg = tmp_path / "c.yaml"
    bad = {"dense": {"cpu": {"block_sise": 9}}, "templates": {"silhouette": {"n_rays": "16"}}}
    cfg.write_text(yaml.safe_dump({"dives": [str(dive)], "results_dir": str(tmp_path), **bad}))
    cmd = [SNAKEMAKE, "-n", "--nolock", "--configfile", str(cfg)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "dense.cpu: unknown setting 'block_sise'" in out
    assert "templates.silhouette.n_rays: expected int, got '16'" in out


def test_cluster_profile_gives_every_job_its_resources(tmp_path):
    # The sample dive through the SLURM profile, dry: each job's threads, memory and run time
    # as the scheduler will get them (run times scale with frames.max_frames, here 300).
    cmd = [SNAKEMAKE, "-n", "--nolock", "--profile", "profiles/slurm", "--forceall"]
    cmd += ["--config", f"results_dir={tmp_path / 'out'}"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = re.findall(r"^rule (\w+):\n(?:    .*\n)*?    resources: (.*)$", proc.stdout, re.M)
    per_rule = {name: dict(kv.split("=", 1) for kv in res.split(", ")) for name, res in jobs}
    assert {"sfm", "dense", "templates", "burial", "evaluate", "qa", "summary"} <= set(per_rule)
    for name, res in per_rule.items():
        assert int(res["mem_mb"]) >= 500 and int(res["runtime"]) >= 5, (name, res)
    assert per_rule["sfm"]["runtime"] == "150" and per_rule["sfm"]["mem_mb"] == "4000"
    assert int(per_rule["burial"]["mem_mb"]) >= 2 * 953  # its measured peak, 953 MiB


def job_threads(cores: int, *extra: str) -> dict[str, set[int]]:
    """Threads of each rule's jobs on the sample dive (3 objects), dry, forced."""
    cmd = [SNAKEMAKE, "-n", "--nolock", "--forceall", "--cores", str(cores), *extra]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out: dict[str, set[int]] = {}
    for rule, body in re.findall(r"^rule (\w+):\n((?:    .*\n)*)", proc.stdout, re.M):
        m = re.search(r"^    threads: (\d+)$", body, re.M)
        out.setdefault(rule, set()).add(int(m.group(1)) if m else 1)
    return out


def test_local_cores_are_shared_among_objects(tmp_path):
    # 3 objects on 2 cores: one thread per job, so two objects' sfm (one-threaded matching
    # and mapping) run side by side; on 8 cores each object gets 2; a rule's own cap stays.
    results = ["--config", f"results_dir={tmp_path / 'out'}"]
    two, eight = job_threads(2, *results), job_threads(8, *results)
    for rule in ("sfm", "undistort", "dense", "segment_cloud", "coarse_pose", "segment"):
        assert two[rule] == {1}, (rule, two[rule])
        assert eight[rule] == {2}, (rule, eight[rule])
    assert job_threads(64, *results)["sfm"] == {4}
    assert two["templates"] == {1}
