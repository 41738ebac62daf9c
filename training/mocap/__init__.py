"""Motion capture for training: loaders (BVH, CMU ASF/AMC, AMASS .npz), retargeting onto the
SMPL-X body skeleton in W at 30 fps, and the cached motion library split by subject.
See docs/MOTION_DATA.md."""

from .amass_npz import load_amass_npz
from .asf_amc import load_asf_amc
from .bvh import load_bvh
from .clip import Clip
from .library import (
    SPLITS,
    TEST_SUBJECTS,
    VAL_SUBJECTS,
    build_motion_cache,
    load_motion_cache,
    motion_kind,
    read_index,
)
from .retarget import RetargetResult, retarget
from .source import SourceMotion

__all__ = [
    "Clip", "RetargetResult", "SPLITS", "SourceMotion", "TEST_SUBJECTS", "VAL_SUBJECTS", "build_motion_cache", "load_amass_npz",
    "load_asf_amc", "load_bvh", "load_motion_cache", "motion_kind", "read_index", "retarget",
]  # fmt: skip
