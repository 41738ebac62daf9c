"""Retargeting error table over a motion cache: ``python -m training.mocap.report``.

Per skeleton style and per joint group: the mean distance (cm) between the retargeted joints
(forward kinematics of the scaled default skeleton) and the source's matching joints, at the
source frame rate; then foot contact on walking clips (the lowest foot joint's height over the
fitted floor at frames where it stands still). Builds the cache first when ``--data`` is given
and it is missing.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict

import numpy as np

from .library import build_motion_cache, read_index
from .retarget import GROUPS


def _row(label: str, entries: list[dict]) -> str:
    secs = np.array([e["seconds"] for e in entries])
    w = secs / secs.sum()  # weight clips by duration: a mean over frames
    cells = [f"{100 * np.sum(w * [e['group_error_m'][g] for e in entries]):5.1f}" for g in GROUPS]
    mean = 100 * np.sum(w * [e["mean_error_m"] for e in entries])
    scale = [e["body_scale"] for e in entries]
    return (f"| {label} | {len(entries)} | {secs.sum() / 60:.1f} | {min(scale):.2f}-{max(scale):.2f} | "
            + " | ".join(cells) + f" | {mean:.1f} |")  # fmt: skip


def error_table(index: dict, per_clip: bool = False) -> str:
    """Markdown tables (errors per style and overall; contact on walking clips)."""
    clips = index["clips"]
    head = "| style | clips | min | body_scale | " + " | ".join(GROUPS) + " | all |"
    lines = ["Mean joint error (cm), retargeted FK vs source joints:", "", head,
             "|" + "---|" * (len(GROUPS) + 5)]  # fmt: skip
    by_style = defaultdict(list)
    for e in clips:
        by_style[e["style"]].append(e)
    for style in sorted(by_style):
        lines.append(_row(style, by_style[style]))
    lines.append(_row("**all**", clips))
    walks = [e for e in clips if e["kind"] == "walk" and np.isfinite(e.get("contact_p01", np.nan))]
    uneven = [e["name"] for e in walks if e.get("uneven_floor")]
    walks = [e for e in walks if not e.get("uneven_floor")]
    if walks:
        lo = np.array([e["contact_p01"] for e in walks]) * 100
        hi = np.array([e["contact_p99"] for e in walks]) * 100
        within = np.array([e["contact_within_3cm"] for e in walks]) * 100
        lines += ["", f"Foot contact on {len(walks)} walking clips (lowest still foot joint over the floor, cm):", "",
                  "| | worst clip | median clip |", "|---|---|---|",
                  f"| 1st percentile (sinking) | {lo.min():.1f} | {np.median(lo):.1f} |",
                  f"| 99th percentile (floating) | {hi.max():.1f} | {np.median(hi):.1f} |",
                  f"| still frames within 3 cm (%) | {within.min():.1f} | {np.median(within):.1f} |"]  # fmt: skip
        if uneven:
            lines.append(
                f"\n(left out: {', '.join(uneven)}, 'walk on uneven terrain': that floor is not a plane)"
            )
    if per_clip:
        lines += ["", "| clip | style | kind | s | " + " | ".join(GROUPS) + " | all | contact p01/p99 |",
                  "|" + "---|" * (len(GROUPS) + 6)]  # fmt: skip
        for e in clips:
            g = " | ".join(f"{100 * e['group_error_m'][k]:.1f}" for k in GROUPS)
            c = f"{100 * e.get('contact_p01', np.nan):.1f}/{100 * e.get('contact_p99', np.nan):.1f}"
            lines.append(f"| {e['name']} | {e['style']} | {e['kind']} | {e['body_scale']:.2f} | {g} | "
                         f"{100 * e['mean_error_m']:.1f} | {c} |")  # fmt: skip
    if index.get("failed"):
        lines += ["", "Failed files:"] + [f"- {e['source']}: {e['error']}" for e in index["failed"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.mocap.report", description=__doc__)
    ap.add_argument("--cache", default="cache/motion", help="motion cache folder (default cache/motion)")
    ap.add_argument("--data", default=None, help="mocap folder: build the cache first if needed")
    ap.add_argument("--per-clip", action="store_true", help="also one row per clip")
    a = ap.parse_args(argv)
    if a.data:
        build_motion_cache(a.data, a.cache)
    print(error_table(read_index(a.cache), per_clip=a.per_clip))
    return 0


if __name__ == "__main__":
    sys.exit(main())
