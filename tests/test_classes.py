"""Error by pixel class (metrics/classes.py) and the outlier count (metrics/image.py), on frames built here."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from denoisebench.metrics.classes import CLASSES, EDGE_ANGLE_DEG, class_errors, class_map, edges, summarize_classes
from denoisebench.metrics.display import DisplayTransform
from denoisebench.metrics.image import OUTLIER_FACTOR, outliers
from denoisebench.metrics.sequence import SequenceMetrics

W, H = 97, 61


def gbuffer():
    """A wall at depth 8 facing the camera, a box in front at depth 3 (x 20..44, y 10..29), a sky band on
    top (rows 0..4: misses, emitting), a dark stripe (x 60..69: blue albedo 0.005) and a small light
    on the wall (x 80..85, y 40..45)."""
    depth = np.full((H, W), 8.0, np.float32)
    depth[10:30, 20:45] = 3.0
    depth[:5] = 0.0
    normal = np.zeros((H, W, 3), np.float32)
    normal[..., 2] = 1.0
    normal[:5] = 0.0
    albedo = np.full((H, W, 3), 0.6, np.float32)
    albedo[:, 60:70, 2] = 0.005
    albedo[:5] = 0.0
    emission = np.zeros((H, W, 3), np.float32)
    emission[:5] = (0.2, 0.3, 0.5)
    emission[40:46, 80:86] = 4.0
    return normal, depth, albedo, emission


def test_classes_are_where_the_frame_puts_them():
    normal, depth, albedo, emission = gbuffer()
    history = np.ones((H, W), bool)
    history[45:, :15] = False  # disoccluded corner
    lab = class_map(normal, depth, albedo, emission, history)
    name = {c: i for i, c in enumerate(CLASSES)}
    assert (lab[:5] == name["emitter"]).all() and (lab[40:46, 80:86] == name["emitter"]).all()
    assert (lab[46:, :15] == name["disoccluded"]).all()
    # The box outline and the sky's lower border are edges; the box's and the wall's insides are not.
    for y, x in ((10, 30), (29, 30), (20, 20), (20, 44), (9, 30), (30, 30), (20, 19), (20, 45), (5, 50)):
        assert lab[y, x] == name["edge"], (y, x)
    assert lab[20, 30] == name["rest"] and lab[50, 50] == name["rest"]
    assert (lab[35:, 60:70] == name["low_albedo"]).all() and lab[35, 59] == name["rest"]
    # Without emission there is no emitter class; without a history every hit is disoccluded.
    lab = class_map(normal, depth, albedo, None, None)
    assert (lab[:4] == name["rest"]).all() and (lab[4] == name["edge"]).all()  # a silhouette marks both sides
    assert (lab[6:] != name["rest"]).all()
    # A crease sharper than the angle is an edge, a gentler one is not.
    n = np.zeros((3, 4, 3), np.float32)
    n[..., 2] = 1
    bend = np.radians(EDGE_ANGLE_DEG + 5)
    n[:, 2:] = (np.sin(bend), 0, np.cos(bend))
    assert edges(n, np.ones((3, 4), np.float32))[:, 1:3].all()
    n[:, 2:] = (np.sin(bend / 2), 0, np.cos(bend / 2))
    assert not edges(n, np.ones((3, 4), np.float32)).any()


def test_a_known_error_in_each_class_is_recovered():
    normal, depth, albedo, emission = gbuffer()
    history = np.ones((H, W), bool)
    history[45:, :15] = False
    lab = class_map(normal, depth, albedo, emission, history)
    rng = np.random.default_rng(1)
    ref = rng.random((H, W, 3)).astype(np.float32) * 0.5 + 0.25
    err = {"emitter": 0.2, "disoccluded": 0.1, "edge": 0.05, "low_albedo": 0.02, "rest": 0.001}
    out = ref.copy()
    for i, c in enumerate(CLASSES):
        out[lab == i] += np.float32(err[c])
    v = class_errors(out, ref, lab)
    for i, c in enumerate(CLASSES):
        n = int((lab == i).sum())
        assert n > 0 and v[f"class_pixels_{c}"] == n
        assert v[f"class_sse_{c}"] == pytest.approx(3 * n * err[c] ** 2, rel=1e-4)
    s = summarize_classes({k: [x] for k, x in v.items()}, [True])
    total = sum(3 * s[c]["pixels"] * err[c] ** 2 for c in CLASSES)
    for c in CLASSES:
        assert s[c]["psnr"] == pytest.approx(-20 * np.log10(err[c]), abs=1e-3)
        assert s[c]["error_share"] == pytest.approx(3 * s[c]["pixels"] * err[c] ** 2 / total, rel=1e-4)
    assert sum(s[c]["pixel_share"] for c in CLASSES) == pytest.approx(1.0)
    assert s["emitter"]["error_share"] > 0.5 > s["rest"]["error_share"]


def test_sequence_metrics_split_by_class_over_the_scored_frames():
    """Through SequenceMetrics: a still camera, so frame 1 has a history everywhere on the wall and frame 0
    none; the summary pools the frames after the warm-up."""
    normal, depth, albedo, emission = gbuffer()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    pos = np.stack([xx * 0.01, yy * 0.01, -depth], -1).astype(np.float32)
    frame = SimpleNamespace(normal=normal, depth=depth, albedo=albedo, emission=emission, position=pos,
                            world_to_clip=np.eye(4), jitter=np.zeros(2))
    ref = np.full((H, W, 3), 0.3, np.float32)
    sm = SequenceMetrics(DisplayTransform(), warmup=1, flip=False)
    for i in range(3):
        out = ref + np.float32(0.05) * (depth == 3.0)[..., None]  # wrong only on the box
        sm.add(i, out, ref, frame=frame)
    r = sm.result()
    assert r["frames"]["class_pixels_disoccluded"][0] > 0 and r["frames"]["class_pixels_disoccluded"][1] == 0
    c = r["classes"]
    assert sum(c[k]["error_share"] for k in CLASSES) == pytest.approx(1.0)
    assert c["emitter"]["error_share"] == 0 and c["emitter"]["psnr"] == 100.0  # PSNR_CAP_DB for no error
    assert c["rest"]["error_share"] > 0.5  # the box's inside
    assert "classes" not in r["undefined"]
    assert SequenceMetrics(DisplayTransform(), warmup=0).add(0, ref, ref).values.get("class_pixels_rest") is None


def test_outliers_count_pixels_off_in_any_way():
    ref = np.full((H, W, 3), 0.5, np.float32)
    ref[0, 0] = 2.0  # the frame's maximum
    out = ref.copy()
    out[1, 1, 0] = np.nan
    out[2, 2] = np.inf
    out[3, 3, 2] = -0.25
    out[4, 4, 1] = OUTLIER_FACTOR * 2.0 * 1.01
    out[5, 5] = (-1, np.nan, 1e9)  # all three kinds, one pixel
    out[6, 6] = OUTLIER_FACTOR * 2.0  # at the limit: not above it
    v = outliers(out, ref)
    assert v == {"outliers_nonfinite": 3, "outliers_negative": 2, "outliers_over": 2, "outliers": 5}
    assert outliers(ref, ref)["outliers"] == 0
