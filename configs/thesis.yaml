# The thesis' own parameters (chapter 3 and the thesis code), for reproducing Table 5.1.
# Needs real ResNet-50 ImageNet weights: --set model.weights=resnet50-0676ba61.pth or the torch hub cache.
database:
  min_dist: 0.15        # m
  min_yaw_deg: 10.0     # deg
  rate_hz: 5.0          # images captured at 5 Hz while mapping
model:
  backbone: resnet50    # global average pool, 2048-D
  pooling: gap
  runtime: torch        # the reference computation (eager torch); onnx gives the same descriptors faster
query:
  rate_hz: 2.5          # 18 images per turn at 1 rad/s
retrieval:
  metric: euclidean
  top_n: 5
  whitening: false      # raw descriptors
  rerank: none          # no local-feature re-rank
  backend: numpy        # exact brute force, as the thesis
cluster:
  mode: thesis          # centroid of the largest cluster; yaw = circular mean of matched yaws
  eps: 0.9              # m
  min_samples: 15
  lower_min_samples: true
  top_k: 1
  scan_check: false
filter:
  particles: 1000
  kld: false
  init_sigma_xy: 0.5
  init_sigma_yaw: 3.14159  # yaw unknown to the thesis' VPR
  converge_score: 0.85
  update_min_d: 0.05
  update_min_a: 0.05
detect:
  detector: max-weight # Eq. 3.11, with a particle-count-independent normalisation
topics:            # null = auto-detect by message type (--scan-topic, --odom-topic, --image-topic)
  scan: null
  odom: null       # or "tf": odometry from TF odom→base
  image: null
frames:            # null = from the message headers / TF tree (--base-frame; --set frames.KEY=...)
  map: null
  odom: null
  base: null
  laser: null
  camera: null
  laser_pose: null   # "x,y,yaw" in the base frame instead of TF
  camera_pose: null
  time_source: header  # header | receive (bag record times)
scanmatch:           # not in the thesis (lidar-only --mode scan); the same calibrated decision as default
  min_fit: 0.45
  margin: 0.03
