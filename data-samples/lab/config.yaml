database:
  image_topic: null
  pose_source: tf
  map_frame: map
  base_frame: base_link
  rate_hz: 5.0
  pose_tolerance_s: 0.2
  min_dist: 0.15
  min_yaw_deg: 10.0
model:
  backbone: resnet50
  weights: null
  device: auto
  batch_size: 16
  dtype: float32
query:
  image_topic: null
  rate_hz: 2.5
  spin_min_rate: 0.3
  spin_max_speed: 0.1
  start_s: null
  end_s: null
retrieval:
  metric: euclidean
  top_n: 5
cluster:
  eps: 0.9
  min_samples: 15
  lower_min_samples: true
  mode: thesis
  top_k: 1
  scan_check: false
filter:
  particles: 1000
  kld: false
  min_particles: 500
  max_particles: 2000
  pf_err: 0.05
  pf_z: 0.99
  alphas:
  - 0.2
  - 0.2
  - 0.2
  - 0.2
  z_hit: 0.5
  z_rand: 0.5
  sigma_hit: 0.2
  laser_max_range: 12.0
  likelihood_max_dist: 2.0
  beams: 60
  likelihood_scale: 1.0
  update_min_d: 0.05
  update_min_a: 0.05
  resample_ess: 0.5
  init_sigma_xy: 0.5
  init_sigma_yaw: 3.141592653589793
  converge_score: 0.85
  converge_spread: 0.3
  time_limit_s: 30.0
eval:
  success_dist: 0.5
  success_yaw_deg: 15.0
  gt_tolerance_s: 0.05
detect:
  detector: max-weight
  threshold: null
  min_duration_s: 0.5
  init_sigma_xy: 0.1
  init_sigma_yaw: 0.1
  alpha_fast: 0.1
  alpha_slow: 0.001
sim:
  world: lab
  trials: 3
  env: both
  format: mcap
  image_width: 160
  image_height: 120
  camera_rate_hz: 2.5
  gt_format: vicon-tracker
  odom_alphas:
  - 0.02
  - 0.02
  - 0.02
  - 0.02
  raw_images: false
  mapping_spacing: 4.0
  mapping_spin_every: 2
seed: 7
