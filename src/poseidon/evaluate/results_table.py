"""A labelled dive's scores: per-object ``metrics.csv``, the dive's Table 2 (paper section 5)
and the histograms of Figures 12 and 13.

Table 2 pools every labelled frame of every object as one instance, as the paper does; a
recall pooled over instances is the instance-weighted mean of the objects' recalls, so the
per-object recalls of metrics.json suffice. Burial errors are means over objects.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from poseidon.core.io import read_json  # noqa: E402
from poseidon.survey.dive_table import FLOAT_FORMAT, trusted  # noqa: E402

AR = ("ar_vsd", "ar_mssd", "ar_mspd")
TABLE2_COLUMNS = [
    "estimate_type",
    "objects",
    "pose_backend",
    "reconstruction",
    "n_objects",
    "n_instances",
    *AR,
    "mean_burial_depth_error_m",
    "mean_burial_ratio_error",
    "n_burial_estimates",
]


def _get(doc: Mapping, *keys, default=float("nan")):
    for key in keys:
        if not isinstance(doc, Mapping) or doc.get(key) is None:
            return default
        doc = doc[key]
    return doc


def metrics_row(object_id: str, metrics: Mapping) -> dict:
    """One object's scores: monocular (top-1 and best of H) and multiview recalls, burial."""
    row = {
        "object_id": object_id,
        "cad_model": metrics.get("cad_model"),
        "status": metrics.get("status"),
    }
    row["n_instances"] = _get(metrics, "multiview", "n_instances", default=0)
    for prefix, path in (
        ("mono", ("monocular", "top1")),
        ("mono_best", ("monocular", "best_of_h")),
        ("multiview", ("multiview",)),
    ):
        for key in AR:
            row[f"{prefix}_{key}"] = float(_get(metrics, *path, key))
    burial = metrics.get("burial") or {}
    est, gt = _get(burial, "depth_est_m"), _get(burial, "depth_gt_m")
    row.update(
        {
            "burial_depth_m": float(est),
            "labelled_burial_depth_m": float(gt),
            "burial_depth_error_m": float(est) - float(gt),
            "abs_burial_depth_error_m": float(_get(burial, "depth_error_m")),
            "burial_ratio_error": float(_get(burial, "ratio_error")),
        }
    )
    return row


def metrics_table(metrics: Mapping[str, Mapping]) -> pd.DataFrame:
    """metrics.csv: one row per labelled object (``metrics[object_id]`` = its metrics.json)."""
    return pd.DataFrame([metrics_row(oid, m) for oid, m in sorted(metrics.items())])


def _pooled(table: pd.DataFrame, prefix: str) -> dict:
    w = table["n_instances"].astype(float)
    out = {}
    for key in AR:
        v = table[f"{prefix}_{key}"].astype(float)
        ok = v.notna() & (w > 0)
        out[key] = float((v[ok] * w[ok]).sum() / w[ok].sum()) if ok.any() else float("nan")
    return out


def _backend(backends: pd.Series, stage: str) -> str:
    names = set()
    for text in backends.dropna():
        for part in str(text).split(";"):
            key, _, value = part.partition(":")
            if key.strip() == stage:
                names.add(value.strip())
    return "+".join(sorted(names)) or "-"


def _multiview(table: pd.DataFrame, backends: pd.Series, objects: str) -> dict:
    burial = table["abs_burial_depth_error_m"].dropna()
    return {
        "estimate_type": "multiview",
        "objects": objects,
        "pose_backend": _backend(backends, "pose"),
        "reconstruction": _backend(backends, "sfm"),
        "n_objects": len(table),
        "n_instances": int(table["n_instances"].sum()),
        **_pooled(table, "multiview"),
        "mean_burial_depth_error_m": float(burial.mean()) if len(burial) else float("nan"),
        "mean_burial_ratio_error": float(table["burial_ratio_error"].dropna().mean())
        if len(burial)
        else float("nan"),
        "n_burial_estimates": len(burial),
    }


def table_2(table: pd.DataFrame, backends: pd.Series | None = None) -> pd.DataFrame:
    """The dive's Table 2: rows monocular (FoundPose top-1), multiview over all objects and
    multiview over the objects not flagged ``low_confidence`` (where ``table`` has the flag;
    objects without an estimate count as flagged), pooled recalls and mean burial errors
    (meters; none for monocular, which has no burial estimate)."""
    backends = pd.Series(dtype=object) if backends is None else backends
    common = {"n_objects": len(table), "n_instances": int(table["n_instances"].sum())}
    mono = {
        "estimate_type": "monocular",
        "objects": "all",
        "pose_backend": _backend(backends, "pose"),
        "reconstruction": "-",
        **common,
        **_pooled(table, "mono"),
        "mean_burial_depth_error_m": float("nan"),
        "mean_burial_ratio_error": float("nan"),
        "n_burial_estimates": 0,
    }
    rows = [mono, _multiview(table, backends, "all")]
    if "low_confidence" in table:
        rows.append(_multiview(table[trusted(table["low_confidence"])], backends, "not flagged"))
    return pd.DataFrame(rows, columns=TABLE2_COLUMNS)


def table2_markdown(t2: pd.DataFrame, title: str = "") -> str:
    """Table 2 as Markdown in the paper's layout (burial depth error in cm)."""

    def f(v, digits=3, scale=1.0):
        return "-" if not np.isfinite(v) else f"{scale * v:.{digits}f}"

    lines = [f"### {title}", ""] if title else []
    lines += [
        "| Estimate type | Objects | Pose backend | Reconstruction | AR_VSD (↑) | AR_MSSD (↑) "
        "| AR_MSPD (↑) | Mean burial depth error (cm) (↓) | Mean burial depth ratio error (↓) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in t2.itertuples():
        objects = r.objects if r.objects == "all" else f"{r.objects} (n = {r.n_objects})"
        lines.append(
            f"| {r.estimate_type} | {objects} | {r.pose_backend} | {r.reconstruction} | "
            f"{f(r.ar_vsd)} | {f(r.ar_mssd)} | {f(r.ar_mspd)} | "
            f"{f(r.mean_burial_depth_error_m, 1, 100)} | {f(r.mean_burial_ratio_error)} |"
        )
    n = t2.iloc[0]
    lines += [
        "",
        f"Labelled objects: {n.n_objects}; labelled frames (instances): {n.n_instances}; "
        f"objects with a burial estimate: {t2.iloc[1].n_burial_estimates}.",
    ]
    if len(t2) > 2:
        lines[-1] += (
            f" Flagged low confidence (or without an estimate): "
            f"{n.n_objects - t2.iloc[2].n_objects}."
        )
    return "\n".join(lines) + "\n"


def pearson(x, y) -> float:
    """Pearson's correlation coefficient; NaN for fewer than 3 pairs or a constant series."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def _bins(values: np.ndarray, n: int = 12) -> np.ndarray:
    top = np.nanmax(values) if np.isfinite(values).any() else 1.0
    return np.linspace(0.0, max(top * 1.05, 0.05), n + 1)


def histograms(table: pd.DataFrame, out: Path, title: str = "") -> Path:
    """Figure 12: distributions of labelled and predicted burial depth, and of the error."""
    pairs = table.dropna(subset=["burial_depth_m", "labelled_burial_depth_m"])
    gt, est = table["labelled_burial_depth_m"].dropna(), pairs["burial_depth_m"]
    bins = _bins(np.concatenate([gt, est]))
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), layout="constrained")
    axes[0].hist(gt, bins=bins, color="C0", edgecolor="white")
    axes[0].set_title(f"labelled (n = {len(gt)})", fontsize=9)
    axes[1].hist(est, bins=bins, color="C1", edgecolor="white")
    axes[1].set_title(f"predicted (n = {len(est)})", fontsize=9)
    err = pairs["burial_depth_m"] - pairs["labelled_burial_depth_m"]
    lim = max(float(err.abs().max()) * 1.1 if len(err) else 0.0, 0.05)
    axes[2].hist(err, bins=np.linspace(-lim, lim, 13), color="C2", edgecolor="white")
    axes[2].axvline(0, color="k", lw=0.8)
    mean = f", mean {err.mean():+.3f} m" if len(err) else ""
    axes[2].set_title(f"error, predicted − labelled (n = {len(err)}{mean})", fontsize=9)
    for ax, label in zip(axes, ["burial depth (m)", "burial depth (m)", "error (m)"], strict=True):
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel("objects", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(title, fontsize=10)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return Path(out)


def histogram_2d(table: pd.DataFrame, out: Path, title: str = "") -> Path:
    """Figure 13: labelled vs predicted burial depth, the line y = x and Pearson's rho."""
    pairs = table.dropna(subset=["burial_depth_m", "labelled_burial_depth_m"])
    x, y = pairs["labelled_burial_depth_m"].to_numpy(), pairs["burial_depth_m"].to_numpy()
    bins = _bins(np.concatenate([x, y]), 10)
    fig, ax = plt.subplots(figsize=(5.2, 4.4), layout="constrained")
    counts, _, _ = np.histogram2d(x, y, bins=[bins, bins])
    _, _, _, image = ax.hist2d(
        x, y, bins=[bins, bins], cmap="Blues", cmin=1, vmin=0, vmax=max(counts.max(), 1)
    )
    bar = fig.colorbar(image, ax=ax, label="objects per cell")
    bar.locator = MaxNLocator(integer=True)
    bar.update_ticks()
    ax.scatter(x, y, s=16, color="white", edgecolors="k", lw=0.8, zorder=3, label="object")
    ax.plot(bins[[0, -1]], bins[[0, -1]], color="red", lw=1.2, label="y = x")
    rho = pearson(x, y)
    text = f"Pearson ρ = {rho:.2f}" if np.isfinite(rho) else "Pearson ρ: n/a (fewer than 3)"
    ax.text(0.04, 0.95, f"{text}\nn = {len(x)}", transform=ax.transAxes, va="top", fontsize=9)
    ax.set_xlabel("labelled burial depth (m)", fontsize=9)
    ax.set_ylabel("predicted burial depth (m)", fontsize=9)
    ax.set_xlim(bins[0], bins[-1])
    ax.set_ylim(bins[0], bins[-1])
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return Path(out)


def run(
    *,
    object_metrics: list[str],
    table: Path,
    metrics: Path,
    table2: Path,
    table2_md: Path,
    hist: Path,
    hist2d: Path,
    labelled: Mapping[str, str],
    title: str = "",
) -> pd.DataFrame:
    """The results_table stage: the labelled objects' metrics.json (``object_metrics``, in
    the order of ``labelled``'s object ids) into ``metrics`` (metrics.csv), the paper's Table 2
    (``table2`` csv, ``table2_md``), ``hist`` (Figure 12) and ``hist2d`` (Figure 13). The dive
    ``table``'s ``low_confidence`` (an object missing from it counts as flagged) joins
    metrics.csv and splits Table 2. Returns Table 2."""
    docs = dict(zip(labelled, object_metrics, strict=True))
    scores = metrics_table({oid: read_json(p) for oid, p in docs.items()})
    dive = pd.read_csv(table, dtype={"object_id": str, "low_confidence": str})
    if "low_confidence" in dive:
        ok = dict(zip(dive["object_id"], trusted(dive["low_confidence"]), strict=True))
        scores["low_confidence"] = [not ok.get(o, False) for o in scores["object_id"]]
    scores.to_csv(metrics, index=False, float_format=FLOAT_FORMAT)
    rows = dive[dive["object_id"].isin(scores["object_id"])]
    t2 = table_2(scores, rows["backends"])
    t2.to_csv(table2, index=False, float_format=FLOAT_FORMAT)
    Path(table2_md).write_text(table2_markdown(t2, title))
    histograms(scores, hist, title)
    histogram_2d(scores, hist2d, title)
    print(t2.to_string(), file=sys.stderr)
    return t2
