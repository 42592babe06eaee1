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
    # 'normals': publish lines/normals; 'image': render camera/image_raw + camera_info for
    # the line_tracker instead (ground_truth/lines in both modes)
    measurements: normals
    image_rate: 30.0
    image_width: 640
    image_height: 480
    camera_k: [600.0, 600.0, 320.0, 240.0]      # fx fy cx cy (px)
    camera_d: [0.0, 0.0, 0.0, 0.0, 0.0]         # plumb_bob k1 k2 p1 p2 k3
    image_noise: 5.0                             # grey levels (std)
    image_blur: 1.0                              # px (Gaussian sigma)
    segment_length: 0.8                          # m, rendered segments
    occluder_rect: [0.0, 0.0, 0.0, 0.0]          # x0 y0 x1 y1 px, all zero: none
    occluder_window: [0.0, 0.0]                  # s since start
