line_tracker:
  ros__parameters:
    # frame_id of the normals when an image comes without one
    camera_frame: camera_optical_frame
    # lines initialised from LSD (the longest ones) ...
    n_lines: 3
    # ... or from approximate raw-pixel endpoints, x0 y0 x1 y1 per line (id i = i-th pair),
    # e.g. endpoints: [180.0, 440.0, 180.0, 120.0, 470.0, 71.0, 170.0, 71.0]
    # (the demo sets them from the simulated segments)
    sample_step: 5.0
    search_range: 8
    threshold: 15.0
    profile: bar
    bar_width: 3.0
    min_sites: 8
    max_lost_frames: 300
    debug_image: false
