"""SMPL-X model loading and posing, on small synthetic model files made here (never a real model)."""

from __future__ import annotations

import numpy as np
import pytest

from watch_blender.core.body_model import load_smplx_model, pad_to_all_joints
from watch_blender.core.errors import ModelFileError
from watch_blender.core.geometry import axis_angle_to_matrix
from watch_blender.core.skeleton import NUM_JOINTS, PARENTS

V = 240
P = (NUM_JOINTS - 1) * 9


def synthetic_arrays(seed: int = 0, n_shape: int = 16) -> dict[str, np.ndarray]:
    """A random but well-formed SMPL-X-like model with V vertices, laid out as real files are."""
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=0.3, size=(V, 3))
    # each joint is a convex combination of 4 vertices (rows of J_regressor sum to 1)
    jr = np.zeros((NUM_JOINTS, V))
    for j in range(NUM_JOINTS):
        cols = rng.choice(V, 4, replace=False)
        jr[j, cols] = rng.dirichlet(np.ones(4))
    w = np.zeros((V, NUM_JOINTS))
    for i in range(V):
        cols = rng.choice(NUM_JOINTS, 3, replace=False)
        w[i, cols] = rng.dirichlet(np.ones(3))
    kintree = np.stack([PARENTS, np.arange(NUM_JOINTS)]).astype(np.uint32)  # root parent = 2**32 - 1
    return {
        "v_template": v,
        "shapedirs": rng.normal(scale=0.02, size=(V, 3, n_shape)),
        "posedirs": rng.normal(scale=0.01, size=(V, 3, P)),
        "J_regressor": jr,
        "weights": w,
        "kintree_table": kintree,
        "f": rng.integers(0, V, size=(300, 3)).astype(np.uint32),
        "vt": rng.random((V, 2)),  # extra keys (as in real files) are ignored
    }


def write(tmp_path, arrays, name="model.npz"):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def reference_vertices(a, betas, local_rot, root_position):
    """SMPL-X's LBS written the classic way (4x4 relative transforms), independent of core."""
    nb = len(betas)
    v_shaped = a["v_template"] + a["shapedirs"][:, :, :nb] @ betas
    J = a["J_regressor"] @ v_shaped
    feat = (local_rot[1:] - np.eye(3)).reshape(-1)
    v_posed = v_shaped + a["posedirs"] @ feat
    G = np.zeros((NUM_JOINTS, 4, 4))
    for j in range(NUM_JOINTS):
        T = np.eye(4)
        T[:3, :3] = local_rot[j]
        T[:3, 3] = J[j] - (J[PARENTS[j]] if j else 0)
        G[j] = T if j == 0 else G[PARENTS[j]] @ T
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], J)  # remove the rest joint position
    Tv = np.einsum("vj,jab->vab", a["weights"], A)
    out = np.einsum("vab,vb->va", Tv[:, :3, :3], v_posed) + Tv[:, :3, 3]
    return out + (root_position - J[0])  # transl = root_position - J0 puts the pelvis there


@pytest.fixture
def model_file(tmp_path):
    arrays = synthetic_arrays()
    return write(tmp_path, arrays), arrays


def test_rest_joints_regress_shaped_template(model_file):
    path, a = model_file
    m = load_smplx_model(path)
    betas = np.linspace(-2, 2, 10)
    expected = a["J_regressor"] @ (a["v_template"] + np.tensordot(a["shapedirs"][:, :, :10], betas, axes=1))
    np.testing.assert_allclose(m.rest_joints(betas), expected, atol=1e-12)
    assert m.rest_joints(betas).shape == (NUM_JOINTS, 3)
    np.testing.assert_allclose(m.rest_joints(), a["J_regressor"] @ a["v_template"], atol=1e-12)
    # fewer betas are zero-padded
    np.testing.assert_allclose(m.rest_joints(betas[:3]), m.rest_joints(np.r_[betas[:3], np.zeros(7)]))
    with pytest.raises(ValueError, match="11 betas"):
        m.rest_joints(np.zeros(11))


def test_zero_pose_gives_shaped_template(model_file):
    path, a = model_file
    m = load_smplx_model(path)
    betas = np.random.default_rng(5).normal(size=10)
    shaped = a["v_template"] + a["shapedirs"][:, :, :10] @ betas
    J0 = m.rest_joints(betas)[0]
    rest = np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3))
    np.testing.assert_allclose(m.vertices(betas, rest, J0), shaped, atol=1e-9)
    shift = np.array([0.4, 1.2, -3.0])
    np.testing.assert_allclose(m.vertices(betas, rest, J0 + shift), shaped + shift, atol=1e-9)


def test_posed_vertices_match_reference(model_file):
    path, a = model_file
    m = load_smplx_model(path)
    rng = np.random.default_rng(7)
    betas = rng.normal(size=10)
    R = axis_angle_to_matrix(rng.normal(scale=0.6, size=(3, NUM_JOINTS, 3)))
    root = rng.normal(size=(3, 3))
    out = m.vertices(betas, R, root)
    assert out.shape == (3, V, 3)
    for t in range(3):
        np.testing.assert_allclose(out[t], reference_vertices(a, betas, R[t], root[t]), atol=1e-6)


def test_22_joint_pose_keeps_hands_at_rest(model_file):
    path, _ = model_file
    m = load_smplx_model(path)
    rng = np.random.default_rng(2)
    R22 = axis_angle_to_matrix(rng.normal(scale=0.5, size=(22, 3)))
    R55 = pad_to_all_joints(R22)
    np.testing.assert_array_equal(R55[22:], np.broadcast_to(np.eye(3), (33, 3, 3)))
    np.testing.assert_allclose(m.vertices(None, R22, np.zeros(3)), m.vertices(None, R55, np.zeros(3)))


@pytest.mark.parametrize("layout", ["V3P", "V*3,P", "P,V*3"])
def test_posedirs_layouts_agree(tmp_path, layout):
    a = synthetic_arrays()
    pd = a["posedirs"]
    a["posedirs"] = {"V3P": pd, "V*3,P": pd.reshape(V * 3, P), "P,V*3": pd.reshape(V * 3, P).T}[layout]
    m = load_smplx_model(write(tmp_path, a))
    np.testing.assert_allclose(m.posedirs, pd, atol=1e-7)


# ---------------------------------------------------------------- bad files


@pytest.mark.parametrize(
    "key", ["v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f"]
)
def test_missing_key_is_named(tmp_path, key):
    a = synthetic_arrays()
    del a[key]
    with pytest.raises(ModelFileError, match=rf"{key}.*missing") as e:
        load_smplx_model(write(tmp_path, a))
    assert "SMPL-X" in str(e.value) and "model.npz" in str(e.value)


@pytest.mark.parametrize(
    "key, bad",
    [
        ("v_template", np.zeros((V, 2))),
        ("shapedirs", np.zeros((V, 3, 5))),
        ("shapedirs", np.zeros((V + 1, 3, 10))),
        ("posedirs", np.zeros((V, 3, 100))),
        ("J_regressor", np.zeros((NUM_JOINTS, V + 3))),
        ("weights", np.zeros((V, 54))),
        ("f", np.zeros((10, 4), dtype=np.int32)),
    ],
)
def test_wrong_shape_is_named(tmp_path, key, bad):
    a = synthetic_arrays()
    a[key] = bad
    with pytest.raises(ModelFileError, match=rf"{key} has shape"):
        load_smplx_model(write(tmp_path, a))


def test_smpl_joint_count_rejected(tmp_path):
    a = synthetic_arrays()
    a["kintree_table"] = np.stack([np.r_[-1, np.zeros(23)], np.arange(24)]).astype(np.int64)
    with pytest.raises(ModelFileError, match="24 joints, expected 55"):
        load_smplx_model(write(tmp_path, a))


def test_wrong_hierarchy_rejected(tmp_path):
    a = synthetic_arrays()
    kt = a["kintree_table"].astype(np.int64)
    kt[0, 0] = -1
    kt[0, 18] = 17  # left_elbow hung on the right shoulder
    a["kintree_table"] = kt
    with pytest.raises(ModelFileError, match="hierarchy.*joint 18"):
        load_smplx_model(write(tmp_path, a))


def test_face_index_out_of_range(tmp_path):
    a = synthetic_arrays()
    a["f"][0, 0] = V
    with pytest.raises(ModelFileError, match="f refers to vertex"):
        load_smplx_model(write(tmp_path, a))


def test_not_a_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        load_smplx_model(tmp_path / "nope.npz")
    junk = tmp_path / "SMPLX_NEUTRAL.pkl"
    junk.write_bytes(b"\x80\x04not an npz")
    with pytest.raises(ModelFileError, match=r"not an \.npz.*\.pkl"):
        load_smplx_model(junk)
    text = write(tmp_path, {"v_template": np.array(["a", "b"])})
    with pytest.raises(ModelFileError, match="missing"):
        load_smplx_model(text)
    a = synthetic_arrays()
    a["weights"] = np.full((V, NUM_JOINTS), "x")
    with pytest.raises(ModelFileError, match="weights has dtype"):
        load_smplx_model(write(tmp_path, a, "strings.npz"))
