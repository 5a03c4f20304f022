# graphbounce robot profile: default (graphbounce's built-in defaults; every key, with its meaning and unit)
# read with --params FILE; override one key with --set section.key=value

robot:  # the robot's body and sensors
  name: default  # profile name (free text, e.g. turtlebot3)
  radius: 0.2  # robot radius (m); the map is inflated by it
  drive: omni  # "diff" (forward speed and yaw rate) or "omni" (holonomic)
  odom_rate_hz: 50.0  # odometry message rate (Hz)
  imu_rate_hz: 400.0  # IMU sample rate (Hz)
  heading_source: gyro-fused  # odometry heading from the "wheels" (encoders only) or "gyro-fused" (integrates the gyro and its bias)
  slip_window: 0.06  # wheel slip after an impact (s), as the simulator's robot zoo simulates it

topics:  # topic names of recorded runs
  odom: /odom  # nav_msgs/Odometry topic
  imu: /imu  # sensor_msgs/Imu topic
  initialpose: /initialpose  # geometry_msgs/PoseWithCovarianceStamped start-pose topic
  ground_truth: /ground_truth  # geometry_msgs/PoseStamped ground-truth topic (evaluation only)
  bumper: null  # bumper/hazard topic used as a contact source (null: none)

odometry_noise:  # the one odometry error model (estimators, planner, navigation)
  xy_per_sqrt_m: 0.035  # position random walk per distance, m/sqrt(m) (variance grows by xy^2 * metres, per axis)
  xy_per_sqrt_s: 0.002  # position random walk per time, m/sqrt(s) (floor while standing/turning)
  yaw_per_sqrt_m: 0.01  # heading random walk per distance, rad/sqrt(m)
  yaw_per_sqrt_s: 0.002  # heading random walk per time, rad/sqrt(s) (gyro-bias-like drift)

detection:  # IMU contact detector
  threshold: 2.0  # lowest threshold on the smoothed XY acceleration (m/s^2) that opens an event
  noise_k: 5.0  # noise multiplier: threshold = max(threshold, drive_acc + noise_k * noise) with the measured quiet-time ...
  drive_acc: 1.0  # largest XY acceleration of the drive itself (m/s^2): the signal level while driving reaches it, so the ...
  smooth: 0.02  # length of the moving mean of the raw samples (s)
  baseline: 0.25  # length of the baseline mean before the moving mean (s); the change signal is the moving mean minus it ...
  window: 0.04  # minimum length of an event's window after its opening (s)
  window_max: 0.2  # longest window (s): it is extended while the pulse lobe lasts
  refractory: 0.3  # no new event opens within this time of the previous opening (s)
  release: 0.1  # no new event opens within this time of the previous window's end (s)
  lobe_fraction: 0.25  # fraction of the window's peak magnitude a sample needs to be part of a lobe
  min_impulse: 0.02  # smallest velocity change of the pulse lobe of an accepted event (m/s)
  noise_block: 0.5  # length of one noise-measurement block (s)
  noise_history: 5.0  # the noise in use is the largest block value within this time (s)
  noise_min_samples: 10  # fewest quiet samples a block needs to give a noise value
  initial_noise: 0.0  # noise of the signal assumed before the first block is measured (m/s^2)

smoother:  # collision-factor smoother
  keyframe_dt: 1.0  # a keyframe at least every this many seconds of odometry (s)
  keyframe_distance: 0.3  # ... or every this many metres travelled (m)
  keyframe_yaw: 0.3  # ... or every this much rotation (rad)
  contact_distance_sigma: 0.0067  # contact ESDF = 0 sigma (m)
  contact_normal_sigma: 0.047  # ESDF normal vs measured force direction sigma (unit-vector components ~ rad)
  robust: huber  # M-estimator on the contact factors: "huber", "cauchy" or None
  robust_k: 1.345  # its threshold (sigmas)
  free_space: near  # where one-sided free-space factors go: "none", "near" (keyframes whose predicted position is within ...
  free_space_sigma: 0.01  # free-space factor sigma (m)
  free_space_near: 0.25  # the "near" distance (m)
  contact_init: true  # initialise contact keyframes from the best contact hypothesis (grid search)
  contact_gate: 200.0  # reject a contact whose best hypothesis costs more than this (chi^2 of the prediction's Mahalanobis ...
  gate_widen: 2.0  # a contact over contact_gate is tested again against a prediction this many times more uncertain (variance) ...
  contact_min_approach: 0.02  # a contact needs the odometry to have moved toward the obstacle (against the measured force direction) at ...
  contact_approach_window: 0.5  # that window (s)
  hypothesis_sigmas: 3.5  # grid-search half-width (sigmas of the predicted position)
  contact_iterations: 3  # extra iSAM2 iterations after a contact (the ESDF is non-smooth)
  contact_match_dt: 0.25  # a contact reported after the keyframe that covers it attaches to the nearest keyframe if within this time (s)
  lag: 60.0  # fixed-lag smoother window (s): long enough to hold the keyframes between two contacts (bump tours space ...
  relinearize_threshold: 0.01  # iSAM2 relinearization threshold (tangent units)
  relinearize_skip: 1  # iSAM2 relinearize every n updates
  batch_optimizer: gn  # "gn" (Gauss-Newton, robust on the non-smooth ESDF) or "lm"
  batch_max_iterations: 30  # batch optimizer iteration cap
  batch_incremental: auto  # the incremental pass that builds and initialises the batch graph: "isam2", "fixed-lag" or "auto" ...
  batch_auto_fixed_lag_s: 600.0  # that run length (s)
  batch_hypotheses: true  # batch re-solves from alternative hypotheses at ambiguous contacts
  hypothesis_widen: 2.0  # contact sigmas are multiplied by this while hypotheses are compared
  hypothesis_optimizer: lm  # optimizer of the alternative-hypothesis re-solves ("lm": a descent method, stays in the basin it starts ...
  rescue_cost: 25.0  # iSAM2 mode: a contact whose best hypothesis costs more than this (a surprise: the estimate may have locked ...
  outlier_check: 3.0  # batch leave-one-out test for contacts whose own factor error exceeds this (gtsam error units, 0.5 chi^2); ...
  outlier_drop: 8.0  # ... a contact is removed if the graph error drops by more than this without it
  outlier_max_checks: 50  # at most this many leave-one-out tests
  outlier_max_fraction: 0.15  # remove at most this fraction of the contacts (at least one): when the estimate is in a wrong basin every ...
  batch_window_keyframes: 800  # above this many keyframes, hypothesis and outlier re-solves use a local window (two contacts either side, ...
  rescue_max_keyframes: 3000  # no iSAM2 rescue beyond this graph size (bounded cost)
  detect_from_imu: true  # run the streaming IMU contact detector inside add_imu
  calibration: true  # estimate odometry calibration c = (forward scale, lateral scale, yaw-rate scale, yaw-rate bias rad/s) as ...
  calib_sigmas: [0.03, 0.04, 0.03, 0.004]  # prior 1-sigma of c (fractions, fractions, fraction, rad/s)
  calibrated_noise:  # odometry noise left after calibration (white part): the prior of the noise self-calibration
    xy_per_sqrt_m: 0.002  # position random walk per distance, m/sqrt(m) (variance grows by xy^2 * metres, per axis)
    xy_per_sqrt_s: 0.0004  # position random walk per time, m/sqrt(s) (floor while standing/turning)
    yaw_per_sqrt_m: 0.0008  # heading random walk per distance, rad/sqrt(m)
    yaw_per_sqrt_s: 0.0004  # heading random walk per time, rad/sqrt(s) (gyro-bias-like drift)
  noise_measure: true  # measure the white odometry noise from the odometry's own high-frequency content (measure_odometry_noise) ...
  noise_measure_every: 5.0  # that period (s)
  noise_measure_distance: 0.5  # with a measurement, the per-distance terms are multiplied by this (the measured white noise already ...
  noise_adapt: true  # online running estimate of the odometry noise level (variance scales of the translation and heading parts) ...
  noise_adapt_floor: 1.0  # the online scales never go below this (online, a few small innovations must not make the odometry ...
  noise_fit: true  # batch: variance-component estimation of the odometry (translation, heading) and contact (distance, normal) ...
  noise_prior_dof: 4.0  # weight of the profile's values (pseudo-observations of an inverse-gamma prior at scale 1) in both estimates
  noise_prior_dof_measured: 30.0  # the same for the odometry components when the white noise was measured from the odometry (a measurement ...
  noise_fit_relax: 1.5  # over-relaxation of the VCE ratio step (1 = plain fixed point)
  noise_fit_iterations: 4  # at most this many VCE re-solves
  noise_fit_tol: 0.05  # stop the VCE when every scale changes by less than this fraction
  noise_scale_bounds: [0.05, 400.0]  # variance scales are clamped to this range (relative to the profile)
  impact_window: 0.4  # after an accepted contact, odometry motion into the surface (against the force direction) for at most this ...
  impact_window_mode: auto  # "auto" (the window ends at the first odometry step whose reported speed into the surface is below ...
  impact_slip_speed: 0.03  # that speed (m/s)
  impact_max_cost: 12.0  # only contacts whose best hypothesis costs at most this (chi^2) open a window
  contact_timing: pulse-end  # "pulse-end" (offline: a contact stamp is moved to the end of its impact pulse measured in the IMU, ...
  heading_source: auto  # where the odometry heading comes from: "gyro" (it integrates the IMU gyro: the IMU yaw rate is not fused ...
  gyro_noise: 0.0003  # white noise density of the IMU yaw rate (rad/sqrt(s)) used for the heading part when the gyro is fused ...
  gyro_calib_sigmas: [0.01, 0.004]  # prior 1-sigma of the yaw-rate scale (fraction) and bias (rad/s) of the calibration when the gyro is fused: ...

filters:  # EKF, PF and dead-reckoning baselines
  ekf:  # Collision-EKF options
    noise_calibration: measured  # "measured" (the per-time terms of noise are replaced by the white odometry noise measured from the run, ...
    measured_distance_factor: 0.25  # that factor
    yaw_bias_sigma: 0.002  # pose state: prior 1-sigma of a heading-rate bias state (rad/s; a gyro bias; 0: no such state)
    yaw_scale_sigma: 0.01  # pose state: prior 1-sigma of a yaw-increment scale error state (fraction; wheel-derived heading; 0: none)
    scale_sigma: 0.0  # pose state: prior 1-sigma of a translation scale error state (fraction; 0: none)
    state: pose  # "position" (the paper's filter: x, y; heading from dead reckoning) or "pose" (x, y, heading; beyond the ...
    initial_sigma_xy: 0.05  # 1-sigma of the start position (m) when the run carries no covariance
    initial_sigma_yaw: 0.02  # 1-sigma of the start heading (rad) when the run carries no covariance (pose state)
    sigma_d: 0.03  # measurement noise of the contact distance z = ESDF(p) = 0 (m), R = sigma_d^2
    sigma_f: 0.05  # measurement noise of the contact direction (rad): the force direction rotated by the heading equals the ...
    direction_gate: 0.6  # a direction innovation larger than this is not applied (rad; pose state)
    collisionless: false  # apply the Fig. 3b update when the prediction is inside an obstacle (off by default: with a drifting ...
    sigma_free: 0.05  # measurement noise of the collisionless update (m)
    iterations: 1  # 1 = the paper's EKF; > 1 iterated EKF (relinearise at the updated state)
    min_grad_norm: 0.2  # skip an update where |grad ESDF| is below this (medial axes, m/m)
    max_contact_gap: 0.25  # a contact farther than this from every odometry stamp is dropped (s)
    slip_window: 0.3  # after a contact, odometry into the obstacle is slip and is removed, until the robot stops pushing, at most ...
    contact_source: auto  # where contacts come from when none are given (see graphbounce.contacts.resolve_contacts)
  pf:  # Collision-PF options
    n_particles: 1000  # number of particles N
    state: pose  # "pose" (x, y, yaw per particle) or "position" (the paper's exact filter: x, y; heading from odometry)
    noise_scale: 1.0  # multiplies the prediction noise's standard deviations
    noise_calibration: measured  # "measured" (the per-time terms of noise are replaced by the white odometry noise measured from the run ...
    measured_distance_factor: 0.1  # that factor
    init: gaussian  # "gaussian" around the known start or "uniform" over free space (unknown start)
    initial_sigma_xy: 0.05  # start position 1-sigma (m) when the run gives no covariance
    initial_sigma_yaw: 0.02  # start heading 1-sigma (rad) when the run gives no covariance (pose state)
    slip_window: 0.3  # after a contact, odometry into the obstacle is slip and is removed, until the robot stops pushing, at most ...
    yaw_bias_sigma: 0.002  # 1-sigma of a per-particle heading-rate bias drawn at the start (rad/s; pose state; 0: none): the odometry ...
    yaw_bias_jitter: 0.0003  # 1-sigma added to each resampled particle's bias (rad/s)
    yaw_scale_sigma: 0.01  # 1-sigma of a per-particle yaw-increment scale error (fraction; pose state; 0: none): heading drift with ...
    yaw_scale_jitter: 0.001  # 1-sigma added to each resampled particle's yaw scale (fraction)
    scale_sigma: 0.01  # 1-sigma of a per-particle translation scale error (fraction; pose state; 0: none)
    scale_jitter: 0.001  # 1-sigma added to each resampled particle's translation scale (fraction)
    sigma_d: 0.02  # contact distance standard deviation of Eq. 2 (m)
    sigma_f: 0.05  # force-direction standard deviation of Eq. 2 (on the unit-vector difference)
    use_direction: true  # include the force-direction term of Eq. 2
    normal_source: normal  # "normal" (ESDF normal field) or "gradient" (bilinear ESDF gradient, normalised)
    resample: ess  # "ess" (when ESS < ess_fraction * N) or "always" (after every update, the paper)
    ess_fraction: 0.5  # ESS threshold as a fraction of N
    collisionless: true  # apply the one-sided free-space weight (Fig. 3b)
    sigma_free: 0.03  # its standard deviation (m)
    free_every: 10  # check free space every this many odometry steps
    chunk_steps: 64  # maximum odometry steps predicted in one vectorised block
    max_contact_gap: 0.25  # contacts farther than this from every odometry stamp are dropped (s)
    contact_source: auto  # see graphbounce.contacts.resolve_contacts
    snapshots: true  # keep particle snapshots before/after each contact update in extras (for viz)
  odom:  # dead-reckoning options
    initial_sigma_xy: 0.05  # 1-sigma of the start position (m) when the run gives no covariance

planner:  # bounce planner
  roadmap:  # sampling and pruning (RoadmapConfig)
    bounce_spacing: 0.3  # spacing (m) of bounce samples along the contact surface
    free_margin: 0.6  # ESDF value (m) of the free-sample contour (paper: 0.6 m)
    free_spacing: 0.6  # spacing (m) of free samples along that contour
    skeleton: true  # add medial-axis free samples where the clearance is below free_margin
    skeleton_spacing: 0.5  # spacing (m) of those samples
    search_range: 15.0  # kd-tree range (m) for connecting samples (paper: 15 m)
    edge_clearance: 0.05  # minimum ESDF (m) along edges away from contact endpoints
    approach_angle_deg: 60.0  # largest angle between an edge into a bounce sample and the inward normal
    depart_min_cos: 0.34  # smallest cosine between an edge leaving a bounce sample and its normal
    hit_depth_cells: 4.0  # how far (cells) beyond a bounce sample the edge must stay inside the obstacle (checked every half cell ...
    min_normal_norm: 0.9  # bounce samples whose interpolated normal is shorter are dropped (corners, medial axes)
    check_step_cells: 0.45  # fine collision-check step (cells), < 0.5
    coarse_factor: 8  # fine steps per coarse step of the accelerated check
    spanner_eps: 0.01  # drop an edge a -> c when a kept two-edge path a -> b -> c through a free sample b is at most 1 + ...
  speed: 0.3  # constant driving speed along edges (m/s)
  contact_sigma: 0.02  # contact-distance standard deviation (m); R = contact_sigma^2 in Eq. 7
  max_labels: 4  # label-set bound per node of the Pareto search
  dominance_rel_tol: 0.03  # relative covariance epsilon of the label dominance (0 = exact)
  search: pareto  # "pareto" (default) or "alg1"
  use_heuristic: true  # A* ordering (with the heuristic of geodesic_heuristic) instead of plain best-first
  start_contact_tolerance: 0.05  # a start this far inside the inflated obstacle (m) is still accepted as "at contact" (the robot just ...
  diagnose_failures: true  # on failure, run the bottleneck (min-max uncertainty) search for the reason and the smallest feasible ...
  geodesic_heuristic: true  # A* heuristic = the exact shortest roadmap distance to the goal (one scipy Dijkstra per goal on the ...
  diagnose_labels: 5  # label-set bound of that search (a full set takes a less uncertain candidate in place of its most similar ...
  band: 0.3  # largest batch width (m) of the label search: labels whose length + heuristic is within the width of the ...
  band_rel: 0.005  # the batch width is min(band, band_rel * d), d the shortest roadmap distance from the start to the goal ...
  bottleneck_band: 0.001  # uncertainty bucket (m) of the failure diagnosis, > 0: the reported smallest feasible threshold is at most ...
  progress: true  # print progress lines on stderr for calls running longer than 2 s
  cache: true  # use the roadmap cache (memory and disk, cache)

nav:  # closed-loop navigation
  threshold: 0.25  # planner uncertainty threshold (m, 1-sigma semi-major axis)
  speed: 0.3  # cruise speed (m/s)
  control_dt: 0.05  # control period (s)
  arrive_tolerance: 0.06  # a waypoint is reached when the estimate is within this distance (m)
  lookahead: 0.3  # the controller aims this far ahead along the current segment (m)
  bounce_overshoot: 0.4  # a planned contact counts as missed after driving this far past the expected contact point (m), or ...
  miss_sigmas: 3.0  # that many standard deviations (the wall may be that much further than the estimate says; a contact tells ...
  max_overshoot: 1.5  # but never further past the expected contact than this (m)
  backoff: 0.2  # distance to back off along the contact normal after a contact (m)
  settle: 0.15  # pause after a contact before backing off (s)
  replan_margin: 0.05  # replan at a waypoint whose estimated uncertainty exceeds the predicted one by more than this (m)
  max_duration: 900.0  # give up after this much robot time (s)
  max_replans: 60  # give up after this many replans
  relax_factor: 1.05  # when the threshold is infeasible from the current state, replan with the smallest feasible threshold times ...
  adapt_noise: true  # keep the planner's process noise consistent with the estimator's: after every contact-free segment, ...
  miss_free_space: false  # after a missed planned contact, add a one-sided free-space observation (ESDF >= miss_margin) at the ...
  miss_margin: 0.0  # that observation's margin (m)
  noise_scale0: 1.0  # initial variance multiplier of the planner's noise (1: the profile's odometry noise as it is; a different ...
  noise_scale_bounds: [0.5, 400.0]  # clip range of that multiplier
  consistency: true  # keep the estimator's covariance consistent with what the loop observes (the guards below); off: the loop ...
  miss_sigma: null  # after a missed planned contact, the position covariance is inflated along the planned wall normal by this ...
  miss_lateral_sigma: 0.15  # ... and along the wall by this one (m)
  consistency_gate: 13.8  # a contact whose innovation (the estimate's jump at the contact, Mahalanobis squared under the pre-contact ...
  alt_cost_gap: 4.0  # hypothesis cost gap (chi^2 units) under which an alternative face counts; a contact the estimator settles ...
  hypothesis_gap: 9.0  # the per-face hypothesis search keeps faces within this cost of the best (chi^2 units; at least alt_cost_gap)
  restart_estimator: true  # apply an inflation by restarting the online smoother from the current estimate with the inflated ...
  arrive_max_uncertainty: null  # declare arrival only when the position uncertainty (1-sigma semi-major, m) is at most this (None: the ...
  max_confirmations: 6  # at most this many confirming attempts at the goal; still doubtful after them, the loop stops with reason ...
  confirm_bump: true  # a confirming attempt at the goal bumps the nearby wall whose normal carries the most position variance ...
  confirm_range: 3.0  # how far from the estimate a wall may be for that bump (m)
  confirm_prior_max: 0.3  # a consistent contact confirms the estimate only when its prior position uncertainty (1-sigma semi-major, ...
  confirm_gate: 5.99  # ... and its innovation (Mahalanobis squared, 2 dof) at most this
  confirm_angle: 30.0  # ... and, in a planned bump, the felt force within this angle (deg) of the planned wall normal (and the ...
  recover_above: 2.0  # in bounce mode, before a plan from a position uncertainty (1-sigma semi-major) above this multiple of the ...
  max_recoveries: 10  # that limit
  confirm_after: 5.0  # the estimate is also doubtful at the goal when the robot has driven more than this far (m, by the ...
  smoother_free_space: none  # the online smoother's free-space factors during navigation ("none", "near", "all"; None: the smoother ...
  flat_face_widen: true  # when every uncovered alternative of a contact lies on the best hypothesis' own flat face (normals within ...
