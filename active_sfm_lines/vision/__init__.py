"""Images -> line normals, ROS-free (numpy and OpenCV; imports nothing of the package but core).

- ``camera``: the camera model (pinhole K with optional skew, plumb_bob D, image size):
  validation, projection, distortion and undistortion; image checks.
- ``edges``: moving-edge sites, the oriented contrast search along the line normal.
- ``fit``: line fits (weighted TLS, Tukey IRLS) and the normal h of a line through pixels.
- ``detect``: LSD segment detection (FLD, Hough fallbacks) to start and re-acquire tracks.
- ``tracker``: the multi-line moving-edges tracker (TrackerParams, MovingEdgeLine,
  LineTracker).
- ``render``: synthetic images of 3D segments (simulation, tests, benchmarks).
"""
