# Dive sheets, wildcards and input functions shared by every rule.
import json
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

from poseidon.inputs.dag import SegmentRule, TemplateRule, backend_config_errors
from poseidon.inputs.dive import DiveError, load_dive

if backend_config_errors(config):
    raise WorkflowError("config:\n" + "\n".join(backend_config_errors(config)))

RESULTS = config["results_dir"]
NAME = "[A-Za-z0-9][A-Za-z0-9_.-]*"


wildcard_constraints:
    dive=NAME,
    object=NAME,


def _load_dives():
    """Check every configured dive before any job runs; skipped objects are reported."""
    dives = {}
    sample = Path(config["sample_dive"]["out"])
    for root in config["dives"]:
        if not Path(root).exists() and Path(root) == sample:
            print(
                f"poseidon: the sample dive {root} is missing; make it with "
                "`snakemake --cores 1 sample_dive`",
                file=sys.stderr,
            )
            continue
        try:
            dive = load_dive(root, config["cad_registry"])
        except DiveError as exc:
            raise WorkflowError(f"dive {root} cannot be read:\n{exc}")
        if dive.name in dives:
            raise WorkflowError(
                f"dives {dives[dive.name].root} and {root} share the name '{dive.name}' "
                "(key 'name' of dive.yaml); results/<name>/ must be unique"
            )
        for oid, why in dive.skipped.items():
            print(
                f"poseidon: dive {dive.name}: skipping object {oid}: {why}",
                file=sys.stderr,
            )
        dives[dive.name] = dive
    return dives


DIVES = _load_dives()


def get_object(wildcards):
    """The checked input of one object."""
    return DIVES[wildcards.dive].objects[wildcards.object]


def get_object_files(wildcards):
    """Input files of an object, so a changed frame, mask or label reruns what follows."""
    obj = get_object(wildcards)
    files = {
        "frames": [str(p) for p in obj.frames],
        "masks": [str(p) for p in obj.masks],
    }
    for key in ("video", "nav", "gt"):
        if getattr(obj, key) is not None:
            files[key] = str(getattr(obj, key))
    return files


def get_object_manifest(wildcards):
    return get_object(wildcards).manifest()


def get_frames_conf(wildcards):
    """frames settings of the config, with the dive's sampling step."""
    step = DIVES[wildcards.dive].settings["frame_step_s"]
    return {**config["frames"], "frame_step_s": step}


def get_overlay_mask(wildcards):
    """The dive's overlay mask as a list (empty when the dive names none)."""
    dive = DIVES[wildcards.dive]
    name = dive.settings.get("overlay_mask")
    return [str(dive.root / name)] if name else []


def get_crop(wildcards):
    return DIVES[wildcards.dive].settings.get("crop")


def get_camera(wildcards):
    """The dive's known calibration (dive.yaml `camera`), or None to estimate it."""
    return DIVES[wildcards.dive].settings.get("camera")


# Input functions of segment.smk: the object's backend (config, overrides) decides what the
# rule reads.
SEGMENT = SegmentRule(config["segment"], RESULTS, DIVES, config["cad_registry"])
# Input functions of pose.smk: the template set of each CAD model, keyed by its settings.
TEMPLATES = TemplateRule(
    config["templates"], RESULTS, DIVES, config.get("templates_dir")
)
TEMPLATES_DIR = TEMPLATES.root


def get_dive_report(wildcards):
    return DIVES[wildcards.dive].report()


def object_targets(pattern, labelled=False):
    """``pattern`` (with {dive} and {object}) for every object that passed the checks
    (with ``labelled``, only those with a gt.json)."""
    return [
        pattern.format(dive=d, object=o)
        for d, dive in DIVES.items()
        for o, obj in sorted(dive.objects.items())
        if obj.gt is not None or not labelled
    ]


def dive_targets(pattern, labelled=False):
    """``pattern`` (with {dive}) for every dive (with ``labelled``, only the dives with at
    least one labelled object)."""
    return [
        pattern.format(dive=d)
        for d, dive in DIVES.items()
        if not labelled or any(obj.gt is not None for obj in dive.objects.values())
    ]


def get_all_targets():
    """What `snakemake` builds by default: every per-dive and per-object product."""
    targets = dive_targets(f"{RESULTS}/{{dive}}/input_report.json")
    for pattern in OBJECT_PRODUCTS:
        targets += object_targets(pattern)
    for pattern in LABELLED_PRODUCTS:
        targets += object_targets(pattern, labelled=True)
    for pattern in DIVE_PRODUCTS:
        targets += dive_targets(pattern)
    for pattern in LABELLED_DIVE_PRODUCTS:
        targets += dive_targets(pattern, labelled=True)
    return targets + SURVEY_PRODUCTS


# Per-object products built by default; each rules file adds its own.
OBJECT_PRODUCTS = [f"{RESULTS}/{{dive}}/{{object}}/input.json"]
# Per-object products of labelled objects (with a gt.json) only.
LABELLED_PRODUCTS = []
# Per-dive products ({dive}), of every dive and of dives with a labelled object.
DIVE_PRODUCTS = []
LABELLED_DIVE_PRODUCTS = []
# Products across all dives (plain paths).
SURVEY_PRODUCTS = []


# Input functions of aggregate.smk.


def get_cad(wildcards):
    """Where the object's CAD model is found (see poseidon.inputs.cad.cad_for)."""
    obj = get_object(wildcards)
    return {
        "cad_model": obj.cad_model,
        "cad_path": str(obj.cad_path),
        "registry": config["cad_registry"],
    }


def get_cad_mesh(wildcards):
    return str(get_object(wildcards).cad_path)


def get_gt(wildcards):
    return str(get_object(wildcards).gt)


# Input functions of survey.smk.


def get_labels(wildcards):
    """The object's gt.json as a list (empty when it has no labels)."""
    gt = get_object(wildcards).gt
    return [str(gt)] if gt is not None else []


def get_dive_objects(wildcards):
    """Object ids of the dive that passed the input checks, in the order of the input lists."""
    return sorted(DIVES[wildcards.dive].objects)


def get_dive_labelled(wildcards):
    """gt.json by object id, for the dive's labelled objects."""
    objects = DIVES[wildcards.dive].objects
    return {o: str(obj.gt) for o, obj in sorted(objects.items()) if obj.gt is not None}


def _per_object(wildcards, name, objects=None):
    objects = get_dive_objects(wildcards) if objects is None else objects
    return [f"{RESULTS}/{wildcards.dive}/{o}/{name}" for o in objects]


def get_dive_table_inputs(wildcards):
    """Every object's stage files the table reads (uncertainty.json when enabled)."""
    inputs = {
        "report": f"{RESULTS}/{wildcards.dive}/input_report.json",
        "burial": _per_object(wildcards, "burial.json"),
        "masks": _per_object(wildcards, "masks.json"),
        "hypotheses": _per_object(wildcards, "hypotheses.json"),
        "cameras": _per_object(wildcards, "cameras.json"),
        "gt": list(get_dive_labelled(wildcards).values()),
        "uncertainty": [],
    }
    if config["uncertainty"]["enabled"]:
        inputs["uncertainty"] = _per_object(wildcards, "uncertainty.json")
    return inputs


def get_dive_qa(wildcards):
    return _per_object(wildcards, "qa/burial.png")


def get_dive_scenes(wildcards):
    return _per_object(wildcards, "scene.glb")


def get_dive_metrics(wildcards):
    return _per_object(wildcards, "metrics.json", list(get_dive_labelled(wildcards)))


def get_region_conf(wildcards):
    """The survey settings the table depends on (not the map's or the QA pictures')."""
    return {k: v for k, v in config["survey"].items() if k not in ("map", "qa")}


def get_map_conf(wildcards):
    return {
        **config["survey"]["map"],
        "reference_rates_cm_yr": config["survey"]["reference_rates_cm_yr"],
    }


def get_dive_title(wildcards):
    settings = DIVES[wildcards.dive].settings
    return f"Dive {wildcards.dive}, surveyed {settings['date']}"


def get_stage_confs(wildcards):
    return {k: config[k] for k in ("scale", "refine_pose", "burial")}


# Input functions of export.smk.


def get_dive_cads(wildcards):
    """get_cad of each of the dive's objects, by object id."""
    objects = DIVES[wildcards.dive].objects
    return {
        o: {
            "cad_model": obj.cad_model,
            "cad_path": str(obj.cad_path),
            "registry": config["cad_registry"],
        }
        for o, obj in sorted(objects.items())
    }


def get_bop_export_inputs(wildcards):
    """Every object's poses, hypotheses, cameras and burial, the labels and the CAD meshes."""
    inputs = {
        name: _per_object(wildcards, f"{name}.json")
        for name in ("pose", "hypotheses", "cameras", "burial")
    }
    inputs["gt"] = list(get_dive_labelled(wildcards).values())
    objects = DIVES[wildcards.dive].objects.values()
    inputs["meshes"] = sorted({str(obj.cad_path) for obj in objects})
    return inputs
