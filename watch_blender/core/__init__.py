"""Core of WATCH for Blender: pure numpy/opencv/onnxruntime code, no bpy, no torch.

Data flows one way: video -> core.perception -> core.model -> core.result -> addon.scene_build.
"""
