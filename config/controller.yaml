# Parameters of the controller node: its declared defaults, with a description, range and
# read-only flag per parameter. The node started without this file behaves exactly the same;
# a file of your own needs only the keys it changes (give several with --params-file, later
# ones win, then -p NAME:=VALUE). Generated from active_sfm_lines/params/schema.py by
# `python -m active_sfm_lines.params --write-config config/`; edit the schema, not this file.
controller:
  ros__parameters:
    # control frequency (Hz) [1 .. 1000, read-only]
    control_rate: 50.0
    # eigenvalue regulation gain k1 of eq. (control_law) [1e-6 .. 1000]
    k1: 1.0
    # null-space gain k2 of eq. (control_law) [1e-6 .. 1000]
    k2: 1.0
    # target eigenvalues [sigma_1^2, sigma_2^2] of Omega Omega^T (positive, ascending) [2
    # values]
    sigma_des: [0.3, 0.6]
    # law variant: 'bounded' (eigenvalue regulation, damped null space, |nu| bounded),
    # 'paper' (eq. control_law as printed), 'passive' (constant velocity in the start
    # direction, same hold, limits and stops) or 'information' (the least-known line's
    # information grows fastest, docs/information_law.md) [one of bounded, paper, passive,
    # information]
    variant: bounded
    # bound on the base speed |(vx, vy)| (m/s) [0.001 .. 5]
    speed_max: 0.5
    # bound on the base acceleration |d(vx, vy)/dt| (m/s^2) [0.001 .. 20]
    accel_max: 1.0
    # bound on |wz| (rad/s) [0.001 .. 5]
    wz_max: 0.5
    # bound on |d wz/dt| (rad/s^2) [0.001 .. 50]
    wz_accel_max: 2.0
    # speed (m/s, at most speed_max) reached along the most informative direction before the
    # law takes over (the law is singular at rest) [0.001 .. 5]
    start_speed: 0.2
    # inputs older than this (s) are stale: zero command [0.001 .. 10]
    input_timeout: 0.25
    # zero command (done, latched until ~/restart or a larger value) after this long (s) in
    # motion (starting or active; waiting does not count) [0.1 .. 1e6]
    max_duration: 60.0
    # publish zero once every line estimate is steady (see docs/nodes.md)
    stop_on_convergence: false
    # publish cmd_vel as TwistStamped instead of Twist [read-only]
    stamped: false
    # frame_id of a stamped cmd_vel and required child_frame_id of odom (empty: any)
    # [read-only]
    base_frame: base_link
    # required frame_id of normals and estimates (empty: any) [read-only]
    camera_frame: camera_optical_frame
    # drop an input stamped more than this (s) ahead of the node clock (offline: of the other
    # input's newest stamp) [0.001 .. 1e6]
    max_future: 1.0
    # a stamp (or, with use_sim_time, the clock) going back by more than this (s) starts
    # over: buffers and tracks reset; smaller reorderings are dropped [0.001 .. 1e6]
    max_backward: 1.0
    # camera optical frame origin in base_link (m), x y z [3 values, read-only]
    camera_xyz: [0.0, 0.0, 0.3]
    # camera optical frame orientation in base_link, roll pitch yaw (rad, fixed axes as in
    # URDF); the default looks along +x (z forward, x right, y down) [3 values, read-only]
    camera_rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]
