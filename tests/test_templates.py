"""Template onboarding: viewsphere, crop cameras, renders lifted to 3D, the keyed folder, and
the retrieval index (PCA, visual words, tf-idf)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from poseidon.inputs import dag  # noqa: E402
from poseidon.inputs.cad import load_registry  # noqa: E402
from poseidon.pose import crops  # noqa: E402
from poseidon.pose import templates as tp  # noqa: E402
from poseidon.pose import viewsphere as vs  # noqa: E402
from poseidon.pose.retrieval import build_tfidf, fit_pca, fit_vocabulary, nearest  # noqa: E402

SMALL = {
    "backend": "silhouette",
    "n_viewpoints": 6,
    "n_inplane": 2,
    "crop_size": 168,
    "n_words": 64,
}


@pytest.fixture(scope="module")
def barrel():
    return load_registry()["barrel"]


@pytest.fixture(scope="module")
def small_set(barrel, tmp_path_factory):
    root = tmp_path_factory.mktemp("templates")
    folder, built = tp.ensure_templates(barrel, SMALL, root)
    assert built
    return folder


def test_viewsphere_is_even():
    v = vs.viewsphere(57)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert np.linalg.norm(v.mean(axis=0)) < 0.02
    angles = np.arccos(np.clip(v @ v.T, -1, 1)) + np.eye(57) * 10
    # Nearest-neighbour spacing close to the ideal sqrt(4 pi / 57) = 27 degrees.
    assert 20 < np.degrees(angles.min(axis=1)).min() and np.degrees(angles.min(axis=1)).max() < 32


def test_crop_camera_frames_the_box_with_padding():
    K = np.array([[800.0, 0, 640], [0, 800, 360], [0, 0, 1]])
    px = np.array([[900.0, 500], [1100, 520], [1000, 700], [950, 640]])
    K_c, R = crops.crop_camera(crops.pixel_rays(px, K), 420, 0.2)
    uvw = crops.pixel_rays(px, K) @ R.T @ K_c.T
    uv = uvw[:, :2] / uvw[:, 2:]
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    assert max(hi - lo) == pytest.approx(420 / 1.4)
    np.testing.assert_allclose((lo + hi) / 2, [209.5, 209.5], atol=1e-6)
    # The crop camera looks through the box centre: a pure rotation of the frame's camera.
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_template_patches_lie_on_the_mesh_and_reproject(barrel):
    mesh = barrel.load_mesh()
    conf = {**SMALL, "n_viewpoints": 3, "n_inplane": 2}
    n = 0
    for t in vs.render_templates(barrel, tp.make_conf(conf)):
        assert t.rgb.shape == (168, 168, 3) and t.mask.any()
        ys, xs = np.nonzero(t.mask)
        side = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        assert side == pytest.approx(168 / 1.4, abs=2)  # the box fills the padded crop
        pts, valid = crops.patch_points(t.depth, t.mask, t.K, t.T_obj2cam, 0.02)
        p = pts[valid]
        assert len(p) > 20
        _, dist, _ = trimesh.proximity.closest_point(mesh, p)
        assert np.median(dist) < 0.003 and dist.max() < 0.02
        cam = p @ t.T_obj2cam[:3, :3].T + t.T_obj2cam[:3, 3]
        uv = cam @ t.K.T
        uv = uv[:, :2] / uv[:, 2:]
        np.testing.assert_allclose(uv, crops.patch_centres_px(168)[valid], atol=1e-6)
        n += 1
    assert n == 6


def test_key_follows_the_parameters_and_the_mesh(barrel, tmp_path):
    key = tp.template_key(SMALL, barrel.mesh_path)
    assert len(key) == 12 and key == tp.template_key(dict(SMALL), barrel.mesh_path)
    assert tp.template_key({**SMALL, "n_inplane": 3}, barrel.mesh_path) != key
    assert tp.template_key({**SMALL, "silhouette": {"w_edges": 0.1}}, barrel.mesh_path) != key
    # Options of a backend that is not used, and run-time settings, leave it alone.
    assert tp.template_key({**SMALL, "dinov2": {"layer": 3}}, barrel.mesh_path) == key
    dino = {**SMALL, "backend": "dinov2"}
    assert tp.template_key(
        {**dino, "dinov2": {"device": "cpu", "batch_size": 2}}, barrel.mesh_path
    ) == tp.template_key(dino, barrel.mesh_path)
    other = tmp_path / "barrel.ply"
    other.write_bytes(barrel.mesh_path.read_bytes() + b"\n")
    assert tp.template_key(SMALL, other) != key
    with pytest.raises(ValueError, match="unknown setting"):
        tp.template_key({**SMALL, "n_views": 3}, barrel.mesh_path)


def test_built_set_is_complete_and_reused(barrel, small_set):
    meta = json.loads((small_set / "templates.json").read_text())
    assert meta["n_templates"] == 12 and meta["backend"] == "silhouette"
    assert meta["key"] == small_set.name == tp.template_key(SMALL, barrel.mesh_path)
    for sub in ("rgb", "depth", "mask"):
        assert len(list((small_set / sub).glob("*.png"))) == 12
    tset = tp.load_templates(small_set)
    assert tset.descriptors.shape == (meta["n_descriptors"], meta["descriptor_dim"])
    assert tset.tfidf.templates.shape == (12, 64) and len(tset.K) == 12
    # A template's own patches retrieve it with similarity 1 (first, or tied with its mirror
    # image: the barrel's flip symmetry makes views from opposite poles look the same).
    for tid in (0, 5, 11):
        ids, scores = tset.tfidf.query(tset.descriptors[tset.template_rows(tid)], 3)
        assert tid in ids[:2] and scores[0] == pytest.approx(1.0, abs=1e-5)
    folder, built = tp.ensure_templates(barrel, SMALL, small_set.parents[1])
    assert folder == small_set and not built


def test_set_keeps_its_mesh_when_the_results_move_away_from_the_source(barrel, tmp_path):
    src = tmp_path / "src" / "barrel.ply"
    src.parent.mkdir()
    src.write_bytes(barrel.mesh_path.read_bytes())
    moved = dataclasses.replace(barrel, mesh_path=src)
    folder, built = tp.ensure_templates(moved, SMALL, tmp_path / "results")
    assert built
    src.unlink()
    mesh = tp.load_templates(folder).load_mesh()
    want = trimesh.load(barrel.mesh_path, force="mesh", process=False)
    assert mesh.faces.shape == want.faces.shape
    assert np.abs(np.asarray(mesh.vertices) - want.vertices).max() < 1e-6


def test_pca_vocabulary_and_tfidf_on_known_clusters():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(8, 5)) * 10
    labels = rng.integers(0, 8, 4000)
    centres = np.hstack([centres, np.zeros((8, 3))])  # three dead dimensions
    x = centres[labels] + np.hstack([rng.normal(size=(4000, 5)) * 0.1, np.zeros((4000, 3))])
    pca = fit_pca(x, 5)
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(5), atol=1e-5)
    y = pca.transform(x)
    d = np.linalg.norm(x[:50, None] - x[None, :50], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(y[:50, None] - y[None, :50], axis=-1), d, atol=1e-3)
    words = fit_vocabulary(y, 8, seed=0)
    ids, _ = nearest(pca.transform(centres), words)
    assert len(set(ids[:, 0])) == 8  # one word per cluster
    # Template t holds clusters t and t+1: clusters (3, 4) retrieve template 3 first.
    tids = np.repeat(np.arange(7), 2)
    feats = pca.transform(centres[np.concatenate([[t, t + 1] for t in range(7)])])
    index = build_tfidf(feats, tids, 7, words, k=1)
    top, _ = index.query(pca.transform(centres[[3, 4]]), 2)
    assert top[0] == 3


def test_rule_shares_one_set_per_model_and_refuses_clashing_names(barrel, tmp_path):
    from types import SimpleNamespace as NS

    def dive(**objects):
        return NS(objects={o: NS(cad_model=m, cad_path=p) for o, (m, p) in objects.items()})

    dives = {"d1": dive(a=("barrel", barrel.mesh_path)), "d2": dive(b=("barrel", barrel.mesh_path))}
    rule = dag.TemplateRule(SMALL, "res", dives)
    key = tp.template_key(SMALL, barrel.mesh_path)
    assert rule.folder(NS(dive="d1", object="a")) == f"res/templates/barrel/{key}"
    assert rule.folder(NS(dive="d2", object="b")) == rule.folder(NS(dive="d1", object="a"))
    assert rule.mesh(NS(model="barrel")) == str(barrel.mesh_path)
    shared = dag.TemplateRule(SMALL, "res", dives, "/data/sets")
    assert shared.folder(NS(dive="d2", object="b")) == f"/data/sets/barrel/{key}"
    other = tmp_path / "barrel.ply"
    other.write_bytes(barrel.mesh_path.read_bytes())
    with pytest.raises(ValueError, match="stands for two meshes"):
        dag.TemplateRule(SMALL, "res", {**dives, "d3": dive(c=("barrel", other))})


def test_rule_checks_the_weights_only_where_the_dag_needs_them(barrel, tmp_path, monkeypatch):
    from types import SimpleNamespace as NS

    import huggingface_hub.constants

    from poseidon.inputs.models import MissingModelError

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    conf = {**SMALL, "backend": "dinov2", "dinov2": {"models_dir": str(tmp_path / "none")}}
    dives = {"d1": NS(objects={"a": NS(cad_model="barrel", cad_path=barrel.mesh_path)})}
    rule = dag.TemplateRule(conf, str(tmp_path / "res"), dives)  # fetch_models can still run
    with pytest.raises(MissingModelError, match=r"^templates: dinov2 model 'facebook/dinov2"):
        rule.mesh(NS(model="barrel"))
    with pytest.raises(MissingModelError, match="poseidon fetch-models"):
        rule.folder(NS(dive="d1", object="a"))
    (tmp_path / "res" / "d1" / "a").mkdir(parents=True)
    (tmp_path / "res" / "d1" / "a" / "hypotheses.json").write_text("{}")
    assert rule.folder(NS(dive="d1", object="a")).endswith(tp.template_key(conf, barrel.mesh_path))


def test_shading_is_lambertian_under_the_template_lights():
    # A face towards the camera: cos of the four lights 1, 0.788, 0.788, 0.819 (by hand),
    # light 0.68 + 0.22 * (1.6 + 2 * 0.8 * 0.788 + 0.5 * 0.819) = 1.3997; a face seen edge-on
    # (normal along +x) gets the ambient and the light from -x only.
    albedo = np.full((1, 3, 3), 100, np.uint8)
    normals = np.array([[[0, 0, -1], [1, 0, 0], [0, 0, 1]]], np.float32)
    mask = np.array([[True, True, False]])
    rgb = vs.shade(albedo, normals, mask)
    assert rgb[0, 0].tolist() == [140, 140, 140]
    assert rgb[0, 1, 0] == round(100 * (0.68 + 0.22 * 0.8 * 0.6 / np.sqrt(1.61)))
    assert rgb[0, 2, 0] == 100  # background keeps the unlit colour


def test_template_renders_repeat_bit_for_bit_across_processes(tmp_path):
    # Each run is a fresh process, as two workflow runs are: the GL driver's lit shader moved
    # a few pixels of this set by a grey level in every such run (three of three differed),
    # which moved burial depths by mm.
    conf = {**SMALL, "n_viewpoints": 24, "n_inplane": 4, "crop_size": 420}
    code = (
        "import hashlib, sys; from poseidon.inputs.cad import load_registry;"
        "from poseidon.pose import templates as tp, viewsphere as vs;"
        "h = hashlib.sha256();"
        f"conf = tp.make_conf({conf!r});"
        "[h.update(t.rgb.tobytes()) for t in vs.render_templates(load_registry()['barrel'], conf)];"
        "print(h.hexdigest())"
    )
    env = {**os.environ, "PYOPENGL_PLATFORM": "egl"}
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        for _ in range(3)
    ]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr[-2000:]
    assert len({r.stdout.strip() for r in runs}) == 1
