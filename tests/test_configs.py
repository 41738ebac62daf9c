"""training/configs: `base = ...` overlays (training.train.load_config), and the configs kept: the
bundled model's lineage, stage by stage (docs/MODEL_CARD.md, "Training stages"), one base and
a device config. Trials not bundled are in git history and MODEL_CARD's "Trials not bundled"."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import pytest

from training import train as T

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "training" / "configs"

# The bundled model's lineage, first stage to last (the bundled one): config, the config whose
# checkpoint it starts from, and how: "init" (train.init_from: the weights, a fresh optimizer) or
# "resume" (train.resume_from: the parent's last.pt, optimizer and all; when the stages ran, the
# recipe copied it into this out_dir by hand). The digest is the sha256 of the merged config (json,
# sorted keys) without resume_from, taken from the full configs and the recipe's --set as they were
# run (commit 473fbbb): a stage that ran is history, a new stage is a new overlay.
LINEAGE = [
    (0, "cpu_stage0.toml", None, None, "79750a889da3a837"),
    (1, "cpu_small.toml", "cpu_stage0.toml", "resume", "0b9b454e226e5fc0"),
    (2, "cpu_detector_noise.toml", "cpu_small.toml", "resume", "07860a71761b075e"),
    (4, "cpu_motion_features.toml", "cpu_detector_noise.toml", "init", "44144531d9560d89"),
    (7, "cpu_lm3d.toml", "cpu_motion_features.toml", "init", "9c95f77a1a7359fe"),
    (8, "cpu_kpcorr.toml", "cpu_lm3d.toml", "init", "5f14a7476e641ba6"),
    (10, "cpu_shrink.toml", "cpu_kpcorr.toml", "init", "e9c0839ad7e19a90"),
    (14, "cpu_flips.toml", "cpu_shrink.toml", "init", "c788c2517eadc172"),
    (15, "cpu_conf.toml", "cpu_flips.toml", "init", "21542866ea72922d"),
]
OTHERS = {"base.toml": None, "gpu_large.toml": "0901cfd240f567e4"}  # the shared base; the device config


def _load(name: str) -> dict:
    return T.load_config(CONFIGS / name)


def _digest(cfg: dict) -> str:
    ran = {**cfg, "train": {k: v for k, v in cfg.get("train", {}).items() if k != "resume_from"}}
    return hashlib.sha256(json.dumps(ran, sort_keys=True).encode()).hexdigest()[:16]


def test_an_overlay_overrides_its_base_key_by_key(tmp_path: Path) -> None:
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "root.toml").write_text(
        "[model]\nd_model = 128\nlayers = 4\n[data]\nwindow = 120\n[data.simulation]\np_swap = 0.4\nswap_len = [1, 6]\n"
        '[train]\nlr = 5e-4\nout_dir = "cache/train/root"\n'
    )
    (tmp_path / "shared" / "mid.toml").write_text(
        'base = "root.toml"\n[data.simulation]\nswap_len = [1, 30]\n'
    )
    (tmp_path / "leaf.toml").write_text(  # relative to the overlay's own folder, bases chained
        'base = "shared/mid.toml"\n[model]\nlayers = 2\n[data.simulation]\nflip_len = 4.1\n'
        '[data.detector]\nfraction = 0.3\n[train]\nout_dir = "cache/train/leaf"\n'
    )
    cfg = T.load_config(tmp_path / "leaf.toml")
    assert cfg == {
        "model": {"d_model": 128, "layers": 2},
        "data": {"window": 120, "simulation": {"p_swap": 0.4, "swap_len": [1, 30], "flip_len": 4.1},
                 "detector": {"fraction": 0.3}},
        "train": {"lr": 5e-4, "out_dir": "cache/train/leaf"},
    }  # fmt: skip
    assert "base" not in T.load_config(tmp_path / "shared" / "mid.toml")
    # a starting point belongs to the run that names it, never to the overlays on it
    (tmp_path / "start.toml").write_text('[train]\ninit_from = "a.pt"\nresume_from = "b.pt"\nlr = 1e-4\n')
    (tmp_path / "next.toml").write_text('base = "start.toml"\n')
    assert T.load_config(tmp_path / "next.toml") == {"train": {"lr": 1e-4}}


def test_a_missing_base_or_a_cycle_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text('base = "nowhere.toml"\n')
    with pytest.raises(FileNotFoundError, match="nowhere.toml"):
        T.load_config(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text('base = "c.toml"\n')
    (tmp_path / "c.toml").write_text('base = "b.toml"\n')
    with pytest.raises(ValueError, match="cycle: b.toml -> c.toml -> b.toml"):
        T.load_config(tmp_path / "b.toml")
    (tmp_path / "d.toml").write_text('base = "d.toml"\n')
    with pytest.raises(ValueError, match="cycle"):
        T.load_config(tmp_path / "d.toml")
    (tmp_path / "e.toml").write_text("base = 3\n")
    with pytest.raises(ValueError, match="string"):
        T.load_config(tmp_path / "e.toml")


def test_every_config_parses_into_the_network_loss_and_simulation_settings() -> None:
    pytest.importorskip("torch")
    from training.losses import LossWeights
    from training.network import NetConfig
    from training.simulation import SimConfig

    for path in sorted(CONFIGS.glob("*.toml")):
        cfg = T.load_config(path)
        T._dataclass_from(NetConfig, cfg["model"])
        SimConfig(**cfg["data"].get("simulation", {}))  # every simulation key is a SimConfig field
        w = T._dataclass_from(LossWeights, cfg["loss"])
        # supp. B.5 but j2d: 1000 there, 100 from stage 1 on (docs/MODEL_CARD.md, "The depth-flip trap")
        old = path.name == "cpu_stage0.toml"
        assert w.cr_j3d == 500 and w.j2d == (1000 if old else 100), path.name
        assert cfg["data"]["simulation"]["p_lm3d_missing"] == (0.5 if old else 0.3), path.name
    with pytest.raises(ValueError, match="unknown"):
        T._dataclass_from(NetConfig, {"depth": 3})


def test_the_configs_are_the_bundled_models_lineage_and_nothing_else() -> None:
    names = {p.name for p in CONFIGS.glob("*.toml")}
    kept = {c for _, c, *_ in LINEAGE} | set(OTHERS)
    assert names == kept, (
        f"not in the bundled model's lineage: {sorted(names - kept)} (a trial goes to MODEL_CARD's "
        f"'Trials not bundled' and git history; a bundled stage joins LINEAGE); missing: {sorted(kept - names)}"
    )
    out_dirs = [_load(n)["train"]["out_dir"] for n in sorted(names - {"base.toml"})]
    assert len(set(out_dirs)) == len(out_dirs), f"two configs share an out_dir: {sorted(out_dirs)}"
    assert "out_dir" not in _load("base.toml").get("train", {})  # not a run itself
    for name, digest in [(c, d) for _, c, _, _, d in LINEAGE] + [(n, d) for n, d in OTHERS.items() if d]:
        assert _digest(_load(name)) == digest, f"{name} is no longer the config that stage ran"


def test_every_stage_starts_from_a_checkpoint_another_stage_writes() -> None:
    card = (ROOT / "docs" / "MODEL_CARD.md").read_text()
    out = {c: _load(c)["train"]["out_dir"] for _, c, *_ in LINEAGE}
    for stage, name, parent, how, _ in LINEAGE:
        train = _load(name)["train"]
        if parent is None:
            assert stage == 0 and "init_from" not in train
            continue
        if how == "init":
            assert train["init_from"] in (f"{out[parent]}/last.pt", f"{out[parent]}/best.pt"), name
        else:  # resumed from the parent's last.pt, optimizer and all
            assert "init_from" not in train, name
            assert train["resume_from"] == f"{out[parent]}/last.pt", name
            assert train["steps"] > _load(parent)["train"]["steps"], name
        assert train["schedule_from"] < train["steps"], name
        assert f"training/configs/{name}" in card, (
            f"stage {stage}'s command is not in MODEL_CARD's 'Reproduce'"
        )


def test_the_last_stage_is_the_bundled_model() -> None:
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("torch")
    from training.network import NetConfig

    model = onnx.load(
        str(ROOT / "watch_blender" / "core" / "assets" / "watch_small.onnx"), load_external_data=False
    )
    meta = {p.key: p.value for p in model.metadata_props}
    last = _load(LINEAGE[-1][1])
    assert json.loads(meta["net_config"]) == asdict(NetConfig(**last["model"]))
    assert int(meta["trained_steps"]) == last["train"]["steps"]
