"""Fit the confidence score (poseidon.aggregate.confidence) on synthetic dives, report it on others.

Reads every labelled object's ``burial.json`` (its evidence) and ``metrics.json`` (its true
burial error) under the ``results/`` of eval_workflow.py ``--work`` folders (with
``--fit-no-icp`` also the ``no_icp/`` reruns there): one set to fit on, another (other seeds)
to report on, its ICP-on objects and (``--report-no-icp``) its no-ICP reruns apart. Fitting on
the ICP-on objects alone fits the score the default workflow uses; the no-ICP reruns then say
how far it carries over to ``refine.icp: false``. Fits the score's non-negative weights by
least squares of the predicted error on the true |error|, each shrunk towards its prior,
poseidon.aggregate.confidence's default (few objects fail, so the data alone cannot pin nine
weights; ``--hold`` keeps a term at its prior where the fit set barely shows it), then the
flag threshold: the lowest predicted error among the fitted objects whose error exceeds
``--bad`` (10 cm), less ``--margin``, so that each is flagged.
With ``--shipped`` nothing is fitted: config.yaml's weights and threshold are scored on the
``--report`` folders, with the evidence terms as the code now computes them from each
``burial.json`` (a change to a term is measured without rerunning burial).
Prints and writes, for both sets: the recall of errors above ``--bad``, the share of flagged
objects whose error is below ``--good`` (5 cm), the mean error of the unflagged objects and how
often the burial depth interval holds the true depth.

    .venv/bin/python benchmarks/calibrate_confidence.py --fit /tmp/ev-a --report /tmp/ev-b \\
        --report-no-icp --json benchmarks/figures/calibrate_confidence.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import nnls

from poseidon.aggregate.burial import default_conf as BURIAL_CONF
from poseidon.aggregate.burial import depth_interval, depth_sigma
from poseidon.aggregate.confidence import CONFIDENCE_CONF, TERMS, terms
from poseidon.core.io import read_json, write_json

REPO = Path(__file__).resolve().parents[1]
NAMES = list(TERMS)


def collect(works: list[Path], no_icp: bool, icp: bool = True) -> tuple[list[dict], int]:
    """Labelled objects with a burial estimate (terms, error, estimate, truth, bootstrap
    std), and how many labelled objects had none (they are flagged by definition): the
    workflow's own (``icp``) and the ``no_icp/`` reruns (``no_icp``)."""
    patterns = (["*/*/metrics.json"] if icp else []) + (
        ["*/*/no_icp/metrics.json"] if no_icp else []
    )
    out, failed = [], 0
    for work in works:
        for pattern in patterns:
            for path in sorted(Path(work, "results").glob(pattern)):
                burial, metrics = read_json(path.parent / "burial.json"), read_json(path)
                b = metrics.get("burial") or {}
                if burial.get("status") != "ok" or b.get("depth_error_m") is None:
                    failed += 1
                    continue
                if "evidence" not in burial:
                    raise ValueError(f"{path.parent}: burial.json has no evidence (rerun burial)")
                out.append(
                    {
                        "object": str(path.parent.relative_to(Path(work, "results"))),
                        "error_m": abs(float(b["depth_error_m"])),
                        "depth_m": float(b["depth_est_m"]),
                        "depth_gt_m": float(b["depth_gt_m"]),
                        "bootstrap_std_m": burial["evidence"]["depth_bootstrap_std_m"],
                        "terms": terms(burial["evidence"]),
                    }
                )
    return out, failed


def design(records: list[dict]) -> np.ndarray:
    """The terms of the records as a matrix; a missing term as the largest value seen."""
    X = np.array([[np.nan if r["terms"][n] is None else r["terms"][n] for n in NAMES]
                  for r in records], dtype=float).reshape(len(records), len(NAMES))  # fmt: skip
    seen = np.isfinite(X)
    worst = np.array(
        [X[seen[:, k], k].max() if seen[:, k].any() else 1.0 for k in range(len(NAMES))]
    )
    return np.where(seen, X, worst)


def fit_weights(X: np.ndarray, y: np.ndarray, prior: np.ndarray, shrink: float) -> np.ndarray:
    """Non-negative ``w`` minimising ``|X w - y|^2 + shrink * sum_k |X_k|^2 (w_k - prior_k)^2``:
    each weight is pulled towards its prior as hard as its own column weighs in the data
    (``shrink`` = 1: the prior counts as much as the data), whatever the term's unit."""
    pull = np.sqrt(shrink * np.maximum(np.sum(X * X, axis=0), 1e-12))
    A = np.vstack([X, np.diag(pull)])
    w, _ = nnls(A, np.concatenate([y, pull * prior]))
    return w


def figures(records: list[dict], pred: np.ndarray, threshold: float, args) -> dict:
    """Flags against errors on one set, and the coverage of the depth intervals."""
    err = np.array([r["error_m"] for r in records])
    flag, big = pred > threshold, err > args.bad
    inside = []
    for r, e in zip(records, pred, strict=True):
        lo, hi = depth_interval(r["depth_m"], depth_sigma(r["bootstrap_std_m"], e), args.z)
        inside.append(lo <= r["depth_gt_m"] <= hi)
    return {
        "n_objects": len(err),
        "n_flagged": int(flag.sum()),
        "n_error_above_bad": int(big.sum()),
        "recall_error_above_bad": float(flag[big].mean()) if big.any() else None,
        "flagged_with_error_below_good": float((err[flag] < args.good).mean())
        if flag.any()
        else None,
        "mean_error_unflagged_m": float(err[~flag].mean()) if (~flag).any() else None,
        "max_error_unflagged_m": float(err[~flag].max()) if (~flag).any() else None,
        "mean_error_all_m": float(err.mean()),
        "interval_coverage": float(np.mean(inside)),
    }


def fit(args, prior: np.ndarray) -> tuple:
    """The weights fitted on ``--fit`` and the threshold that flags each of its objects more
    than ``--bad`` off: (weights, threshold, records, failed objects, predicted errors)."""
    fit_rec, fit_failed = collect(args.fit, args.fit_no_icp)
    if len(fit_rec) < 2:
        raise SystemExit(
            f"need 2 or more objects with a burial error to fit on, got {len(fit_rec)}"
        )
    X, y = design(fit_rec), np.array([r["error_m"] for r in fit_rec])
    held = np.array([n in args.hold for n in NAMES])
    w = prior.copy()
    w[~held] = fit_weights(X[:, ~held], y - X[:, held] @ prior[held], prior[~held], args.shrink)
    pred = X @ w
    big = y > args.bad
    scale = 1.0 - args.margin if big.any() else 1.0 + args.margin
    threshold = scale * float(pred[big].min() if big.any() else pred.max())
    return w, threshold, fit_rec, fit_failed, pred


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fit", type=Path, nargs="+", default=[], help="work folders")
    parser.add_argument(
        "--shipped",
        action="store_true",
        help="no fit: score config.yaml's weights and threshold on the --report folders",
    )
    parser.add_argument("--report", type=Path, nargs="*", default=[], help="work folders")
    parser.add_argument("--fit-no-icp", action="store_true", help="fit also on no_icp/ reruns")
    parser.add_argument(
        "--report-no-icp", action="store_true", help="report the no_icp/ reruns too, apart"
    )
    parser.add_argument("--bad", type=float, default=0.10, help="errors to flag (m)")
    parser.add_argument("--good", type=float, default=0.05, help="errors not to flag (m)")
    parser.add_argument("--margin", type=float, default=0.2, help="threshold below the lowest")
    parser.add_argument(
        "--shrink", type=float, default=4.0, help="pull towards the prior (4: the prior counts 4x)"
    )
    parser.add_argument(
        "--hold",
        nargs="*",
        default=[],
        choices=NAMES,
        metavar="TERM",
        help="terms kept at their prior weight (where no fitted object shows them)",
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if not args.fit and not args.shipped:
        parser.error("--fit is needed unless --shipped")
    conf = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["burial"]
    args.z = conf.get("interval_z", BURIAL_CONF["interval_z"])
    prior = np.array([float(CONFIDENCE_CONF["weights"].get(n, 0.0)) for n in NAMES])

    if args.shipped:
        shipped = conf.get("confidence", {})
        weights = {**CONFIDENCE_CONF["weights"], **shipped.get("weights", {})}
        w = np.array([float(weights[n]) for n in NAMES])
        threshold = float(shipped.get("threshold_m", CONFIDENCE_CONF["threshold_m"]))
        fit_rec, fit_failed, pred = [], 0, None
    else:
        w, threshold, fit_rec, fit_failed, pred = fit(args, prior)
    out = {
        "fitted_on": [str(p) for p in args.fit],
        "reported_on": [str(p) for p in args.report],
        "fit_no_icp": args.fit_no_icp,
        "bad_m": args.bad,
        "good_m": args.good,
        "weights": dict(zip(NAMES, w.tolist(), strict=True)),
        "prior_weights": dict(zip(NAMES, prior.tolist(), strict=True)),
        "shrink": args.shrink,
        "held_at_prior": args.hold,
        "config_weights": conf.get("confidence", {}).get("weights"),
        "threshold_m": threshold,
        "shipped": args.shipped,
    }
    sets = []
    if not args.shipped:
        out["fit"] = {**figures(fit_rec, pred, threshold, args), "n_failed": fit_failed}
        sets.append(("fit", fit_rec, pred))
    reports = [("report", False)] + ([("report_no_icp", True)] if args.report_no_icp else [])
    for name, no_icp in reports:
        rep_rec, rep_failed = collect(args.report, no_icp, icp=not no_icp)
        if rep_rec:
            rep_pred = design(rep_rec) @ w
            out[name] = {**figures(rep_rec, rep_pred, threshold, args), "n_failed": rep_failed}
            sets.append((name, rep_rec, rep_pred))
    out["objects"] = [
        {"set": name, **r, "predicted_error_m": float(e), "low_confidence": bool(e > threshold)}
        for name, records, p in sets
        for r, e in zip(records, p, strict=True)
    ]
    print(json.dumps({k: v for k, v in out.items() if k != "objects"}, indent=1))
    for o in out["objects"]:
        flag = "FLAG" if o["low_confidence"] else ""
        print(f"{o['set']:6s} {o['object']:40s} error {o['error_m']:.3f} "
              f"predicted {o['predicted_error_m']:.3f} {flag}")  # fmt: skip
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
