# Parameters of the line_tracker node: its declared defaults, with a description, range and
# read-only flag per parameter. The node started without this file behaves exactly the same;
# a file of your own needs only the keys it changes (give several with --params-file, later
# ones win, then -p NAME:=VALUE). Generated from active_sfm_lines/params/schema.py by
# `python -m active_sfm_lines.params --write-config config/`; edit the schema, not this file.
line_tracker:
  ros__parameters:
    # frame_id of the normals when an image comes without one [read-only]
    camera_frame: camera_optical_frame
    # lines initialised from LSD (the longest ones), without endpoints [1 .. 50, read-only]
    n_lines: 3
    # initial endpoints x0 y0 x1 y1 per line (raw px, flat list; id i = i-th pair); empty:
    # the n_lines longest LSD segments [a multiple of 4 values, read-only]
    # e.g. endpoints: [180.0, 440.0, 180.0, 120.0, 470.0, 71.0, 170.0, 71.0] (the demo sets
    # them from the simulated segments)
    endpoints: []
    # site spacing along a line (px) [1 .. 100, read-only]
    sample_step: 5.0
    # search +- this many px along the normal [1 .. 50, read-only]
    search_range: 8
    # minimum contrast of a site (grey levels) [0.1 .. 255, read-only]
    threshold: 15.0
    # 'bar' (thin line) or 'edge' (step edge) [one of bar, edge, read-only]
    profile: bar
    # bar width (px) [1 .. 30, read-only]
    bar_width: 3.0
    # a line with fewer inlier sites is lost [2 .. 1000, read-only]
    min_sites: 8
    # forget a track lost for this many frames [1 .. 100000, read-only]
    max_lost_frames: 300
    # publish an annotated image on lines/debug_image [read-only]
    debug_image: false
