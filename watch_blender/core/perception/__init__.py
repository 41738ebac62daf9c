"""Perception front end: video -> keypoints, boxes, 3D landmarks and camera motion.

Entry point: :func:`core.perception.frontend.run_frontend` -> ``Observations``.
Modules: video (streaming reading), keypoints_mediapipe (BlazePose -> 21 keypoints),
keypoint_files (user keypoints), person_track (one consistent person), camera_motion (from the
video), camera_sources (static, gyro CSV, existing camera), intrinsics (default focal length).
"""
