"""The dive format (DESIGN.md): load a dive folder, check it, and say what is wrong where.

A dive-level problem (no dive.yaml, a bad key in it, an unreadable objects.csv) raises
``DiveError``: nothing of that dive can run. A problem with one object (a bad row, no frames,
an unreadable image, stray masks, a bad gt.json) skips that object only; the reason is kept
in ``Dive.skipped`` so the dive's table still gets a row for it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from poseidon.core.schemas import schema_errors
from poseidon.core.sheets import SheetError, read_sheet, typed_rows
from poseidon.geometry.camera import camera_error
from poseidon.geometry.transforms import rigid_error
from poseidon.inputs.cad import load_registry, resolve_cad_model

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png"}
DEFAULT_VIDEO = "video.mp4"
MIN_FRAMES = 3
"""Fewer frames than this cannot give a burial depth (sfm, then a scale from several views)."""


class DiveError(ValueError):
    """A dive that cannot be processed at all; the message names the file and key."""


@dataclass
class ObjectInput:
    """One object of a dive, with every input file resolved."""

    object_id: str
    folder: Path
    cad_model: str
    cad_path: Path
    lat: float
    lon: float
    depth_m: float | None = None
    frames: list[Path] = field(default_factory=list)
    video: Path | None = None
    start_s: float | None = None
    end_s: float | None = None
    masks: list[Path] = field(default_factory=list)
    nav: Path | None = None
    gt: Path | None = None
    notes: str = ""
    frame_size: tuple[int, int] | None = None

    def manifest(self) -> dict:
        """JSON-ready description, written to ``input.json`` for the stages to read."""
        return {
            "object_id": self.object_id,
            "folder": str(self.folder),
            "cad_model": self.cad_model,
            "cad_path": str(self.cad_path),
            "lat": self.lat,
            "lon": self.lon,
            "depth_m": self.depth_m,
            "source": "frames" if self.frames else "video",
            "frames": [str(p) for p in self.frames],
            "video": str(self.video) if self.video else None,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "masks": [str(p) for p in self.masks],
            "nav": str(self.nav) if self.nav else None,
            "gt": str(self.gt) if self.gt else None,
            "notes": self.notes,
        }


@dataclass
class Dive:
    """A checked dive: its settings, the objects that can run and those skipped with why."""

    root: Path
    name: str
    settings: dict
    objects: dict[str, ObjectInput]
    skipped: dict[str, str]
    rows: list[dict]

    def report(self) -> dict:
        """Summary of the check, written to ``results/<dive>/input_report.json``."""
        return {
            "dive": self.name,
            "root": str(self.root),
            "settings": self.settings,
            "objects": sorted(self.objects),
            "skipped": self.skipped,
            "rows": self.rows,
        }


def _check_image(path: Path) -> str | None:
    return _image_size(path)[0]


def _image_size(path: Path) -> tuple[str | None, tuple[int, int] | None]:
    """(what is wrong, None) or (None, (width, height)) of an image file, without decoding
    it (the check runs each time the workflow starts): its header, PIL's verify (PNG chunk
    checksums) and, for JPEG, the end-of-image marker that a truncated file lacks."""
    if path.stat().st_size == 0:
        return f"{path}: zero-byte image", None
    try:
        with Image.open(path) as im:
            size, fmt = im.size, im.format
            im.verify()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        return f"{path}: unreadable image ({exc.__class__.__name__}: {exc})", None
    if fmt == "JPEG" and not _has_jpeg_end(path):
        return f"{path}: truncated JPEG (no end-of-image marker; the file was cut short)", None
    return None, size


def _has_jpeg_end(path: Path, tail: int = 4096) -> bool:
    """Whether the last ``tail`` bytes hold the EOI marker FF D9 (entropy-coded data never
    does: a 0xFF there is followed by 0x00 or a restart marker)."""
    with open(path, "rb") as fh:
        fh.seek(max(0, path.stat().st_size - tail))
        return b"\xff\xd9" in fh.read()


def _video_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of a video's frames, or None where OpenCV cannot open it."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return None
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    return (w, h) if w > 0 and h > 0 else None


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def _load_dive_yaml(root: Path) -> dict:
    path = root / "dive.yaml"
    if not path.is_file():
        raise DiveError(f"{path}: file not found (every dive folder needs a dive.yaml)")
    try:
        with open(path) as fh:
            settings = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise DiveError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(settings, dict):
        raise DiveError(f"{path}: expected a mapping of keys (name, date, ...)")
    if "date" in settings and not isinstance(settings["date"], str):
        settings["date"] = str(settings["date"])
    errors = schema_errors(settings, "dive", str(path))
    if errors:
        raise DiveError("\n".join(errors))
    why = camera_error(settings["camera"]) if settings.get("camera") else None
    if why:
        raise DiveError(f"{path}: {why}")
    mask = settings.get("overlay_mask")
    if mask:
        mpath = root / mask
        if not mpath.is_file():
            raise DiveError(f"{path}: key 'overlay_mask': file {mpath} not found")
        problem = _check_image(mpath)
        if problem:
            raise DiveError(f"{path}: key 'overlay_mask': {problem}")
    settings.setdefault("frame_step_s", 1.5)
    return settings


def _check_gt(path: Path, frame_stems: set[str]) -> str | None:
    try:
        with open(path) as fh:
            gt = json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return f"{path}: not valid JSON ({exc})"
    errors = schema_errors(gt, "gt", str(path))
    if errors:
        return errors[0]
    K = np.asarray(gt.get("K", np.eye(3)), dtype=float)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        return f"{path}: key 'K': expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
    for stem, entry in gt["frames"].items():
        if frame_stems and stem not in frame_stems:
            return f"{path}: key 'frames.{stem}': no frame named {stem} in frames/"
        for key, mat in entry.items():
            if not key.startswith("T_"):
                continue
            why = rigid_error(np.asarray(mat, dtype=float))
            if why:
                return f"{path}: key 'frames.{stem}.{key}': not a rigid transform ({why})"
    return None


def _check_nav(path: Path) -> str | None:
    try:
        df = read_sheet(path, "nav")
    except SheetError as exc:
        return str(exc)
    for _, errors in typed_rows(df, "nav", path):
        if errors:
            return errors[0]
    return None


def _load_object(root: Path, row: dict, registry: dict) -> ObjectInput:
    """Resolve one row of objects.csv; raises ValueError with the reason it cannot run."""
    oid = row["object_id"]
    folder = root / oid
    if not folder.is_dir():
        raise ValueError(f"{folder}: object folder not found (objects.csv names '{oid}')")
    try:
        cad = resolve_cad_model(row["cad_model"], registry, root)
    except ValueError as exc:
        raise ValueError(f"{root / 'objects.csv'} (object {oid}): {exc}") from exc
    obj = ObjectInput(
        object_id=oid,
        folder=folder,
        cad_model=cad.name,
        cad_path=cad.mesh_path,
        lat=float(row["lat"]),
        lon=float(row["lon"]),
        depth_m=row.get("depth_m"),
        start_s=row.get("start_s"),
        end_s=row.get("end_s"),
        notes=row.get("notes", ""),
    )
    frames_dir = folder / "frames"
    if frames_dir.is_dir():
        obj.frames = _images(frames_dir)
        if not obj.frames:
            raise ValueError(f"{frames_dir}: no frames (*.jpg, *.jpeg, *.png)")
        if len(obj.frames) < MIN_FRAMES:
            raise ValueError(
                f"{frames_dir}: {len(obj.frames)} frame(s); a clip needs at least {MIN_FRAMES} "
                "frames of the object for structure from motion and the scale"
            )
        for img in obj.frames:
            problem, size = _image_size(img)
            if problem:
                raise ValueError(problem)
            if obj.frame_size is None:
                obj.frame_size = size
            elif size != obj.frame_size:
                first = obj.frames[0].name
                raise ValueError(
                    f"{img}: frame is {size[0]}x{size[1]}, {first} is "
                    f"{obj.frame_size[0]}x{obj.frame_size[1]}; a clip's frames must share one size"
                )
    else:
        video = folder / row.get("video", DEFAULT_VIDEO)
        if not video.is_file():
            raise ValueError(f"{folder}: no frames/ folder and no video clip {video.name}")
        if video.stat().st_size == 0:
            raise ValueError(f"{video}: zero-byte video")
        obj.video = video
        obj.frame_size = _video_size(video)
        if obj.frame_size is None:
            raise ValueError(f"{video}: OpenCV cannot read this video")
    if obj.start_s is not None and obj.end_s is not None and obj.end_s <= obj.start_s:
        raise ValueError(f"{root / 'objects.csv'} (object {oid}): end_s must exceed start_s")
    stems = {p.stem for p in obj.frames}
    masks_dir = folder / "masks"
    if masks_dir.is_dir():
        obj.masks = _images(masks_dir)
        stray = sorted(p.name for p in obj.masks if stems and p.stem not in stems)
        if stray:
            raise ValueError(
                f"{masks_dir}: {len(stray)} mask(s) match no frame in frames/ "
                f"(e.g. {', '.join(stray[:3])}); masks must share the frame's file stem"
            )
        for img in obj.masks:
            problem = _check_image(img)
            if problem:
                raise ValueError(problem)
    if (folder / "nav.csv").is_file():
        obj.nav = folder / "nav.csv"
        problem = _check_nav(obj.nav)
        if problem:
            raise ValueError(problem)
    if (folder / "gt.json").is_file():
        obj.gt = folder / "gt.json"
        problem = _check_gt(obj.gt, stems)
        if problem:
            raise ValueError(problem)
    return obj


def load_dive(root: str | Path, registry_path: str | Path | None = None) -> Dive:
    """Read and check a dive folder (see DESIGN.md, "The dive format")."""
    root = Path(root)
    if not root.is_dir():
        raise DiveError(f"{root}: dive folder not found")
    settings = _load_dive_yaml(root)
    registry = load_registry(Path(registry_path) if registry_path else None)
    sheet = root / "objects.csv"
    try:
        df = read_sheet(sheet, "objects")
    except SheetError as exc:
        raise DiveError(str(exc)) from exc
    objects: dict[str, ObjectInput] = {}
    skipped: dict[str, str] = {}
    rows: list[dict] = []
    typed = list(typed_rows(df, "objects", sheet))
    _check_unique_ids(sheet, [row for row, _ in typed])
    for i, (row, errors) in enumerate(typed):
        oid = str(row.get("object_id") or f"line{i + 2}")
        rows.append(row)
        if errors:
            skipped[oid] = errors[0]
            continue
        try:
            objects[oid] = _load_object(root, row, registry)
        except ValueError as exc:
            skipped[oid] = str(exc)
    _check_frame_geometry(root, settings, objects)
    return Dive(root, settings["name"], settings, objects, skipped, rows)


def _check_unique_ids(sheet: Path, rows: list[dict]) -> None:
    """Two rows with one object_id would share a results folder: a dive-level error, since
    which row is meant cannot be told."""
    lines: dict[str, list[int]] = {}
    for i, row in enumerate(rows):
        if row.get("object_id"):
            lines.setdefault(str(row["object_id"]), []).append(i + 2)
    twice = {oid: at for oid, at in lines.items() if len(at) > 1}
    if twice:
        raise DiveError(
            "\n".join(
                f"{sheet}: object_id '{oid}' appears on lines {', '.join(map(str, at))}; "
                "every object needs its own id (it names its results folder)"
                for oid, at in twice.items()
            )
        )


def _check_frame_geometry(root: Path, settings: dict, objects: dict[str, ObjectInput]) -> None:
    """dive.yaml's ``crop`` and ``overlay_mask`` hold for every clip of the dive: the crop lies
    inside the frames and the mask has the frames' size (both apply to the uncropped frame)."""
    path = root / "dive.yaml"
    sized = [(oid, o) for oid, o in sorted(objects.items()) if o.frame_size]
    crop = settings.get("crop")
    if crop:
        x0, y0, x1, y1 = crop
        if not (0 <= x0 < x1 and 0 <= y0 < y1):
            raise DiveError(
                f"{path}: key 'crop': {crop} is not [x0, y0, x1, y1] with 0 <= x0 < x1 and "
                "0 <= y0 < y1"
            )
        for oid, obj in sized:
            w, h = obj.frame_size
            if x1 > w or y1 > h:
                raise DiveError(
                    f"{path}: key 'crop': {crop} reaches past the {w}x{h} frames of object "
                    f"{oid} ({_source(obj)}); expected x1 <= {w} and y1 <= {h}"
                )
    mask = settings.get("overlay_mask")
    if mask:
        _, size = _image_size(root / mask)
        for oid, obj in sized:
            if size != obj.frame_size:
                w, h = obj.frame_size
                raise DiveError(
                    f"{path}: key 'overlay_mask': {root / mask} is {size[0]}x{size[1]}, the "
                    f"frames of object {oid} ({_source(obj)}) are {w}x{h}; the mask must have "
                    "the size of the uncropped frames"
                )


def _source(obj: ObjectInput) -> str:
    return str(obj.frames[0].parent) if obj.frames else str(obj.video)
