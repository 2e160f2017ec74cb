# diver_follow parameters: one block per node, one comment per key (meaning; unit;
# range; default). Generated from the tables in the code by `diver-follow params`; a
# test keeps this file equal to them. Write floats with a decimal point (the nodes also
# accept an integer for a float, other ROS tools may not).

detector:
  ros__parameters:
    # which camera topic to read: raw = 'image' (sensor_msgs/Image), compressed =
    #   'image/compressed' (sensor_msgs/CompressedImage); one of: raw, compressed; default:
    #   "raw"; read-only (start-up only)
    input: "raw"
    # frames held while the detector is busy; when full the oldest is dropped (and counted);
    #   unit: frames; range: [1, 100]; default: 2
    queue_depth: 2
    # publish diver/debug_image: the frame with the trajectories coloured by score and the best
    #   candidate marked; default: false
    publish_debug_image: false
    # reference amplitude spectrum YAML for the Bhattacharyya score; empty = the default
    #   shipped in config/reference_spectrum.yaml; default: ""
    reference_file: ""
    # width each frame is reduced to (INTER_AREA); the height keeps the source aspect ratio;
    #   unit: px; range: [32, 1024]; default: 192
    work_width: 192
    # operator subwindow size as a fraction of each working-image dimension; the Gaussian sigma
    #   is a quarter of it; unit: fraction; range: [0.02, 0.5]; default: 0.08
    subwindow: 0.08
    # operator placement: grid = the direction shapes tiled over anchors_x x anchors_y anchors;
    #   paper = the paper's Fig. 4 trajectories once; one of: grid, paper; default: "grid"
    layout: "grid"
    # anchor columns of the grid layout; range: [1, 32]; default: 12
    anchors_x: 12
    # anchor rows of the grid layout; range: [1, 32]; default: 9
    anchors_y: 9
    # directions of image motion per speed ring; directions = 1 + num_angles x rings; range:
    #   [1, 32]; default: 8
    num_angles: 8
    # grid layout: distance a subwindow travels over one window, per speed ring, as a fraction
    #   of the working width; unit: fraction; range: [0, 1]; default: [0.1, 0.05]
    trajectory_lengths: [0.1, 0.05]
    # temporal window; the frequency bins are 1/window_s apart; unit: s; range: [0.5, 10];
    #   default: 2.0
    window_s: 2.0
    # lowest rate of the uniform analysis grid: the frame rate divided by the largest integer
    #   keeping it at or above this; unit: Hz; range: [4, 1000]; default: 10.0
    analysis_rate_hz: 10.0
    # time constant of the exponential weighting of the window (recent samples weigh more);
    #   unit: s; range: [0.05, 100]; default: 2.0
    decay_s: 2.0
    # low edge of the kick band; unit: Hz; range: [0.05, 20]; default: 1.0
    band_lo_hz: 1.0
    # high edge of the kick band; unit: Hz; range: [0.1, 30]; default: 2.0
    band_hi_hz: 2.0
    # also look for the kick at twice the band (legs in antiphase); kick_hz is then half the
    #   peak's frequency; default: true
    harmonic: true
    # fewest frequency bins the kick band must hold to be resolved; unit: bins; range: [1, 50];
    #   default: 2
    min_band_bins: 2
    # mode: map = peaks of the dense kick map (default); ratio, bhattacharyya = the paper's
    #   modes (a) and (b) on the operators; one of: map, ratio, bhattacharyya; default: "map"
    scoring: "map"
    # ratio mode: kick-band / higher-band energy needed; range: [0, 1e+06]; default: 2.0
    ratio_threshold: 2.0
    # bhattacharyya mode: Bhattacharyya coefficient to the reference needed; range: [0, 1];
    #   default: 0.8
    similarity_threshold: 0.8
    # spectra are compared with the reference up to this frequency; unit: Hz; range: [0.5,
    #   100]; default: 5.0
    similarity_max_hz: 5.0
    # paper modes: in-band peak amplitude needed; all modes: the noise floor of the contrasts;
    #   unit: % of mean luminance; range: [0, 100]; default: 0.6
    min_amplitude: 0.6
    # map mode: an operator's or probe's score is its in-band peak x min(1, prominence / this);
    #   range: [0, 1000]; default: 1.6
    min_prominence: 1.6
    # paper modes on the grid layout: an operator is a candidate once its 3x3 anchor
    #   neighbourhood has passed this long; unit: s; range: [0, 10]; default: 1.0
    min_persistence_s: 1.0
    # non-max suppression radius over neighbouring anchors; unit: anchors; range: [0, 32];
    #   default: 1
    nms_radius: 1
    # most candidates reported per frame; range: [1, 10000]; default: 8
    max_candidates: 8
    # map: the kick map runs on the working image reduced by this factor (pyrDown steps: 1 =
    #   working resolution, 2 = half); range: [1, 4]; default: 2
    map_scale: 2
    # map: sigma of the spatial pooling of the per-pixel energies; unit: map px; range: [0.3,
    #   10]; default: 1.5
    map_pool: 1.5
    # map: time constant of the score map's smoothing in scene-fixed coordinates (0 = none);
    #   unit: s; range: [0, 10]; default: 0.3
    map_tau_s: 0.3
    # map: detection threshold on the smoothed score; range: [0, 1e+06]; default: 7.0
    map_threshold: 7.0
    # map: largest share of the energy below the kick band; the score fades out from half this
    #   share to all of it; range: [0, 1]; default: 0.45
    map_max_low: 0.45
    # map: hysteresis; near a previous frame's detection a peak needs only this fraction of
    #   map_threshold; range: [0, 1]; default: 0.15
    map_hold: 0.15
    # map: a detection's centre is the kick-energy centroid within this radius of the map peak
    #   (0 = the peak); unit: map px; range: [0, 50]; default: 9.0
    map_centroid_radius: 9.0
    # map: strongest moving-target seeds probed with the direction shapes each frame (0 = the
    #   stationary map alone); range: [0, 32]; default: 4
    map_seeds: 4
    # map: hold a confirmed kick detection by optical flow for at most this long after its last
    #   kick (0 = off); unit: s; range: [0, 60]; default: 4.0
    hold_max_s: 4.0
    # map: kick detections near one another within 1 s that start a hold; range: [1, 100];
    #   default: 3
    hold_confirm: 3
    # compensate the camera's own motion (global image shift, see ego_method); default: true
    ego_motion: true
    # camera shift measurement: pc = phase correlation of the whole frame; lk = Lucas-Kanade
    #   consensus of 8x6 cells; one of: lk, pc; default: "pc"
    ego_method: "pc"
    # phase-correlation peak response below which a frame's shift is taken as zero; range: [0,
    #   1]; default: 0.05
    ego_min_response: 0.05
    # largest compensated image shift over one window, as a fraction of the working width;
    #   unit: fraction; range: [0, 1]; default: 1.0
    ego_max_shift: 1.0

tracker:
  ros__parameters:
    # rate of the predict-only timer that keeps the estimate and state coming when spectra
    #   stop; unit: Hz; range: [1, 200]; default: 20.0
    publish_rate: 20.0
    # frame_id for outputs when none came with the spectra (timer outputs before any spectra);
    #   default: ""
    frame_id: ""
    # UKF state: 'position' = (x, y) as in the paper (5 sigma points); 'velocity' = (x, y, vx,
    #   vy) (9 sigma points; measured not better); one of: position, velocity; default:
    #   "position"
    state_model: "position"
    # Merwe sigma-point spread alpha (small state: 0.1-1); range: [0.1, 1]; default: 1.0
    ukf_alpha: 1.0
    # Merwe beta (2 is optimal for Gaussians); range: [0, 4]; default: 2.0
    ukf_beta: 2.0
    # Merwe kappa (3 - N = 1 for the 2-D state); range: [0, 3]; default: 1.0
    ukf_kappa: 1.0
    # 1-sigma noise of a detection centre, per axis; unit: px; range: [0.5, 500]; default: 10.0
    meas_noise_px: 10.0
    # R scaling by score: sigma = meas_noise_px * (1 + gain * (1 - score/best)); range: [0,
    #   10]; default: 0.0
    meas_noise_score_gain: 0.0
    # 1-sigma of the initial position (from one detection); unit: px; range: [0.5, 1000];
    #   default: 20.0
    init_sigma_px: 20.0
    # 1-sigma of the initial velocity ('velocity' model only); unit: px/s; range: [0.1, 5000];
    #   default: 60.0
    init_speed_sigma_px_s: 60.0
    # process noise density along the diver's heading (position random walk); unit: px/sqrt(s);
    #   range: [0, 1000]; default: 20.0
    sigma_forward: 20.0
    # process noise density for the diver's up/down motion; unit: px/sqrt(s); range: [0, 1000];
    #   default: 16.0
    sigma_vertical: 16.0
    # process noise density for the diver's sideways motion; unit: px/sqrt(s); range: [0.01,
    #   1000]; default: 12.0
    sigma_sideways: 12.0
    # 'velocity' model: acceleration density = sigma_* x this rate; unit: 1/s; range: [0.01,
    #   100]; default: 2.0
    accel_noise_rate: 2.0
    # speed at which the drift saturates (tanh); unit: px/s; range: [1, 10000]; default: 150.0
    max_speed_px_s: 150.0
    # share of the velocity across the heading kept in the drift (forward = 1); range: [0, 1];
    #   default: 0.3
    perp_drift_gain: 0.3
    # 'position' model: Q += gain x drift_dt^2 x Cov(drift input u); > 1 for the time
    #   correlation of u (4 gives NIS ~ 2 on generated data); range: [0, 100]; default: 4.0
    drift_noise_gain: 4.0
    # 'velocity' model: decay time of the velocity across the heading; unit: s; range: [0.01,
    #   1000]; default: 1.0
    side_velocity_tau_s: 1.0
    # width of the border zone that pulls inward; unit: px; range: [1, 10000]; default: 40.0
    border_margin_px: 40.0
    # inward pull speed at the image border; unit: px/s; range: [0, 10000]; default: 40.0
    border_pull_px_s: 40.0
    # smoothing time of the detector's direction vector; unit: s; range: [0.01, 60]; default:
    #   0.5
    heading_tau_s: 0.5
    # 'position' model: smoothing time of the track velocity that drives the drift; unit: s;
    #   range: [0.01, 60]; default: 0.5
    velocity_tau_s: 0.5
    # longest Euler sub-step inside f(x, dt); unit: s; range: [0.001, 1]; default: 0.05
    integration_step_s: 0.05
    # Mahalanobis gate d^2 on the 2-D innovation (9.21 = chi-square 2 dof, 99 %); range: [0.1,
    #   1000]; default: 9.21
    gate_chi2: 9.21
    # cost weight of -2 ln(score/best score) in the selection; range: [0, 100]; default: 1.0
    score_weight: 1.0
    # cost weight of -2 ln(signature similarity) while tracking; range: [0, 100]; default: 1.0
    signature_weight: 1.0
    # cost weight of -2 ln(signature similarity) while lost; range: [0, 100]; default: 4.0
    reacquire_signature_weight: 4.0
    # gated candidates less similar than this to a mature signature are rejected; range: [0,
    #   1]; default: 0.1
    signature_min_similarity: 0.1
    # a lost track re-acquires a candidate outside the gate above this similarity; range: [0,
    #   1]; default: 0.5
    reacquire_min_similarity: 0.5
    # running-signature update weight per measurement; range: [0.001, 1]; default: 0.1
    signature_alpha: 0.1
    # updates before the signature is used; range: [1, 10000]; default: 5
    signature_min_updates: 5
    # kick-frequency tolerance in the similarity; unit: Hz; range: [0.01, 10]; default: 0.3
    kick_sigma_hz: 0.3
    # gated detections (incl. the first) that confirm a track; range: [1, 1000]; default: 3
    confirm_hits: 3
    # without a measurement the mean is predicted this long, then held; unit: s; range: [0,
    #   3600]; default: 0.5
    predict_timeout: 0.5
    # without a measurement this long the track is 'lost'; unit: s; range: [0.001, 3600];
    #   default: 2.0
    lost_timeout: 2.0
    # without a measurement this long the track is dropped; unit: s; range: [0.001, 36000];
    #   default: 6.0
    forget_timeout: 6.0
    # a confirmed track without a gated measurement this long hands over to another diver's
    #   confirmed tracklet (0 = never switch); unit: s; range: [0, 3600]; default: 1.2
    switch_after_s: 1.2
    # a tracklet lasting switch_after_s with this many times the track's evidence (score EMA)
    #   takes the track over (0 = only when the track is stale); range: [0, 1000]; default: 3.0
    switch_evidence_ratio: 3.0
    # association radius of the other divers' tracklets (plus their motion); unit: px; range:
    #   [1, 10000]; default: 60.0
    tracklet_gate_px: 60.0
    # a frame at most this much older than the last is ignored quietly; an older one is a stamp
    #   outlier, dropped and counted (only a sustained jump resets); unit: s; range: [0, 10];
    #   default: 0.0
    stale_tolerance_s: 0.0

servo:
  ros__parameters:
    # frame_id of cmd_thrust (the vehicle body frame); default: "base_link"
    frame_id: "base_link"
    # yaw (horizontal image error): proportional gain; unit: 1 (command per error); range: [0,
    #   20]; default: 1.2
    yaw_kp: 1.2
    # yaw (horizontal image error): integral gain; unit: 1/s; range: [0, 20]; default: 0.1
    yaw_ki: 0.1
    # yaw (horizontal image error): derivative gain, on the measurement; unit: s; range: [0,
    #   10]; default: 0.5
    yaw_kd: 0.5
    # yaw (horizontal image error): lower clamp of the integral term; unit: command; range:
    #   [-1, 1]; default: -0.4
    yaw_i_min: -0.4
    # yaw (horizontal image error): upper clamp of the integral term; unit: command; range:
    #   [-1, 1]; default: 0.4
    yaw_i_max: 0.4
    # yaw (horizontal image error): lower output clamp; unit: command; range: [-1, 1]; default:
    #   -1.0
    yaw_u_min: -1.0
    # yaw (horizontal image error): upper output clamp; unit: command; range: [-1, 1]; default:
    #   1.0
    yaw_u_max: 1.0
    # yaw (horizontal image error): anti-windup strategy; one of: back_calculation,
    #   conditional, none; default: "conditional"
    yaw_antiwindup: "conditional"
    # yaw (horizontal image error): back-calculation tracking gain (0 = control_toolbox
    #   default); unit: 1/s; range: [0, 100]; default: 1.0
    yaw_kt: 1.0
    # yaw (horizontal image error): error deadband (P zero, integrator frozen inside); unit:
    #   error units; range: [0, 1]; default: 0.01
    yaw_deadband: 0.01
    # yaw (horizontal image error): time constant of the derivative low-pass (0 = none); unit:
    #   s; range: [0, 10]; default: 0.1
    yaw_d_filter_tau: 0.1
    # yaw (horizontal image error): output slew limit (0 = none); unit: command/s; range: [0,
    #   100]; default: 2.0
    yaw_rate_limit: 2.0
    # heave (vertical image error): proportional gain; unit: 1 (command per error); range: [0,
    #   20]; default: 3.0
    heave_kp: 3.0
    # heave (vertical image error): integral gain; unit: 1/s; range: [0, 20]; default: 0.2
    heave_ki: 0.2
    # heave (vertical image error): derivative gain, on the measurement; unit: s; range: [0,
    #   10]; default: 1.5
    heave_kd: 1.5
    # heave (vertical image error): lower clamp of the integral term; unit: command; range:
    #   [-1, 1]; default: -0.5
    heave_i_min: -0.5
    # heave (vertical image error): upper clamp of the integral term; unit: command; range:
    #   [-1, 1]; default: 0.5
    heave_i_max: 0.5
    # heave (vertical image error): lower output clamp; unit: command; range: [-1, 1]; default:
    #   -1.0
    heave_u_min: -1.0
    # heave (vertical image error): upper output clamp; unit: command; range: [-1, 1]; default:
    #   1.0
    heave_u_max: 1.0
    # heave (vertical image error): anti-windup strategy; one of: back_calculation,
    #   conditional, none; default: "conditional"
    heave_antiwindup: "conditional"
    # heave (vertical image error): back-calculation tracking gain (0 = control_toolbox
    #   default); unit: 1/s; range: [0, 100]; default: 1.0
    heave_kt: 1.0
    # heave (vertical image error): error deadband (P zero, integrator frozen inside); unit:
    #   error units; range: [0, 1]; default: 0.01
    heave_deadband: 0.01
    # heave (vertical image error): time constant of the derivative low-pass (0 = none); unit:
    #   s; range: [0, 10]; default: 0.1
    heave_d_filter_tau: 0.1
    # heave (vertical image error): output slew limit (0 = none); unit: command/s; range: [0,
    #   100]; default: 2.0
    heave_rate_limit: 2.0
    # surge (range proxy error): proportional gain; unit: 1 (command per error); range: [0,
    #   20]; default: 0.6
    surge_kp: 0.6
    # surge (range proxy error): integral gain; unit: 1/s; range: [0, 20]; default: 0.05
    surge_ki: 0.05
    # surge (range proxy error): derivative gain, on the measurement; unit: s; range: [0, 10];
    #   default: 0.0
    surge_kd: 0.0
    # surge (range proxy error): lower clamp of the integral term; unit: command; range: [-1,
    #   1]; default: -0.2
    surge_i_min: -0.2
    # surge (range proxy error): upper clamp of the integral term; unit: command; range: [-1,
    #   1]; default: 0.2
    surge_i_max: 0.2
    # surge (range proxy error): lower output clamp; unit: command; range: [-1, 1]; default:
    #   -0.3
    surge_u_min: -0.3
    # surge (range proxy error): upper output clamp; unit: command; range: [-1, 1]; default:
    #   0.5
    surge_u_max: 0.5
    # surge (range proxy error): anti-windup strategy; one of: back_calculation, conditional,
    #   none; default: "conditional"
    surge_antiwindup: "conditional"
    # surge (range proxy error): back-calculation tracking gain (0 = control_toolbox default);
    #   unit: 1/s; range: [0, 100]; default: 1.0
    surge_kt: 1.0
    # surge (range proxy error): error deadband (P zero, integrator frozen inside); unit: error
    #   units; range: [0, 1]; default: 0.05
    surge_deadband: 0.05
    # surge (range proxy error): time constant of the derivative low-pass (0 = none); unit: s;
    #   range: [0, 10]; default: 0.3
    surge_d_filter_tau: 0.3
    # surge (range proxy error): output slew limit (0 = none); unit: command/s; range: [0,
    #   100]; default: 0.5
    surge_rate_limit: 0.5
    # where the diver should sit horizontally in the image; unit: fraction of image width;
    #   range: [0, 1]; default: 0.5
    setpoint_x: 0.5
    # where the diver should sit vertically in the image; unit: fraction of image height;
    #   range: [0, 1]; default: 0.5
    setpoint_y: 0.5
    # desired range proxy (e.g. diver height / image height); the proxy must grow as the diver
    #   gets closer; unit: range_proxy units; range: [0.001, 1000]; default: 0.3
    surge_setpoint: 0.3
    # a track whose last measurement is older than this (now - stamp + time_since_update) is
    #   stale: ramp to zero; unit: s; range: [0.01, 10]; default: 0.5
    stale_timeout: 0.5
    # time to ramp the commands linearly to zero when stale or lost; unit: s; range: [0, 10];
    #   default: 1.0
    ramp_down_time: 1.0
    # servo update rate the node calls update() at; unit: Hz; range: [1, 200]; default: 20.0;
    #   read-only (start-up only)
    rate: 20.0
    # start with the servo enabled; default: false; read-only (start-up only)
    enabled_at_start: false
    # which wrench axis the vertical image error drives; one of: heave, pitch, both; default:
    #   "heave"; read-only (start-up only)
    vertical_axis: "heave"
    # sign from surge PID output to force.x; range: [-1, 1]; default: 1; read-only (start-up
    #   only)
    surge_sign: 1
    # sign from vertical PID output to force.z; range: [-1, 1]; default: 1; read-only (start-up
    #   only)
    heave_sign: 1
    # sign from vertical PID output to torque.y; range: [-1, 1]; default: -1; read-only (start-
    #   up only)
    pitch_sign: -1
    # sign from yaw PID output to torque.z; range: [-1, 1]; default: 1; read-only (start-up
    #   only)
    yaw_sign: 1

sim:
  ros__parameters:
    # scene of the synthetic world (diver-follow synth --list); the camera starts at the
    #   scene's scripted pose and then moves only by the thrust commands; default:
    #   "pool_across"; read-only (start-up only)
    scene: "pool_across"
    # random seed of the world; range: [0, 2.14748e+09]; default: 0; read-only (start-up only)
    seed: 0
    # camera frame rate; unit: Hz; range: [1, 60]; default: 10.0; read-only (start-up only)
    fps: 10.0
    # image width; unit: px; range: [64, 4096]; default: 768; read-only (start-up only)
    width: 768
    # image height; unit: px; range: [48, 4096]; default: 576; read-only (start-up only)
    height: 576
    # yaw rate at full torque.z; unit: rad/s; range: [0, 5]; default: 0.6
    max_yaw_rate: 0.6
    # yaw response time constant; unit: s; range: [0.01, 10]; default: 0.4
    yaw_tau: 0.4
    # pitch rate at full torque.y; unit: rad/s; range: [0, 5]; default: 0.3
    max_pitch_rate: 0.3
    # pitch response time constant; unit: s; range: [0.01, 10]; default: 0.4
    pitch_tau: 0.4
    # vertical speed at full force.z; unit: m/s; range: [0, 5]; default: 0.3
    max_heave_speed: 0.3
    # heave response time constant; unit: s; range: [0.01, 10]; default: 0.6
    heave_tau: 0.6
    # forward speed at full force.x; unit: m/s; range: [0, 5]; default: 0.5
    max_surge_speed: 0.5
    # surge response time constant; unit: s; range: [0.01, 10]; default: 0.8
    surge_tau: 0.8
    # a thrust command older than this counts as zero; unit: s; range: [0.01, 10]; default: 0.5
    command_timeout: 0.5
