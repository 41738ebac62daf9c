"""ONNX export and the onnxruntime runner: parity with torch, dynamic shapes, windowing, bad files."""

from __future__ import annotations

import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxscript")

from model_helpers import tiny_model_path, tiny_net  # noqa: E402

from watch_blender.core.errors import ModelFileError  # noqa: E402
from watch_blender.core.model.model_file import load_model  # noqa: E402
from watch_blender.core.model.onnx_runner import WatchRunner, blend_weights, window_starts  # noqa: E402
from watch_blender.core.model.output_layout import CONDITION_NAMES, OUTPUT_SIZE  # noqa: E402
from watch_blender.core.window_spec import CONDITIONS  # noqa: E402


def _conditions(T: int, seed: int = 0, smooth: bool = False) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {}
    for n in CONDITION_NAMES:
        x = rng.normal(0, 1, (T,) + CONDITIONS[n][0])
        if smooth:  # slowly varying conditions, like a real video's
            x = np.cumsum(x, 0) * 0.05
        out[n] = x.astype(np.float32)
    return out


@pytest.fixture(scope="module")
def runner() -> WatchRunner:
    return WatchRunner(tiny_model_path(), threads=1)


@pytest.mark.parametrize("B,L", [(1, 7), (3, 300), (2, 1)])
def test_onnx_matches_torch(runner: WatchRunner, B: int, L: int) -> None:
    net = tiny_net()
    c = {n: np.stack([_conditions(L, s)[n] for s in range(B)]) for n in CONDITION_NAMES}
    valid = np.ones((B, L), np.float32)
    if L > 5:
        valid[0, L // 2 :] = 0
    with torch.no_grad():
        ref = net(*(torch.from_numpy(c[n]) for n in CONDITION_NAMES), torch.from_numpy(valid)).numpy()
    got = runner.run_batch(c, valid)
    assert got.shape == (B, L, OUTPUT_SIZE)
    assert np.abs(got - ref).max() < 1e-4


def test_window_plan_covers_every_frame() -> None:
    for T in (1, 50, 120, 121, 209, 210, 211, 1000):
        starts = window_starts(T, 120, 30)
        assert starts[0] == 0 and starts[-1] + min(120, T) == T
        assert all(b - a <= 90 for a, b in zip(starts, starts[1:]))
        w = blend_weights(starts, 120, T)
        total = np.zeros(T)
        for s, wk in zip(starts, w):
            total[s : s + len(wk)] += wk
        assert total.min() > 0.99 - 1e-6 or len(starts) == 1  # cross-fades sum to one


def test_short_sequences_run_as_one_window(runner: WatchRunner) -> None:
    for T in (1, 2, 57, 120):
        c = _conditions(T, 1)
        v = np.ones(T, bool)
        assert np.allclose(runner(c, v), runner.run_whole(c, v), atol=1e-6)


def test_long_sequences_are_continuous_at_the_seams(runner: WatchRunner) -> None:
    T = 600
    c = _conditions(T, 2, smooth=True)
    v = np.ones(T, bool)
    out = runner(c, v).astype(np.float64)
    assert out.shape == (T, OUTPUT_SIZE) and np.all(np.isfinite(out))
    # away from the seams, a frame's output equals that of the window that alone covers it
    starts = window_starts(T, 120, 30)
    s = starts[1]
    alone = runner.run_whole({n: c[n][s : s + 120] for n in c}, v[s : s + 120])
    assert np.allclose(out[s + 40 : s + 80], alone[40:80], atol=1e-5)
    # no jumps: the largest frame-to-frame step at a seam is no larger than the steps elsewhere
    step = np.abs(np.diff(out, axis=0)).max(1)
    seams = [st + d for st in starts[1:] for d in range(0, 31)]
    inner = np.setdiff1d(np.arange(T - 1), seams)
    assert step[[i for i in seams if i < T - 1]].max() < 1.5 * step[inner].max()


def test_very_long_input_runs(runner: WatchRunner) -> None:
    T = 100_000
    c = {n: np.zeros((T,) + CONDITIONS[n][0], np.float32) for n in CONDITION_NAMES}
    t0 = time.perf_counter()
    out = runner(c, np.ones(T, bool))
    assert out.shape == (T, OUTPUT_SIZE) and np.all(np.isfinite(out))
    assert time.perf_counter() - t0 < 120


def test_runner_reports_progress_and_cancels(runner: WatchRunner) -> None:
    from watch_blender.core.errors import Cancelled
    from watch_blender.core.progress import CancelToken

    seen = []
    c = _conditions(2000, 3)
    runner(c, np.ones(2000, bool), progress=lambda s, f: seen.append(f))
    assert seen and seen[-1] == pytest.approx(1.0) and seen == sorted(seen)
    tok = CancelToken()
    tok.cancel()
    with pytest.raises(Cancelled):
        runner(c, np.ones(2000, bool), cancel=tok)
    with pytest.raises(ValueError, match="kp2d"):
        runner({**c, "kp2d": c["kp2d"][:5]}, np.ones(2000, bool))


def test_bad_model_files_raise_model_file_error(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "missing.onnx")
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"this is not a protobuf" * 10)
    with pytest.raises(ModelFileError, match="not a readable ONNX"):
        load_model(bad)
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 3])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, 3])
    g = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "other", [x], [y])
    other = tmp_path / "other.onnx"
    onnx.save_model(helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)]), str(other))
    with pytest.raises(ModelFileError, match="inputs"):
        load_model(other)
    good = load_model(tiny_model_path())
    assert good.metadata["format"] == "watch-onnx" and good.net_config["d_model"] == 32


def test_bundled_model_is_valid_and_small() -> None:
    from watch_blender.core.model.model_file import DEFAULT_MODEL

    if not DEFAULT_MODEL.is_file():
        pytest.skip("no bundled model in watch_blender/core/assets")
    m = load_model(threads=1)
    assert m.metadata["format"] == "watch-onnx" and int(m.metadata["trained_steps"]) > 0
    assert DEFAULT_MODEL.stat().st_size < 20e6
    r = WatchRunner(m)
    out = r(_conditions(130, 5), np.ones(130, bool))
    assert out.shape == (130, OUTPUT_SIZE) and np.all(np.isfinite(out))


def test_motion_features_export_and_match_torch(tmp_path) -> None:  # noqa: ANN001
    """The motion-feature branch (frame differences computed in the graph) exports with dynamic
    length and agrees with torch, including across invalid frames and missing keypoints."""
    from training.export import export_onnx

    net = tiny_net(motion_features=True)
    r = WatchRunner(export_onnx(net, tmp_path / "motion.onnx"), threads=1)
    for L in (1, 9, 130):
        c = {n: _conditions(L, L, smooth=True)[n][None] for n in CONDITION_NAMES}
        c["bbox"][..., 2] = np.abs(c["bbox"][..., 2]) + 0.2
        c["kp2d"][0, ::3, 4, 2] = 0.0  # a keypoint missing on every third frame
        valid = np.ones((1, L), np.float32)
        valid[0, L // 3 : L // 2] = 0
        with torch.no_grad():
            ref = net(*(torch.from_numpy(c[n]) for n in CONDITION_NAMES), torch.from_numpy(valid)).numpy()
        got = r.run_batch(c, valid)
        assert np.abs(got - ref).max() < 1e-4
    # the branch reads frame differences: a constant offset of every frame's keypoints leaves them
    # alone, while moving one frame changes the neighbours' features
    from training.network import motion_features

    kp = torch.from_numpy(_conditions(6, 1)["kp2d"])[None]
    kp[..., 2] = 1.0
    box = torch.full((1, 6, 3), 0.5)
    v = torch.ones(1, 6)
    shifted = kp.clone()
    shifted[..., :2] += 0.3
    assert torch.allclose(motion_features(kp, box, v), motion_features(shifted, box, v), atol=1e-6)
    moved = kp.clone()
    moved[:, 3, :, :2] += 0.1
    changed = (motion_features(moved, box, v) - motion_features(kp, box, v)).abs().sum(-1)[0]
    assert changed[2] > 0 and changed[3] > 0 and changed[4] > 0 and changed[0] == 0
