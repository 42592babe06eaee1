controller:
  ros__parameters:
    control_rate: 50.0
    k1: 1.0
    k2: 1.0
    sigma_des: [0.3, 0.6]
    variant: bounded
    speed_max: 0.5
    accel_max: 1.0
    wz_max: 0.5
    wz_accel_max: 2.0
    start_speed: 0.2
    input_timeout: 0.25
    max_duration: 60.0
    stop_on_convergence: false
    stamped: false
    base_frame: base_link
    camera_frame: camera_optical_frame
    camera_xyz: [0.0, 0.0, 0.3]
    camera_rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]
