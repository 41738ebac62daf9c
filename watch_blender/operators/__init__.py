"""Thin bpy operators: import a video, import a Result, cancel a running import."""
