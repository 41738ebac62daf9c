"""train.py: a few steps run, log, checkpoint, resume exactly; export.py turns the checkpoint into ONNX."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from training import train as T  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "training" / "configs" / "cpu_small.toml"


def _cfg(tmp: Path, name: str) -> dict:
    cfg = T.load_config(CONFIG)
    cfg["train"].pop("resume_from")  # stage 0's checkpoint: these runs start from scratch
    cfg["model"].update(d_model=32, layers=1, heads=2, dropout=0.1)
    cfg["data"].update(source="synthetic", window=24, batch_size=2, val_windows=2)
    cfg["train"].update(steps=4, warmup=2, val_every=2, log_every=1, threads=1, max_minutes=0,
                        out_dir=str(tmp / name), log_dir=str(tmp / "logs"))  # fmt: skip
    return cfg


def test_a_fine_tuning_stage_has_its_own_warm_up_and_cosine(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, "ft")
    cfg["train"].update(steps=6, schedule_from=6)
    with pytest.raises(ValueError, match="schedule_from"):
        T.train(cfg, fresh=True, quiet=True)
    cfg["train"].update(steps=4, schedule_from=2, warmup=2)
    run = T.train(cfg, fresh=True, quiet=True)
    lrs = [json.loads(x)["lr"] for x in Path(run["log"]).read_text().splitlines()]
    base = float(cfg["train"]["lr"])
    # steps 2-3 are the stage's own warm-up (steps before a stage hold its first rate)
    assert lrs[2] == pytest.approx(base / 2) and lrs[3] == pytest.approx(base)


def test_training_runs_logs_and_resumes_exactly(tmp_path: Path) -> None:
    a = T.train(_cfg(tmp_path, "a"), fresh=True, quiet=True)
    assert a["step"] == 4 and a["steps_per_s"] > 0 and "PA-MPJPE" in a["val"]
    lines = [json.loads(x) for x in Path(a["log"]).read_text().splitlines()]
    assert [r["step"] for r in lines] == [1, 2, 3, 4] and "val/MPJPE" in lines[1]
    assert all(np.isfinite(r["total"]) for r in lines)
    T.train(_cfg(tmp_path, "b"), fresh=True, max_steps=2, quiet=True)
    b = T.train(_cfg(tmp_path, "b"), max_steps=2, quiet=True)  # resumes from step 2
    assert b["step"] == 4
    sa = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    sb = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    assert all(torch.allclose(sa[k], sb[k], atol=1e-6) for k in sa)


def test_exported_checkpoint_loads_in_onnxruntime(tmp_path: Path) -> None:
    pytest.importorskip("onnxscript")
    from training import export
    from watch_blender.core.model.model_file import load_model

    T.main(["--config", str(CONFIG), "--fresh", "--max-steps", "1", "--set", "data.source=synthetic",
            "--set", "model.d_model=32", "--set", "model.layers=1", "--set", "data.window=16",
            "--set", "data.batch_size=2", "--set", "data.val_windows=2", "--set", "train.threads=1",
            "--set", "train.resume_from=''", "--set", f"train.out_dir='{tmp_path / 'c'}'", "--set", f"train.log_dir='{tmp_path / 'logs'}'"])  # fmt: skip
    out = tmp_path / "m.onnx"
    assert export.main([str(tmp_path / "c" / "last.pt"), str(out), "--meta", "data=synthetic"]) == 0
    m = load_model(out, threads=1)
    assert m.metadata["trained_steps"] == "1" and m.metadata["data"] == "synthetic"
    assert out.stat().st_size < 20e6


def test_worker_processes_give_the_same_batches() -> None:
    data = {"source": "synthetic", "window": 12, "batch_size": 2}
    a = T.train_batches(data, 2, 7, 3)
    b = T.train_batches({**data, "workers": 2}, 2, 7, 3)
    for _ in range(3):
        x, y = next(a), next(b)
        assert all(torch.equal(x[k], y[k]) for k in x)


def test_overrides_reach_nested_tables_and_parse_toml_values() -> None:
    cfg = {"data": {"detector": {"dirs": ["a"], "fraction": 0.3}}, "train": {"steps": 10}}
    T.apply_overrides(cfg, ["data.detector.fraction=0.5", "train.steps=20", "train.out_dir=cache/x",
                            "model.d_model=32", "data.simulation={p_swap=0.1}"])  # fmt: skip
    assert cfg["data"]["detector"] == {"dirs": ["a"], "fraction": 0.5}
    assert cfg["train"] == {"steps": 20, "out_dir": "cache/x"}  # a bare string stays a string
    assert cfg["model"] == {"d_model": 32} and cfg["data"]["simulation"] == {"p_swap": 0.1}


def test_init_from_adds_the_motion_branch_as_a_no_op(tmp_path: Path) -> None:
    """train.init_from loads a checkpoint without the motion branch into a model with it: the
    outputs are unchanged until training moves the branch, the step carries on, and a checkpoint
    of another shape is refused."""
    from training.network import NetConfig, WatchNet

    base = T.train(_cfg(tmp_path, "base"), fresh=True, quiet=True)
    old = torch.load(base["checkpoint"], weights_only=False)
    cfg = _cfg(tmp_path, "motion")
    cfg["model"]["motion_features"] = True
    new = WatchNet(T._dataclass_from(NetConfig, cfg["model"])).eval()
    assert T.init_weights(new, base["checkpoint"]) == 4
    ref = WatchNet(NetConfig(**old["net"])).eval()
    ref.load_state_dict(old["model"])
    g = torch.Generator().manual_seed(0)
    x = [torch.randn(1, 12, *s, generator=g) for s in ((21, 3), (3,), (6,), (4,), (64,))]
    x[1][..., 2] = x[1][..., 2].abs() + 0.2
    v = torch.ones(1, 12)
    with torch.no_grad():
        assert torch.allclose(new(*x, v), ref(*x, v), atol=1e-6)
    cfg["train"].update(steps=6, schedule_from=4, init_from=base["checkpoint"])
    run = T.train(cfg, quiet=True)
    assert run["step"] == 6
    moved = torch.load(run["checkpoint"], weights_only=False)["model"]["embed_motion.2.weight"]
    assert moved.abs().sum() > 0
    wide = WatchNet(NetConfig(d_model=64, layers=1, heads=2))
    with pytest.raises((ValueError, RuntimeError)):
        T.init_weights(wide, base["checkpoint"])


def test_a_stage_resumes_another_runs_last_checkpoint_with_its_optimizer(tmp_path: Path) -> None:
    parent = T.train(_cfg(tmp_path, "parent"), fresh=True, quiet=True)
    cfg = _cfg(tmp_path, "child")
    cfg["train"].update(steps=6, schedule_from=4, resume_from=parent["checkpoint"])
    child = T.train(cfg, quiet=True)
    assert child["step"] == 6  # went on from the parent's step 4
    state = torch.load(child["checkpoint"], weights_only=False)
    assert len(state["opt"]["state"]) > 0 and int(state["step"]) == 6
    cfg["train"]["init_from"] = parent["checkpoint"]
    with pytest.raises(ValueError, match="exclusive"):
        T.train(cfg, fresh=True, quiet=True)
