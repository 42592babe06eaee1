sim_base:
  ros__parameters:
    n_lines: 3
    distance: 1.5
    lag: 0.1
    start_delay: 0.0
    odom_noise: 0.02
    normal_noise: 0.0002
    seed: 0
    odom_rate: 50.0
    normals_rate: 30.0
    cmd_timeout: 0.5
    stamped: false
    odom_frame: odom
    base_frame: base_link
    camera_frame: camera_optical_frame
    camera_xyz: [0.0, 0.0, 0.3]
    camera_rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]
