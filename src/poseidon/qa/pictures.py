"""The QA pictures of one object (paper Figures 10 and 11), from its stage files.

``frames.png`` follows a few frames through the stages: the mask, the H monocular hypotheses
(scale inliers green, outliers red), the final pose as a wireframe with the fitted seafloor
plane as a grid, and the labelled pose where there are labels. ``burial.png`` shows the
posed CAD model cut by the plane, the part above the floor blue and the buried part orange,
over a frame and from the side. An object that failed still gets both, saying where and why.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from poseidon.core.io import read_image, read_json  # noqa: E402
from poseidon.geometry.transforms import apply, invert, make_T  # noqa: E402
from poseidon.inputs.cad import CadModel  # noqa: E402
from poseidon.qa.drawing import (  # noqa: E402
    ABOVE,
    BURIED,
    INLIER,
    LABEL,
    OBJECT,
    OUTLIER,
    PLANE,
    Wireframe,
    _rgb,
    crop_around,
    draw_lines,
    floor_grid,
    pick_frames,
    project,
    side_view,
    split_at_floor,
    tile,
    tint,
)

QA_CONF = {"n_frames": 4, "tile_width": 400, "grid_step_m": 0.25, "grid_half_m": 1.5}
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
FAST_PNG = {"compress_level": 1}
"""PNG at zlib's fastest level: the same pixels; on a 1280x720 object both pictures were
written in 2.5 s instead of 3.8 s (PIL's default level 6), for files 15 % larger."""


class ObjectPictures:
    """Draws the QA pictures of one object from its stage files (see CONTRACTS.md)."""

    def __init__(self, files: dict, cad: CadModel, conf: dict | None = None):
        self.conf = {**QA_CONF, **(conf or {})}
        folder = Path(files["images"])
        self.images = {
            p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES
        }
        self.masks = read_json(files["masks"])
        self.masks_dir = Path(files["masks"]).parent / "masks"
        self.hyps = read_json(files["hypotheses"])
        self.inliers = {(s, j) for s, j in read_json(files["scale"]).get("inliers", [])}
        self.cams = read_json(Path(files["scaled"]) / "cameras.json")
        self.pose, self.burial = read_json(files["pose"]), read_json(files["burial"])
        self.gt = read_json(files["gt"]) if files.get("gt") else None
        self.cad = cad
        self.mesh = cad.load_mesh()
        self.wire = Wireframe(self.mesh)
        self._renderer = None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _render(self, meshes, poses, K, size, **kw):
        """Render through one renderer (EGL contexts of pyrender do not nest), resized to
        each picture's size: a new renderer per size cost a context and a garbage
        collection (pyrender's ``delete``) each, a tenth of the stage."""
        from poseidon.geometry.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(*size)
        elif (self._renderer.width, self._renderer.height) != tuple(size):
            self._renderer.resize(*size)
        return self._renderer.render(meshes, poses, K, **kw)

    def _K(self, stem: str):
        cam = self.cams.get("frames", {}).get(stem)
        if cam is None and self.cams.get("frames"):
            cam = next(iter(self.cams["frames"].values()))
        return None if cam is None else np.asarray(cam["K"], dtype=float)

    def stems(self) -> list[str]:
        """The frames drawn: spread over the registered frames (all frames if none)."""
        registered = [s for s in self.images if s in self.pose.get("frames", {})]
        return pick_frames(registered or list(self.images), self.conf["n_frames"])

    def _mask(self, stem: str) -> np.ndarray | None:
        row = self.masks.get("frames", {}).get(stem, {})
        path = self.masks_dir / f"{stem}.png"
        if not row.get("mask") or not path.is_file():
            return None
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 0

    def object_box(self, stem: str, size) -> list[int]:
        """Where the object is in frame ``stem``: its mask's box, else the final pose's."""
        mask = self._mask(stem)
        if mask is not None and mask.any():
            ys, xs = np.nonzero(mask)
            return [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
        frame = self.pose.get("frames", {}).get(stem)
        if frame is not None and self._K(stem) is not None:
            cam = apply(np.asarray(frame["T_obj2cam"]), self.wire.vertices)
            if (cam[:, 2] > 0.05).all():
                px = project(cam, self._K(stem))
                return [*px.min(axis=0), *px.max(axis=0)]
        return [0, 0, size[0], size[1]]

    def mask_tile(self, stem: str, img: np.ndarray, A: np.ndarray) -> str:
        mask = self._mask(stem)
        if mask is None:
            row = self.masks.get("frames", {}).get(stem, {})
            return f"no mask: {row.get('reason', 'not segmented')}"
        warped = cv2.warpAffine(
            mask.astype(np.uint8), A[:2], img.shape[1::-1], flags=cv2.INTER_NEAREST
        )
        tint(img, warped > 0, LABEL, alpha=0.35)
        row = self.masks["frames"][stem]
        score = row.get("score")
        return f"{row.get('backend', '')}" + (f", score {score:.2f}" if score is not None else "")

    def hypotheses_tile(self, stem: str, img: np.ndarray, A: np.ndarray) -> str:
        hyps, K = self.hyps.get("frames", {}).get(stem), self._K(stem)
        if not hyps or K is None:
            return "no hypotheses" if not hyps else "frame not registered"
        n_in = 0
        for j in reversed(range(len(hyps))):
            T = make_T(hyps[j]["R"], hyps[j]["t"])
            m = self._render([self.mesh], [T], A @ K, img.shape[1::-1], color=False).masks[0]
            inlier = (stem, j) in self.inliers
            n_in += inlier
            contours, _ = cv2.findContours(
                m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
            )
            cv2.drawContours(img, contours, -1, INLIER if inlier else OUTLIER, 2 if j == 0 else 1)
        return f"{len(hyps)} hypotheses (thick: top-ranked), {n_in} scale inliers"

    def _pose_overlay(self, img, T_obj2cam, T_floor2cam, K) -> None:
        """Plane grid, then the model's wireframe: above the floor solid, below it faint."""
        size = img.shape[1::-1]
        depth = self._render([self.mesh], [T_obj2cam], K, size, color=False).depth
        if T_floor2cam is not None:
            centre = apply(invert(T_floor2cam) @ T_obj2cam, np.zeros((1, 3)))[0]
            grid = floor_grid(
                T_floor2cam, K, centre, self.conf["grid_half_m"], self.conf["grid_step_m"], depth
            )
            draw_lines(img, grid, PLANE, 1)
        segments, below = self.wire.segments(T_obj2cam, K, depth, T_floor2cam)
        faint = img.copy()
        draw_lines(faint, segments[below], OBJECT, 1)
        img[:] = (0.5 * img + 0.5 * faint).astype(np.uint8)
        draw_lines(img, segments[~below], OBJECT, 2)

    def final_tile(self, stem: str, img: np.ndarray, A: np.ndarray) -> str:
        frame = self.pose.get("frames", {}).get(stem)
        if self.pose.get("status") != "ok" or frame is None:
            return self.pose.get("status") if self.pose.get("status") != "ok" else "no pose"
        T_floor = self.burial.get("frames", {}).get(stem, {}).get("T_floor2cam")
        T_floor = None if T_floor is None else np.asarray(T_floor)
        self._pose_overlay(img, np.asarray(frame["T_obj2cam"]), T_floor, A @ self._K(stem))
        if self.burial.get("status") != "ok":
            return self.burial["status"]
        return f"burial depth {100 * self.burial['burial_depth_m']:.1f} cm"

    def labelled_tile(self, stem: str, img: np.ndarray, A: np.ndarray) -> str:
        frame = self.gt.get("frames", {}).get(stem)
        if frame is None:
            return "not labelled"
        K = self._K(stem)
        if K is None:
            return "labelled; no camera to draw it with"
        # The frames are undistorted (and cropped): the label is drawn through their camera.
        T_floor = frame.get("T_floor2cam")
        T_floor = None if T_floor is None else np.asarray(T_floor)
        self._pose_overlay(img, np.asarray(frame["T_obj2cam"]), T_floor, A @ K)
        depth = self.gt.get("burial_depth_m")
        return "labelled" + (f": burial depth {100 * depth:.1f} cm" if depth is not None else "")

    def frames_picture(self, out: Path, title: str) -> Path:
        """``frames.png``: rows mask, hypotheses, final pose (+ labelled), one column per frame,
        each frame cropped around the object."""
        rows = {
            "mask": self.mask_tile,
            "monocular hypotheses": self.hypotheses_tile,
            "final pose + seafloor": self.final_tile,
        }
        if self.gt is not None:
            rows["labelled pose + seafloor"] = self.labelled_tile
        stems = self.stems()
        tiles = []
        for stem in stems:
            image = read_image(self.images[stem])
            size = image.shape[1::-1]
            box = crop_around(self.object_box(stem, size), size)
            column = []
            for draw in rows.values():
                img, A = tile(image, box, self.conf["tile_width"])
                column.append((img, draw(stem, img, A)))
            tiles.append(column)
        h, w = tiles[0][0][0].shape[:2]
        # one image pixel per picture pixel at dpi 100, so thin lines stay sharp
        fig, axes = plt.subplots(
            len(rows),
            len(stems),
            figsize=(len(stems) * (w / 100 + 0.1) + 0.4, len(rows) * (h / 100 + 0.45) + 0.9),
            squeeze=False,
        )
        for c, column in enumerate(tiles):
            for r, (img, caption) in enumerate(column):
                ax = axes[r, c]
                ax.imshow(img)
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_xlabel(caption, fontsize=8)
                if r == 0:
                    ax.set_title(f"frame {stems[c]}", fontsize=9)
                if c == 0:
                    ax.set_ylabel(list(rows)[r], fontsize=9)
        handles = [
            Patch(facecolor=_rgb(LABEL), edgecolor="0.5", label="mask"),
            Line2D([], [], color=_rgb(INLIER), lw=2, label="hypothesis, scale inlier"),
            Line2D([], [], color=_rgb(OUTLIER), lw=2, label="hypothesis, outlier"),
            Line2D([], [], color=_rgb(OBJECT), lw=2, label="CAD model (faint: below the floor)"),
            Line2D(
                [],
                [],
                color=_rgb(PLANE),
                lw=2,
                label=f"seafloor plane ({self.conf['grid_step_m']:g} m grid)",
            ),
        ]
        fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout(rect=(0, 0.03, 1, 0.98))
        fig.savefig(out, dpi=100, pil_kwargs=FAST_PNG)
        plt.close(fig)
        return Path(out)

    def _frame_panel(self, ax, stem: str, parts) -> None:
        """The cut CAD model blended over frame ``stem``, with the plane's grid."""
        image = read_image(self.images[stem])
        box = crop_around(self.object_box(stem, image.shape[1::-1]), image.shape[1::-1], 3.0, 0.5)
        img, A = tile(image, box, 2 * self.conf["tile_width"])
        K = A @ self._K(stem)
        T_floor2cam = np.asarray(self.burial["frames"][stem]["T_floor2cam"])
        meshes = [p for p in parts if p is not None]
        out = self._render(meshes, [T_floor2cam] * len(meshes), K, img.shape[1::-1], ambient=0.35)
        seen = np.any(out.masks, axis=0)
        img[seen] = (0.3 * img[seen] + 0.7 * out.color[seen]).astype(np.uint8)
        centre = np.asarray(self.burial["T_obj2floor"])[:3, 3]
        grid = floor_grid(
            T_floor2cam, K, centre, self.conf["grid_half_m"], self.conf["grid_step_m"], out.depth
        )
        draw_lines(img, grid, PLANE, 1)
        ax.imshow(img)
        ax.set_title(f"over frame {stem}", fontsize=9)
        ax.set_axis_off()

    def _side_panel(self, ax, parts) -> None:
        """The cut CAD model seen level with the floor, burial depth marked."""
        from poseidon.aggregate.measures import lowest_point

        T_obj2floor = np.asarray(self.burial["T_obj2floor"])
        w, h = 720, 480
        K, T_floor2cam = side_view(T_obj2floor, self.cad.diameter_bop_m, w, h)
        meshes = [p for p in parts if p is not None]
        out = self._render(
            meshes, [T_floor2cam] * len(meshes), K, (w, h), ambient=0.35, bg_color=(1, 1, 1)
        )
        ax.imshow(out.color)
        low = lowest_point(self.mesh, T_obj2floor)
        (u, v_low), (_, v_floor) = project(apply(T_floor2cam, [low, low * [1, 1, 0]]), K)
        right = project(apply(T_floor2cam @ T_obj2floor, self.wire.vertices), K)[:, 0].max() + 25
        ax.axhspan(v_floor, h, color="#8c6d46", alpha=0.25, lw=0)
        ax.axhline(v_floor, color=_rgb(PLANE), lw=2)
        ax.text(8, v_floor - 6, "seafloor plane", color=_rgb(PLANE), fontsize=8, va="bottom")
        depth_cm = 100 * self.burial["burial_depth_m"]
        ax.plot([u, right], [v_low, v_low], color="k", lw=0.8, ls=":")
        if depth_cm > 0.5:
            ax.annotate(
                "", (right, v_low), (right, v_floor), arrowprops={"arrowstyle": "<->", "lw": 1.2}
            )
        v_text = max((v_low + v_floor) / 2, v_floor + 26)
        ax.text(right + 6, v_text, f"burial depth\n{depth_cm:.1f} cm", fontsize=9, va="center")
        bar = K[0, 0] * 0.5 / np.linalg.norm(T_floor2cam[:3, :3] @ low + T_floor2cam[:3, 3])
        ax.plot([20, 20 + bar], [h - 20, h - 20], color="k", lw=3)
        ax.text(20 + bar / 2, h - 28, "0.5 m", ha="center", fontsize=8)
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_title("side view, level with the floor", fontsize=9)
        ax.set_axis_off()

    def burial_picture(self, out: Path, title: str) -> Path:
        """``burial.png`` (Figure 10): the model cut by the plane, above blue, buried orange."""
        ok = self.burial.get("status") == "ok"
        stems = [s for s in self.stems() if s in self.burial.get("frames", {})]
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), gridspec_kw={"width_ratios": [1.35, 1]})
        if ok and stems:
            parts = split_at_floor(self.mesh, self.burial["T_obj2floor"])
            self._frame_panel(axes[0], stems[len(stems) // 2], parts)
            self._side_panel(axes[1], parts)
            handles = [
                Patch(color=_rgb(ABOVE), label="above the seafloor"),
                Patch(color=_rgb(BURIED), label="buried"),
                Line2D([], [], color=_rgb(PLANE), lw=2, label="fitted seafloor plane"),
            ]
            fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
        else:
            stem = self.stems()[len(self.stems()) // 2]
            image = read_image(self.images[stem])
            img, _ = tile(image, [0, 0, *image.shape[1::-1]], 2 * self.conf["tile_width"])
            axes[0].imshow(img)
            axes[0].set_title(f"frame {stem}", fontsize=9)
            for ax in axes:
                ax.set_axis_off()
            axes[1].text(
                0.5,
                0.5,
                f"no burial estimate\n{self.burial.get('status')}",
                ha="center",
                va="center",
                wrap=True,
                fontsize=10,
                transform=axes[1].transAxes,
            )
        fig.suptitle(title, fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 0.95))
        fig.savefig(out, dpi=110, pil_kwargs=FAST_PNG)
        plt.close(fig)
        return Path(out)
