"""Input functions the rules call when the DAG is built (workflow/rules/common.smk uses them).

``SegmentRule``: the object's segment backend decides what the segment rule reads; a backend's
``requires`` becomes the rule's inputs, so the DAG follows the backend (the geometric backend
waits for the dense cloud, the others do not). ``TemplateRule``: one template set per CAD model
of the configured dives, keyed by the settings. Both check their backend when the DAG is built,
so missing weights stop the run before any job starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from poseidon.inputs.cad import DEFAULT_PROMPT, load_registry
from poseidon.inputs.models import MissingModelError
from poseidon.pose.templates import make_conf, make_extractor, template_key
from poseidon.segment.segment import backend_class, load_segmenter, object_conf


class SegmentRule:
    """Input functions (``inputs``, ``conf``, ``prompt``) of the segment rule, per wildcards.

    ``dives`` maps dive names to checked dives (``poseidon.inputs.dive.Dive``); ``registry`` is the
    CAD registry file, for the objects' prompts.
    """

    def __init__(self, section: Mapping, results: str, dives: Mapping, registry: str | Path):
        self.section = section
        self.results = results
        self.dives = dives
        self.registry = registry
        self._confs: dict[tuple[str, str], dict] = {}
        self._prompts: dict[str, str] | None = None

    def _folder(self, w) -> str:
        return f"{self.results}/{w.dive}/{w.object}"

    def conf(self, w) -> dict:
        """The object's settings (see ``object_conf``), checked once.

        Missing weights raise here, unless the object's masks.json exists already (made on
        another machine, say): then only a job that must run fails.
        """
        key = (w.dive, w.object)
        if key not in self._confs:
            conf = object_conf(self.section, w.dive, w.object)
            if not Path(f"{self._folder(w)}/masks.json").exists():
                try:
                    load_segmenter(conf["backend"], conf[conf["backend"]]).check()
                except MissingModelError as exc:
                    raise MissingModelError(f"segment, object {w.dive}/{w.object}: {exc}") from None
            self._confs[key] = conf
        return self._confs[key]

    def requires(self, w) -> tuple[str, ...]:
        return backend_class(self.conf(w)["backend"]).requires

    def inputs(self, w) -> dict:
        """The undistorted frames, their cameras.json, the manifest, and the files the object's
        backend requires (the dense cloud with its dense.json, the dive's masks)."""
        folder = self._folder(w)
        files = {
            "images": f"{folder}/undistorted/images",
            "cameras": f"{folder}/cameras.json",
            "manifest": f"{folder}/input.json",
        }
        requires = self.requires(w)
        if "dense" in requires:
            files["dense"] = f"{folder}/dense.ply"
            files["dense_report"] = f"{folder}/dense.json"
        if "masks" in requires:
            files["dive_masks"] = [str(p) for p in self.dives[w.dive].objects[w.object].masks]
        return files

    def prompt(self, w) -> str | None:
        """The CAD model's text prompt (models.yaml) for a backend that takes one, else None."""
        if "prompt" not in self.requires(w):
            return None
        if self._prompts is None:
            self._prompts = {name: m.prompt for name, m in load_registry(self.registry).items()}
        cad_model = self.dives[w.dive].objects[w.object].cad_model
        return self._prompts.get(cad_model, DEFAULT_PROMPT)


class TemplateRule:
    """Input functions of the templates and coarse_pose rules: one template set per CAD model
    of the configured dives, at ``<root>/<model>/<key>`` (``root``: the config's
    ``templates_dir``, by default ``<results>/templates``).

    Keys are computed once, when the Snakefile is read. The backend is checked when the DAG
    first asks for a set that is not there or for an object without hypotheses.json: missing
    weights stop the run before any job starts, and targets without templates (``fetch_models``)
    still run.
    """

    def __init__(self, section: Mapping, results: str, dives: Mapping, root: str | None = None):
        self.section = make_conf(section)
        self.results = results
        self.root = root or f"{results}/templates"
        self.dives = dives
        self.meshes: dict[str, str] = {}
        for dive in dives.values():
            for obj in dive.objects.values():
                mesh = str(obj.cad_path)
                if self.meshes.setdefault(obj.cad_model, mesh) != mesh:
                    raise ValueError(
                        f"CAD model name '{obj.cad_model}' stands for two meshes, "
                        f"{self.meshes[obj.cad_model]} and {mesh}; rename one of the files"
                    )
        self.keys = {m: template_key(self.section, p) for m, p in self.meshes.items()}
        self._checked = False

    def _path(self, model: str) -> str:
        return f"{self.root}/{model}/{self.keys[model]}"

    def check(self) -> None:
        """MissingModelError (``templates: ...``) if the backend's weights are absent; once."""
        if not self._checked:
            try:
                make_extractor(self.section).check()
            except MissingModelError as exc:
                raise MissingModelError(f"templates: {exc}") from None
            self._checked = True

    def mesh(self, w) -> str:
        """The mesh of the template set's CAD model (``{model}`` wildcard)."""
        if not (Path(self._path(w.model)) / "templates.json").exists():
            self.check()
        return self.meshes[w.model]

    def folder(self, w) -> str:
        """The template set of the object's CAD model (``{dive}``, ``{object}`` wildcards)."""
        if not Path(f"{self.results}/{w.dive}/{w.object}/hypotheses.json").exists():
            self.check()  # coarse_pose describes the frames with the same backend
        return self._path(self.dives[w.dive].objects[w.object].cad_model)


def backend_config_errors(config: Mapping) -> list[str]:
    """What is wrong in the backend blocks of the config (``segment.<backend>``,
    ``templates.<backend>``, ``dense.<backend>``), checked against each backend's declared
    options: a new backend needs no schema entry of its own."""
    from poseidon.pose.features import BACKENDS as FEATURES
    from poseidon.reconstruct.dense import BACKENDS as DENSE
    from poseidon.segment.segment import BACKENDS as SEGMENT

    errors = []
    for backends, section in ((SEGMENT, "segment"), (FEATURES, "templates"), (DENSE, "dense")):
        errors += backends.conf_errors(config.get(section) or {})
    return errors
