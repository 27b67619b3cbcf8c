"""Stereo vision: calibrate the camera pair and measure the markers from the logged frames.

camera.py (pinhole + distortion model, the paper's pair), board.py (ChArUco board),
render.py (frames with known truth), calibrate.py (per-camera + stereo + bundle adjustment),
stereo_file.py (stereo.yaml), check.py (Table I), blobs.py (marker detection),
triangulate.py (epipolar matching, triangulation), track.py (naming in time, logs).
OpenCV (``opencv-python-headless``) is imported inside the functions that need it.
"""
