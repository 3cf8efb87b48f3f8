"""A one-node SLURM cluster on this machine for the cluster test and benchmark.

Debian's slurmctld, slurmd and munge (installed when missing), a slurm.conf for this one node
at /etc/slurm/slurm.conf (the jobstep plugin drops ``SLURM_CONF`` before its inner ``srun``),
and the three daemons run in the foreground as children of this process, so that ``stop`` ends
them by the pids it started, never by name. No systemd, cgroups or accounting database: jobs
are tracked by process (proctrack/linuxproc) and their state read with ``squeue``, whose memory
of ended jobs (MinJobAge) outlasts the workflow's status checks.

    python tests/slurm_cluster.py up STATE_DIR     start it; pids in STATE_DIR/pids.json
    python tests/slurm_cluster.py down STATE_DIR   stop what ``up`` started
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

PACKAGES = ("slurmctld", "slurmd", "slurm-client", "munge")
CONF = Path("/etc/slurm/slurm.conf")
MARK = "# One-node test cluster written by poseidon's tests/slurm_cluster.py"
MIN_JOB_AGE_S = 3600
"""How long slurmctld keeps an ended job for ``squeue``: the workflow's status checks and the
test's look at the jobs after it (>= 3x the first status check)."""


class ClusterUnavailable(RuntimeError):
    """This machine cannot host the test cluster (not root, not Debian, a real cluster)."""


def missing_packages() -> list[str]:
    """The Debian packages of the cluster that are not installed."""
    missing = []
    for name in PACKAGES:
        q = subprocess.run(
            ["dpkg-query", "-W", "-f=${Status}", name], capture_output=True, text=True
        )
        if "ok installed" not in q.stdout:
            missing.append(name)
    return missing


def install() -> None:
    """apt-get install the cluster's packages where any is missing."""
    missing = missing_packages()
    if not missing:
        return
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    cmd = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *missing]
    subprocess.run(cmd, check=True, env=env)


def node_line() -> str:
    """This machine's NodeName line (``slurmd -C``), as the node ``localhost``."""
    out = subprocess.run(["slurmd", "-C"], capture_output=True, text=True, check=True).stdout
    line = next(w for w in out.splitlines() if w.startswith("NodeName="))
    fields = [f for f in line.split() if not f.startswith("NodeName=")]
    return " ".join(["NodeName=localhost", "NodeAddr=127.0.0.1", *fields, "State=UNKNOWN"])


def slurm_conf(state: Path) -> str:
    """slurm.conf of the one-node cluster whose state, spool and logs live under ``state``."""
    return f"""{MARK}
ClusterName=poseidon-test
SlurmctldHost=localhost(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
MinJobAge={MIN_JOB_AGE_S}
StateSaveLocation={state}/ctld
SlurmdSpoolDir={state}/spool
SlurmctldPidFile={state}/slurmctld.pid
SlurmdPidFile={state}/slurmd.pid
SlurmctldLogFile={state}/slurmctld.log
SlurmdLogFile={state}/slurmd.log
{node_line()}
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
"""


def check_host() -> None:
    """Refuse where the test cluster would clash with the machine: not root, no Debian
    packages, or a slurm.conf that this module did not write (a real cluster)."""
    if os.geteuid() != 0:
        raise ClusterUnavailable("the test cluster needs root (slurmd runs jobs as any user)")
    if shutil.which("dpkg-query") is None or shutil.which("apt-get") is None:
        raise ClusterUnavailable("not a Debian machine (no dpkg-query, apt-get)")
    if CONF.exists() and MARK not in CONF.read_text():
        raise ClusterUnavailable(f"{CONF} belongs to another cluster; not overwriting it")


def _spawn(cmd: list[str], log: Path, **kw) -> int:
    with open(log, "ab") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, **kw)
    return proc.pid


def _wait(what: str, ok, timeout_s: float, logs: list[Path]) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if ok():
            return
        time.sleep(0.5)
    tails = "\n".join(f"{p}:\n{p.read_text()[-1500:]}" for p in logs if p.exists())
    raise RuntimeError(f"the test cluster's {what} did not come up in {timeout_s:.0f} s\n{tails}")


def _idle() -> bool:
    q = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True)
    return q.returncode == 0 and q.stdout.strip() in ("idle", "mix", "alloc")


def up(state: Path) -> dict:
    """Install what is missing, write slurm.conf and start munged, slurmctld and slurmd;
    their pids, also written to ``state/pids.json``."""
    check_host()
    install()
    state = Path(state).resolve()
    for sub in ("ctld", "spool"):
        (state / sub).mkdir(parents=True, exist_ok=True)
    CONF.parent.mkdir(parents=True, exist_ok=True)
    CONF.write_text(slurm_conf(state))
    run_dir = Path("/run/munge")
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.chown(run_dir, "munge", "munge")
    pids = {}
    pids["munged"] = _spawn(
        ["/usr/sbin/munged", "--foreground", "--force"], state / "munged.log", user="munge"
    )
    sock = run_dir / "munge.socket.2"
    _wait("munged", sock.exists, 20, [state / "munged.log"])
    pids["slurmctld"] = _spawn(["slurmctld", "-D", "-i"], state / "slurmctld.out")
    ping = lambda: subprocess.run(["scontrol", "ping"], capture_output=True).returncode == 0  # noqa: E731
    _wait("slurmctld", ping, 60, [state / "slurmctld.out", state / "slurmctld.log"])
    pids["slurmd"] = _spawn(["slurmd", "-D", "-N", "localhost"], state / "slurmd.out")
    _wait("node", _idle, 90, [state / "slurmd.out", state / "slurmd.log", state / "slurmctld.log"])
    (state / "pids.json").write_text(json.dumps(pids))
    return pids


def down(state: Path, pids: dict | None = None) -> None:
    """Stop the daemons that ``up`` started (by pid: SIGTERM, then SIGKILL after 15 s) and
    remove the slurm.conf it wrote."""
    state = Path(state).resolve()
    if pids is None:
        path = state / "pids.json"
        pids = json.loads(path.read_text()) if path.exists() else {}
    for name in ("slurmd", "slurmctld", "munged"):
        pid = pids.get(name)
        if pid is None:
            continue
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            continue
        end = time.monotonic() + 15
        while time.monotonic() < end:
            try:
                if os.waitpid(pid, os.WNOHANG)[0] == pid:
                    break
            except ChildProcessError:
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
            time.sleep(0.2)
        else:
            os.kill(pid, signal.SIGKILL)
    if CONF.exists() and MARK in CONF.read_text():
        CONF.unlink()


def snakemake_args(logdir: Path) -> list[str]:
    """Flags that run ``--profile profiles/slurm`` on this cluster: two jobs at a time (its
    node's cores), job states from squeue (no accounting), a quick first status check, and
    every job's SLURM log kept under ``logdir``."""
    return [
        "--profile", "profiles/slurm", "--jobs", "2", "--max-threads", "2",
        "--slurm-status-command", "squeue", "--slurm-init-seconds-before-status-checks", "5",
        "--slurm-logdir", str(logdir), "--slurm-keep-successful-logs",
    ]  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("up", "down"):
        sys.exit(__doc__)
    if sys.argv[1] == "up":
        print(json.dumps(up(Path(sys.argv[2]))))
    else:
        down(Path(sys.argv[2]))
