# Parameters of the estimator node: its declared defaults, with a description, range and
# read-only flag per parameter. The node started without this file behaves exactly the same;
# a file of your own needs only the keys it changes (give several with --params-file, later
# ones win, then -p NAME:=VALUE). Generated from active_sfm_lines/params/schema.py by
# `python -m active_sfm_lines.params --write-config config/`; edit the schema, not this file.
estimator:
  ros__parameters:
    # estimates published: 'observer' (the paper's eq. (obs_z) with the gain schedule below)
    # or 'filter' (the EKF of all lines of docs/line_filter.md); both run on every message,
    # so a change at run time takes effect on the next estimate [one of observer, filter]
    method: observer
    # observer gain alpha of eq. (obs_z) of a line not yet informed [0.001 .. 1e6]
    # with the schedule below it decays as the line accumulates information (I = int
    # sigma_1^2 dt): like alpha_kappa / I down to alpha_final, the recursive-least-squares
    # gain (see docs/nodes.md)
    alpha: 300000.0
    # gain schedule of each line: 'information' (1 / (1 / alpha + I / alpha_kappa), at least
    # alpha_final) or 'exponential' (alpha_final + (alpha - alpha_final) exp(-I /
    # alpha_info)); I = int sigma_1^2 dt the excitation the line received [one of
    # information, exponential]
    gain_schedule: information
    # gain schedule: floor of the gain of a line (0 = constant alpha) [0 .. 1e6]
    alpha_final: 5.0
    # information schedule: gain x information product once informed (the error decays like
    # I^-alpha_kappa; 1 = least squares) [0.001 .. 1e6]
    alpha_kappa: 10.0
    # exponential schedule: excitation int sigma_1^2 dt over which the gain decays by 1/e
    # [1e-6 .. 1e6]
    alpha_info: 0.3
    # observer: start a line again from its normal (like a new id) when its innovation |h -
    # h_hat| exceeds this (rad) on 3 messages in a row: a track that jumped to another edge
    # otherwise leaves the observer stuck (0 = never; a normal that jumps to a plane the
    # state cannot be integrated to restarts its line in any case) [0 .. 3.15]
    restart_innovation: 0.05
    # depth (m) of the initial guess chi_hat of a new line [0.05 .. 100]
    initial_depth: 1.0
    # drop a line id unseen for this long (s, stamp time) [0.01 .. 60]
    id_timeout: 1.0
    # longest measurement interval (s) integrated; longer gaps (normals or odometry) restart
    # the interval [0.001 .. 10]
    max_gap: 0.5
    # hold the newest odometry twist this long (s) past its stamp [0 .. 1]
    odom_hold: 0.25
    # filter: std (rad) of the measured normals h per tangent axis [1e-7 .. 0.5]
    noise_h: 0.0005
    # filter: relative std of each odometry twist component (0 = exact odometry) [0 .. 1]
    noise_twist: 0.02
    # filter: a line is reported converged when its largest std (chart coordinates: rad, 1/m)
    # is at most this [1e-9 .. 10]
    converged_std: 0.01
    # filter: reject a line's normal whose normalised innovation squared (2 dof) exceeds this
    # and whose innovation angle exceeds gate_angle, so that an outlier does not pull the
    # lines correlated with it; 3 rejections in a row restart the line (0 = no gate) [0 ..
    # 1e6]
    gate_nis: 30.0
    # filter: innovation angle (rad) below which a normal is never rejected by the gate
    # (guards against a noise_h set too small) [0 .. 3.15]
    gate_angle: 0.01
    # filter: lower the twist noise (down to 1e-4 of noise_twist^2) while the normals agree
    # with the predictions 10 times better than the model says and than the twist noise alone
    # would allow (near-exact odometry; two CUSUM tests); it returns to noise_twist as soon
    # as the normals fit the model
    adapt_twist: true
    # longest RK4 sub-step (s) [0.0001 .. 0.1, read-only]
    max_substep: 0.034
    # low-pass time constant (s) on odometry twists, 0 = off [0 .. 5, read-only]
    odom_smoothing: 0.0
    # required frame_id of lines/normals (empty: any) [read-only]
    camera_frame: camera_optical_frame
    # required child_frame_id of odom (empty: any) [read-only]
    base_frame: base_link
    # half length (m) of the line segments drawn in lines/markers [0.01 .. 100]
    marker_half_length: 1.0
    # publish lines/markers and active_sfm/status at most once per this stamp interval (s); 0
    # = markers with every estimate (the status never more often than 0.1 s) [0 .. 10]
    aux_period: 0.1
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
