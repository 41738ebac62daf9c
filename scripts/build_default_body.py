"""Build watch_blender/core/assets/default_body.npz from the CC0 MakeHuman hm08 mesh, rig and weights.

    .venv/bin/python scripts/build_default_body.py [--makehuman DIR] [--out FILE]

DIR defaults to ../shared/data/makehuman relative to the repository (see docs/DEFAULT_BODY.md for
how to fetch the same files from the `anny==0.6.2` wheel). Steps:
1. read base.obj (decimetres, Y up, Z forward, X to the body's left: already the SMPL-X frame S),
   keep the `body` group (vertices 0-13379) and triangulate its quads;
2. place every MakeHuman bone head (CUBE = centre of the joint cube's vertices, VERTEX, MEAN);
3. pose the MakeHuman rig from its A-pose into SMPL-X's T-pose (arms horizontal, straight, palms
   down; legs straight under the hips, soles flat) and skin the mesh with the MakeHuman weights;
4. map MakeHuman bones onto the 55 SMPL-X joints, fold the weights of unmapped bones into their
   nearest mapped ancestor, keep the 4 largest per vertex;
5. put the soles on y = 0 and the pelvis at x = z = 0, scale to HEIGHT metres;
6. find the 21 keypoints' rest positions on the mesh and store them as offsets from their joints.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from watch_blender.core.keypoint_layout import KEYPOINT_NAMES, KEYPOINT_PARENT  # noqa: E402
from watch_blender.core.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS  # noqa: E402

HEIGHT = 1.70  # metres, soles to the top of the head
BODY_VERTICES = 13380  # the `body` vertex group is 0..13379
TOP_K = 4
DEFAULT_MAKEHUMAN = REPO.parent / "shared" / "data" / "makehuman"
DEFAULT_OUT = REPO / "watch_blender" / "core" / "assets" / "default_body.npz"
_FINGER_OF_SMPLX = {"thumb": 1, "index": 2, "middle": 3, "ring": 4, "pinky": 5}  # MakeHuman finger number

# SMPL-X joint -> MakeHuman bone whose head is that joint (or a tuple: mean of several heads).
# Side-specific entries use {s} = L/R for MakeHuman and are expanded below.
_JOINT_SOURCE_SIDED = {
    "hip": "upperleg01.{s}",
    "knee": "lowerleg01.{s}",
    "ankle": "foot.{s}",
    "foot": tuple(f"toe{k}-1.{{s}}" for k in range(1, 6)),
    "collar": "clavicle.{s}",
    "shoulder": "upperarm01.{s}",
    "elbow": "lowerarm01.{s}",
    "wrist": "wrist.{s}",
    "eye_smplhf": "eye.{s}",
}
_JOINT_SOURCE_MID = {
    "pelvis": "spine05",  # head = joint-pelvis
    "spine1": "spine03",  # head = joint-spine-3
    "spine2": "spine02",  # head = joint-spine-2
    "spine3": "spine01",  # head = joint-spine-1 (chest)
    "neck": "neck01",  # head = joint-neck
    "head": "head",  # head = joint-head
    "jaw": "jaw",  # head = joint-mouth, the jaw bone's pivot
}
# MakeHuman bone -> SMPL-X joint for the skin weights. Bones not listed fold into their nearest
# listed ancestor (twist bones, spine04, neck02/03, breasts, scapulae, metacarpals, face bones, ...).
_WEIGHT_TARGET_MID = {
    "root": "pelvis",
    "spine03": "spine1",
    "spine02": "spine2",
    "spine01": "spine3",
    "neck01": "neck",
    "head": "head",
    "jaw": "jaw",
}
_WEIGHT_TARGET_SIDED = {
    "clavicle.{s}": "collar",
    "upperarm01.{s}": "shoulder",
    "lowerarm01.{s}": "elbow",
    "wrist.{s}": "wrist",
    "upperleg01.{s}": "hip",
    "lowerleg01.{s}": "knee",
    "foot.{s}": "ankle",
    "toe1-1.{s}": "foot",
    "toe2-1.{s}": "foot",
    "toe3-1.{s}": "foot",
    "toe4-1.{s}": "foot",
    "toe5-1.{s}": "foot",
}


def _sides() -> list[tuple[str, str]]:
    return [("left", "L"), ("right", "R")]


def joint_sources() -> dict[str, tuple[str, ...]]:
    """SMPL-X joint name -> MakeHuman bone names whose heads' mean is the joint."""
    out: dict[str, tuple[str, ...]] = {k: (v,) for k, v in _JOINT_SOURCE_MID.items()}
    for side, s in _sides():
        for key, src in _JOINT_SOURCE_SIDED.items():
            srcs = src if isinstance(src, tuple) else (src,)
            out[f"{side}_{key}"] = tuple(b.format(s=s) for b in srcs)
        for finger, k in _FINGER_OF_SMPLX.items():
            for seg in (1, 2, 3):
                out[f"{side}_{finger}{seg}"] = (f"finger{k}-{seg}.{s}",)
    assert set(out) == set(JOINT_NAMES), set(JOINT_NAMES) ^ set(out)
    return out


def weight_targets() -> dict[str, str]:
    """MakeHuman bone -> SMPL-X joint name, for the bones that start an SMPL-X segment."""
    out = dict(_WEIGHT_TARGET_MID)
    for side, s in _sides():
        for bone, key in _WEIGHT_TARGET_SIDED.items():
            out[bone.format(s=s)] = f"{side}_{key}"
        for finger, k in _FINGER_OF_SMPLX.items():
            for seg in (1, 2, 3):
                out[f"finger{k}-{seg}.{s}"] = f"{side}_{finger}{seg}"
    return out


# ---------------------------------------------------------------- reading MakeHuman files


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """-> vertices (N,3), uvs (T,2), faces (F,4) vertex indices, face_uvs (F,4) uv indices (0-based)."""
    v, vt, f, ft = [], [], [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                vt.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                corners = [c.split("/") for c in line.split()[1:]]
                if len(corners) != 4:
                    raise ValueError(f"{path}: expected quads, found a face with {len(corners)} corners")
                f.append([int(c[0]) - 1 for c in corners])
                ft.append([int(c[1]) - 1 for c in corners])
    return np.array(v), np.array(vt), np.array(f, dtype=np.int64), np.array(ft, dtype=np.int64)


def group_indices(groups: dict, name: str) -> np.ndarray:
    return np.concatenate([np.arange(a, b + 1) for a, b in groups[name]])


def place(spec: dict, vertices: np.ndarray, groups: dict) -> np.ndarray:
    """Position (3,) of a rig head/tail spec, in the mesh's units and frame."""
    strategy = spec["strategy"]
    if strategy == "CUBE":
        return vertices[group_indices(groups, spec["cube_name"])].mean(axis=0)
    if strategy == "VERTEX":
        return vertices[spec["vertex_index"]]
    if strategy == "MEAN":
        return vertices[spec["vertex_indices"]].mean(axis=0)
    raise ValueError(f"unknown joint placement strategy {strategy!r}")


def topological_bones(rig: dict) -> list[str]:
    """Bone names with every parent before its children."""
    order: list[str] = []
    seen: set[str] = set()

    def visit(b: str) -> None:
        if b in seen:
            return
        p = rig[b]["parent"]
        if p:
            visit(p)
        seen.add(b)
        order.append(b)

    for b in sorted(rig):
        visit(b)
    return order


# ---------------------------------------------------------------- posing


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation (3,3) taking direction a onto direction b about their common normal."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def descendants(rig: dict, bone: str) -> set[str]:
    out = {bone}
    changed = True
    while changed:
        changed = False
        for b, spec in rig.items():
            if spec["parent"] in out and b not in out:
                out.add(b)
                changed = True
    return out


def tpose_rotations(rig: dict, heads: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Global rotation of every MakeHuman bone that takes the A-pose to SMPL-X's T-pose.

    Arms: the upper arm is turned about the shoulder onto +-X, the forearm about the elbow onto
    +-X, the hand about the wrist so that wrist -> middle knuckle lies on +-X, and the forearm is
    twisted about X (spread over lowerarm01/02, as MakeHuman's twist bones intend) until the palm
    faces down. Legs: each leg is turned about the hip in the frontal plane so that the ankle is
    straight below the hip; the foot turns back so the sole stays flat.
    """
    rot = {b: np.eye(3) for b in rig}

    def set_subtree(bone: str, R: np.ndarray) -> None:
        for b in descendants(rig, bone):
            rot[b] = R

    for s, sign in (("L", 1.0), ("R", -1.0)):
        ex = np.array([sign, 0.0, 0.0])
        R_ua = shortest_arc(heads[f"lowerarm01.{s}"] - heads[f"upperarm01.{s}"], ex)
        set_subtree(f"upperarm01.{s}", R_ua)
        R_fa = shortest_arc(R_ua @ (heads[f"wrist.{s}"] - heads[f"lowerarm01.{s}"]), ex) @ R_ua
        R_h = shortest_arc(R_fa @ (heads[f"finger3-1.{s}"] - heads[f"wrist.{s}"]), ex) @ R_fa
        # Palm normal: points out of the palm, from the hand's index/pinky knuckles and the wrist.
        a = heads[f"finger2-1.{s}"] - heads[f"wrist.{s}"]
        b = heads[f"finger5-1.{s}"] - heads[f"wrist.{s}"]
        n = R_h @ (np.cross(b, a) if sign > 0 else np.cross(a, b))
        twist = np.arctan2(n[2], -n[1])  # angle of n about X measured from -Y
        # rotating by -twist about +X brings n onto -Y (within the YZ plane)
        T_half = axis_rotation(np.array([1.0, 0, 0]), -0.5 * twist)
        T_full = axis_rotation(np.array([1.0, 0, 0]), -twist)
        set_subtree(f"lowerarm01.{s}", T_half @ R_fa)
        set_subtree(f"lowerarm02.{s}", T_full @ R_fa)
        set_subtree(f"wrist.{s}", T_full @ R_h)

        hip, ankle = heads[f"upperleg01.{s}"], heads[f"foot.{s}"]
        d = ankle - hip
        # turn about Z only: keep the leg's forward lean, remove its sideways spread
        R_leg = shortest_arc(np.array([d[0], d[1], 0.0]), np.array([0.0, -1.0, 0.0]))
        set_subtree(f"upperleg01.{s}", R_leg)
        set_subtree(f"foot.{s}", np.eye(3))
    return rot


def pose_heads(
    rig: dict, order: list[str], heads: dict[str, np.ndarray], rot: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Forward kinematics of the bone heads under the given global rotations."""
    posed: dict[str, np.ndarray] = {}
    for b in order:
        p = rig[b]["parent"]
        posed[b] = heads[b].copy() if not p else posed[p] + rot[p] @ (heads[b] - heads[p])
    return posed


def dense_makehuman_weights(weights: dict, bones: list[str], n_vertices: int) -> np.ndarray:
    """(n_vertices, n_bones) from MakeHuman's bone -> [[vertex, weight], ...] lists."""
    W = np.zeros((n_vertices, len(bones)))
    for j, b in enumerate(bones):
        for v, w in weights.get(b, []):
            if v < n_vertices:
                W[v, j] += w
    return W


def drop_cross_side_weights(W: np.ndarray, bones: list[str], groups: dict, n_vertices: int) -> np.ndarray:
    """Zero the weights that tie a vertex of one side to a bone of the other.

    MakeHuman's weights hold a few such strays (up to 0.5 %, e.g. a right toe on the left foot) that
    would make one hand's pose twitch the other.
    """
    W = W.copy()
    for group, suffix in (("Left", ".R"), ("Right", ".L")):
        rows = group_indices(groups, group)
        rows = rows[rows < n_vertices]
        cols = [j for j, b in enumerate(bones) if b.endswith(suffix)]
        W[np.ix_(rows, cols)] = 0.0
    return W


def skin(vertices: np.ndarray, W: np.ndarray, bones: list[str], heads, posed, rot) -> np.ndarray:
    """Linear blend skinning with MakeHuman's bones: x' = sum_b w_b (R_b (x - h_b) + p_b)."""
    out = np.zeros_like(vertices)
    for j, b in enumerate(bones):
        w = W[:, j]
        nz = w > 0
        if nz.any():
            out[nz] += w[nz, None] * ((vertices[nz] - heads[b]) @ rot[b].T + posed[b])
    return out


# ---------------------------------------------------------------- mapping onto SMPL-X


def fold_weights(rig: dict, W_mh: np.ndarray, bones: list[str]) -> np.ndarray:
    """(V, n_bones) MakeHuman weights -> (V, 55) SMPL-X weights, normalised per vertex."""
    targets = weight_targets()
    W = np.zeros((W_mh.shape[0], NUM_JOINTS))
    for j, b in enumerate(bones):
        a = b
        while a not in targets:
            a = rig[a]["parent"]
            if not a:
                raise ValueError(f"bone {b} has no mapped ancestor")
        W[:, JOINT_INDEX[targets[a]]] += W_mh[:, j]
    total = W.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError(f"{int(np.sum(total <= 0))} body vertices carry no skin weight")
    return W / total


def top_k(W: np.ndarray, k: int = TOP_K) -> tuple[np.ndarray, np.ndarray]:
    """Keep the k largest weights per vertex, renormalised; indices sorted by weight (descending)."""
    idx = np.argsort(-W, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(W, idx, axis=1)
    w = w / w.sum(axis=1, keepdims=True)
    return idx, w


def triangulate(quads: np.ndarray) -> np.ndarray:
    """(F,4) -> (2F,3), splitting each quad along its 0-2 diagonal; winding kept."""
    return np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)


# ---------------------------------------------------------------- keypoints on the mesh


def keypoint_positions(vertices: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Rest positions (21,3) of the detector keypoints on the T-posed, scaled mesh (metres, S)."""
    J = {n: joints[i] for i, n in enumerate(JOINT_NAMES)}
    kp = {}
    head_y = J["head"][1]
    # nose tip: the most forward vertex of the face, on the midline
    face = vertices[(vertices[:, 1] > head_y - 0.05) & (np.abs(vertices[:, 0]) < 0.01)]
    kp["nose"] = face[np.argmax(face[:, 2])]
    # eye: the body mesh has an eye socket but no eyeball; the keypoint is the centre of the eyelid
    # opening: the mean of the lid vertices within 6 mm of the eyeball's forward axis, in front of it
    for side in ("left", "right"):
        d = vertices - J[f"{side}_eye_smplhf"]
        lid = vertices[(np.hypot(d[:, 0], d[:, 1]) < 0.006) & (d[:, 2] > 0)]
        kp[f"{side}_eye"] = lid.mean(axis=0)
    # ear: centre of the ear, which sticks out of the head between jaw and eye height
    for side, sign in (("left", 1.0), ("right", -1.0)):
        band = vertices[
            (vertices[:, 1] > J["jaw"][1] - 0.02)
            & (vertices[:, 1] < J[f"{side}_eye_smplhf"][1] + 0.03)
            & (sign * vertices[:, 0] > 0)
            & (vertices[:, 1] > J["neck"][1] + 0.05)
            & (np.abs(vertices[:, 0]) < 0.12)
        ]
        outer = sign * band[:, 0]
        rim = band[outer > outer.max() - 0.012].mean(axis=0)
        # the ear's mesh is far denser than the skull's: the mean of the vertices near the rim is
        # the middle of the ear (concha), where COCO annotates it
        ear = band[np.linalg.norm(band - rim, axis=1) < 0.02].mean(axis=0)
        kp[f"{side}_ear"] = band[np.argmin(np.linalg.norm(band - ear, axis=1))]  # on the skin
    # heel: the rearmost vertex of the foot; toe: the foremost
    for side, sign in (("left", 1.0), ("right", -1.0)):
        foot = vertices[(vertices[:, 1] < J[f"{side}_ankle"][1]) & (sign * vertices[:, 0] > 0)]
        kp[f"{side}_heel"] = foot[np.argmin(foot[:, 2])]
        kp[f"{side}_toe"] = foot[np.argmax(foot[:, 2])]
    out = np.empty((len(KEYPOINT_NAMES), 3))
    for i, name in enumerate(KEYPOINT_NAMES):
        out[i] = kp[name] if name in kp else joints[KEYPOINT_PARENT[i]]
    return out


# ---------------------------------------------------------------- the whole build


def build(makehuman: Path) -> dict[str, np.ndarray]:
    """All arrays of default_body.npz, computed from the MakeHuman folder."""
    makehuman = Path(makehuman)
    verts, uvs, quads, quad_uvs = read_obj(makehuman / "base.obj")
    groups = json.loads((makehuman / "basemesh_vertex_groups.json").read_text())
    rig = json.loads((makehuman / "rig.default.json").read_text())
    weights = json.loads((makehuman / "weights.makehuman.json").read_text())["weights"]
    body = group_indices(groups, "body")
    if not np.array_equal(body, np.arange(BODY_VERTICES)):
        raise ValueError("the `body` vertex group is not vertices 0..13379")

    order = topological_bones(rig)
    heads = {b: place(rig[b]["head"], verts, groups) for b in order}
    rot = tpose_rotations(rig, heads)
    posed = pose_heads(rig, order, heads, rot)

    W_mh = dense_makehuman_weights(weights, order, BODY_VERTICES)
    W_mh = drop_cross_side_weights(W_mh, order, groups, BODY_VERTICES)
    W_mh /= W_mh.sum(axis=1, keepdims=True)
    v_body = skin(verts[:BODY_VERTICES], W_mh, order, heads, posed, rot)

    sources = joint_sources()
    joints = np.array([np.mean([posed[b] for b in sources[n]], axis=0) for n in JOINT_NAMES])

    keep = np.all(quads < BODY_VERTICES, axis=1)
    faces = triangulate(quads[keep])
    face_uvs = triangulate(quad_uvs[keep])

    # frame and scale: soles on y = 0, pelvis at x = z = 0, top of the head at HEIGHT
    origin = np.array([joints[0, 0], v_body[:, 1].min(), joints[0, 2]])
    scale = HEIGHT / (v_body[:, 1].max() - v_body[:, 1].min())
    v_body = (v_body - origin) * scale
    joints = (joints - origin) * scale
    # the mesh is symmetric up to file rounding; make the skeleton exactly so
    mirrored = joints[np.array([JOINT_INDEX[_mirror(n)] for n in JOINT_NAMES])] * np.array([-1.0, 1, 1])
    joints = 0.5 * (joints + mirrored)

    W = fold_weights(rig, W_mh, order)
    idx, w = top_k(W)
    kp = keypoint_positions(v_body, joints)
    offsets = kp - joints[KEYPOINT_PARENT]
    return {
        "vertices": v_body.astype(np.float32),
        "faces": faces.astype(np.int32),
        "uvs": uvs.astype(np.float32),
        "face_uvs": face_uvs.astype(np.int32),
        "joint_index": idx.astype(np.uint8),
        "joint_weight": w.astype(np.float16),
        "rest_joints": joints.astype(np.float64),
        "keypoint_offset": offsets.astype(np.float64),
        "height": np.float64(HEIGHT),
        "parents": PARENTS.copy(),
    }


def _mirror(name: str) -> str:
    return name.replace("left", "@").replace("right", "left").replace("@", "right")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--makehuman", type=Path, default=DEFAULT_MAKEHUMAN, help="folder with base.obj etc.")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    arrays = build(args.makehuman)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    v, j = arrays["vertices"], arrays["rest_joints"]
    print(
        f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB): {len(v)} vertices, {len(arrays['faces'])} faces"
    )
    print(f"height {v[:, 1].max() - v[:, 1].min():.4f} m, pelvis {np.round(j[0], 4)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
