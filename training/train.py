"""Train the WATCH network: ``python -m training.train --config training/configs/cpu_small.toml``.

Windows come from the simulation (training.simulation.sample_window over the motion cache
of training.mocap, 'train' split; validation on the held-out subjects of the 'val' split) or,
with ``data.source = "synthetic"``, from training.synthetic (procedural walks, for smoke
tests). Checkpoints (``<out_dir>/last.pt``) resume exactly: the data of step s is drawn from
``default_rng([seed, s])``. A stage starts from another run by ``train.resume_from`` (its
last.pt: weights, optimizer, step; used when the stage's own last.pt does not exist yet) or
``train.init_from`` (weights only, a fresh optimizer; a .pt or an exported .onnx). A one-line progress display shows the loss, steps/s and the latest
validation numbers; a JSON-lines log goes to ``<log_dir>/<run>.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from watch_blender.core.model.output_layout import CONDITION_NAMES

from . import decoder_torch as dt
from .losses import LossWeights, watch_loss
from .metrics import mpjpe, pa_mpjpe, w_mpjpe
from .network import NetConfig, WatchNet, count_parameters

Window = dict[str, np.ndarray]
Sampler = Callable[[np.random.Generator], Window]


def load_config(path: str | Path) -> dict:
    """A TOML config. ``base = "other.toml"`` (top level, relative to this file's folder) starts it
    from another config: this file's keys override the base's, tables merged key by key, arrays and
    plain values replaced whole; a base may have its own base. A missing base or a cycle is an error.
    A run's starting point (``train.init_from``, ``train.resume_from``) is its own: never taken from
    a base. The returned dict is the merged one, without ``base``."""
    return _load_config(Path(path), ())


def _load_config(path: Path, chain: tuple[Path, ...]) -> dict:
    path = path.resolve()
    if path in chain:
        raise ValueError("config base cycle: " + " -> ".join(p.name for p in (*chain, path)))
    with open(path, "rb") as f:
        cfg = tomllib.load(f)
    base = cfg.pop("base", None)
    if base is None:
        return cfg
    if not isinstance(base, str):
        raise ValueError(f"{path}: base must be a config file name (a string), got {base!r}")
    base_path = path.parent / base
    if not base_path.is_file():
        raise FileNotFoundError(f"{path}: its base {base!r} is not a file ({base_path})")
    inherited = _load_config(base_path, (*chain, path))
    train = {k: v for k, v in inherited.get("train", {}).items() if k not in _STARTING_POINTS}
    return _merged({**inherited, "train": train} if "train" in inherited else inherited, cfg)


_STARTING_POINTS = ("init_from", "resume_from")


def _merged(base: dict, overlay: dict) -> dict:
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _dataclass_from(cls: type, table: dict) -> object:
    names = {f.name for f in fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys in config: {sorted(unknown)}")
    return cls(**table)


def make_sampler(data: dict, split: str) -> Sampler:
    """A function rng -> one window dict (window_spec keys) for ``split`` ('train' or 'val').

    data.source: 'simulation' (mocap cache + training.simulation), 'simulation_synthetic'
    (the simulation on its procedural clips) or 'synthetic' (training.synthetic walks).
    data.detector {dirs, fraction}: for 'train', that fraction of the windows comes from the real
    front end on rendered training-subject clips (training.detector_windows).
    """
    length = int(data.get("window", 120))
    source = data.get("source", "simulation")
    if source == "synthetic":
        from .synthetic import synthetic_sequence

        return lambda rng: synthetic_sequence(length, rng, kp_noise_px=float(data.get("kp_noise_px", 2.0)))
    if source not in ("simulation", "simulation_synthetic"):
        raise ValueError(
            f"data.source must be 'simulation', 'simulation_synthetic' or 'synthetic', got {source!r}"
        )
    from .simulation import ClipPool, SimConfig, sample_window

    sim_cfg = SimConfig(**data.get("simulation", {}))
    if source == "simulation_synthetic":  # the simulation on its own procedural clips (wiring checks)
        from .synthetic import synthetic_clips

        clips = synthetic_clips(np.random.default_rng(0 if split == "train" else 1), count=8, num_frames=240)
    else:
        load_motion_cache = _motion_cache_loader()
        clips = load_motion_cache(data["cache_dir"], split)
    pool = ClipPool(clips, sim_cfg.kind_weights, sim_cfg.min_clip_frames)
    det = data.get("detector", {})
    fraction = float(det.get("fraction", 0.0))
    if split != "train" or fraction <= 0:
        return lambda rng: sample_window(pool, rng, length, sim_cfg)
    # detector-in-the-loop: a share of the training windows comes from the real front end on renders
    from .detector_windows import DetectorPool, load_detector_clips

    if not 0 < fraction <= 1:
        raise ValueError(f"data.detector.fraction must be in (0, 1], got {fraction}")
    detected = DetectorPool(load_detector_clips(list(det.get("dirs", [])), log=lambda *_: None))

    def mixed(rng: np.random.Generator) -> dict:
        if rng.random() < fraction:
            return detected.window(rng, length, sim_cfg)
        return sample_window(pool, rng, length, sim_cfg)

    return mixed


def _motion_cache_loader() -> Callable:
    """training.mocap's load_motion_cache(dir, split) -> list of clips."""
    try:
        from .mocap import load_motion_cache  # type: ignore[attr-defined]
    except ImportError:
        from .mocap.library import load_motion_cache
    return load_motion_cache


def collate(windows: list[Window]) -> dict[str, torch.Tensor]:
    """Stack window dicts into a batch of tensors (float32, bools kept)."""
    out = {}
    for k in windows[0]:
        a = np.stack([np.asarray(w[k]) for w in windows])
        if a.dtype.kind == "f":
            a = a.astype(np.float32)
        out[k] = torch.from_numpy(np.ascontiguousarray(a))
    return out


def batches(
    sampler: Sampler, batch_size: int, seed: int, start_step: int
) -> Iterator[dict[str, torch.Tensor]]:
    step = start_step
    while True:
        rng = np.random.default_rng([seed, step])
        yield collate([sampler(rng) for _ in range(batch_size)])
        step += 1


class StepBatches(torch.utils.data.IterableDataset):
    """Batches of steps start, start+1, ... drawn in worker processes; worker w of n makes the steps
    ``s = w (mod n)`` and the DataLoader's round-robin returns them in step order, so a run with
    workers gives the same batches as one without."""

    def __init__(self, data: dict, split: str, batch_size: int, seed: int, start_step: int) -> None:
        self.data, self.split, self.bs, self.seed, self.start = data, split, batch_size, seed, start_step

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = torch.utils.data.get_worker_info()
        wid, n = (0, 1) if info is None else (info.id, info.num_workers)
        sampler = make_sampler(self.data, self.split)
        step = self.start + wid
        while True:
            rng = np.random.default_rng([self.seed, step])
            yield collate([sampler(rng) for _ in range(self.bs)])
            step += n


def train_batches(
    data: dict, batch_size: int, seed: int, start_step: int
) -> Iterator[dict[str, torch.Tensor]]:
    """Training batches from step ``start_step`` on; ``data.workers`` > 0 simulates them in subprocesses."""
    workers = int(data.get("workers", 0))
    if workers <= 0:
        return batches(make_sampler(data, "train"), batch_size, seed, start_step)
    ds = StepBatches(data, "train", batch_size, seed, start_step)
    # its own generator: the loader must not draw from the global torch RNG (dropout masks), or a
    # resumed run would diverge from an uninterrupted one
    gen = torch.Generator().manual_seed(seed)
    loader = torch.utils.data.DataLoader(
        ds, batch_size=None, num_workers=workers, prefetch_factor=2, generator=gen
    )
    return iter(loader)


def pick_device(name: str) -> torch.device:
    """'auto' (CUDA when available), 'cpu' or 'cuda'."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    if device.type == "cpu":
        return batch
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def forward(model: WatchNet, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    return model(*(batch[n] for n in CONDITION_NAMES), batch["valid"])


def lr_at(step: int, base: float, warmup: int, total: int) -> float:
    """Linear warm-up then cosine decay to 10%."""
    if step < warmup:
        return base * (step + 1) / warmup
    p = min(1.0, (step - warmup) / max(1, total - warmup))
    return base * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * p)))


@torch.no_grad()
def validate(model: WatchNet, val: list[dict[str, torch.Tensor]], weights: LossWeights) -> dict[str, float]:
    """Loss and decoded metrics (mm) on fixed validation batches."""
    model.eval()
    sums: dict[str, list[float]] = {}
    for batch in val:
        batch = to_device(batch, next(model.parameters()).device)
        pred = forward(model, batch)
        _, terms = watch_loss(pred, batch, weights)
        dec = dt.decode(pred, batch["cam_angvel"], batch["bbox"], batch["valid"])
        local_c = torch.cat([dec["R_hc"][:, :, None], dec["body_pose"]], 2)
        _, jc = dt.forward_kinematics(local_c, batch["rest_joints"], dec["transl_c"])
        local_w = torch.cat([dec["R_hw"][:, :, None], dec["body_pose"]], 2)
        _, jw = dt.forward_kinematics(local_w, batch["rest_joints"], dec["pelvis_w"])
        for b in range(pred.shape[0]):
            v = batch["valid"][b].cpu().numpy().astype(bool)
            if v.sum() < 3:
                continue
            gc, gw = batch["joints_c"][b].cpu().numpy()[v], batch["joints_w"][b].cpu().numpy()[v]
            pc, pw = jc[b].cpu().numpy()[v], jw[b].cpu().numpy()[v]
            wa, _ = w_mpjpe(pw, gw)
            sums.setdefault("PA-MPJPE", []).append(float(pa_mpjpe(pc, gc).mean()))
            sums.setdefault("MPJPE", []).append(float(mpjpe(pc, gc).mean()))
            sums.setdefault("WA-MPJPE", []).append(float(wa.mean()))
        for k in ("total", "simple", "traj", "cam"):
            sums.setdefault(f"loss/{k}", []).append(terms[k])
    model.train()
    return {k: float(np.mean(v)) for k, v in sums.items()}


def _save(path: Path, model: WatchNet, opt: torch.optim.Optimizer, step: int, cfg: dict, best: float) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(
        {"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "config": cfg, "best": best,
         "net": model.cfg.to_dict(), "torch_rng": torch.get_rng_state()},
        tmp,
    )  # fmt: skip
    tmp.replace(path)  # atomic: an interrupted save never leaves a broken checkpoint


def train(cfg: dict, fresh: bool = False, max_steps: int | None = None, quiet: bool = False) -> dict:
    """Run (or resume) training as configured; returns a summary dict."""
    tr, data = cfg.get("train", {}), cfg.get("data", {})
    seed = int(tr.get("seed", 0))
    torch.manual_seed(seed)
    torch.set_num_threads(int(tr.get("threads", 2)))
    net_cfg = _dataclass_from(NetConfig, cfg.get("model", {}))
    weights = _dataclass_from(LossWeights, cfg.get("loss", {}))
    device = pick_device(str(tr.get("device", "auto")))
    model = WatchNet(net_cfg).to(device)  # type: ignore[arg-type]
    opt = torch.optim.AdamW(
        model.parameters(), lr=float(tr.get("lr", 3e-4)), weight_decay=float(tr.get("weight_decay", 0.01))
    )
    out_dir = Path(tr.get("out_dir", "cache/train/run"))
    out_dir.mkdir(parents=True, exist_ok=True)
    log_dir = Path(tr.get("log_dir", "cache/train_logs"))
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{out_dir.name}.jsonl"
    ckpt = out_dir / "last.pt"
    step, best = 0, float("inf")
    if tr.get("resume_from") and tr.get("init_from"):
        raise ValueError("train.resume_from and train.init_from are exclusive: continue a run or seed one")
    if ckpt.exists() and not fresh:
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        step, best = int(state["step"]), float(state.get("best", best))
        if "torch_rng" in state:  # dropout masks continue as if never interrupted
            torch.set_rng_state(state["torch_rng"])
    elif tr.get("resume_from"):  # another run's last.pt, optimizer and all: a stage that continues it
        if not Path(tr["resume_from"]).is_file():
            raise FileNotFoundError(
                f"train.resume_from {tr['resume_from']} does not exist: train the stage that writes it first"
            )
        state = torch.load(str(tr["resume_from"]), map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        step = int(state["step"])  # best starts over: the stage's validation windows are its own
        if "torch_rng" in state:
            torch.set_rng_state(state["torch_rng"])
    elif tr.get("init_from"):
        step = init_weights(model, str(tr["init_from"]))
    total = int(tr.get("steps", 1000))
    sched0 = int(tr.get("schedule_from", 0))
    if not 0 <= sched0 < total:
        raise ValueError(f"train.schedule_from must be in [0, steps), got {sched0}")
    stop = min(total, step + max_steps) if max_steps is not None else total
    bs = int(data.get("batch_size", 16))
    train_it = train_batches(data, bs, seed, step)
    val_sampler = make_sampler(data, str(data.get("val_split", "val")))
    n_val = int(data.get("val_windows", 32))
    val = [collate([val_sampler(np.random.default_rng([seed + 10_000, i])) for i in range(j, min(j + bs, n_val))])
           for j in range(0, n_val, bs)]  # fmt: skip
    every = int(tr.get("val_every", 500))
    budget_s = float(tr.get("max_minutes", 0)) * 60.0
    t0, s0, last_val = time.time(), step, {}
    model.train()
    tty = sys.stderr.isatty()
    log_every = int(tr.get("log_every", 10))
    ckpt_every = int(tr.get("ckpt_every", every))
    try:
        while step < stop:
            for g in opt.param_groups:  # schedule_from: a fine-tuning stage starts its own warm-up and cosine
                g["lr"] = lr_at(
                    max(step - sched0, 0),
                    float(tr.get("lr", 3e-4)),
                    int(tr.get("warmup", 200)),
                    total - sched0,
                )
            batch = to_device(next(train_it), device)
            loss, terms = watch_loss(forward(model, batch), batch, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(tr.get("grad_clip", 1.0)))
            opt.step()
            step += 1
            rate = (step - s0) / max(time.time() - t0, 1e-9)
            done = step >= stop or (budget_s > 0 and time.time() - t0 > budget_s)
            rec = {"step": step, "time_s": round(time.time() - t0, 2), "steps_per_s": round(rate, 3),
                   "lr": opt.param_groups[0]["lr"], **terms}  # fmt: skip
            if step % every == 0 or done:
                last_val = validate(model, val, weights)
                rec.update({f"val/{k}": v for k, v in last_val.items()})
                if last_val.get("loss/total", best) < best:
                    best = last_val["loss/total"]
                    _save(out_dir / "best.pt", model, opt, step, cfg, best)
            if step % ckpt_every == 0 or step % every == 0 or done:
                _save(ckpt, model, opt, step, cfg, best)
            if step % log_every == 0 or done:
                with open(log_path, "a") as f:
                    f.write(json.dumps(rec) + "\n")
            if not quiet and (tty or step % log_every == 0 or done):
                vtxt = " ".join(f"{k}={v:.1f}" for k, v in last_val.items() if not k.startswith("loss"))
                bar = "#" * int(30 * step / total)
                line = f"[{bar:<30}] {step}/{total} loss={terms['total']:.3f} {rate:.2f} it/s {vtxt}"
                sys.stderr.write(f"\r{line}   " if tty else line + "\n")
                sys.stderr.flush()
            if done:
                break
    except KeyboardInterrupt:
        _save(ckpt, model, opt, step, cfg, best)  # resume later from exactly here
        raise
    if not quiet:
        sys.stderr.write("\n")
    return {"step": step, "steps_per_s": (step - s0) / max(time.time() - t0, 1e-9), "val": last_val,
            "params": count_parameters(model), "checkpoint": str(ckpt), "log": str(log_path)}  # fmt: skip


def init_weights(model: WatchNet, path: str) -> int:
    """Load another run's weights into ``model`` (a fresh optimizer follows); returns its step.

    ``path`` is a checkpoint (``.pt``) or an exported model (``.onnx``, training.onnx_weights: the
    bundled model seeds a stage when its checkpoint is gone). A branch this config adds
    (``embed_motion``) may be absent from the checkpoint: it starts as built (a zero output, so the
    model starts as the checkpoint's). Any other mismatch is an error.
    """
    if str(path).endswith(".onnx"):
        from .onnx_weights import state_dict_from_onnx

        weights, step = state_dict_from_onnx(path)
        state = {"model": weights, "step": step}
    else:
        state = torch.load(path, map_location="cpu", weights_only=False)
    missing, unexpected = model.load_state_dict(state["model"], strict=False)
    bad = [k for k in missing if not k.startswith("embed_motion.")] + list(unexpected)
    if bad:
        raise ValueError(f"{path} does not fit this model config: {bad[:5]}")
    return int(state["step"])


def apply_overrides(cfg: dict, items: list[str]) -> dict:
    """``SECTION.KEY=VALUE`` overrides (VALUE in TOML, else a bare string) written into cfg, in place;
    dotted keys reach nested tables (``data.detector.fraction=0.5``)."""
    for item in items:
        key, _, value = item.partition("=")
        *path, name = key.split(".")
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value  # a bare string
        table = cfg
        for part in path:
            table = table.setdefault(part, {})
        table[name] = parsed
    return cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint")
    ap.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (this run)")
    ap.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value"
    )
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    apply_overrides(cfg, args.set)
    summary = train(cfg, fresh=args.fresh, max_steps=args.max_steps)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
