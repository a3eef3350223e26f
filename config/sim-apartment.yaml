# The paper's live test in simulation: the `apartment` world (config/worlds/apartment.yaml,
# an 8 x 8 m studio like the paper's real room), every device simulated, the physics stepped
# as fast as the CPU allows. Run:
#   huskyloc nav --config config/sim-apartment.yaml \
#       --waypoints config/waypoints/apartment-loop.yaml --report runs/nav-apartment
# Compare pose sources with --set nav.pose_source=beacon|localiser|fused.
sim:
  world: apartment
  realtime_factor: 0        # 0 = as fast as possible; 1 = real time
  seed: 0
base:
  backend: sim
  cmd_timeout_s: 0.25
beacon:
  backend: sim
camera:
  backend: sim
  width: 320
  height: 240
pose:
  heading_source: beacon
  max_pose_gap_s: 0.25
map:
  # no map.path: the simulated world rasterises its own map (map_server conventions)
  inflation_margin_m: 0.1
localiser:
  model: models/apartment/model.onnx
nav:
  pose_source: localiser
  waypoints: config/waypoints/apartment-loop.yaml
  distance_tolerance_m: 0.5   # T_d (paper)
  angle_tolerance_deg: 5      # T_a (paper)
  step_m: 1.0                 # paper
  linear_mps: 0.3
  angular_radps: 0.5
  step_clearance_m: 0.4       # half the Husky's width (0.335 m) and a margin
  log_dir: runs/nav
