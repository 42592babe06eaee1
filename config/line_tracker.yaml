line_tracker:
  ros__parameters:
    camera_frame: camera_optical_frame
