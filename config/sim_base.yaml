# Parameters of the sim_base node: its declared defaults, with a description, range and
# read-only flag per parameter. The node started without this file behaves exactly the same;
# a file of your own needs only the keys it changes (give several with --params-file, later
# ones win, then -p NAME:=VALUE). Generated from active_sfm_lines/params/schema.py by
# `python -m active_sfm_lines.params --write-config config/`; edit the schema, not this file.
sim_base:
  ros__parameters:
    # number of board lines about distance ahead (1: the vertical one) [1 .. 3, read-only]
    n_lines: 3
    # distance (m) of the lines ahead [0.2 .. 50, read-only]
    distance: 1.5
    # first-order actuator time constant (s) [0 .. 10, read-only]
    lag: 0.1
    # delay (s) between the first non-zero command and motion [0 .. 60, read-only]
    start_delay: 0.0
    # relative noise (std) on each odometry twist component [0 .. 1, read-only]
    odom_noise: 0.02
    # angular noise (std, rad) on the normals [0 .. 0.1, read-only]
    normal_noise: 0.0002
    # random seed of all simulated noise [0 .. 2147483647, read-only]
    seed: 0
    # odometry rate (Hz) [1 .. 1000, read-only]
    odom_rate: 50.0
    # normals rate (Hz) [1 .. 1000, read-only]
    normals_rate: 30.0
    # stop the base when no cmd_vel came for this long (s) [0.01 .. 60]
    cmd_timeout: 0.5
    # cmd_vel is TwistStamped [read-only]
    stamped: false
    # odometry frame [read-only]
    odom_frame: odom
    # base frame [read-only]
    base_frame: base_link
    # camera optical frame [read-only]
    camera_frame: camera_optical_frame
    # camera optical frame origin in base_link (m), x y z [3 values, read-only]
    camera_xyz: [0.0, 0.0, 0.3]
    # camera optical frame orientation in base_link, roll pitch yaw (rad, fixed axes as in
    # URDF); the default looks along +x (z forward, x right, y down) [3 values, read-only]
    camera_rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]
    # 'normals': publish lines/normals; 'image': render camera/image_raw + camera_info for
    # the line_tracker instead (ground_truth/lines in both modes) [one of normals, image,
    # read-only]
    measurements: normals
    # image rate (Hz, image mode) [1 .. 200, read-only]
    image_rate: 30.0
    # image width (px) [8 .. 8192, read-only]
    image_width: 640
    # image height (px) [8 .. 8192, read-only]
    image_height: 480
    # intrinsics fx fy cx cy (px) [4 values, read-only]
    camera_k: [600.0, 600.0, 320.0, 240.0]
    # plumb_bob distortion k1 k2 p1 p2 [k3] [4 or 5 values, read-only]
    camera_d: [0.0, 0.0, 0.0, 0.0, 0.0]
    # image noise std (grey levels) [0 .. 100, read-only]
    image_noise: 5.0
    # Gaussian blur sigma (px), 0 = none [0 .. 20, read-only]
    image_blur: 1.0
    # length (m) of the rendered line segments [0.05 .. 10, read-only]
    segment_length: 0.8
    # occluder rectangle x0 y0 x1 y1 (px); all zero = no occluder [4 values, read-only]
    occluder_rect: [0.0, 0.0, 0.0, 0.0]
    # occluder shown from t_start to t_end (s since the first callback) [2 values, read-only]
    occluder_window: [0.0, 0.0]
