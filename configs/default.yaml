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
  init_uniform_fraction: 0.2   # VPR is a prior, not a certainty: 20 % of the cloud covers the map
  deskew: true                 # a spinning RPLidar smears each scan by 10 degrees: undo it
  likelihood_scale: 0.5        # temper 60 correlated beams so the cloud does not collapse at once
  converge_score: 0.85         # the thesis threshold ...
  converge_updates: 3          # ... held for 3 updates, not just touched once
  recovery_after_s: 1.5        # not converged 1.5 s after seeding: respread half the cloud (AMCL-like)
  recovery_fraction: 0.5
detect:
  detector: scan-fit   # the filter's convergence score: robust to people and moved furniture
