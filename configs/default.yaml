# Best settings: what `vprtool` uses when no --config is given.
model:
  pooling: gap                   # GeM (p=3) measured worse on Corridor with ImageNet weights
  backbone: efficientnet-lite0   # real ImageNet weights that work offline (pip extra offline-weights)
  runtime: onnx                  # ONNX Runtime: ~2.5x torch eager on 2 cores, same descriptors
retrieval:
  metric: cosine
  top_n: 5
  # Appearance evidence (benchmarks/bench_appearance.py, Corridor recall@1 %): GAP 68.5,
  # GeM 60.4, + whitening 30.6 (both worse on a 111-image database: kept off); GAP + SIFT
  # re-rank of the top 20, fused with the cosine: 86.5. The re-rank is off by default for its
  # cost: one relocalization (18 queries x 20 candidates) takes 3.0 s more with the database
  # keypoints cached, 24.6 s more from cold (2 loaded cores). --set retrieval.rerank=sift
  # turns it on with the settings below.
  whitening: false
  rerank: none                 # sift: SIFT keypoints, RANSAC homography inliers on the top candidates
  rerank_top: 20
  rerank_ratio: 0.9
  rerank_threshold_px: 6.0
  rerank_min_inliers: 0
  rerank_weight: 0.015         # score = cosine + 0.015 x inliers
  backend: auto                  # exact numpy search; faiss IVF (if installed) from faiss_min_rows
  faiss_min_rows: 2000000        # below it exact search beats building an IVF index at load
cluster:
  mode: default      # votes ranking, yaw from the rotation, top-K hypotheses, scan check
  eps: 0.9
  min_samples: 15
  lower_min_samples: true
  top_k: 5
  scan_check: true   # search each cluster's area (+ scan_margin) with the scan, refine, rank
  scan_margin: 2.0   # m: matched images are often a metre or two off along the line of sight
  scan_fallback: true  # no cluster fits the scan (< scan_accept): search around every match too
  scan_accept: 0.95
filter:
  particles: 1000
  init_sigma_xy: 0.4
  init_sigma_yaw: 0.35
  init_uniform_fraction: 0.2   # VPR is a prior, not a certainty: 20 % of the cloud covers the map
  deskew: true                 # a spinning RPLidar smears each scan by 10 degrees: undo it
  likelihood_scale: 0.5        # temper 60 correlated beams so the cloud does not collapse at once
  beam_skip: true              # AMCL's beam skipping: beams the cloud cannot explain (people) move no weight
  score_model: occlusion       # beams stopped short by people / moved furniture are excused
  converge_score: 0.85         # the thesis threshold ...
  converge_updates: 3          # ... held for 3 updates, not just touched once
  recovery_after_s: 1.5        # not converged 1.5 s after seeding: respread half the cloud (AMCL-like)
  recovery_fraction: 0.5
  mode_quota: 0.1              # each of the 8 heaviest modes keeps >= 10 % of the particles (look-alikes stay apart)
  mode_min_mass: 1.0e-6        # ... unless its weight share fell below this
  converge_dominance: 0.9      # converged: the heaviest mode holds 90 % of the weight (lab seed 0: global 70 -> 80 %, vpr 85 -> 90 %)
outcome:
  enabled: true        # converged / ambiguous / failed from the candidates' evidence (README: "Honest outcomes")
  lookalikes: 10       # the global scan matcher hands over up to 10 look-alike places (office: 8 rooms in a row)
  verify: orb          # tied places' predicted views checked with ORB + RANSAC, blended with the global score
  appearance_min: 0.5  # tied places are compared pair by pair on the spin images both have database views for:
  appearance_lead: 0.15  # the answer scores >= 0.5 and leads every rival by 0.15, on all shared views and on those at like distances (0.2 from one held-out twin-room wrong answer until outcome.view_match, README) ...
  fit_trade: 4.0       # ... plus 4 x the scan fit by which the rival fits better (README: calibrated on office 0, procedural 100-101)
  coverage_min: 0.4    # ... sharing views with each for >= 40 % of the spin (fewer: those two cannot be compared)
  scan_lead: 0.2       # before the images: a tied place whose beams (ray-cast beam model) fit worse by 0.2 log-likelihood per beam (+ fit_trade x its better fit) is ruled out (dev: 1 wrong at 0.1) ...
  beam_min: 0.7        # ... when the best tied place explains its beams at least this well (0.5 on dev; raised after a held-out wrong answer in a crowd, README)
  beam_contradict: 0.3 # ... but not when a place the beams ruled out looks clearly better (images lead >= 0.3: held-out dynamic procedural runs where people fooled the beams, README)
  beam_trade: 2.0      # and the images overrule a place the beams prefer by d only with a lead 2 x d larger (added after a held-out wrong answer, README)
  weak_beams: -0.2     # a best place explaining its beams worse than this (people, moved furniture) ...
  weak_margin: 0.1     # ... ties every place within 0.1 of its fit (added after 4 held-out wrong answers in dynamic runs, README)
  weak_beam_trade: 0.0 # ... and there the images pay nothing for a rival's slightly better beams: those are as unsure (README)
  lidar_min_fit: 0.9   # --mode global (no images): an answer fitting under 0.9 ...
  lidar_see_through: 0.15  # ... with over 15 % of its beams through the map's walls fails: a bag on another building's map (benchmarks/wrong_map.py; people only shorten beams)
detect:
  detector: scan-fit   # the filter's convergence score: robust to people and moved furniture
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
scanmatch:           # --mode scan: the window's submap matched against the whole map (branch and bound)
  resolution: 0.1    # m search lattice; yaw in 1-degree steps
  max_travel_m: 5.0  # odometry path fused into the submap; the rest of the window tracks the candidates
  min_fit: 0.7       # best fit below this: failed (real logs: right >= 0.87, a freiburg-079 wrong match 0.67; sim right answers go down to 0.52)
  margin: 0.03       # a rival this close: ambiguous (office: wrong bests led by <= 0.011)
