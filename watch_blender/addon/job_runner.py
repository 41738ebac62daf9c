"""Running the (long, pure-core) pipeline: in a worker thread for the UI, or synchronously headless.

The worker never touches bpy (Blender's data is not thread-safe): it only computes a Result. The
main thread polls the job from a modal operator's timer, shows its progress, and builds the scene
once the Result is ready; cancelling sets the job's CancelToken, and the scene is never touched.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

from ..core import errors, progress
from ..core import import_options as options_mod

Work = Callable[[progress.ProgressFn, progress.CancelToken], Any]

RUNNING, DONE, FAILED, CANCELLED = "RUNNING", "DONE", "FAILED", "CANCELLED"


def run_pipeline(video_path: str, options: options_mod.ImportOptions, progress_fn, cancel, info=None):
    """core.pipeline.run_pipeline with the options' thread count, model file and keypoints file.

    ``threads`` go to onnxruntime (the network's session) and OpenCV (restored afterwards).
    ``info``: the video's VideoInfo when the import has probed it (passed down, not probed again).
    """
    from ..core import ort_quiet, pipeline
    from ..core.model import model_file

    threads = int(options.threads or 0)
    model_path = options.model_path
    model = None
    ort_quiet.import_onnxruntime()  # no '.ses' file left in the temp folder
    if threads or model_path:
        model = model_file.load_model(model_path, threads=threads)
    import cv2

    cv_threads = cv2.getNumThreads()
    if threads:
        cv2.setNumThreads(threads)
    try:
        return pipeline.run_pipeline(
            video_path, options, progress_fn, cancel, model=model,
            keypoints_file=options.keypoints_file, info=info,
        )  # fmt: skip
    finally:
        cv2.setNumThreads(cv_threads)


class Job:
    """One piece of work in a daemon thread, polled from the main thread.

    ``work(progress, cancel)`` returns a value (the Result). ``state`` is RUNNING, DONE, FAILED or
    CANCELLED; ``stage``/``fraction`` are the latest progress; ``value`` or ``error`` the outcome.
    """

    def __init__(self, work: Work, name: str = "watch") -> None:
        self._work = work
        self.cancel_token = progress.CancelToken()
        self._lock = threading.Lock()
        self.state = RUNNING
        self.stage, self.fraction = "starting", 0.0
        self.value: Any = None
        self.error: BaseException | None = None
        self.error_trace = ""
        self.started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> Job:
        self._thread.start()
        return self

    def _progress(self, stage: str, fraction: float) -> None:
        with self._lock:
            self.stage, self.fraction = stage, float(fraction)
        self.cancel_token.check()  # every progress report is a cancellation point

    def _run(self) -> None:
        try:
            value = self._work(self._progress, self.cancel_token)
        except errors.Cancelled as e:
            self._finish(CANCELLED, error=e)
        except BaseException as e:  # reported to the user from the main thread
            self._finish(FAILED, error=e, trace=traceback.format_exc())
        else:
            self._finish(CANCELLED if self.cancel_token.cancelled else DONE, value=value)

    def _finish(self, state, value=None, error=None, trace="") -> None:
        with self._lock:
            self.value, self.error, self.error_trace = value, error, trace
            self.state = state

    def cancel(self) -> None:
        self.cancel_token.cancel()

    def poll(self) -> tuple[str, str, float]:
        """(state, stage, fraction) as of now."""
        with self._lock:
            return self.state, self.stage, self.fraction

    def wait(self, timeout: float | None = None) -> str:
        self._thread.join(timeout)
        return self.poll()[0]


def run_sync(work: Work, progress_fn: progress.ProgressFn = progress.no_progress, cancel=None) -> Any:
    """The same work on the calling thread (background mode, CLI, Python API)."""
    return work(progress_fn, cancel if cancel is not None else progress.CancelToken())


class ProgressPrinter:
    """Progress as ``[watch] stage 42%`` on a stream (stdout by default).

    On a terminal (``live``, default: the stream is a TTY) one line is rewritten in place with a
    carriage return; :meth:`end` finishes it before anything else is printed. Otherwise (a log
    file, a pipe) a line is printed when the stage changes, when a stage reaches 100 %, and at most
    every ``interval`` seconds in between, so that a log shows a few lines and a long stage still
    shows it is alive.
    """

    def __init__(
        self, stream=None, prefix: str = "[watch]", live: bool | None = None, interval: float = 30.0
    ):
        import sys

        self.stream = stream or sys.stdout
        self.prefix = prefix
        if live is None:
            try:
                live = bool(self.stream.isatty())
            except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
                live = False
        self.live = live
        self.interval = float(interval)
        self._last: tuple[str, int] | None = None
        self._printed_at = 0.0
        self._width = 0  # characters of the live line now on screen (0: none)

    def __call__(self, stage: str, fraction: float) -> None:
        pct = int(round(100 * min(max(fraction, 0.0), 1.0)))
        if self._last == (stage, pct):
            return
        new_stage = self._last is None or self._last[0] != stage
        self._last = (stage, pct)
        text = f"{self.prefix} {stage} {pct}%"
        if self.live:
            pad = " " * max(0, self._width - len(text))  # blank out the rest of a longer line
            self.stream.write(f"\r{text}{pad}")
            self.stream.flush()
            self._width = len(text)
            return
        now = time.monotonic()
        if new_stage or pct == 100 or now - self._printed_at >= self.interval:
            self._printed_at = now
            print(text, file=self.stream, flush=True)

    def end(self, clear: bool = False) -> None:
        """Finish the live line before other output: keep it on its own line, or (``clear``) erase
        it. The next report starts a new line. Nothing to do when not live."""
        if not self._width:
            return
        self.stream.write("\r" + " " * self._width + "\r" if clear else "\n")
        self.stream.flush()
        self._width = 0


# Jobs started from the UI, so the cancel operator (and Esc) can reach them.
ACTIVE_JOBS: list[Job] = []
