"""Project exceptions. Each message says what was wrong and what to do about it."""


class WatchError(Exception):
    """Base class of every error the add-on reports to the user."""


class VideoError(WatchError):
    """The video is missing, not a video, or has no decodable frames."""


class NoPersonError(WatchError):
    """No person was found in the video (or in the requested frame range)."""


class ResultFormatError(WatchError):
    """A Result file is malformed: a key, shape, dtype or version is wrong."""


class ModelFileError(WatchError):
    """A model file (SMPL-X .npz or the bundled ONNX network) is missing or malformed."""


class InputFormatError(WatchError):
    """A user-supplied input (keypoints, gyro CSV, camera track, motion file) is malformed."""


class Cancelled(WatchError):
    """The user cancelled a long-running job; nothing was changed."""


class PersonIndexError(InputFormatError):
    """The person option asks for the k-th person from the left, and fewer people were found.

    ``index`` is the k asked for (0-based), ``found`` how many people the first frame with anyone
    in view held.
    """

    def __init__(self, message: str, index: int = 0, found: int = 0):
        super().__init__(message)
        self.index, self.found = index, found
