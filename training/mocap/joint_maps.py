"""Which source joints stand for which SMPL-X body joints, per skeleton style.

A map names, for the SMPL-X limb joints and the head, the source joint at the same anatomical
place (a joint is where its bone starts: ASF ``ltibia`` is the knee). The pelvis, spine1..3 and
neck have no one-to-one partner (CMU has lowerback/upperback/thorax/lowerneck/upperneck, Daz
abdomen/chest/neck, CC waist/spine01/spine02/two neck bones, and their neck joints sit at other
heights), so the retargeter places them along the source spine polyline, mid-hip -> ``spine``
joints -> head, at the arc-length fractions where the default skeleton has them: a spine that is
longer or shorter than the scaled default spreads its difference over all five instead of piling
it onto the neck. The
collars have no partner either (CMU's clavicle starts on the midline): they follow the chest and
aim at the shoulder. ``hand`` (middle-finger base, thumb tip) and ``eyes`` give the wrist and head
their twist where the source has them.
"""

from __future__ import annotations

from dataclasses import dataclass

from watch_blender.core.errors import InputFormatError
from watch_blender.core.rig_maps import strip_prefix  # the one bone-name vocabulary's prefix rule

# SMPL-X joints with a direct partner: (name, left template); "{s}" is the side letter/word.
_LIMBS = ("hip", "knee", "ankle", "foot", "shoulder", "elbow", "wrist")


@dataclass(frozen=True)
class JointMap:
    """Source names for one skeleton style.

    direct: SMPL-X joint name -> source joint name (limbs and head).
    spine: source joints between mid-hip and the head, bottom to top (the polyline's inner points).
    hand: side ("left"/"right") -> (middle-finger base, thumb tip) source names, or empty.
    eyes: (left eye, right eye) source names or None.
    """

    style: str
    direct: dict[str, str]
    spine: tuple[str, ...]
    hand: dict[str, tuple[str, str]]
    eyes: tuple[str, str] | None = None

    def source_names(self) -> set[str]:
        out = set(self.direct.values()) | set(self.spine)
        for pair in self.hand.values():
            out |= set(pair)
        return out | set(self.eyes or ())


def _sided(names: dict[str, str], left: str, right: str) -> dict[str, str]:
    out = {}
    for part, tmpl in names.items():
        out[f"left_{part}"] = tmpl.format(s=left)
        out[f"right_{part}"] = tmpl.format(s=right)
    return out


CMU_ASF = JointMap(
    style="cmu_asf",
    direct={
        **_sided(
            {
                "hip": "{s}femur",
                "knee": "{s}tibia",
                "ankle": "{s}foot",
                "foot": "{s}toes",
                "shoulder": "{s}humerus",
                "elbow": "{s}radius",
                "wrist": "{s}wrist",
            },
            "l",
            "r",
        ),
        "head": "head",
    },  # fmt: skip
    spine=("upperback", "thorax", "lowerneck", "upperneck"),
    hand={"left": ("lfingers", "lthumb_end"), "right": ("rfingers", "rthumb_end")},
)

DAZ = JointMap(
    style="daz",
    direct={
        **_sided(
            {
                "hip": "{s}Thigh",
                "knee": "{s}Shin",
                "ankle": "{s}Foot",
                "foot": "{s}Foot_end",
                "shoulder": "{s}Shldr",
                "elbow": "{s}ForeArm",
                "wrist": "{s}Hand",
            },
            "l",
            "r",
        ),
        "head": "head",
    },  # fmt: skip
    spine=("abdomen", "chest", "neck"),
    hand={"left": ("lMid1", "lThumb2_end"), "right": ("rMid1", "rThumb2_end")},
    eyes=("leftEye", "rightEye"),
)

CC_BASE = JointMap(
    style="cc_base",
    direct={
        **_sided(
            {
                "hip": "CC_Base_{s}_Thigh",
                "knee": "CC_Base_{s}_Calf",
                "ankle": "CC_Base_{s}_Foot",
                "foot": "CC_Base_{s}_ToeBase",
                "shoulder": "CC_Base_{s}_Upperarm",
                "elbow": "CC_Base_{s}_Forearm",
                "wrist": "CC_Base_{s}_Hand",
            },
            "L",
            "R",
        ),
        "head": "CC_Base_Head",
    },  # fmt: skip
    spine=(
        "CC_Base_Waist",
        "CC_Base_Spine01",
        "CC_Base_Spine02",
        "CC_Base_NeckTwist01",
        "CC_Base_NeckTwist02",
    ),
    hand={
        "left": ("CC_Base_L_Mid1", "CC_Base_L_Thumb3_end"),
        "right": ("CC_Base_R_Mid1", "CC_Base_R_Thumb3_end"),
    },
    eyes=("CC_Base_L_Eye", "CC_Base_R_Eye"),
)

# Mixamo / MotionBuilder HumanIK names (also CMU's "MB-friendly" BVH); a "mixamorig:" prefix is stripped.
HUMANIK = JointMap(
    style="humanik",
    direct={
        **_sided(
            {
                "hip": "{s}UpLeg",
                "knee": "{s}Leg",
                "ankle": "{s}Foot",
                "foot": "{s}ToeBase",
                "shoulder": "{s}Arm",
                "elbow": "{s}ForeArm",
                "wrist": "{s}Hand",
            },
            "Left",
            "Right",
        ),
        "head": "Head",
    },  # fmt: skip
    spine=("Spine", "Spine1", "Spine2", "Neck"),
    hand={"left": ("LeftHandMiddle1", "LeftHandThumb3"), "right": ("RightHandMiddle1", "RightHandThumb3")},
)

# An armature that already has the SMPL-X joint names (e.g. a BVH exported from the SMPL-X add-on).
SMPLX = JointMap(
    style="smplx",
    direct={
        **{f"{s}_{p}": f"{s}_{p}" for s in ("left", "right") for p in _LIMBS},
        "head": "head",
    },
    spine=("spine1", "spine2", "spine3", "neck"),
    hand={s: (f"{s}_middle1", f"{s}_thumb3") for s in ("left", "right")},
    eyes=("left_eye_smplhf", "right_eye_smplhf"),
)

STYLES: dict[str, JointMap] = {m.style: m for m in (CMU_ASF, DAZ, CC_BASE, HUMANIK, SMPLX)}


def detect_style(names: tuple[str, ...] | list[str]) -> JointMap:
    """The map whose direct joints all exist in ``names``; raises InputFormatError if none fits."""
    have = {strip_prefix(n) for n in names}
    for m in STYLES.values():
        if set(m.direct.values()) | set(m.spine) <= have:
            return m
    raise InputFormatError(
        "Unknown skeleton: its joint names match none of the known styles "
        f"({', '.join(STYLES)}); first names: {', '.join(list(names)[:10])}. "
        "Pass a JointMap for it to the retargeter."
    )
