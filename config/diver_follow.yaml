# diver_follow parameters, per node: the keys an operator tunes (meaning; unit; range), then
# the advanced ones; every key is described by `ros2 param describe /<node> <key>`. Generated
# by `diver-follow params` from the tables in the code (a test keeps them equal). Dotted names
# (`yaw.kp`) may also be nested (`yaw: {kp: 1.2}`). Write floats with a decimal point.

detector:
  ros__parameters:
    # which camera topic to read: raw = 'image' (sensor_msgs/Image), compressed =
    #   'image/compressed' (sensor_msgs/CompressedImage); start-up only
    input: "raw"
    # publish diver/debug_image: the frame with the trajectories coloured by score and the best
    #   candidate marked
    publish_debug_image: false
    # width each frame is reduced to (INTER_AREA); the height keeps the source aspect ratio; px;
    #   [32, 1024]
    work_width: 192
    # temporal window; the frequency bins are 1/window_s apart; s; [0.5, 10]
    window_s: 2.0
    # low edge of the kick band; Hz; [0.05, 20]
    band_lo_hz: 1.0
    # high edge of the kick band; Hz; [0.1, 30]
    band_hi_hz: 2.0
    # mode: map = peaks of the dense kick map (default); ratio, bhattacharyya = the paper's modes
    #   (a) and (b) on the operators
    scoring: "map"
    # paper modes: in-band peak amplitude needed; all modes: the noise floor of the contrasts; % of
    #   mean luminance; [0, 100]
    min_amplitude: 0.6
    # most candidates reported per frame; [1, 10000]
    max_candidates: 8
    # map: detection threshold on the smoothed score; [0, 1e+06]
    map_threshold: 7.0
    # compensate the camera's own motion (global image shift, see ego_method)
    ego_motion: true
    # ---- advanced ----
    queue_depth: 2
    reference_file: ""
    subwindow: 0.08
    layout: "grid"
    anchors_x: 12
    anchors_y: 9
    num_angles: 8
    trajectory_lengths: [0.1, 0.05]
    analysis_rate_hz: 10.0
    decay_s: 2.0
    harmonic: true
    min_band_bins: 2
    ratio_threshold: 2.0
    similarity_threshold: 0.8
    similarity_max_hz: 5.0
    min_prominence: 1.6
    min_persistence_s: 1.0
    nms_radius: 1
    map_scale: 2
    map_pool: 1.5
    map_tau_s: 0.3
    map_max_low: 0.45
    map_hold: 0.15
    map_centroid_radius: 9.0
    map_seeds: 4
    hold_max_s: 4.0
    hold_confirm: 3
    ego_method: "pc"
    ego_min_response: 0.05
    ego_max_shift: 1.0

tracker:
  ros__parameters:
    # rate of the predict-only timer that keeps the estimate and state coming when spectra stop;
    #   Hz; [1, 200]
    publish_rate: 20.0
    # frame_id for outputs when none came with the spectra (timer outputs before any spectra)
    frame_id: ""
    # UKF state: 'position' = (x, y) as in the paper (5 sigma points); 'velocity' = (x, y, vx, vy)
    #   (9 sigma points; measured not better)
    state_model: "position"
    # 1-sigma noise of a detection centre, per axis; px; [0.5, 500]
    meas_noise_px: 10.0
    # speed at which the drift saturates (tanh); px/s; [1, 10000]
    max_speed_px_s: 150.0
    # Mahalanobis gate d^2 on the 2-D innovation (9.21 = chi-square 2 dof, 99 %); [0.1, 1000]
    gate_chi2: 9.21
    # a lost track re-acquires a candidate outside the gate above this similarity; [0, 1]
    reacquire_min_similarity: 0.5
    # gated detections (incl. the first) that confirm a track; [1, 1000]
    confirm_hits: 3
    # without a measurement the mean is predicted this long, then held; s; [0, 3600]
    predict_timeout: 0.5
    # without a measurement this long the track is 'lost'; s; [0.001, 3600]
    lost_timeout: 2.0
    # without a measurement this long the track is dropped; s; [0.001, 36000]
    forget_timeout: 6.0
    # ---- advanced ----
    ukf_alpha: 1.0
    ukf_beta: 2.0
    ukf_kappa: 1.0
    meas_noise_score_gain: 0.0
    init_sigma_px: 20.0
    init_speed_sigma_px_s: 60.0
    sigma_forward: 20.0
    sigma_vertical: 16.0
    sigma_sideways: 12.0
    accel_noise_rate: 2.0
    perp_drift_gain: 0.3
    drift_noise_gain: 4.0
    side_velocity_tau_s: 1.0
    border_margin_px: 40.0
    border_pull_px_s: 40.0
    heading_tau_s: 0.5
    velocity_tau_s: 0.5
    integration_step_s: 0.05
    score_weight: 1.0
    signature_weight: 1.0
    reacquire_signature_weight: 4.0
    signature_min_similarity: 0.1
    signature_alpha: 0.1
    signature_min_updates: 5
    kick_sigma_hz: 0.3
    switch_after_s: 1.2
    switch_evidence_ratio: 3.0
    tracklet_gate_px: 60.0
    stale_tolerance_s: 0.0

servo:
  ros__parameters:
    # yaw (horizontal image error): proportional gain; command per unit error; [0, 20]
    yaw.kp: 1.2
    # yaw (horizontal image error): integral gain; 1/s; [0, 20]
    yaw.ki: 0.1
    # yaw (horizontal image error): derivative gain, on the measurement; s; [0, 10]
    yaw.kd: 0.5
    # heave (vertical image error): proportional gain; command per unit error; [0, 20]
    heave.kp: 3.0
    # heave (vertical image error): integral gain; 1/s; [0, 20]
    heave.ki: 0.2
    # heave (vertical image error): derivative gain, on the measurement; s; [0, 10]
    heave.kd: 1.5
    # surge (range error): proportional gain; command per unit error; [0, 20]
    surge.kp: 0.6
    # surge (range error): integral gain; 1/s; [0, 20]
    surge.ki: 0.05
    # where the diver should sit horizontally in the image; fraction of image width; [0, 1]
    setpoint_x: 0.5
    # where the diver should sit vertically in the image; fraction of image height; [0, 1]
    setpoint_y: 0.5
    # desired range proxy (it grows as the diver nears); range_proxy units; [0.001, 1000]
    surge_setpoint: 0.3
    # a track measured longer ago than this is stale: commands ramp to zero; s; [0.01, 10]
    stale_timeout: 0.5
    # time to ramp the commands linearly to zero when stale or lost; s; [0, 10]
    ramp_down_time: 1.0
    # start with the servo enabled; start-up only
    enabled_at_start: false
    # which wrench axis the vertical image error drives; one of: heave, pitch, both; start-up only
    vertical_axis: "heave"
    # ---- advanced ----
    frame_id: "base_link"
    yaw.i_min: -0.4
    yaw.i_max: 0.4
    yaw.u_min: -1.0
    yaw.u_max: 1.0
    yaw.antiwindup: "conditional"
    yaw.kt: 1.0
    yaw.deadband: 0.01
    yaw.d_filter_tau: 0.1
    yaw.rate_limit: 2.0
    heave.i_min: -0.5
    heave.i_max: 0.5
    heave.u_min: -1.0
    heave.u_max: 1.0
    heave.antiwindup: "conditional"
    heave.kt: 1.0
    heave.deadband: 0.01
    heave.d_filter_tau: 0.1
    heave.rate_limit: 2.0
    surge.kd: 0.0
    surge.i_min: -0.2
    surge.i_max: 0.2
    surge.u_min: -0.3
    surge.u_max: 0.5
    surge.antiwindup: "conditional"
    surge.kt: 1.0
    surge.deadband: 0.05
    surge.d_filter_tau: 0.3
    surge.rate_limit: 0.5
    rate: 20.0
    surge_sign: 1
    heave_sign: 1
    pitch_sign: -1
    yaw_sign: 1

sim:
  ros__parameters:
    # scene of the synthetic world (diver-follow synth --list); the camera starts at the scene's
    #   scripted pose and then moves only by the thrust commands; start-up only
    scene: "pool_across"
    # random seed of the world; [0, 2.14748e+09]; start-up only
    seed: 0
    # camera frame rate; Hz; [1, 60]; start-up only
    fps: 10.0
    # image width; px; [64, 4096]; start-up only
    width: 768
    # image height; px; [48, 4096]; start-up only
    height: 576
    # yaw rate at full torque.z; rad/s; [0, 5]
    max_yaw_rate: 0.6
    # pitch rate at full torque.y; rad/s; [0, 5]
    max_pitch_rate: 0.3
    # vertical speed at full force.z; m/s; [0, 5]
    max_heave_speed: 0.3
    # forward speed at full force.x; m/s; [0, 5]
    max_surge_speed: 0.5
    # a thrust command older than this counts as zero; s; [0.01, 10]
    command_timeout: 0.5
    # ---- advanced ----
    yaw_tau: 0.4
    pitch_tau: 0.4
    heave_tau: 0.6
    surge_tau: 0.8
