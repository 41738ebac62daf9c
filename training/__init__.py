"""Training (not shipped; the only place that imports torch): motion data (mocap), the simulation,
renders (render), the network, losses, training, export, and what training and the evaluation
harnesses share: the metrics, the synthetic walks and the front end's observation cache. Imports
core (and watch_blender.addon.scene_build, to render), never evaluation."""
