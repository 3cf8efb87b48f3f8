"""The ``grounded_sam`` backend (paper 3.6): a Grounding DINO box, then a SAM mask from it.

Grounding DINO finds boxes for the text prompt ("seabed underwater junk" in the paper); since
jellyfish and other junk are found too, only the highest-scoring box is kept, and SAM (or
SAM 2) segments the object inside it. The stage then takes the mask's convex hull. Both models
load through transformers from ids or local folders (``poseidon.inputs.models``); nothing is
downloaded here: missing weights stop the run with the command that fetches them.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from poseidon.inputs.models import DEFAULT_MODELS_DIR, load_pretrained, locate, resolve_device
from poseidon.segment.base import FrameMask, Segmenter, SegmentInputs


def top_box(boxes: np.ndarray, scores: np.ndarray) -> tuple[list[float], float] | None:
    """The highest-scoring of (N, 4) ``boxes`` and its score, None when there are none."""
    scores = np.asarray(scores, dtype=float).reshape(-1)
    if scores.size == 0:
        return None
    best = int(np.argmax(scores))
    return [float(v) for v in np.asarray(boxes, dtype=float)[best]], float(scores[best])


def detector_text(prompt: str) -> str:
    """Grounding DINO wants lower-case phrases, each ending with a period."""
    text = prompt.strip().lower()
    return text if text.endswith(".") else text + "."


def _read_rgb(path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


class GroundedSam(Segmenter):
    """Grounding DINO's top box for the prompt, segmented by SAM; batched on CPU or GPU.

    ``info`` (masks.json) records the device, the folders the models loaded from, and the
    number of batches.
    """

    name = "grounded_sam"
    default_conf = {
        "models": {
            "grounding_dino": "IDEA-Research/grounding-dino-tiny",
            "sam": "facebook/sam-vit-base",
        },
        "models_dir": DEFAULT_MODELS_DIR,
        "prompt": None,
        "box_threshold": 0.35,
        "text_threshold": 0.25,
        "device": "auto",
        "batch_size": 4,
    }
    requires = ("prompt",)

    def __init__(self, conf: dict | None = None):
        super().__init__(conf)
        self._models = None

    def check(self, inputs: SegmentInputs | None = None) -> None:
        super().check(inputs)
        for kind, model in self.conf["models"].items():
            locate(kind, model, self.conf["models_dir"])

    def models(self):
        """(detector, its processor, SAM, its processor, device), loaded on first use."""
        if self._models is None:
            device = resolve_device(self.conf["device"])
            folder = self.conf["models_dir"]
            names = self.conf["models"]
            detector, det_proc = load_pretrained(
                "grounding_dino", names["grounding_dino"], folder, device
            )
            sam, sam_proc = load_pretrained("sam", names["sam"], folder, device)
            self._models = (detector, det_proc, sam, sam_proc, device)
            self.info.update(
                device=device,
                models={"grounding_dino": detector.name_or_path, "sam": sam.name_or_path},
            )
        return self._models

    def detect(self, images: list[np.ndarray], prompt: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """(boxes (N, 4) in pixels, scores (N,)) per RGB image, above the thresholds."""
        import torch

        detector, proc, _, _, device = self.models()
        text = [detector_text(prompt)] * len(images)
        inputs = proc(images=images, text=text, return_tensors="pt").to(device)
        with torch.inference_mode():
            outputs = detector(**inputs)
        results = proc.post_process_grounded_object_detection(
            outputs,
            inputs["input_ids"],
            threshold=self.conf["box_threshold"],
            text_threshold=self.conf["text_threshold"],
            target_sizes=[im.shape[:2] for im in images],
        )
        found = []
        for im, res in zip(images, results, strict=True):
            h, w = im.shape[:2]
            boxes = res["boxes"].detach().cpu().numpy().reshape(-1, 4)
            boxes = np.clip(boxes, 0.0, [w, h, w, h])
            found.append((boxes, res["scores"].detach().cpu().numpy().reshape(-1)))
        return found

    def masks_in_boxes(
        self, images: list[np.ndarray], boxes: list[list[float]]
    ) -> list[np.ndarray]:
        """SAM's bool mask of the object inside each image's box."""
        import torch

        if not images:
            return []
        _, _, sam, proc, device = self.models()
        inputs = proc(images=images, input_boxes=[[b] for b in boxes], return_tensors="pt")
        inputs = inputs.to(device)
        sizes = ("original_sizes", "reshaped_input_sizes")
        model_inputs = {k: v for k, v in inputs.items() if k not in sizes}
        with torch.inference_mode():
            outputs = sam(**model_inputs, multimask_output=False)
        # SAM needs the resized input size to undo its padding; SAM 2 resizes without padding.
        sizes = {k: inputs[k].cpu() for k in ("reshaped_input_sizes",) if k in inputs}
        masks = proc.post_process_masks(
            outputs.pred_masks.cpu(), inputs["original_sizes"].cpu(), **sizes
        )
        return [np.asarray(m[0, 0].numpy(), dtype=bool) for m in masks]

    def segment(self, inputs: SegmentInputs) -> dict[str, FrameMask]:
        prompt = self.conf["prompt"] or inputs.prompt
        stems = list(inputs.images)
        size = max(1, int(self.conf["batch_size"]))
        out: dict[str, FrameMask] = {}
        for start in range(0, len(stems), size):
            batch = stems[start : start + size]
            images = [_read_rgb(inputs.images[s]) for s in batch]
            tops = [top_box(*found) for found in self.detect(images, prompt)]
            self.info["batches"] = self.info.get("batches", 0) + 1
            hit = [i for i, top in enumerate(tops) if top is not None]
            masks = self.masks_in_boxes([images[i] for i in hit], [tops[i][0] for i in hit])
            for i, stem in enumerate(batch):
                if tops[i] is None:
                    reason = f"no box for '{prompt}' above box_threshold"
                    out[stem] = FrameMask(None, reason=f"{reason} {self.conf['box_threshold']}")
            for i, mask in zip(hit, masks, strict=True):
                box, score = tops[i]
                if mask.any():
                    out[batch[i]] = FrameMask(mask, box=box, score=score)
                else:
                    out[batch[i]] = FrameMask(None, box, score, reason="SAM mask is empty")
            print(f"grounded_sam: {start + len(batch)}/{len(stems)} frames", file=sys.stderr)
        return {s: out[s] for s in stems}
