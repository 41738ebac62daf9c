"""BlazePose on onnxruntime (core/perception/blazepose_onnx.py, scripts/convert_blazepose.py).

1. Conversion: every op of the two .tflite graphs is handled; DENSIFY gives exactly the weights
   the TFLite interpreter builds; each converted model matches the TFLite interpreter (reference
   kernels) to float32 round-off, max |diff| <= 2e-5 x max(1, max |output|) (segmentation mask:
   5e-4), on random and real inputs.
2. Pipeline vs mp.solutions.pose on the same frames: the astronaut photo (square and letterboxed
   both ways, static mode) and a rendered clip of the CC0 body at 640x360 (video mode, tracking,
   the person leaving and coming back, with and without smoothing): landmark distance median
   < 0.2 px and max < 1 px (static) / median < 0.5 px and max < 6 px (video), visibility within
   0.005 / 0.05, world landmarks within 5 mm / 3 cm, and the same frames with no person.

The conversion needs only the .tflite files (mediapipe's wheel, or $WATCH_BLAZEPOSE_TFLITE_DIR);
the comparisons need mediapipe, the parity tests tflite-runtime; each skips without them.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from scripts import convert_blazepose as cb
from watch_blender.core import errors
from watch_blender.core.errors import InputFormatError, ModelFileError
from watch_blender.core.perception import blazepose_onnx as bp

W, H = 640, 360
MEDIAN_PX, MAX_PX = 0.5, 6.0  # video mode (tracking drifts by round-off)
STATIC_MEDIAN_PX, STATIC_MAX_PX = 0.2, 1.0  # one frame, one detection: nothing to drift


# ------------------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="session")
def tflite_dir():
    pytest.importorskip("tflite", reason="the converter reads .tflite with the tflite package")
    d = cb.find_tflite_dir()
    try:
        for name in cb.MODELS:
            cb.tflite_path(name, d)
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    return d


@pytest.fixture(scope="session")
def onnx_dirs(tflite_dir, tmp_path_factory):
    """Both models converted twice: as the runtime assets (pruned) and with every output."""
    pytest.importorskip("onnx")
    runtime = tmp_path_factory.mktemp("blazepose_onnx")
    full = tmp_path_factory.mktemp("blazepose_onnx_full")
    cb.convert_all(runtime, tflite_dir)
    cb.convert_all(full, tflite_dir, full_outputs=True)
    return {"runtime": runtime, "full": full}


@pytest.fixture(scope="session")
def astronaut():
    data = pytest.importorskip("skimage.data")
    return np.ascontiguousarray(data.astronaut())  # RGB uint8 (512, 512, 3)


def _session(path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _tflite_reference(path, x: np.ndarray, preserve: bool = False):
    tr = pytest.importorskip("tflite_runtime.interpreter")
    it = tr.Interpreter(
        model_path=str(path),
        num_threads=1,
        experimental_op_resolver_type=tr.OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
        experimental_preserve_all_tensors=preserve,
    )
    it.allocate_tensors()
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return it, {d["name"]: it.get_tensor(d["index"]) for d in it.get_output_details()}


# ------------------------------------------------------------------------------------ conversion


def test_every_op_of_both_graphs_is_supported(tflite_dir):
    for name in cb.MODELS:
        hist = cb.op_histogram(cb.read_tflite(cb.tflite_path(name, tflite_dir)))
        missing = [k for k in hist if not hasattr(cb._Emitter, "op_" + k.lower())]
        assert not missing, f"{name}: unsupported ops {missing}"
        assert hist.get("CONV_2D", 0) > 10 and hist.get("DEQUANTIZE", 0) > 10


def test_densify_matches_the_tflite_interpreter(tflite_dir):
    path = cb.tflite_path("pose_detection", tflite_dir)
    graph = cb.read_tflite(path)
    it, _ = _tflite_reference(path, np.zeros((1, 224, 224, 3), np.float32), preserve=True)
    checked = 0
    for op in graph.ops:
        if op.kind != "DENSIFY":
            continue
        t = graph.tensors[op.inputs[0]]
        ours = cb.densify(t.data, t.shape, t.sparsity)
        ref = it.get_tensor(op.outputs[0])
        assert ours.dtype == ref.dtype and ours.shape == ref.shape
        np.testing.assert_array_equal(ours, ref)
        assert 0 < np.count_nonzero(ours) < ours.size  # really sparse, really filled
        checked += 1
    assert checked > 0


@pytest.mark.parametrize("name", list(cb.MODELS))
@pytest.mark.parametrize("kind", ["random", "real"])
def test_converted_model_matches_tflite(name, kind, tflite_dir, onnx_dirs, request):
    size = 224 if name == "pose_detection" else 256
    lo, hi = (-1.0, 1.0) if name == "pose_detection" else (0.0, 1.0)
    if kind == "random":
        x = np.random.default_rng(0).uniform(lo, hi, (1, size, size, 3)).astype(np.float32)
    else:
        img = cv2.resize(
            request.getfixturevalue("astronaut"), (size, size), interpolation=cv2.INTER_AREA
        ).astype(np.float32)
        x = (img / 255.0 * (hi - lo) + lo)[None].astype(np.float32)
    _, ref = _tflite_reference(cb.tflite_path(name, tflite_dir), x)
    sess = _session(onnx_dirs["full"] / f"{name}.onnx")
    got = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {"input_1": x})))
    assert sorted(got) == sorted(ref)
    for k, r in ref.items():
        assert got[k].shape == r.shape
        rel = 5e-4 if (name, k) == ("pose_landmark_full", "Identity_2") else 2e-5
        err = float(np.abs(got[k] - r).max())
        assert err <= rel * max(1.0, float(np.abs(r).max())), f"{name} {k}: max |diff| {err}"


def test_runtime_landmark_model_drops_only_the_segmentation(onnx_dirs):
    full = _session(onnx_dirs["full"] / "pose_landmark_full.onnx")
    pruned = _session(onnx_dirs["runtime"] / "pose_landmark_full.onnx")
    names = [o.name for o in pruned.get_outputs()]
    assert sorted(names) == ["Identity", "Identity_1", "Identity_3", "Identity_4"]
    x = np.random.default_rng(1).uniform(0, 1, (1, 256, 256, 3)).astype(np.float32)
    for a, b in zip(full.run(names, {"input_1": x}), pruned.run(names, {"input_1": x})):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)


def test_converter_cli_reports_missing_models(tmp_path, capsys):
    assert cb.main(["--tflite-dir", str(tmp_path), "--out", str(tmp_path / "out")]) == 1
    assert "pose_detection.tflite not found" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------ pure parts


def test_anchors_cover_the_three_grids():
    a = bp.ssd_anchors()
    assert a.shape == (2254, 2)
    # 28x28 cells, 2 anchors each, row by row; then 14x14x2; then 7x7x6
    np.testing.assert_allclose(a[0], [0.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(a[2], [1.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(a[56], [0.5 / 28, 1.5 / 28])
    np.testing.assert_allclose(a[1568], [0.5 / 14, 0.5 / 14])
    np.testing.assert_allclose(a[-1], [6.5 / 7, 6.5 / 7])
    assert np.all(a[1960:1966] == a[1960])


def test_alignment_rect_turns_the_body_upright():
    up = bp.alignment_rect(np.array([0.5, 0.6]), np.array([0.5, 0.3]), W, H)
    assert abs(up.rotation) < 1e-12
    assert math.isclose(up.width * W, 2 * 0.3 * H) and math.isclose(up.height * H, 2 * 0.3 * H)
    lying = bp.alignment_rect(np.array([0.5, 0.5]), np.array([0.7, 0.5]), W, H)  # head to the right
    assert math.isclose(lying.rotation, math.pi / 2)
    top_of_crop = bp.project_landmarks(np.array([[0.5, 0.0, 0.0]]), lying, (0, 0, 0, 0))
    assert top_of_crop[0, 0] > lying.x_center and math.isclose(top_of_crop[0, 1], 0.5, abs_tol=1e-12)
    big = bp.expand_rect(lying, W, H)
    assert math.isclose(big.width * W, big.height * H) and math.isclose(big.width, 1.25 * lying.width)


@pytest.mark.parametrize("rotation", [0.0, 0.6, -2.0])
def test_crop_and_projection_are_inverse(rotation):
    img = np.zeros((H, W, 3), np.uint8)
    dot = np.array([352.0, 151.0])
    cv2.circle(img, (int(dot[0]), int(dot[1])), 3, (255, 255, 255), -1)
    rect = bp.NormRect(340 / W, 170 / H, 256 / W, 256 / H, rotation)  # 1 image px per crop px
    crop, pad = bp.crop_roi(img, rect, 256, (0.0, 1.0), cv2.BORDER_REPLICATE)
    assert crop.shape == (1, 256, 256, 3) and crop.dtype == np.float32 and pad == (0.0, 0.0, 0.0, 0.0)
    g = crop[0, :, :, 0]
    ys, xs = np.nonzero(g > 0.5)
    found = np.array([[xs.mean() / 256, ys.mean() / 256, 0.0]])
    back = bp.project_landmarks(found, rect, pad)[0, :2] * [W, H]
    assert np.linalg.norm(back - dot) < 1.0


def test_letterbox_of_a_wide_frame():
    img = np.full((H, W, 3), 200, np.uint8)
    crop, pad = bp.crop_roi(img, None, 224, (-1.0, 1.0), cv2.BORDER_CONSTANT)
    assert pad == pytest.approx((0.0, (1 - H / W) / 2, 0.0, (1 - H / W) / 2))
    bar = round(224 * pad[1])
    assert np.all(crop[0, : bar - 1] == -1.0) and np.all(crop[0, -(bar - 1) :] == -1.0)  # black bars
    np.testing.assert_allclose(crop[0, bar + 2 : -bar - 2], 200 / 255 * 2 - 1, atol=1e-6)


def _raw_detection(anchors, idx, centre, size, kps):
    raw = np.zeros(12)
    raw[:2] = (np.asarray(centre) - anchors[idx]) * 224
    raw[2:4] = np.asarray(size) * 224
    raw[4:] = ((np.asarray(kps) - anchors[idx]) * 224).ravel()
    return raw


def test_weighted_nms_averages_the_overlapping_cluster_only():
    a = bp.ssd_anchors()
    boxes = np.zeros((2254, 12))
    logits = np.full(2254, -8.0)
    kp_a = [[0.40, 0.50], [0.40, 0.20], [0.40, 0.35], [0.40, 0.30]]
    kp_b = [[0.42, 0.52], [0.42, 0.22], [0.42, 0.37], [0.42, 0.32]]
    boxes[100] = _raw_detection(a, 100, (0.40, 0.40), (0.30, 0.50), kp_a)
    boxes[101] = _raw_detection(a, 101, (0.42, 0.42), (0.30, 0.50), kp_b)
    boxes[2000] = _raw_detection(a, 2000, (0.85, 0.40), (0.20, 0.40), kp_a)  # another person
    logits[[100, 101, 2000]] = [3.0, 1.0, 2.0]
    det = bp.decode_best_detection(boxes, logits, 0.5)
    s = 1 / (1 + np.exp(-np.array([3.0, 1.0])))
    wa, wb = s / s.sum()
    np.testing.assert_allclose(det.keypoints, wa * np.array(kp_a) + wb * np.array(kp_b), atol=1e-9)
    np.testing.assert_allclose(
        det.box, [0.25 + 0.02 * wb, 0.15 + 0.02 * wb, 0.55 + 0.02 * wb, 0.65 + 0.02 * wb]
    )
    assert det.score == pytest.approx(s[0])
    assert bp.decode_best_detection(boxes, logits, 0.99) is None


def test_people_are_counted_after_non_maximum_suppression():
    a = bp.ssd_anchors()
    boxes = np.zeros((2254, 12))
    logits = np.full(2254, -8.0)
    kp = [[0.40, 0.50], [0.40, 0.20], [0.40, 0.35], [0.40, 0.30]]
    kp_right = [[0.85, 0.50], [0.85, 0.25], [0.85, 0.37], [0.85, 0.33]]
    boxes[100] = _raw_detection(a, 100, (0.40, 0.40), (0.30, 0.50), kp)
    boxes[101] = _raw_detection(a, 101, (0.42, 0.42), (0.30, 0.50), kp)  # the same person again
    boxes[2000] = _raw_detection(a, 2000, (0.85, 0.40), (0.20, 0.40), kp_right)  # another, on the right
    logits[[100, 101, 2000]] = [3.0, 1.0, 2.0]
    assert bp.count_people(boxes, logits, 0.5) == (2, 0.0)  # the best is the left one
    logits[100] = -1.0  # now the right one is the best (101 stays, above 0.5)
    assert bp.count_people(boxes, logits, 0.5) == (2, 1.0)
    logits[2000] = -8.0
    assert bp.count_people(boxes, logits, 0.5) == (1, 0.5)
    assert bp.count_people(boxes, logits, 0.99) == (0, 0.5)


def _det(hips, circle, score, box=None):
    """An image-normalised Detection: hip centre, body-circle point (x, y), score."""
    hips, circle = np.asarray(hips, float), np.asarray(circle, float)
    box = np.array(box if box is not None else [*(hips - 0.05), *(hips + 0.05)], float)
    return bp.Detection(box, np.array([hips, circle, hips, hips]), score)


def test_every_person_of_the_detector_is_decoded_most_confident_first():
    a = bp.ssd_anchors()
    boxes = np.zeros((2254, 12))
    logits = np.full(2254, -8.0)
    kp_l = [[0.20, 0.50], [0.20, 0.10], [0.20, 0.30], [0.20, 0.25]]
    kp_m = [[0.50, 0.55], [0.50, 0.40], [0.50, 0.45], [0.50, 0.44]]
    boxes[100] = _raw_detection(a, 100, (0.20, 0.20), (0.10, 0.10), kp_l)
    boxes[101] = _raw_detection(a, 101, (0.21, 0.21), (0.10, 0.10), kp_l)  # the same person again
    boxes[2000] = _raw_detection(a, 2000, (0.50, 0.35), (0.06, 0.06), kp_m)
    logits[[100, 101, 2000]] = [1.0, 0.5, 3.0]
    people = bp.decode_people(boxes, logits, 0.5)
    assert len(people) == 2 and people[0].score > people[1].score
    np.testing.assert_allclose(people[0].keypoints, kp_m, atol=1e-9)
    np.testing.assert_allclose(people[1].keypoints, kp_l, atol=1e-9)  # both of its anchors, averaged
    best = bp.decode_best_detection(boxes, logits, 0.5)
    assert np.array_equal(best.box, people[0].box) and np.array_equal(best.keypoints, people[0].keypoints)
    assert bp.decode_people(boxes, logits, 0.99) == []


def test_the_person_rule_picks_among_the_detections():
    W, H = 400, 200  # pixels: sizes and distances are measured in pixels, not in normalised units
    right_big = _det((0.80, 0.50), (0.80, 0.05), 0.70)  # 90 px body
    middle = _det((0.55, 0.50), (0.55, 0.35), 0.95)  # 30 px, the most confident, nearest the centre
    left = _det((0.10, 0.50), (0.10, 0.25), 0.60)  # 50 px
    people = [middle, right_big, left]  # most confident first, as decode_people gives them
    assert bp.pick_detection(people, W, H, None) == 0  # mediapipe's graph: the most confident
    assert bp.pick_detection(people, W, H, "largest") == 1
    assert bp.pick_detection(people, W, H, "central") == 0
    assert [bp.pick_detection(people, W, H, k) for k in (0, 1, 2)] == [2, 0, 1]  # left to right
    with pytest.raises(errors.PersonIndexError, match="3 people were found"):
        bp.pick_detection(people, W, H, 3)
    # after a loss the person nearest the tracked one's last hips, whatever the rule
    for rule in ("largest", "central", 0):
        assert bp.pick_detection(people, W, H, rule, last_centre=np.array([60.0, 90.0])) == 2
    centres, sizes = bp.body_centres_sizes(people, W, H)
    np.testing.assert_allclose(sizes, [30.0, 90.0, 50.0])
    np.testing.assert_allclose(centres[1], [320.0, 100.0])


def test_people_seen_in_overlapping_tiles_are_merged():
    a = _det((0.30, 0.50), (0.30, 0.20), 0.9, box=[0.25, 0.10, 0.35, 0.20])
    a_again = _det((0.31, 0.50), (0.31, 0.21), 0.7, box=[0.255, 0.105, 0.355, 0.205])  # the next tile
    b = _det((0.70, 0.50), (0.70, 0.20), 0.8, box=[0.65, 0.10, 0.75, 0.20])
    merged = bp.merge_people([a_again, b, a])
    assert len(merged) == 2 and merged[0] is a and merged[1] is b
    assert bp.merge_people([]) == []


def _two_astronauts(astronaut):
    """Two copies side by side; each astronaut's hips are left of her picture's middle, so the
    right one is nearer the composite's centre (its mirror image: the left one)."""
    return np.ascontiguousarray(
        np.concatenate([astronaut, np.zeros_like(astronaut)[:, :100], astronaut], axis=1)
    )


def test_the_detector_takes_the_person_the_rule_asks_for(astronaut):
    two = _two_astronauts(astronaut)
    mirrored = np.ascontiguousarray(two[:, ::-1])
    mid = two.shape[1] / 2

    def hips_x(pose, img):
        res = pose.process(img)
        assert res is not None and pose.people_seen[0] == 2
        return float(res.landmarks[[23, 24], 0].mean())

    for person, img, right in ((0, two, False), (1, two, True), ("central", two, True),
                               ("central", mirrored, False)):  # fmt: skip
        with bp.BlazePoseOnnx(person=person) as pose:
            assert (hips_x(pose, img) > mid) == right, person
            assert pose.people_seen[1] == (1.0 if right else 0.0)  # where the chosen one stands
    with bp.BlazePoseOnnx(person="central") as pose:
        assert hips_x(pose, two) > mid  # the right one ...
        assert pose.process(np.zeros_like(two)) is None  # ... is lost,
        assert hips_x(pose, mirrored) > mid  # and taken up again nearest where she was, not by the rule
    with bp.BlazePoseOnnx(person=2) as pose, pytest.raises(errors.PersonIndexError, match="2 people"):
        pose.process(two)


def test_the_detector_counts_people_on_the_frames_it_runs(astronaut):
    two = np.ascontiguousarray(
        np.concatenate([astronaut, np.zeros_like(astronaut)[:, :100], astronaut], axis=1)
    )
    with bp.BlazePoseOnnx() as pose:  # the bundled models
        assert pose.process(astronaut) is not None and pose.people_seen == (1, 0.5)
        pose.reset()
        assert pose.process(two) is not None and pose.people_seen[0] == 2
        assert pose.process(two) is not None and pose.people_seen is None  # tracked: no detector run


def test_a_video_with_two_people_warns_which_was_tracked(astronaut, tmp_path):
    from watch_blender.core.perception.frontend import run_frontend

    two = np.concatenate([astronaut, np.zeros_like(astronaut)[:, :100], astronaut], axis=1)
    path = str(tmp_path / "two.mp4")
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (two.shape[1], two.shape[0]))
    for _ in range(4):
        out.write(np.ascontiguousarray(two[..., ::-1]))
    out.release()
    obs = run_frontend(path, camera_source="static")
    (w,) = [w for w in obs.warnings if w.startswith("Several people are in view on 1 of the 1 frames")]
    assert "was tracked" in w and "--person" in w
    obs = run_frontend(path, camera_source="static", person=0)
    assert np.median(obs.kp2d[obs.person_valid][:, :, 0]) < two.shape[1] / 2  # the left one
    assert any("person 0 from the left" in w for w in obs.warnings), obs.warnings
    with pytest.raises(errors.PersonIndexError, match="2 people were found on video frame 1"):
        run_frontend(path, frame_range=(1, 4), camera_source="static", person=2)


def test_one_euro_passes_still_values_and_lags_motion():
    f = bp.OneEuro(0.05, 80.0)
    x = np.array([10.0, -3.0])
    for k in range(1, 5):
        np.testing.assert_allclose(f(x, 33333 * k, 0.01), x)
    out = f(x + 5.0, 33333 * 5, 0.01)
    assert np.all(out > x) and np.all(out < x + 5.0)
    f.reset()
    np.testing.assert_allclose(f(x + 5.0, 33333 * 6, 0.01), x + 5.0)  # a reset filter starts afresh


def test_clear_errors(tmp_path, onnx_dirs):
    with pytest.raises(ModelFileError, match="convert_blazepose"):
        bp.BlazePoseOnnx(tmp_path)
    for name in (bp.DETECTOR_FILE, bp.LANDMARK_FILE):
        (tmp_path / name).write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="not a usable ONNX model"):
        bp.BlazePoseOnnx(tmp_path)
    pose = bp.BlazePoseOnnx(onnx_dirs["runtime"])
    with pytest.raises(InputFormatError, match="RGB uint8"):
        pose.process(np.zeros((10, 10), np.uint8))
    assert pose.process(np.zeros((H, W, 3), np.uint8)) is None  # no person in a black frame


# ------------------------------------------------------------------------------------ vs mediapipe


def _mediapipe_arrays(res, w: int, h: int):
    if res.pose_landmarks is None:
        return None
    lm = np.array([[p.x * w, p.y * h, p.z * w, p.visibility] for p in res.pose_landmarks.landmark])
    world = np.array([[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark])
    return lm, world


def _agreement(ours: bp.BlazePoseResult, theirs) -> dict:
    lm, world = theirs
    d = np.linalg.norm(ours.landmarks[:, :2] - lm[:, :2], axis=1)
    return {
        "px": d,
        "vis": float(np.abs(ours.landmarks[:, 3] - lm[:, 3]).max()),
        "world": float(np.abs(ours.world - world).max()),
    }


def _check(dists, vis, world, median_px, max_px, vis_tol, world_tol) -> None:
    assert np.median(dists) < median_px, f"median {np.median(dists):.3f} px"
    assert dists.max() < max_px, f"max {dists.max():.3f} px"
    assert vis < vis_tol, f"visibility differs by {vis:.4f}"
    assert world < world_tol, f"world landmarks differ by {world:.4f} m"


@pytest.mark.parametrize("pad", ["none", "wide", "tall"])
def test_static_image_matches_mediapipe(pad, astronaut, onnx_dirs):
    mp_pose = pytest.importorskip("mediapipe.python.solutions.pose")
    img = astronaut
    if pad == "wide":
        img = cv2.copyMakeBorder(img, 0, 0, 200, 200, cv2.BORDER_CONSTANT, value=(90, 90, 90))
    elif pad == "tall":
        img = cv2.copyMakeBorder(img, 150, 150, 0, 0, cv2.BORDER_REFLECT)
    h, w = img.shape[:2]
    with mp_pose.Pose(static_image_mode=True, model_complexity=1) as pose:
        theirs = _mediapipe_arrays(pose.process(img), w, h)
    ours = bp.BlazePoseOnnx(onnx_dirs["runtime"], static_image_mode=True).process(img)
    assert theirs is not None and ours is not None and ours.from_detection
    a = _agreement(ours, theirs)
    _check(a["px"], a["vis"], a["world"], STATIC_MEDIAN_PX, STATIC_MAX_PX, 0.005, 0.005)


GAP = range(14, 17)  # frames where the person has left the picture
T_CLIP = 24


@pytest.fixture(scope="module")
def rendered_frames():
    pytest.importorskip("bpy")
    return render_test_clip()


def render_test_clip() -> np.ndarray:
    """RGB frames (T, 360, 640, 3) of the CC0 body walking towards a slowly panning camera.

    Rendered with bpy Workbench straight to PNG (no video codec in between). The person steps
    out of the picture for the frames in GAP, so tracking is lost and the detector runs again.
    """
    import bpy

    from training.render.bodies import walking_body
    from training.render.camera_paths import smooth_path
    from training.render.room import BodySpec, RoomSpec, render_room_frames

    body = walking_body(T_CLIP, position=(0.3, 1.5, 4.0), swing_rad=0.5)
    verts = body.vertices.copy()
    verts[list(GAP)] += np.array([0.0, 0.0, -60.0])  # behind the camera
    R, c = smooth_path(T_CLIP, pan_deg_s=6, start_deg=(0, -8, 0), shake_deg=0.3, seed=1)
    frames = render_room_frames(
        R, c, 520.0, W, H, 30.0, RoomSpec(texture_px=256), BodySpec(verts, body.faces, body.strip_v),
        antialias="OFF",
    )  # fmt: skip
    rgb = np.array([cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return rgb


@pytest.mark.slow
@pytest.mark.blender
@pytest.mark.parametrize("smooth", [False, True])
def test_video_mode_matches_mediapipe(smooth, rendered_frames, onnx_dirs):
    mp_pose = pytest.importorskip("mediapipe.python.solutions.pose")
    ours = bp.BlazePoseOnnx(onnx_dirs["runtime"], smooth_landmarks=smooth)
    dists, vis, world, detected = [], 0.0, 0.0, []
    with mp_pose.Pose(model_complexity=1, smooth_landmarks=smooth) as pose:
        for t, rgb in enumerate(rendered_frames):
            theirs = _mediapipe_arrays(pose.process(rgb), W, H)
            mine = ours.process(rgb)
            assert (theirs is None) == (mine is None), f"frame {t}: person found by only one of the two"
            assert (mine is None) == (t in GAP), f"frame {t}"
            if mine is None:
                continue
            detected.append((t, mine.from_detection))
            a = _agreement(mine, theirs)
            dists.append(a["px"])
            vis, world = max(vis, a["vis"]), max(world, a["world"])
    # the detector ran on the first frame and on the first frame back after the gap, only
    assert [t for t, d in detected if d] == [0, GAP.stop]
    # tracked ROIs drift apart by float round-off, which the unsmoothed visibility and the world
    # landmarks (metres, one-euro beta 40 on unscaled values) feel most
    _check(np.concatenate(dists), vis, world, MEDIAN_PX, MAX_PX, 0.05, 0.03)


def _mediapipe_video(frames, smooth: bool):
    mp_pose = pytest.importorskip("mediapipe.python.solutions.pose")
    with mp_pose.Pose(model_complexity=1, smooth_landmarks=smooth) as pose:
        return [_mediapipe_arrays(pose.process(rgb), W, H) for rgb in frames]


@pytest.mark.slow
@pytest.mark.blender
def test_world_and_visibility_filters_match_mediapipe(rendered_frames):
    """Our filters applied to mediapipe's unfiltered output give mediapipe's filtered output.

    The two mediapipe runs track the same ROIs (the auxiliary landmarks are smoothed either
    way), so this isolates the filters, including what they keep across the gap.
    """
    raw, smoothed = _mediapipe_video(rendered_frames, False), _mediapipe_video(rendered_frames, True)
    world_f, vis_f = bp.OneEuro(0.1, 40.0), bp.LowPass(0.1)
    n = 0
    for t, (r, s) in enumerate(zip(raw, smoothed)):
        assert (r is None) == (s is None)
        if r is None:
            continue
        np.testing.assert_allclose(world_f(r[1], 33333 * (t + 1)), s[1], atol=1e-6)
        np.testing.assert_allclose(vis_f(r[0][:, 3]), s[0][:, 3], atol=1e-6)
        n += t > 0 and not np.allclose(r[1], s[1], atol=1e-4)  # the filter really acted
    assert n > T_CLIP // 2


@pytest.mark.slow
@pytest.mark.blender
def test_drop_in_detector_matches_the_mediapipe_one(rendered_frames, onnx_dirs):
    pytest.importorskip("mediapipe")
    from watch_blender.core.perception.keypoints_mediapipe import BlazePoseDetector

    ours = bp.BlazePoseOnnxDetector(model_dir=onnx_dirs["runtime"])
    with BlazePoseDetector() as theirs:
        for rgb in rendered_frames[:8]:
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            a, b = ours(bgr), theirs(bgr)
            assert a.found == b.found and a.kp2d.shape == (21, 3) and a.lm3d.shape == (21, 3)
            np.testing.assert_allclose(a.kp2d[:, :2], b.kp2d[:, :2], atol=MAX_PX)
            np.testing.assert_allclose(a.kp2d[:, 2], b.kp2d[:, 2], atol=0.02)
            np.testing.assert_allclose(a.lm3d, b.lm3d, atol=0.01)
