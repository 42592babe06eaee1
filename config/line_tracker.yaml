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
    # edge model: 'auto' (chosen per line: step edge of either polarity or thin bar), 'edge'
    # (step edges) or 'bar' (thin lines) [one of auto, bar, edge, read-only]
    profile: auto
    # bar width (px) [1 .. 30, read-only]
    bar_width: 3.0
    # a line with fewer inlier sites is lost [2 .. 1000, read-only]
    min_sites: 8
    # good-site ratio (inliers / expected sites) below which a frame is weak: the line is not
    # published, and lost after weak_frames such frames in a row [0 .. 1, read-only]
    min_good_ratio: 0.65
    # weak frames tolerated in a row before a line is lost [0 .. 100, read-only]
    weak_frames: 2
    # a frame whose inlier sites scatter more than this about the line (robust scale, px) is
    # weak [0.05 .. 10, read-only]
    max_scale: 1.0
    # sites tried beyond each end per frame: the bound on growth per frame [0 .. 50,
    # read-only]
    extremity_sites: 3
    # without endpoints, while fewer than n_lines lines are valid, LSD on one image tile
    # every this many frames finds new lines (0: never) [0 .. 1000, read-only]
    redetect_interval: 2
    # tiles the image is cut into for re-detection, visited in turn [one of 1, 2, 4, 6, 9,
    # read-only]
    redetect_tiles: 9
    # a re-detected line is published after this many good frames [0 .. 100, read-only]
    confirm_frames: 2
    # a lost line takes its id back only on a candidate within this distance (px) of its
    # predicted line (the gate grows from reacquire_distance with the frames lost) [1 .. 500,
    # read-only]
    reacquire_max_distance: 20.0
    # forget a track lost for this many frames [1 .. 100000, read-only]
    max_lost_frames: 90
    # publish an annotated image on line_tracker/debug_image [read-only]
    debug_image: false
