"""The WATCH model at run time (numpy + onnxruntime, no torch).

- conditions: observations at the video's fps -> the network's 30 Hz conditions, and back
- model_file: load and validate the bundled ONNX file (core/assets/watch_small.onnx)
- onnx_runner: windowed, cross-faded inference over sequences of any length
- decoder: raw outputs -> camera- and world-space motion (paper eq. 1-4, 7)
- predict: all of it -> the keyword arguments of core.result.result_from_world
"""
