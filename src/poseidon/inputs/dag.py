"""Input functions of the segment rule: the object's backend decides what the rule reads.

A backend's ``requires`` becomes the rule's inputs, so the DAG follows the backend: the
geometric backend waits for the dense cloud, the others do not. The settings are checked when
the DAG is built, so missing weights stop the run before any job starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from poseidon.inputs.cad import DEFAULT_PROMPT, load_registry
from poseidon.inputs.models import MissingModelError
from poseidon.segment.segment import backend_class, load_segmenter, object_conf


class SegmentRule:
    """Input functions (``inputs``, ``conf``, ``prompt``) of the segment rule, per wildcards.

    ``dives`` maps dive names to checked dives (``poseidon.dive.Dive``); ``registry`` is the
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
            files["masks"] = [str(p) for p in self.dives[w.dive].objects[w.object].masks]
        return files

    def prompt(self, w) -> str | None:
        """The CAD model's text prompt (models.yaml) for a backend that takes one, else None."""
        if "prompt" not in self.requires(w):
            return None
        if self._prompts is None:
            self._prompts = {name: m.prompt for name, m in load_registry(self.registry).items()}
        cad_model = self.dives[w.dive].objects[w.object].cad_model
        return self._prompts.get(cad_model, DEFAULT_PROMPT)
