# Best settings: what `vprtool` uses when no --config is given.
model:
  backbone: efficientnet-lite0   # real ImageNet weights that work offline (pip extra offline-weights)
retrieval:
  metric: cosine
  top_n: 5
cluster:
  mode: default      # votes ranking, yaw from the rotation, top-K hypotheses, scan check
  eps: 0.9
  min_samples: 15
  lower_min_samples: true
  top_k: 3
  scan_check: true
filter:
  particles: 1000
  init_sigma_xy: 0.4
  init_sigma_yaw: 0.35
  converge_score: 0.85
detect:
  detector: scan-fit   # the filter's convergence score: robust to people and moved furniture
