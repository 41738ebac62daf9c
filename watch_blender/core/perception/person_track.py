"""Keep one person consistently: link per-frame detections into tracklets, keep the chosen person.

Rule (documented for users): detections in consecutive frames belong to the same tracklet when
their boxes overlap (IoU >= 0.3). The user's ``person`` option (:func:`parse_person`) picks the
first tracklet:

- ``"largest"`` (default): each tracklet scores the sum over its frames of box size x mean
  keypoint confidence, so the person who is large, clearly seen and present longest wins;
- ``"central"``: on the first frame where anyone is found, the person whose box centre is nearest
  the picture's centre;
- an index k >= 0: on that first frame, the k-th person counted from the left (0 = leftmost, by
  box centre); fewer people there is a :class:`~core.errors.PersonIndexError`.

The kept person is that tracklet, extended forward and backward in time by tracklets that resume
where it left off (centre within 0.75 box sizes of its last/first box after a gap, size ratio
within 1.5x). Frames where the kept person is not seen are marked invalid (conf 0).
"""

from __future__ import annotations

import numpy as np

from ..cliff import box_from_keypoints
from ..errors import InputFormatError, PersonIndexError

_LINK_IOU = 0.3
_RESUME_DIST = 0.75
_RESUME_SIZE = 1.5

PERSON_RULES = ("largest", "central")  # or a whole number: the k-th person from the left


def parse_person(person: str | int) -> str | int:
    """The person option as 'largest', 'central' or an int index >= 0 (from an int or a string).

    Strings are read case-insensitively ('Central', ' 2 '); anything else raises InputFormatError
    naming the allowed values.
    """
    if isinstance(person, str):
        value = person.strip().lower()
        if value in PERSON_RULES:
            return value
        if value.isascii() and value.isdigit():
            return int(value)
    elif isinstance(person, int | np.integer) and not isinstance(person, bool) and person >= 0:
        return int(person)
    raise InputFormatError(
        f"The person option (--person) must be 'largest', 'central' or a whole number >= 0 (the person "
        f"counted from the left, 0 = leftmost, on the first frame with anyone in view), got {person!r}."
    )


def person_index_error(index: int, found: int, frame: int | None = None) -> PersonIndexError:
    """The error for ``--person index`` when the first frame with anyone holds only ``found`` people."""
    where = "the first frame where anyone is seen"
    where = f"video frame {frame}, {where}" if frame is not None else where
    people = "1 person was" if found == 1 else f"{found} people were"
    return PersonIndexError(
        f"The person option asks for person {index} (counted from 0, left to right), but {people} found on "
        f"{where}. Give 0..{max(found - 1, 0)} (--person N), 'largest' or 'central', or start the frame "
        "range where everyone is in view.",
        index=index,
        found=found,
    )


def choose_person(
    centres: np.ndarray, sizes: np.ndarray, image_size: tuple[int, int], person: str | int
) -> int:
    """Which of N people on one frame the rule picks: centres (N, 2) px, sizes (N,) px, N >= 1.

    'largest': the largest size (the first of equals); 'central': the centre nearest the
    picture's centre (W/2, H/2); k: the k-th by centre x, left to right (equal x keep their order).
    Raises PersonIndexError when k >= N.
    """
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    sizes = np.asarray(sizes, np.float64).reshape(-1)
    person = parse_person(person)
    if person == "largest":
        return int(np.argmax(sizes))
    if person == "central":
        mid = np.asarray(image_size, np.float64) / 2.0
        return int(np.argmin(np.hypot(*(centres - mid).T)))
    if person >= len(centres):
        raise person_index_error(person, len(centres))
    return int(np.argsort(centres[:, 0], kind="stable")[person])


def share_left_of(xs: np.ndarray, i: int) -> float:
    """Where person i stands among N: the share of the others whose x is left of theirs (0..1; 0.5 alone)."""
    xs = np.asarray(xs, np.float64).reshape(-1)
    n = len(xs)
    return float(np.sum(xs < xs[i] - 1e-9)) / (n - 1) if n > 1 else 0.5


def square_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of square boxes (cx, cy, s): a (N, 3), b (M, 3) -> (N, M)."""
    a = np.asarray(a, float)[:, None]
    b = np.asarray(b, float)[None]
    lo = np.maximum(a[..., :2] - a[..., 2:] / 2, b[..., :2] - b[..., 2:] / 2)
    hi = np.minimum(a[..., :2] + a[..., 2:] / 2, b[..., :2] + b[..., 2:] / 2)
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    union = a[..., 2] ** 2 + b[..., 2] ** 2 - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def link_tracklets(boxes: list[np.ndarray]) -> list[list[tuple[int, int]]]:
    """Per-frame boxes (list of (P_t, 3)) -> tracklets, each a list of (frame, detection index)."""
    tracklets: list[list[tuple[int, int]]] = []
    active: dict[int, int] = {}  # detection index in previous frame -> tracklet id
    for t, bt in enumerate(boxes):
        new_active: dict[int, int] = {}
        prev = [(d, tid) for d, tid in active.items()]
        if prev and len(bt):
            pb = np.stack([boxes[t - 1][d] for d, _ in prev])
            iou = square_iou(pb, bt)
            rows, cols = _best_assignment(iou)
            for r, c in zip(rows, cols):
                if iou[r, c] >= _LINK_IOU:
                    tid = prev[r][1]
                    tracklets[tid].append((t, int(c)))
                    new_active[int(c)] = tid
        for c in range(len(bt)):
            if c not in new_active:
                tracklets.append([(t, c)])
                new_active[c] = len(tracklets) - 1
        active = new_active
    return tracklets


def _resumes(b_from: np.ndarray, b_to: np.ndarray) -> bool:
    size = max(b_from[2], b_to[2])
    ratio = max(b_from[2], b_to[2]) / max(min(b_from[2], b_to[2]), 1e-9)
    return bool(np.hypot(*(b_to[:2] - b_from[:2])) <= _RESUME_DIST * size and ratio <= _RESUME_SIZE)


def select_person(
    kp: list[np.ndarray],
    person: str | int = "largest",
    image_size: tuple[int, int] | None = None,
    first_frame: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Choose one person per frame.

    kp: T arrays of shape (P_t, K, 3) (pixels + conf; P_t may be 0) -> (kp_sel (T, K, 3),
    valid (T,) bool). Frames without the kept person have zeros. person: the rule of the module
    docstring ('central' needs image_size (W, H)); first_frame: the video frame of kp[0], for the
    PersonIndexError's message.
    """
    person = parse_person(person)
    if person == "central" and image_size is None:
        raise InputFormatError("select_person(person='central') needs the image size (W, H).")
    T = len(kp)
    K = next((k.shape[1] for k in kp if len(k)), 21)
    boxes, oks = [], []
    for k in kp:
        if len(k):
            b, ok = box_from_keypoints(k)
            boxes.append(b[ok])
            oks.append(np.flatnonzero(ok))
        else:
            boxes.append(np.zeros((0, 3)))
            oks.append(np.zeros(0, int))
    tracklets = link_tracklets(boxes)
    out = np.zeros((T, K, 3))
    valid = np.zeros(T, bool)
    if not tracklets:
        return out, valid

    def score(tr):
        return sum(boxes[t][d][2] * kp[t][oks[t][d]][:, 2].mean() for t, d in tr)

    order = sorted(range(len(tracklets)), key=lambda i: -score(tracklets[i]))
    first = order[0]
    if person != "largest":
        # every detection of the first frame with anyone starts a tracklet: pick among those
        t0 = min(tr[0][0] for tr in tracklets)
        try:
            d0 = choose_person(boxes[t0][:, :2], boxes[t0][:, 2], image_size or (0, 0), person)
        except PersonIndexError as exc:
            frame = None if first_frame is None else first_frame + t0
            raise person_index_error(exc.index, exc.found, frame) from None
        first = next(i for i, tr in enumerate(tracklets) if tr[0] == (t0, d0))
    chosen = [tracklets[first]]
    used = {first}
    for direction in (1, -1):
        while True:
            edge = chosen[-1] if direction == 1 else chosen[0]
            t_edge, d_edge = edge[-1] if direction == 1 else edge[0]
            cands = []
            for i in order:
                if i in used:
                    continue
                tr = tracklets[i]
                t0, d0 = tr[0] if direction == 1 else tr[-1]
                if (t0 - t_edge) * direction <= 0:
                    continue
                if _resumes(boxes[t_edge][d_edge], boxes[t0][d0]):
                    cands.append((abs(t0 - t_edge), i))
            if not cands:
                break
            i = min(cands)[1]
            used.add(i)
            if direction == 1:
                chosen.append(tracklets[i])
            else:
                chosen.insert(0, tracklets[i])
    for tr in chosen:
        for t, d in tr:
            if not valid[t]:
                out[t] = kp[t][oks[t][d]]
                valid[t] = True
    return out, valid


def _best_assignment(score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the one-to-one matching with the largest total score (N, M).

    Greedy on the sorted scores: frames hold a handful of well-separated detections, where it
    matches the optimal assignment, and it keeps scipy out of the add-on's run-time dependencies.
    """
    order = np.argsort(-score, axis=None)
    used_r: set[int] = set()
    used_c: set[int] = set()
    rows, cols = [], []
    for flat in order:
        r, c = divmod(int(flat), score.shape[1])
        if r in used_r or c in used_c:
            continue
        used_r.add(r)
        used_c.add(c)
        rows.append(r)
        cols.append(c)
    return np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64)
