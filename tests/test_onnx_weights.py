"""training.onnx_weights: an exported model's weights come back as the torch net that wrote them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from tests.model_helpers import tiny_net  # noqa: E402
from training.export import export_onnx  # noqa: E402
from training.onnx_weights import state_dict_from_onnx  # noqa: E402
from training.train import init_weights  # noqa: E402


def _trained_looking(net):  # noqa: ANN001, ANN202
    # untrained norms are all ones and zeros, which the exporter stores once for every layer
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return net


def test_every_parameter_of_an_exported_net_is_recovered_exactly(tmp_path: Path) -> None:
    net = _trained_looking(tiny_net(seed=3, motion_features=True))
    path = export_onnx(net, tmp_path / "m.onnx", {"trained_steps": "17"})
    state, step = state_dict_from_onnx(path)
    assert step == 17
    expected = net.state_dict()
    assert sorted(state) == sorted(expected)
    for k, v in expected.items():
        assert torch.equal(state[k], v), k
    # init_from a .onnx seeds a fresh net with them
    fresh = tiny_net(seed=4, motion_features=True)
    assert not torch.equal(fresh.head.weight, net.head.weight)
    assert init_weights(fresh, str(path)) == 17
    assert torch.equal(fresh.head.weight, net.head.weight)


def test_a_file_missing_a_layer_is_refused(tmp_path: Path) -> None:
    path = export_onnx(_trained_looking(tiny_net(seed=1)), tmp_path / "m.onnx")
    model = onnx.load(str(path))
    bias = next(t for t in model.graph.initializer if t.name == "head.bias")
    bias.name = "renamed"  # the head's weight can no longer be named either
    onnx.save(model, str(tmp_path / "bad.onnx"))
    with pytest.raises(ValueError, match="head"):
        state_dict_from_onnx(tmp_path / "bad.onnx")


def test_the_bundled_model_comes_back_with_the_same_outputs() -> None:
    ort = pytest.importorskip("onnxruntime")
    path = Path(__file__).resolve().parent.parent / "watch_blender" / "core" / "assets" / "watch_small.onnx"
    if not path.is_file():
        pytest.skip("no bundled model")
    from training.export import example_inputs
    from training.network import WatchNet
    from training.onnx_weights import net_config_from_onnx

    state, _ = state_dict_from_onnx(path)
    net = WatchNet(net_config_from_onnx(path))
    net.load_state_dict(state)
    net.eval()
    x = example_inputs(2, 40)
    with torch.no_grad():
        ours = net(*x).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    theirs = sess.run(None, {i.name: t.numpy() for i, t in zip(sess.get_inputs(), x)})[0]
    np.testing.assert_allclose(ours, theirs, atol=1e-4)
