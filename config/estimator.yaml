estimator:
  ros__parameters:
    # observer gain of eq. (obs_z) at the start of a line; with the schedule below it decays
    # to alpha_final as the line gets excited (exp(-int sigma_1^2 dt / alpha_info)): a fast
    # transient, then a long average of the odometry noise (see docs/nodes.md)
    alpha: 300.0
    alpha_final: 5.0
    alpha_info: 0.3
    initial_depth: 1.0
    id_timeout: 1.0
    max_gap: 0.5
    odom_hold: 0.05
    max_substep: 0.034
    odom_smoothing: 0.0
    camera_frame: camera_optical_frame
    base_frame: base_link
    marker_half_length: 1.0
    aux_period: 0.1
    camera_xyz: [0.0, 0.0, 0.3]
    camera_rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]
