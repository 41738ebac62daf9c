"""Import onnxruntime without the file it leaves in the temp folder.

onnxruntime's telemetry library writes a session file ``.ses`` into ``$TMPDIR`` when the module is
first imported (every run, never removed). :func:`import_onnxruntime` does the first import with
``TMPDIR`` pointing at a private folder of its own and removes that folder afterwards, so nothing
is left behind; later imports reuse the loaded module. Telemetry events are switched off too.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import threading

_LOCK = threading.Lock()


def import_onnxruntime():
    """The onnxruntime module (imported once, leaving no file in the temp folder)."""
    with _LOCK:
        if "onnxruntime" in sys.modules:
            return sys.modules["onnxruntime"]
        private = tempfile.mkdtemp(prefix="watch-ort-")
        saved = {k: os.environ.get(k) for k in ("TMPDIR", "TMP", "TEMP")}
        try:
            for k in saved:
                os.environ[k] = private
            import onnxruntime
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            shutil.rmtree(private, ignore_errors=True)
        try:
            onnxruntime.disable_telemetry_events()
        except AttributeError:  # pragma: no cover - builds without telemetry
            pass
        return onnxruntime
