"""Issue 14's targets on pooled eval_workflow.py figures: normal and hard sets scored together.

The issue sets its targets on sets of seeds (normal: 10 seeds x 2 objects, hard: 5 seeds x 2
objects), which eval_workflow.py runs in pieces. This pools the rows of its JSON files by
difficulty, scores them with eval_workflow's own ``report`` and prints each target, met or
missed, per file and pooled. Rows written before eval_workflow recorded the size correction
get it from the run's pose.json files where ``--work`` names the run's folder.

    .venv/bin/python benchmarks/trust_targets.py benchmarks/figures/eval_workflow-normal-*-X.json \\
        --work /tmp/eN0_4 /tmp/eN5_9 --json benchmarks/figures/trust_targets-X.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from eval_workflow import fmt, provenance, report, size_figures  # noqa: E402

from poseidon.core.io import read_json, write_json  # noqa: E402

TARGETS = {
    "normal": [
        ("mean_depth_err_m", "<=", 0.025),
        ("max_depth_err_m", "<=", 0.10),
        ("mean_ar_mssd_final", ">=", 0.80),
        ("icp_worse_than_noicp_by_2cm", "<=", 0),
    ],
    "hard": [
        ("mean_depth_err_unflagged_m", "<=", 0.08),
        ("recall_err_above_10cm", ">=", 1.0),
        ("flagged_err_below_5cm", "<=", 0.2),
    ],
}
SCALE = [
    "median_abs_scale_err",
    "p90_abs_scale_err",
    "median_abs_final_scale_err",
    "p90_abs_final_scale_err",
]


def number(value) -> float | None:
    """A figure of ``report``: a number, ``"x (n=k)"`` or ``"a/b"`` (a share; None of 0)."""
    if value is None or value == "-":
        return None
    if isinstance(value, int | float):
        return float(value)
    head = value.split()[0]
    if "/" in head:
        a, b = head.split("/")
        return int(a) / int(b) if int(b) else None
    return float(head)


def with_sizes(rows: list[dict], works: list[Path]) -> list[dict]:
    """Rows without ``final_scale_err`` take the size correction of the first run folder
    that holds their pose.json."""
    for row in rows:
        if "final_scale_err" in row:
            continue
        for work in works:
            res = work / "results" / row["dive"] / row["object"]
            if (res / "pose.json").exists():
                row.update(size_figures(res, row.get("scale_err")))
                break
    return rows


def score(rows: list[dict], difficulty: str) -> dict:
    """The targets of ``difficulty`` and the scale figures over ``rows``."""
    summary = report(rows)
    out = {"objects": len(rows), "targets": {}}
    for key, op, goal in TARGETS.get(difficulty, []):
        value = number(summary[key])
        # no object above 10 cm, or none flagged: nothing to catch, nothing flagged wrongly
        met = key in ("recall_err_above_10cm", "flagged_err_below_5cm")
        if value is not None:
            met = value <= goal if op == "<=" else value >= goal
        out["targets"][key] = {"value": summary[key], "goal": f"{op} {goal}", "met": met}
    out.update({key: summary[key] for key in SCALE})
    out["n_flagged"] = summary["n_flagged"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figures", type=Path, nargs="+", help="eval_workflow.py JSON files")
    parser.add_argument("--work", type=Path, nargs="*", default=[], help="the runs' folders")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    pooled: dict[str, list[dict]] = {}
    per_file = {}
    for path in args.figures:
        run = read_json(path)
        difficulty = run["run"]["args"]["difficulty"]
        rows = with_sizes(run["rows"], args.work)
        per_file[path.name] = {"difficulty": difficulty, **score(rows, difficulty)}
        pooled.setdefault(difficulty, []).extend(rows)
    result = {
        "run": provenance(
            argparse.Namespace(
                figures=[str(p) for p in args.figures], work=[str(p) for p in args.work]
            ),
            "benchmarks/trust_targets.py",
        ),
        "files": per_file,
        "pooled": {d: score(rows, d) for d, rows in pooled.items()},
        "pooled_all": score([r for rows in pooled.values() for r in rows], "all"),
    }
    for name, fig in [
        *per_file.items(),
        *(("pooled " + d, f) for d, f in result["pooled"].items()),
    ]:
        print(f"{name} ({fig['objects']} objects, flagged {fig['n_flagged']})")
        for key, t in fig["targets"].items():
            print(
                f"  {key}: {fmt(t['value'])} (goal {t['goal']}) {'met' if t['met'] else 'MISSED'}"
            )
        stage, final = (" / ".join(fmt(fig[k]) for k in part) for part in (SCALE[:2], SCALE[2:]))
        print(f"  |s / s_true - 1| median / p90: scale stage {stage}, final poses {final}")
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
