"""Build the motion cache: ``python -m training.build_motion_cache --data DIR --out cache/motion``.

Converts the mocap folder (CMU ASF/AMC, BVH, AMASS .npz) into 30 fps SMPL-X clips
(training.mocap.library), skipping clips that are up to date, and prints the minutes per split.
"""

from __future__ import annotations

import argparse
import sys
import time

from watch_blender.core.errors import WatchError

from .mocap.library import SPLITS, TEST_SUBJECTS, VAL_SUBJECTS, build_motion_cache


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.build_motion_cache", description=__doc__)
    ap.add_argument("--data", required=True, help="mocap folder (with index.csv, or any .bvh/.amc/.npz tree)")
    ap.add_argument("--out", default="cache/motion", help="cache folder (default cache/motion)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--force", action="store_true", help="reconvert clips that are up to date")
    ap.add_argument(
        "--val-subjects",
        default=",".join(str(s) for s in sorted(VAL_SUBJECTS)),
        help="comma-separated CMU subjects held out for validation (default %(default)s)",
    )
    ap.add_argument(
        "--test-subjects", default=",".join(str(s) for s in sorted(TEST_SUBJECTS)),
        help="comma-separated CMU subjects of the test split, the rendered benchmark (default %(default)s)",
    )  # fmt: skip
    a = ap.parse_args(argv)
    val = {int(s) for s in a.val_subjects.split(",") if s.strip()}
    test = {int(s) for s in a.test_subjects.split(",") if s.strip()}
    t0 = time.perf_counter()
    try:
        index = build_motion_cache(
            a.data, a.out, workers=a.workers, force=a.force, val_subjects=val, test_subjects=test
        )
    except WatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    clips = index["clips"]
    skipped = sum(e["skipped"] for e in clips)
    print(f"{len(clips)} clips in {a.out} ({len(clips) - skipped} converted, {skipped} up to date) "
          f"in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    for split in SPLITS:
        subj = sorted({e["subject"] for e in clips if e["split"] == split})
        n = sum(e["split"] == split for e in clips)
        print(f"  {split}: {index['minutes'][split]:.2f} min in {n} clips, subjects {subj}")
    for e in index["failed"]:
        print(f"  FAILED {e['source']}: {e['error']}", file=sys.stderr)
    return 1 if index["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
