"""A user-supplied SMPL-X model file (.npz): rest joints for given betas, and posed vertices.

The file stays on the user's disk (its licence forbids bundling it). Only plain arrays are read
(no pickles): v_template (V,3), shapedirs (V,3,B>=10), posedirs (V,3,P) or (V*3,P) or (P,V*3) with
P = 54*9, J_regressor (55,V), weights (V,55), kintree_table (2,55), f (F,3).

Frames: everything is in the model's own frame, which for SMPL-X files is S (Y up, Z forward,
X to the body's left) with the pelvis near the origin, *not* the default skeleton's convention of
soles on y = 0. ``vertices(..., root_position)`` places the pelvis joint at ``root_position``, as
core.skeleton.forward_kinematics does, so the two bodies are interchangeable under one root
trajectory; to stand a shaped SMPL-X body on the ground, lift it by -min(vertices[..., 1]).

The steps follow the published SMPL-X model (shape blend, joint regression, pose blend, LBS), one
function each below.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ModelFileError
from .skeleton import NUM_BODY_JOINTS, NUM_JOINTS, PARENTS, forward_kinematics
from .skinning import lbs_dense

NUM_BETAS = 10
_EXPECTED = (
    "an SMPL-X model .npz (e.g. SMPLX_NEUTRAL.npz from https://smpl-x.is.tue.mpg.de, 'SMPL-X v1.1 NPZ') "
    "with v_template, shapedirs, posedirs, J_regressor, weights, kintree_table and f"
)
REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


@dataclass(frozen=True)
class SmplxModel:
    """Arrays of an SMPL-X model, float64, already checked.

    v_template (V,3), shapedirs (V,3,10), posedirs (V,3,P) float32 with P = (J-1)*9,
    J_regressor (J,V), weights (V,J), faces (F,3) int64, source: the file it came from.
    """

    v_template: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray
    J_regressor: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    source: str = ""

    @property
    def num_betas(self) -> int:
        return self.shapedirs.shape[-1]

    def rest_joints(self, betas: np.ndarray | None = None) -> np.ndarray:
        """(55,3) rest joint positions for shape ``betas`` (up to 10 values; None = mean shape)."""
        return regress_joints(self.J_regressor, self.shaped_vertices(betas))

    def shaped_vertices(self, betas: np.ndarray | None = None) -> np.ndarray:
        """(V,3) rest (T-pose) vertices of shape ``betas``."""
        return shape_blend(self.v_template, self.shapedirs, self._betas(betas))

    def vertices(
        self, betas: np.ndarray | None, local_rot: np.ndarray, root_position: np.ndarray
    ) -> np.ndarray:
        """Posed vertices (...,V,3).

        local_rot (...,55,3,3) or (...,22,3,3) (hands, jaw and eyes then stay at rest), as in
        core.skeleton.forward_kinematics; root_position (...,3) is where the pelvis joint lands.
        """
        local_rot = pad_to_all_joints(local_rot)
        v_shaped = self.shaped_vertices(betas)
        rest = regress_joints(self.J_regressor, v_shaped)
        v_posed = v_shaped + pose_blend(self.posedirs, local_rot)
        g, p = forward_kinematics(local_rot, rest, root_position)
        return lbs_dense(v_posed, rest, g, p, self.weights)

    def _betas(self, betas: np.ndarray | None) -> np.ndarray:
        b = np.zeros(self.num_betas)
        if betas is None:
            return b
        betas = np.asarray(betas, dtype=np.float64).reshape(-1)
        if len(betas) > self.num_betas:
            raise ValueError(
                f"{len(betas)} betas given but the model {self.source} has {self.num_betas} shape directions"
            )
        b[: len(betas)] = betas
        return b


def shape_blend(v_template: np.ndarray, shapedirs: np.ndarray, betas: np.ndarray) -> np.ndarray:
    """v_template (V,3) + shapedirs (V,3,B) @ betas (B,) -> (V,3)."""
    return v_template + np.einsum("vcb,b->vc", shapedirs, betas)


def regress_joints(J_regressor: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """J_regressor (J,V) @ vertices (...,V,3) -> (...,J,3)."""
    return np.einsum("jv,...vc->...jc", J_regressor, vertices)


def pose_feature(local_rot: np.ndarray) -> np.ndarray:
    """(...,55,3,3) -> (...,54*9): (R_j - I) of every joint but the root, flattened row-major."""
    R = np.asarray(local_rot, dtype=np.float64)[..., 1:, :, :]
    return (R - np.eye(3)).reshape(R.shape[:-3] + (-1,))


def pose_blend(posedirs: np.ndarray, local_rot: np.ndarray) -> np.ndarray:
    """Pose-dependent corrective offsets (...,V,3): posedirs (V,3,P) @ pose_feature(local_rot)."""
    return np.einsum("vcp,...p->...vc", posedirs, pose_feature(local_rot))


def pad_to_all_joints(local_rot: np.ndarray) -> np.ndarray:
    """(...,22,3,3) body rotations -> (...,55,3,3) with identity for jaw, eyes and fingers."""
    local_rot = np.asarray(local_rot, dtype=np.float64)
    J = local_rot.shape[-3]
    if J == NUM_JOINTS:
        return local_rot
    if J != NUM_BODY_JOINTS:
        raise ValueError(f"local_rot must have {NUM_BODY_JOINTS} or {NUM_JOINTS} joints, got {J}")
    out = np.broadcast_to(np.eye(3), local_rot.shape[:-3] + (NUM_JOINTS, 3, 3)).copy()
    out[..., :J, :, :] = local_rot
    return out


# ---------------------------------------------------------------- loading and checking


def _fail(path: Path, what: str) -> ModelFileError:
    return ModelFileError(f"{path} is not a usable SMPL-X model file: {what}. Expected {_EXPECTED}.")


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ModelFileError(f"SMPL-X model file {path} does not exist. Choose {_EXPECTED}.")
    if not zipfile.is_zipfile(path):
        hint = " (.pkl models must be converted to .npz first)" if path.suffix == ".pkl" else ""
        raise _fail(path, f"it is not an .npz archive{hint}")
    from .npz_limits import GiB, MemberSpec, check_npz

    # the members that are read, checked before any is decompressed (an SMPL-X posedirs is 120 MB)
    spec = MemberSpec(None, "fiubU", GiB // 2, ranks=(1, 2, 3), max_side=1_000_000)
    check_npz(
        str(path), dict.fromkeys(REQUIRED_KEYS, spec), ModelFileError, what="SMPL-X model file",
        only=set(REQUIRED_KEYS),
    )  # fmt: skip
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in REQUIRED_KEYS if k not in z.files]
            if missing:
                raise _fail(
                    path,
                    f"key(s) {', '.join(missing)} missing (found: {', '.join(sorted(z.files)) or 'none'})",
                )
            return {k: z[k] for k in REQUIRED_KEYS}
    except ModelFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise _fail(path, f"it could not be read ({exc})") from exc


def _numeric(path: Path, key: str, a: np.ndarray) -> np.ndarray:
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise _fail(path, f"{key} has dtype {a.dtype}, expected numbers")
    return a


def _shape_error(path: Path, key: str, a: np.ndarray, expected: str) -> ModelFileError:
    return _fail(path, f"{key} has shape {a.shape}, expected {expected}")


def _check_posedirs(path: Path, a: np.ndarray, V: int) -> np.ndarray:
    P = (NUM_JOINTS - 1) * 9
    if a.shape == (V, 3, P):
        return a
    if a.shape == (V * 3, P):
        return a.reshape(V, 3, P)
    if a.shape == (P, V * 3):
        return a.T.reshape(V, 3, P)
    raise _shape_error(path, "posedirs", a, f"({V}, 3, {P}), ({V * 3}, {P}) or ({P}, {V * 3})")


def _check_kintree(path: Path, a: np.ndarray) -> None:
    if a.ndim != 2 or a.shape[0] != 2:
        raise _shape_error(path, "kintree_table", a, f"(2, {NUM_JOINTS})")
    if a.shape[1] != NUM_JOINTS:
        raise _fail(
            path, f"kintree_table has {a.shape[1]} joints, expected {NUM_JOINTS} (SMPL-X, not SMPL or SMPL+H)"
        )
    parents = a[0].astype(np.int64)
    # SMPL-X files store the root's parent as -1 or as uint32 4294967295
    parents[0] = -1 if parents[0] in (-1, 2**32 - 1) else parents[0]
    if not np.array_equal(a[1].astype(np.int64), np.arange(NUM_JOINTS)) or not np.array_equal(
        parents, PARENTS
    ):
        bad = np.nonzero(parents != PARENTS)[0]
        where = f" (first mismatch at joint {int(bad[0])})" if len(bad) else ""
        raise _fail(path, f"kintree_table does not match the SMPL-X joint hierarchy{where}")


def load_smplx_model(path: str | Path) -> SmplxModel:
    """Read and check an SMPL-X .npz; raises core.errors.ModelFileError naming what is wrong."""
    path = Path(path)
    a = {k: _numeric(path, k, v) for k, v in _read_arrays(path).items()}
    vt = a["v_template"]
    if vt.ndim != 2 or vt.shape[1] != 3 or vt.shape[0] < 1:
        raise _shape_error(path, "v_template", vt, "(V, 3)")
    V = vt.shape[0]
    _check_kintree(path, a["kintree_table"])  # first: a SMPL or SMPL+H file is told so by name
    sd = a["shapedirs"]
    if sd.ndim != 3 or sd.shape[:2] != (V, 3) or sd.shape[2] < NUM_BETAS:
        raise _shape_error(path, "shapedirs", sd, f"({V}, 3, B) with B >= {NUM_BETAS}")
    posedirs = _check_posedirs(path, a["posedirs"], V)
    jr = a["J_regressor"]
    if jr.shape != (NUM_JOINTS, V):
        raise _shape_error(path, "J_regressor", jr, f"({NUM_JOINTS}, {V})")
    w = a["weights"]
    if w.shape != (V, NUM_JOINTS):
        raise _shape_error(path, "weights", w, f"({V}, {NUM_JOINTS})")
    f = a["f"]
    if f.ndim != 2 or f.shape[1] != 3:
        raise _shape_error(path, "f", f, "(F, 3)")
    if f.size and (f.min() < 0 or f.max() >= V):
        raise _fail(path, f"f refers to vertex {int(f.max())} but v_template has {V} vertices")
    return SmplxModel(
        v_template=vt.astype(np.float64),
        # the first 10 directions are the body shape (later ones, where present, are more shape
        # components or the expression space, which this project does not use)
        shapedirs=sd[:, :, :NUM_BETAS].astype(np.float64),
        posedirs=posedirs.astype(np.float32),  # (V,3,486): float32 halves ~120 MB for a real model
        J_regressor=jr.astype(np.float64),
        weights=w.astype(np.float64),
        faces=f.astype(np.int64),
        source=str(path),
    )
