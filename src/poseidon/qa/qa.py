"""The qa stage: the QA pictures of one object (``frames.png`` and ``burial.png``)."""

from __future__ import annotations

import sys
from pathlib import Path

from poseidon.aggregate.confidence import reasons_text
from poseidon.inputs.cad import CadModel, cad_for
from poseidon.qa.pictures import ObjectPictures


def describe(burial: dict, name: str) -> str:
    """A picture's title: the object and its burial numbers or status; where the depth is
    flagged, a second line with the predicted error and its largest reason (burial.json's
    ``confidence_reasons``), what to look for in the picture."""
    if burial.get("status") != "ok":
        return f"{name}: {burial.get('cad_model', '')}, {burial.get('status')}"
    line = (
        f"{name}: {burial['cad_model']}, burial depth {100 * burial['burial_depth_m']:.1f} cm, "
        f"ratio {burial['burial_ratio']:.2f}, {100 * burial['buried_volume_fraction']:.0f}% "
        f"of the volume buried, tilt {burial['tilt_deg']:.0f}°, "
        f"confidence {burial['confidence']:.2f}"
    )
    if not burial.get("low_confidence"):
        return line
    flag = f"LOW CONFIDENCE, predicted error {100 * burial['predicted_error_m']:.0f} cm"
    first = reasons_text(burial.get("confidence_reasons"), most=1)
    return f"{line}\n{flag}: {first}" if first else f"{line}\n{flag}"


def run(
    *,
    images: Path,
    masks: Path,
    hypotheses: Path,
    scale: Path,
    scaled: Path,
    pose: Path,
    burial: Path,
    frames_picture: Path,
    burial_picture: Path,
    cad: dict | CadModel,
    gt: list[str] = (),
    conf: dict | None = None,
    name: str = "",
) -> tuple[Path, Path]:
    """The qa stage: ``frames_picture`` (frames.png) and ``burial_picture`` (burial.png) of one
    object from its undistorted frames (``images``), masks.json (``masks``, next to masks/),
    hypotheses, scale, scaled cameras, pose, burial and labels (``gt``: its gt.json, if any)."""
    files = {"images": images, "masks": masks, "hypotheses": hypotheses, "scale": scale}
    files.update(scaled=scaled, pose=pose, burial=burial, gt=gt[0] if gt else None)
    out_frames, out_burial = frames_picture, burial_picture
    pictures = ObjectPictures(files, cad_for(cad), conf)
    try:
        title = describe(pictures.burial, name)
        Path(out_frames).parent.mkdir(parents=True, exist_ok=True)
        pictures.frames_picture(out_frames, title)
        pictures.burial_picture(out_burial, title)
    finally:
        pictures.close()
    print(f"wrote {out_frames} and {out_burial}", file=sys.stderr)
    return Path(out_frames), Path(out_burial)
