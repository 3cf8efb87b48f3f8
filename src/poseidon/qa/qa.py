"""QA pictures of one object, after the paper's Figures 10 and 11.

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
import trimesh  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from poseidon.core.io import read_json  # noqa: E402
from poseidon.geometry.transforms import apply, invert, make_T  # noqa: E402
from poseidon.inputs.cad import CadModel  # noqa: E402

QA_CONF = {"n_frames": 4, "tile_width": 400, "grid_step_m": 0.25, "grid_half_m": 1.5}
OBJECT, PLANE, LABEL = (255, 140, 0), (60, 140, 255), (255, 255, 255)
INLIER, OUTLIER, BURIED, ABOVE = (60, 220, 90), (235, 60, 60), (255, 130, 20), (70, 130, 255)
"""RGB colours: CAD model, seafloor, mask, scale inliers and outliers, mesh parts."""
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def _rgb(c) -> tuple:
    return tuple(v / 255 for v in c)


class Wireframe:
    """The edges of a mesh worth drawing: its sharp edges and, per view, its silhouette."""

    def __init__(self, mesh: trimesh.Trimesh, sharp_deg: float = 35.0):
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        self.edges = np.asarray(mesh.face_adjacency_edges)
        self.pairs = np.asarray(mesh.face_adjacency)
        self.sharp = np.asarray(mesh.face_adjacency_angles) > np.radians(sharp_deg)
        self.normals = np.asarray(mesh.face_normals, dtype=float)
        self.centres = np.asarray(mesh.triangles_center, dtype=float)

    def segments(self, T_obj2cam, K, depth=None, T_floor2cam=None) -> tuple[np.ndarray, ...]:
        """(E, 2, 2) pixel segments seen from ``T_obj2cam``, and whether each lies below the
        floor of ``T_floor2cam``; ``depth`` (rendered z, 0 where empty) hides the edges behind
        other surfaces."""
        T = np.asarray(T_obj2cam, dtype=float)
        facing = np.einsum("ij,ij->i", self.normals @ T[:3, :3].T, apply(T, self.centres)) < 0
        a, b = facing[self.pairs[:, 0]], facing[self.pairs[:, 1]]
        keep = (a | b) & (self.sharp | (a != b))
        ends = apply(T, self.vertices[self.edges[keep]].reshape(-1, 3)).reshape(-1, 2, 3)
        ends = ends[(ends[..., 2] > 0.05).all(axis=1)]
        px = project(ends.reshape(-1, 3), K).reshape(-1, 2, 2)
        if depth is not None and len(px):
            seen = visible(px.mean(axis=1), ends[..., 2].mean(axis=1), depth, tolerance=0.02)
            px, ends = px[seen], ends[seen]
        below = np.zeros(len(px), bool)
        if T_floor2cam is not None and len(px):
            below = apply(invert(np.asarray(T_floor2cam)), ends.mean(axis=1))[:, 2] < 0
        return px, below


def project(points_cam: np.ndarray, K) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3), OpenCV pinhole."""
    p = np.asarray(points_cam, dtype=float) @ np.asarray(K, dtype=float).T
    return p[:, :2] / p[:, 2:3]


def visible(px: np.ndarray, z: np.ndarray, depth: np.ndarray, tolerance: float) -> np.ndarray:
    """Points at pixels ``px`` and depths ``z`` not behind the rendered ``depth`` map."""
    h, w = depth.shape
    u = np.clip(np.round(px[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(px[:, 1]).astype(int), 0, h - 1)
    d = depth[v, u]
    return (d == 0) | (z <= d * (1 + tolerance) + 0.01)


def floor_grid(T_floor2cam, K, centre, half: float, step: float, depth=None) -> list[np.ndarray]:
    """Polylines (pixels) of a grid on the floor plane z = 0 around ``centre`` (floor frame),
    cut where the object (``depth``) hides them or they pass behind the camera."""
    T = np.asarray(T_floor2cam, dtype=float)
    ticks = np.arange(-half, half + 1e-9, step)
    t = np.linspace(-half, half, 60)
    lines = []
    for k in ticks:
        for pts in (
            np.column_stack([t, np.full_like(t, k)]),
            np.column_stack([np.full_like(t, k), t]),
        ):
            cam = apply(T, np.column_stack([pts + centre[:2], np.zeros(len(t))]))
            ok = cam[:, 2] > 0.1
            px = np.full((len(t), 2), np.nan)
            px[ok] = project(cam[ok], K)
            if depth is not None:
                ok[ok] &= visible(px[ok], cam[ok, 2], depth, tolerance=0.0)
            for run in np.split(np.arange(len(t)), np.flatnonzero(np.diff(ok.astype(int))) + 1):
                if ok[run[0]] and len(run) > 1:
                    lines.append(px[run])
    return lines


def draw_lines(img: np.ndarray, segments, colour, thickness: int = 1) -> None:
    """Draw pixel polylines or (E, 2, 2) segments on ``img`` in place."""
    pts = [np.round(s).astype(np.int32).reshape(-1, 1, 2) for s in segments]
    cv2.polylines(img, pts, False, colour, thickness, cv2.LINE_AA)


def tint(img: np.ndarray, mask: np.ndarray, colour, alpha: float = 0.45) -> None:
    """Blend ``colour`` over ``img`` where ``mask``, and outline the mask, in place."""
    m = mask.astype(bool)
    img[m] = ((1 - alpha) * img[m] + alpha * np.asarray(colour)).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, colour, 1, cv2.LINE_AA)


def pick_frames(stems, n: int) -> list[str]:
    """``n`` stems spread evenly over the clip."""
    stems = sorted(stems)
    if len(stems) <= n:
        return stems
    return [stems[i] for i in np.linspace(0, len(stems) - 1, n).round().astype(int)]


def view_transform(box, width: int) -> np.ndarray:
    """3x3 map from frame pixels to those of the crop ``box`` [x0, y0, x1, y1] resized to
    ``width`` (pixel centres at integers); intrinsics of the tile are ``A @ K``."""
    f = width / (box[2] - box[0])
    return np.array([[f, 0, f * (0.5 - box[0]) - 0.5], [0, f, f * (0.5 - box[1]) - 0.5], [0, 0, 1]])


def crop_around(box, image_size, zoom: float = 2.2, min_fraction: float = 0.35) -> list[int]:
    """A crop of the frame's aspect around ``box`` (the object), ``zoom`` times its size and
    at least ``min_fraction`` of the frame, kept inside the frame."""
    w, h = image_size
    x0, y0, x1, y1 = box
    cw = max(zoom * (x1 - x0), zoom * (y1 - y0) * w / h, min_fraction * w)
    cw = min(cw, w)
    ch = cw * h / w
    cx = np.clip((x0 + x1) / 2, cw / 2, w - cw / 2)
    cy = np.clip((y0 + y1) / 2, ch / 2, h - ch / 2)
    return [round(cx - cw / 2), round(cy - ch / 2), round(cx + cw / 2), round(cy + ch / 2)]


def split_at_floor(mesh: trimesh.Trimesh, T_obj2floor) -> tuple[trimesh.Trimesh | None, ...]:
    """The posed mesh (floor frame) cut by z = 0: (above, buried), caps closed, coloured."""
    posed = mesh.copy()
    posed.apply_transform(np.asarray(T_obj2floor, dtype=float))
    parts = []
    for normal, colour in (([0, 0, 1.0], ABOVE), ([0, 0, -1.0], BURIED)):
        try:
            part = trimesh.intersections.slice_mesh_plane(posed, normal, [0, 0, 0], cap=True)
        except ValueError:
            part = None
        if part is not None and len(part.faces):
            part.visual.face_colors = [*colour, 255]
            parts.append(part)
        else:
            parts.append(None)
    return tuple(parts)


def side_view(T_obj2floor, size: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, T_floor2cam) of a level camera looking across the object's long axis."""
    axis = np.asarray(T_obj2floor)[:2, 2]
    d = np.array([-axis[1], axis[0], 0.0]) if np.linalg.norm(axis) > 0.2 else np.array([0, 1.0, 0])
    d /= np.linalg.norm(d)
    centre = np.asarray(T_obj2floor, dtype=float)[:3, 3]
    distance = 6.0
    f = 0.75 * min(width, height) * distance / size
    eye = centre - distance * d
    y = np.array([0, 0, -1.0])
    R = np.column_stack([np.cross(y, d), y, d])
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    return K, invert(make_T(R, eye))


def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def tile(image: np.ndarray, box, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The crop ``box`` of ``image`` resized to ``width``, and its :func:`view_transform`."""
    x0, y0, x1, y1 = box
    height = round(width * (y1 - y0) / (x1 - x0))
    out = cv2.resize(image[y0:y1, x0:x1], (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out), view_transform(box, width)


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
        """Render through one renderer at a time (EGL contexts of pyrender do not nest)."""
        from poseidon.geometry.render import Renderer

        if self._renderer is None or (self._renderer.width, self._renderer.height) != size:
            self.close()
            self._renderer = Renderer(*size)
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
            image = _read_rgb(self.images[stem])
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
        fig.savefig(out, dpi=100)
        plt.close(fig)
        return Path(out)

    def _frame_panel(self, ax, stem: str, parts) -> None:
        """The cut CAD model blended over frame ``stem``, with the plane's grid."""
        image = _read_rgb(self.images[stem])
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
        from poseidon.aggregate.burial import lowest_point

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
            image = _read_rgb(self.images[stem])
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
        fig.savefig(out, dpi=110)
        plt.close(fig)
        return Path(out)


def describe(burial: dict, name: str) -> str:
    """One line for a picture's title: the object and its burial numbers or status."""
    if burial.get("status") != "ok":
        return f"{name}: {burial.get('cad_model', '')}, {burial.get('status')}"
    return (
        f"{name}: {burial['cad_model']}, burial depth {100 * burial['burial_depth_m']:.1f} cm, "
        f"ratio {burial['burial_ratio']:.2f}, {100 * burial['buried_volume_fraction']:.0f}% "
        f"of the volume buried, tilt {burial['tilt_deg']:.0f}°, "
        f"confidence {burial['confidence']:.2f}"
    )


def run_qa(
    files: dict,
    cad: CadModel,
    out_frames: Path,
    out_burial: Path,
    conf=None,
    name: str = "",
) -> tuple[Path, Path]:
    """The qa stage: write ``frames.png`` and ``burial.png`` of one object.

    ``files`` names ``images`` (the undistorted frames), ``masks`` (masks.json, next to masks/),
    ``hypotheses``, ``scale``, ``scaled`` (folder), ``pose``, ``burial`` and optionally ``gt``.
    """
    pictures = ObjectPictures(files, cad, conf)
    try:
        title = describe(pictures.burial, name)
        Path(out_frames).parent.mkdir(parents=True, exist_ok=True)
        pictures.frames_picture(out_frames, title)
        pictures.burial_picture(out_burial, title)
    finally:
        pictures.close()
    return Path(out_frames), Path(out_burial)
