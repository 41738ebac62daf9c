"""The Blender side of WATCH that is not an operator: scene building, preferences, the job runner,
the CLI command and the Python API. Modules here may import bpy; core never does."""
