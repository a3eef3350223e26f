# A tour of every room of the simulated cabin (config/worlds/cabin.yaml: 7 x 15 m, kitchen and
# living room in the south, bedroom, corridor and bathroom in the north, joined by doors), every
# device simulated, the physics stepped as fast as the CPU allows. The legs go through doors,
# so they are planned on the map (nav.planner: grid, the default; docs/navigation.md "Planner").
# Run:
#   huskyloc nav --config config/sim-cabin.yaml --set nav.pose_source=beacon --report runs/nav-cabin
# Compare pose sources with --set nav.pose_source=beacon|localiser|fused (the last two need a
# model of the cabin at localiser.model, trained as docs/training.md says).
sim:
  world: cabin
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
  model: models/cabin/model.onnx
nav:
  pose_source: localiser
  waypoints: config/waypoints/cabin-tour.yaml
  planner: grid               # the default; none = the paper's straight legs (refused in doors)
  distance_tolerance_m: 0.5   # T_d (paper)
  angle_tolerance_deg: 5      # T_a (paper)
  step_m: 1.0                 # paper
  linear_mps: 0.3
  angular_radps: 0.5
  # half the Husky's width (0.335 m) and a 3.5 cm margin (the apartment has 6.5 cm): between
  # the bedroom door's south jamb and the corridor's coat stand the map leaves 0.9 m, so at
  # 0.4 m the robot's centre had a 5 cm band there, less than beacon noise plus a step's
  # heading error, and the bedroom was given up in 2 of 2 tries; at 0.37 m, 11 cm
  step_clearance_m: 0.37
  waypoint_timeout_s: 600     # the longest leg is about 6 m round furniture and through a door
  log_dir: runs/nav
