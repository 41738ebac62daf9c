"""Torch side: the decoder twin equals the numpy decoder, the network's masks and RoPE, the losses."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from model_helpers import oracle_outputs, tiny_net  # noqa: E402

from training import decoder_torch as dt  # noqa: E402
from training.losses import watch_loss  # noqa: E402
from training.network import apply_rope, rope_tables  # noqa: E402
from training.synthetic import synthetic_sequence  # noqa: E402
from training.train import collate, forward  # noqa: E402
from watch_blender.core.model import decoder as npdec  # noqa: E402
from watch_blender.core.model.output_layout import CONDITION_NAMES, OUTPUT_SIZE, OUTPUT_SLICES  # noqa: E402
from watch_blender.core.skeleton import forward_kinematics  # noqa: E402
from watch_blender.core.window_spec import CONDITIONS  # noqa: E402


def _batch(n: int = 3, T: int = 48, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return collate(
        [synthetic_sequence(T, rng, p, kp_noise_px=1.0) for p in ("static", "orbit", "handheld")[:n]]
    )


def test_torch_decoder_equals_numpy_decoder_on_random_outputs() -> None:
    rng = np.random.default_rng(0)
    B, L = 3, 40
    out = rng.normal(0, 1, (B, L, OUTPUT_SIZE))
    out[..., OUTPUT_SLICES["weak_cam"][0].start] = rng.uniform(0.5, 1.5, (B, L))
    out[..., OUTPUT_SLICES["v_h"][0]] *= 0.05
    angvel = np.concatenate([np.eye(3)[:, :2].T.reshape(-1)[None, None] + rng.normal(0, 0.05, (B, L, 6))], -1)
    bbox = np.c_[rng.normal(0, 0.2, (B * L, 2)), rng.uniform(0.2, 1.0, B * L)].reshape(B, L, 3)
    valid = rng.random((B, L)) > 0.2
    t = dt.decode(torch.tensor(out), torch.tensor(angvel), torch.tensor(bbox), torch.tensor(valid))
    for b in range(B):
        n = npdec.decode(out[b], angvel[b], bbox[b], valid[b])
        for key in ("body_pose", "R_hc", "R_cam", "R_hw", "pelvis_w", "cam_t", "contact"):
            assert np.allclose(t[key][b].numpy(), getattr(n, key), atol=1e-9), key
        # numpy holds the nearest valid translation where no person is seen; torch leaves those masked
        v = valid[b]
        assert np.allclose(t["transl_c"][b].numpy()[v], n.transl_c[v], atol=1e-9)
        assert float(t["body_scale"][b]) == pytest.approx(n.body_scale, abs=1e-12)
        hard_t = dt.decode(torch.tensor(out[b : b + 1]), torch.tensor(angvel[b : b + 1]), torch.tensor(bbox[b : b + 1]),
                           torch.tensor(valid[b : b + 1]), hard=True)  # fmt: skip
        hard_n = npdec.decode(out[b], angvel[b], bbox[b], valid[b], hard=True)
        assert np.allclose(hard_t["pelvis_w"][0].numpy()[v], hard_n.pelvis_w[v], atol=1e-9)


def test_torch_fk_equals_numpy_fk() -> None:
    seq = synthetic_sequence(20, np.random.default_rng(1), "follow")
    from watch_blender.core.geometry import sixd_to_matrix

    local = np.concatenate([seq["R_hw"][:, None], sixd_to_matrix(seq["body_pose"])], 1).astype(np.float64)
    rest = seq["rest_joints"].astype(np.float64)
    g, p = dt.forward_kinematics(
        torch.tensor(local)[None],
        torch.tensor(rest)[None],
        torch.tensor(seq["pelvis_w"], dtype=torch.float64)[None],
    )
    g_n, p_n = forward_kinematics(local, rest, seq["pelvis_w"].astype(np.float64))
    assert np.allclose(p[0].numpy(), p_n, atol=1e-9) and np.allclose(g[0].numpy(), g_n, atol=1e-9)


def test_network_shapes_and_padding_mask() -> None:
    net = tiny_net()
    B, L = 2, 30
    g = torch.Generator().manual_seed(0)
    x = [torch.randn((B, L) + CONDITIONS[n][0], generator=g) for n in CONDITION_NAMES]
    valid = torch.ones(B, L)
    valid[1, 20:] = 0
    y = net(*x, valid)
    assert y.shape == (B, L, OUTPUT_SIZE) and torch.isfinite(y).all()
    # masked frames do not influence the others: change their conditions, outputs on real frames stay
    x2 = [a.clone() for a in x]
    for a in x2:
        a[1, 20:] = torch.randn_like(a[1, 20:]) * 5
    y2 = net(*x2, valid)
    assert torch.allclose(y[1, :20], y2[1, :20], atol=1e-5)
    assert not torch.allclose(y[1, 20:], y2[1, 20:], atol=1e-3)
    # body_scale is one value per window: the mean over valid frames
    s = OUTPUT_SLICES["body_scale"][0]
    assert torch.allclose(y[..., s], y[:, :1, s].expand_as(y[..., s]))
    # contact is a probability
    c = y[..., OUTPUT_SLICES["contact"][0]]
    assert (c >= 0).all() and (c <= 1).all()
    # an all-invalid window still gives finite outputs
    assert torch.isfinite(net(*x, torch.zeros(B, L))).all()


def test_rope_makes_attention_scores_depend_on_offsets_only() -> None:
    D = 16
    cos, sin = rope_tables(50, D, 10000.0, torch.device("cpu"))
    q, k = torch.randn(D), torch.randn(D)

    def score(i: int, j: int) -> float:
        qi = apply_rope(q[None, None, None], cos[i : i + 1], sin[i : i + 1])
        kj = apply_rope(k[None, None, None], cos[j : j + 1], sin[j : j + 1])
        return float((qi * kj).sum())

    assert score(3, 7) == pytest.approx(score(30, 34), rel=1e-4, abs=1e-5)
    assert score(3, 7) != pytest.approx(score(3, 20), rel=1e-3)


def test_losses_vanish_for_perfect_outputs_and_are_positive_otherwise() -> None:
    batch = _batch()
    perfect = torch.tensor(np.stack([oracle_outputs({k: batch[k][b].numpy() for k in batch}) for b in range(3)]),
                           dtype=torch.float32)  # fmt: skip
    loss, terms = watch_loss(perfect, batch)
    assert terms["simple"] < 1e-6 and terms["cr_j3d"] < 1e-8 and terms["j2d"] < 1e-6
    assert terms["traj"] < 1e-3 and terms["cam"] < 1e-3 and terms["transl_c"] < 1e-4
    noisy = perfect + 0.05 * torch.randn_like(perfect)
    loss2, terms2 = watch_loss(noisy, batch)
    assert float(loss2) > 10 * max(float(loss), 1e-6)
    for k in ("simple", "cr_j3d", "j2d", "transl_c", "traj", "cam"):
        assert terms2[k] > terms[k], k


def test_masks_remove_targets_from_the_simple_loss() -> None:
    batch = _batch(2)
    pred = torch.zeros(2, 48, OUTPUT_SIZE)
    _, t = watch_loss(pred, batch)
    batch["v_h_mask"][:] = False
    _, t2 = watch_loss(pred, batch)
    assert t["simple/v_h"] > 0 and t2["simple/v_h"] == 0 and t2["traj"] == 0


def test_a_few_steps_reduce_the_loss_on_a_fixed_batch() -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # many tiny ops: threads only add overhead on a shared machine
    try:
        _overfit()
    finally:
        torch.set_num_threads(threads)


def _overfit() -> None:
    torch.manual_seed(0)
    net = tiny_net(d_model=48).train()
    batch = _batch(3, 36, seed=4)
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    first = None
    for _ in range(30):
        loss, _ = watch_loss(forward(net, batch), batch)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)  # as train.py does
        opt.step()
    assert float(loss.detach()) < 0.1 * first


def test_the_body_pose_factor_weights_only_its_own_term() -> None:
    from training.losses import LossWeights

    batch = _batch(2)
    pred = torch.zeros(2, 48, OUTPUT_SIZE)
    _, t1 = watch_loss(pred, batch, LossWeights())
    _, t10 = watch_loss(pred, batch, LossWeights(simple_body_pose=10.0))
    assert t10["simple/body_pose"] == pytest.approx(t1["simple/body_pose"])  # logged unweighted
    assert t10["simple"] == pytest.approx(t1["simple"] + 9.0 * t1["simple/body_pose"], rel=1e-5)
