"""Mocap loaders: BVH (Daz, CC_Base, amc2bvh, synthetic), CMU ASF/AMC, AMASS .npz, and the library."""

from __future__ import annotations

import csv
import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from training.mocap.asf_amc import load_asf_amc, parse_asf
from training.mocap.bvh import load_bvh, parse_bvh
from training.mocap.library import (
    build_motion_cache,
    discover_sources,
    load_motion_cache,
    motion_kind,
    read_index,
)
from training.mocap.source import CMU_UNIT_M, read_text
from watch_blender.core.errors import InputFormatError

DATA = Path(__file__).parent / "data" / "mocap"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"


def _bvh_text(angles_zxy: np.ndarray, root_pos: np.ndarray, newline: str = "\n") -> str:
    """A two-bone BVH: root -> a (offset 0,10,0) -> end (offset 5,0,0), channels Z X Y."""
    lines = [
        "HIERARCHY", "ROOT hip", "{", "  OFFSET 0 0 0",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "  JOINT a", "  {", "    OFFSET 0 10 0", "    CHANNELS 3 Zrotation Xrotation Yrotation",
        "    End Site", "    {", "      OFFSET 5 0 0", "    }", "  }", "}", "MOTION",
        f"Frames: {len(angles_zxy)}", "Frame Time: 0.0333333",
    ]  # fmt: skip
    for ang, p in zip(angles_zxy, root_pos):
        lines.append(" ".join(f"{v:.6f}" for v in [*p, *ang, *ang]))
    return newline.join(lines) + newline


def test_bvh_channel_order_is_intrinsic_in_file_order(tmp_path):
    rng = np.random.default_rng(0)
    ang = rng.uniform(-80, 80, size=(5, 3))
    root = rng.uniform(-50, 50, size=(5, 3))
    p = tmp_path / "two.bvh"
    p.write_text(_bvh_text(ang, root))
    m = load_bvh(p, unit="cm", drop_first=0)
    R = Rotation.from_euler("ZXY", ang, degrees=True).as_matrix()  # Rz @ Rx @ Ry
    a = root + np.einsum("fij,j->fi", R, [0.0, 10.0, 0.0])
    end = a + np.einsum("fij,fjk,k->fi", R, R, [5.0, 0.0, 0.0])
    assert m.names == ("hip", "a", "a_end")
    np.testing.assert_allclose(m.positions[:, 1], a / 100, atol=1e-6)
    np.testing.assert_allclose(m.positions[:, 2], end / 100, atol=1e-6)
    assert m.fps == pytest.approx(30.0, rel=1e-4)


def test_bvh_line_endings_gzip_and_fps_override(tmp_path):
    ang = np.zeros((3, 3))
    ang[:, 0] = [0.0, 10.0, 20.0]
    text = _bvh_text(ang, np.zeros((3, 3)), newline="\r\n")
    gz = tmp_path / "crlf.bvh.gz"
    gz.write_bytes(gzip.compress(text.encode()))
    plain = tmp_path / "lf.bvh"
    plain.write_text(text.replace("\r\n", "\n"))
    a = load_bvh(gz, fps=120, unit="cm", drop_first=0)
    b = load_bvh(plain, unit="cm", drop_first=0)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.fps == 120 and a.meta["header_fps"] == pytest.approx(30.0, rel=1e-4)


def test_bvh_errors_name_the_problem(tmp_path):
    with pytest.raises(InputFormatError, match="does not exist"):
        load_bvh(tmp_path / "missing.bvh")
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT hip\n{\n OFFSET 0 0\n")
    with pytest.raises(InputFormatError, match="not a BVH"):
        load_bvh(bad)
    bad.write_text(_bvh_text(np.zeros((2, 3)), np.zeros((2, 3))).replace("0.000000", "x", 1))
    with pytest.raises(InputFormatError, match="non-numeric"):
        load_bvh(bad)


def test_daz_excerpt_drops_the_tpose_and_is_in_metres():
    raw = parse_bvh(read_text(DATA / "07_07_first90.bvh.gz"))
    m = load_bvh(DATA / "07_07_first90.bvh.gz")
    assert len(raw.names) == 57 and raw.motion.shape == (90, 132)
    assert 1 <= m.meta["dropped_frames"] <= 6 and m.num_frames == 90 - m.meta["dropped_frames"]
    assert m.meta["unit"] == "cm"
    head, foot = m.positions[:, m.names.index("head")], m.positions[:, m.names.index("lFoot")]
    rise = head[:, 1] - foot[:, 1]
    assert np.all(rise > 1.0) and 1.2 < np.median(rise) < 1.5  # a 1.5 m character, centimetres read right
    # after the drop no frame jumps: steps of a 120 fps walk are a few cm
    step = np.linalg.norm(np.diff(m.positions, axis=0), axis=-1).max(axis=1)
    assert step.max() < 0.1


def test_ccbase_root_offset_adds_to_position_channels():
    m = load_bvh(DATA / "06_06_first60.bvh.gz")
    assert m.meta["dropped_frames"] == 0 and m.fps == pytest.approx(60.0, rel=1e-3)
    hip = m.positions[:, m.names.index("CC_Base_Hip")]
    toe = m.positions[:, m.names.index("CC_Base_L_ToeBase")]
    assert 0.9 < np.median(hip[:, 1] - toe[:, 1]) < 1.2  # OFFSET 105 cm + Yposition ~ -2 cm


def test_asf_amc_excerpt_bones_match_the_asf_and_amc2bvh():
    skel = parse_asf(read_text(DATA / "16.asf.gz"))
    assert skel.length_unit_m == pytest.approx(CMU_UNIT_M)
    m = load_asf_amc(DATA / "16.asf.gz", DATA / "16_15_first120.amc.gz")
    assert m.num_frames == 120 and m.fps == 120
    by_name = {b.name: b for b in skel.bones}
    # amc2bvh wrote the same subject's skeleton as BVH OFFSETs: independent parsers agree
    b = load_bvh(DATA / "16_02_first120.bvh.gz", fps=120)
    assert b.meta["unit"] == "cmu" and b.fps == 120
    for name in ("lfemur", "ltibia", "rfoot", "lhumerus", "rradius", "head"):
        i, ib = m.names.index(name), b.names.index(name)
        child = [k for k, p in enumerate(m.parents) if p == i][0]
        length = np.linalg.norm(m.positions[:, child] - m.positions[:, i], axis=-1)
        np.testing.assert_allclose(length, by_name[name].length * CMU_UNIT_M, rtol=1e-6)
        kid_b = [k for k, p in enumerate(b.parents) if p == ib][0]
        lb = np.linalg.norm(b.positions[:, kid_b] - b.positions[:, ib], axis=-1)
        np.testing.assert_allclose(lb, by_name[name].length * CMU_UNIT_M, rtol=1e-4)


def test_amc_walk_looks_like_a_walk():
    m = load_asf_amc(DATA / "16.asf.gz", DATA / "16_15_first120.amc.gz")
    P = m.positions
    root, head = P[:, m.names.index("root")], P[:, m.names.index("head")]
    assert np.all(head[:, 1] > root[:, 1] + 0.4)
    toes = P[:, [m.names.index("ltoes"), m.names.index("rtoes")]]
    assert -0.03 < toes[..., 1].min() < 0.08  # CMU's floor is y = 0
    # toes point where the body walks; knees bend forward (a wrong Euler convention breaks both)
    vel = np.diff(root[:, [0, 2]], axis=0)
    foot_dir = (P[:, m.names.index("ltoes")] - P[:, m.names.index("lfoot")])[:-1, [0, 2]]
    assert np.mean(np.sum(vel * foot_dir, axis=1) > 0) > 0.9
    hip, knee, ankle = (P[:, m.names.index(n)] for n in ("lfemur", "ltibia", "lfoot"))
    bend = knee - (hip + ankle) / 2
    assert np.mean(np.sum(bend[:-1, [0, 2]] * vel, axis=1) > 0) > 0.8


def test_amc_bone_missing_from_asf_is_reported(tmp_path):
    amc = tmp_path / "x.amc"
    amc.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nnosuchbone 1 2 3\n")
    with pytest.raises(InputFormatError, match="not in the ASF"):
        load_asf_amc(DATA / "16.asf.gz", amc)


def test_motion_kinds():
    assert motion_kind("salsa dance") == "dance"
    assert motion_kind("walk, veer left") == "walk"
    assert motion_kind("walk to run") == "run"
    assert motion_kind("playground - forward jumps, turn around") == "climb"
    assert motion_kind("basketball - forward dribble, 90-degree left turns") == "basketball"
    assert motion_kind("something new") == "other"


def _tiny_folder(root: Path) -> Path:
    """A miniature of the shared folder (three formats) with its own index.csv."""
    d = root / "mocap"
    (d / "asfamc" / "16").mkdir(parents=True)
    (d / "bvh_cgspeed_daz" / "07").mkdir(parents=True)
    (d / "bvh_amc2bvh" / "16").mkdir(parents=True)
    shutil.copy(DATA / "16.asf.gz", d / "asfamc/16/16.asf.gz")
    shutil.copy(DATA / "16_15_first120.amc.gz", d / "asfamc/16/16_15.amc.gz")
    shutil.copy(DATA / "07_07_first90.bvh.gz", d / "bvh_cgspeed_daz/07/07_07.bvh.gz")
    shutil.copy(DATA / "16_02_first120.bvh.gz", d / "bvh_amc2bvh/16/16_02.bvh.gz")
    cols = "file,folder,subject,trial,description,format,fps,tpose_first_frame,sha256_uncompressed"
    rows = [
        "asfamc/16/16.asf.gz,asfamc,16,,skeleton (ASF),ASF,,,a",
        "asfamc/16/16_15.amc.gz,asfamc,16,15,walk,AMC,120,no,b",
        "bvh_cgspeed_daz/07/07_07.bvh.gz,bvh_cgspeed_daz,7,7,walk,BVH,120,yes,c",
        'bvh_amc2bvh/16/16_02.bvh.gz,bvh_amc2bvh,16,2,"forward jump",BVH,120,no,d',
    ]
    (d / "index.csv").write_text("\n".join([cols, *rows]) + "\n")
    return d


def test_library_builds_resumes_and_splits(tmp_path):
    data = _tiny_folder(tmp_path)
    srcs = {s.name: s for s in discover_sources(data)}
    assert set(srcs) == {"16_15", "07_07", "16_02"}
    assert srcs["16_02"].fps == 120 and srcs["16_02"].unit == "cmu" and srcs["07_07"].drop_first == "auto+1"
    out = tmp_path / "cache"
    index = build_motion_cache(data, out, workers=1, val_subjects={7})
    assert not index["failed"] and len(index["clips"]) == 3
    assert {e["name"]: e["split"] for e in index["clips"]} == {
        "16_15": "train",
        "16_02": "train",
        "07_07": "val",
    }
    assert index["minutes"]["train"] == pytest.approx((120 + 120) / 120 / 60, rel=0.05)
    assert json.loads((out / "index.json").read_text())["stamp"] == index["stamp"]
    again = build_motion_cache(data, out, workers=1, val_subjects={7})
    assert all(e["skipped"] for e in again["clips"])
    val = load_motion_cache(out, "val")
    assert [c.meta["name"] for c in val] == ["07_07"]
    c = val[0]
    assert (
        c.fps == 30
        and c.local_rot.shape == (c.num_frames, 22, 3, 3)
        and c.pelvis_w.shape == (c.num_frames, 3)
    )
    assert c.meta["fps_source"] == 120 and c.meta["dropped_frames"] >= 1 and c.meta["kind"] == "walk"
    np.testing.assert_allclose(
        c.local_rot @ np.swapaxes(c.local_rot, -1, -2),
        np.eye(3).reshape(1, 1, 3, 3) + 0 * c.local_rot,
        atol=1e-5,
    )
    assert len(load_motion_cache(out, "all")) == 3


def test_library_two_workers_and_scan_without_index(tmp_path):
    data = _tiny_folder(tmp_path)
    (data / "index.csv").unlink()
    srcs = {s.name: s for s in discover_sources(data)}
    assert srcs["16_15"].loader == "amc" and srcs["07_07"].loader == "bvh"
    index = build_motion_cache(data, tmp_path / "c2", workers=2)
    assert len(index["clips"]) == 3 and not index["failed"]


def test_missing_cache_says_how_to_build(tmp_path):
    with pytest.raises(InputFormatError, match="build_motion_cache"):
        read_index(tmp_path)
    with pytest.raises(InputFormatError, match="split"):
        load_motion_cache(tmp_path, "holdout")


@pytest.mark.skipif(not (SHARED / "index.csv").is_file(), reason="shared mocap data not present")
def test_shared_folder_is_discovered_completely():
    srcs = discover_sources(SHARED)
    with open(SHARED / "index.csv", newline="") as f:  # a row per file: motions and ASF skeletons
        motions = [r for r in csv.DictReader(f) if r["format"] != "ASF"]
    assert len(srcs) == len(motions) >= 237  # 237 clips before the data grew to 58.9 min
    assert all(Path(s.path).is_file() and (s.loader != "amc" or Path(s.asf).is_file()) for s in srcs)
    salsa = [s for s in srcs if s.subject in (60, 61)]
    assert salsa and all(s.fps == 60 for s in salsa)
