# huskyloc default configuration: everything simulated (the `cabin` world), so a fresh
# machine can run capture, training and navigation with no hardware.
# Real robots: see config/husky-a200.yaml and config/husky-a300.yaml.
sim:
  world: cabin
  realtime_factor: 0        # 0 = as fast as possible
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
capture:
  trigger_distance_m: 0.10
  trigger_angle_deg: 10
  walk: random
nav:
  pose_source: localiser
  distance_tolerance_m: 0.5
  angle_tolerance_deg: 5
  step_m: 1.0
