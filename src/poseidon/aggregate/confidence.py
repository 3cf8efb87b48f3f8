"""How far to trust a burial depth: a predicted error from the evidence, a confidence in
[0, 1] and a ``low_confidence`` flag (DESIGN.md, "Trust").

The predicted error (m) is a weighted sum of non-negative terms, each a way the estimate fails
(:mod:`poseidon.aggregate.evidence`): the hypotheses disagree on the depth, ICP moved the depth
away from the monocular poses, the scale is loose, the floor is rough or seen on one side only,
the posed CAD does not explain the cloud (or, after ICP, not even half of it), most of the
posed CAD stands where the cloud has nothing, the object in
the cloud is not the CAD's size, few hypotheses agree. The weights and the threshold are fitted
on synthetic dives against the true error by benchmarks/calibrate_confidence.py; config.yaml
(burial.confidence) holds them. An object is flagged where the predicted error exceeds the
threshold; the confidence ``1 / (1 + (e / threshold)^2)`` is 0.5 there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

UNEXPLAINED_KNEE = 0.35
"""Share of the upper half of the object cloud (``cloud_fit_fraction_upper``) farther than
``support_tol_m`` from the posed CAD's surface, after ICP, beyond which the fit has failed:
a right pose leaves the cloud's noise (at most 0.27 on the 23 objects within 5 cm of the
truth on hard seeds 0-4 and normal seeds 0-9, where the fit is made); 0.36-0.70 means the CAD
settled on part of the cloud or beside it (three of the six objects there more than 10 cm
off; the other three show it in their silhouettes). The lower half is left out: there the
segmentation takes in floor and sediment around the object's base, which no pose explains
(a right depth charge half buried on a murky dive left 0.55 of its cloud 3-10 cm above the
floor unexplained, 0.25 of it 20-40 cm up)."""


def _mostly_unexplained(e: Mapping) -> float:
    """How far the upper cloud ICP left unexplained exceeds :data:`UNEXPLAINED_KNEE` (0
    without ICP: monocular poses are not fitted to the cloud, so their share says little).
    Evidence written before the upper share existed is read on the whole cloud."""
    if not e["icp_refined"]:
        return 0.0
    fit = e.get("cloud_fit_fraction_upper", e["cloud_fit_fraction"])
    return max(1.0 - fit - UNEXPLAINED_KNEE, 0.0)


CAD_UNSEEN_KNEE = 0.7
"""Share of the posed CAD above the floor with no cloud near it beyond which the CAD stands
where the cameras saw no object: a flyby sees the side of an object that faces it and its top
(0.12-0.65 unseen on the 28 synthetic objects within 5 cm of the truth, normal and hard
dives; 0.58-0.78 on those more than 10 cm off), so more than 0.7 means the pose holds the
CAD up in the water, as where the visible part of a deeply buried object was taken for a
whole one lying on the floor."""


def _mostly_unseen(e: Mapping) -> float:
    """How far the posed CAD's unseen share exceeds :data:`CAD_UNSEEN_KNEE` (0 without ICP:
    a monocular pose a few centimetres off the cloud would leave most of the CAD unseen)."""
    if not e["icp_refined"]:
        return 0.0
    return max(1.0 - e["cad_seen_fraction"] - CAD_UNSEEN_KNEE, 0.0)


SILHOUETTE_GAIN = 0.1
"""Gain in the median silhouette IoU (final pose against the monocular consensus) at which
a depth change by ICP no longer counts against the object, where the final silhouette also
fits (:data:`SILHOUETTE_KNEE`, :data:`SILHOUETTE_FIT_RAMP`): ICP then moved the CAD to where
the masks see it, repairing a monocular range error (at hard difficulty the scale, and with
it every monocular range, is often 10-30 % off; one hard mousetrap's 47 cm monocular error
went to 1.4 cm). A shift of a tenth of the object's size at a few metres costs about 0.15 of
IoU (tests/test_silhouette.py), so a gain of 0.1 is a move the images confirm, not mask
noise: both poses are scored on the same masks. A gain alone is not enough: ICP often moves
the right way and stops short (four hard mousetraps gained 0.10-0.25 and were still 10-22 cm
off, at IoU 0.56-0.63)."""

SILHOUETTE_KNEE = 0.65
"""Median silhouette IoU below which the final pose does not fit the masks: the objects
within 5 cm of the truth on hard synthetic dives, whose masks are convex hulls of a
segmentation of 0.76 mean Dice, reached 0.67-0.85; those more than 10 cm off 0.56-0.63."""


SILHOUETTE_FIT_RAMP = 0.05
"""Width of silhouette IoU above :data:`SILHOUETTE_KNEE` over which the final fit comes to
confirm an ICP move in full (0.65 -> 0.70, where the right objects of the hard fit set
begin, at 0.67): a fit just past the knee confirms little. With a hard knee a rocket 18.8 cm
off on a held-out normal dive (IoU 0.656, a 7.3 cm move; normal seed 28) had its move fully
excused and went unflagged."""


def _silhouette_fit(e: Mapping) -> float:
    """How far the final silhouette fits the masks, 0 at :data:`SILHOUETTE_KNEE` (or without
    silhouettes) to 1 at :data:`SILHOUETTE_FIT_RAMP` above it."""
    iou = e.get("silhouette_iou")
    if iou is None:
        return 0.0
    return min(max((iou - SILHOUETTE_KNEE) / SILHOUETTE_FIT_RAMP, 0.0), 1.0)


def _icp_depth_change(e: Mapping) -> float:
    """|depth change by ICP|, less the share the masks confirm: the silhouette's gain over
    the monocular one (in full at :data:`SILHOUETTE_GAIN`) times how well the final
    silhouette fits (:func:`_silhouette_fit`). In full without silhouette evidence, with a
    final fit below the knee, or where the move made the fit worse."""
    change = abs(e["icp_depth_change_m"])
    mono = e.get("silhouette_iou_monocular")
    if mono is None or e.get("silhouette_iou") is None:
        return change
    gain = min(max((e["silhouette_iou"] - mono) / SILHOUETTE_GAIN, 0.0), 1.0)
    return change * (1.0 - gain * _silhouette_fit(e))


def _silhouette_poor(e: Mapping) -> float:
    """How far the final silhouette IoU falls short of :data:`SILHOUETTE_KNEE`."""
    return max(SILHOUETTE_KNEE - e["silhouette_iou"], 0.0)


SLENDER_KNEE = 1.5
"""Height above the floor over widest horizontal extent beyond which an object stands as a
slender column (:func:`poseidon.aggregate.evidence.upright_slenderness`): a whole drum or
depth charge on end reaches 1.4-1.6, so only a slender shape standing up goes past it."""


def _upright_slender(e: Mapping) -> float:
    """How far the posed CAD's upright slenderness exceeds :data:`SLENDER_KNEE`."""
    return max(e["upright_slenderness"] - SLENDER_KNEE, 0.0)


TERMS = {
    "depth_spread": lambda e: e["depth_spread_m"],
    "icp_depth_change": _icp_depth_change,
    "scale_depth_sigma": lambda e: e["scale_depth_sigma_m"],
    "plane_rmse": lambda e: e["plane_rmse_m"],
    "floor_gap": lambda e: 1.0 - e["floor_coverage"],
    "cloud_unexplained": lambda e: 1.0 - e["cloud_fit_fraction"],
    "cloud_mostly_unexplained": _mostly_unexplained,
    "cad_unseen": lambda e: 1.0 - e["cad_seen_fraction"],
    "cad_mostly_unseen": _mostly_unseen,
    "rotation_outliers": lambda e: 1.0 - e["rotation_inlier_fraction"],
    "scale_outliers": lambda e: 1.0 - e["scale_inlier_fraction"],
    "size_mismatch": lambda e: abs(e["cloud_size_ratio"] - 1.0),
    "silhouette_miss": lambda e: 1.0 - e["silhouette_iou"],
    "silhouette_poor": _silhouette_poor,
    "upright_slender": _upright_slender,
}
"""Each term from burial.json's ``evidence`` (meters, or a fraction in [0, 1])."""

CONFIDENCE_CONF = {
    "weights": {
        "depth_spread": 0.5,
        "icp_depth_change": 0.5,
        "scale_depth_sigma": 1.0,
        "plane_rmse": 1.0,
        "floor_gap": 0.05,
        "cloud_unexplained": 0.05,
        "cloud_mostly_unexplained": 1.0,
        "cad_unseen": 0.0,
        "cad_mostly_unseen": 1.0,
        "rotation_outliers": 0.0,
        "scale_outliers": 0.1,
        "size_mismatch": 0.1,
        "silhouette_miss": 0.0,
        "silhouette_poor": 1.0,
        "upright_slender": 0.1,
    },
    "threshold_m": 0.13,
}
"""Priors of the calibration (benchmarks/calibrate_confidence.py shrinks its fit towards
them): meters of error per meter of spread, ICP shift, scale or plane scatter; 5 cm for a
floor seen on no side or a cloud the CAD does not explain at all, 10 cm of error per tenth of
the cloud's upper half left unexplained by ICP beyond :data:`UNEXPLAINED_KNEE`, as much per
tenth of the posed CAD unseen beyond 0.7 of it, 10 cm for a scale fitted on none of the
hypotheses, 0.1 m per unit of size mismatch (a cloud 10 % too big for the CAD is a scale
10 % off; the burial stage reads the depth at the object's own size, so what is left is the
risk that the similarity slid, 1 cm per 10 %); 10 cm per tenth of silhouette IoU below
:data:`SILHOUETTE_KNEE`, as for the unexplained cloud; the silhouette's whole miss (1 - IoU)
with no weight (a mask's own error is in it); 10 cm per unit of upright slenderness beyond
:data:`SLENDER_KNEE` (a size error of a few per cent on a 0.2 m width, taken over a visible
height of 0.6-0.8 m, the height of three to four widths).
config.yaml holds the fitted values the workflow uses."""


def _cm(meters: float) -> str:
    return f"{100 * abs(meters):.0f} cm"


def _pct(fraction: float) -> str:
    return f"{100 * fraction:.0f} %"


WHY = {
    "depth_spread": lambda e: f"the inlier hypotheses' depths spread {_cm(e['depth_spread_m'])}",
    "icp_depth_change": lambda e: (
        f"ICP moved the depth {_cm(e['icp_depth_change_m'])} from the monocular poses'"
    ),
    "scale_depth_sigma": lambda e: (
        f"the scale is loose ({_cm(e['scale_depth_sigma_m'])} of depth per std)"
    ),
    "plane_rmse": lambda e: f"the floor is rough (plane RMS {_cm(e['plane_rmse_m'])})",
    "floor_gap": lambda e: f"floor seen on {_pct(e['floor_coverage'])} of the sides",
    "cloud_unexplained": lambda e: (
        f"{_pct(1 - e['cloud_fit_fraction'])} of the object cloud is off the posed CAD"
    ),
    "cloud_mostly_unexplained": lambda e: (
        f"{_pct(1 - e.get('cloud_fit_fraction_upper', e['cloud_fit_fraction']))} of the upper "
        f"object cloud is off the posed CAD (knee {_pct(UNEXPLAINED_KNEE)})"
    ),
    "cad_unseen": lambda e: f"{_pct(1 - e['cad_seen_fraction'])} of the posed CAD has no cloud",
    "cad_mostly_unseen": lambda e: (
        f"{_pct(1 - e['cad_seen_fraction'])} of the posed CAD has no cloud near it "
        f"(knee {_pct(CAD_UNSEEN_KNEE)})"
    ),
    "rotation_outliers": lambda e: (
        f"{_pct(1 - e['rotation_inlier_fraction'])} of the hypotheses disagree on the rotation"
    ),
    "scale_outliers": lambda e: (
        f"{_pct(1 - e['scale_inlier_fraction'])} of the hypotheses disagree on the scale"
    ),
    "size_mismatch": lambda e: (
        f"the object in the cloud is {e['cloud_size_ratio']:.2f} times the CAD's size"
    ),
    "silhouette_miss": lambda e: f"silhouette IoU {e['silhouette_iou']:.2f}",
    "silhouette_poor": lambda e: (
        f"the posed CAD's outline fits the masks poorly (IoU {e['silhouette_iou']:.2f}, "
        f"knee {SILHOUETTE_KNEE})"
    ),
    "upright_slender": lambda e: (
        f"a slender object on end ({e['upright_slenderness']:.1f} times as tall as wide)"
    ),
}
"""Each term in words, with the evidence it reads: why an object's predicted error is what
it is (burial.json's ``confidence_reasons``, burial.csv's column of that name)."""


def terms(evidence: Mapping) -> dict:
    """The score's terms of one object; None where the evidence lacks what a term needs."""
    out = {}
    for name, term in TERMS.items():
        try:
            value = term(evidence)
        except (KeyError, TypeError):
            value = None
        out[name] = None if value is None or not math.isfinite(value) else max(float(value), 0.0)
    return out


def _contributions(evidence: Mapping, conf: Mapping) -> list[tuple[str, float, bool]]:
    """Each weighted term's share of the predicted error (m) and whether its evidence was
    there: a term with a weight but no value counts as the threshold itself (missing
    evidence is not good evidence)."""
    weights = conf["weights"]
    unknown = set(weights) - set(TERMS)
    if unknown:
        raise ValueError(f"confidence weights: unknown terms {sorted(unknown)}")
    out = []
    for name, value in terms(evidence).items():
        w = float(weights.get(name, 0.0))
        if w:
            out.append(
                (name, conf["threshold_m"] if value is None else w * value, value is not None)
            )
    return out


def predicted_error(evidence: Mapping, conf: Mapping | None = None) -> float:
    """Weighted sum of the terms (m); see :func:`_contributions` for missing evidence."""
    conf = {**CONFIDENCE_CONF, **(conf or {})}
    return float(sum(error for _, error, _ in _contributions(evidence, conf)))


def reasons(evidence: Mapping, conf: Mapping | None = None, min_m: float = 0.005) -> list[dict]:
    """The terms that make up the predicted error (:func:`predicted_error`), largest first,
    those of at least ``min_m`` meters: ``{"term", "error_m", "why"}``, ``why`` the term in
    words (:data:`WHY`). A term with a weight but no evidence says so; it counts as the
    threshold."""
    conf = {**CONFIDENCE_CONF, **(conf or {})}
    out = [
        {
            "term": name,
            "error_m": error,
            "why": WHY[name](evidence)
            if seen
            else f"no evidence for {name} (counts as the threshold)",
        }
        for name, error, seen in _contributions(evidence, conf)
        if error >= min_m
    ]
    return sorted(out, key=lambda r: -r["error_m"])


def reasons_text(items: list | None, most: int = 3) -> str:
    """The first ``most`` of :func:`reasons`' items as one line, each with the centimeters it
    adds to the predicted error: why a row is, or is not, to be trusted (burial.csv, the QA
    pictures' titles)."""
    return "; ".join(f"{r['why']} (+{100 * r['error_m']:.0f} cm)" for r in (items or [])[:most])


def score(evidence: Mapping, conf: Mapping | None = None) -> dict:
    """``predicted_error_m``, ``confidence``, ``low_confidence`` and ``confidence_reasons``
    (:func:`reasons`) of one object."""
    conf = {**CONFIDENCE_CONF, **(conf or {})}
    if not conf["threshold_m"] > 0:
        raise ValueError(f"confidence threshold_m must be positive, got {conf['threshold_m']}")
    e = predicted_error(evidence, conf)
    return {
        "predicted_error_m": e,
        "confidence": 1.0 / (1.0 + (e / conf["threshold_m"]) ** 2),
        "low_confidence": bool(e > conf["threshold_m"]),
        "confidence_reasons": reasons(evidence, conf),
    }
