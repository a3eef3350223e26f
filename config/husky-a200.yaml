# huskyloc on a real Clearpath Husky A200 (RS-232 to the MCU, Clearpath's Horizon protocol).
#
#   huskyloc <verb> --config config/husky-a200.yaml
#   huskyloc base check --config config/husky-a200.yaml     # drives nothing; exit 0 = it answers
#
# Wiring: the DE-9 serial port on the user power panel, straight-through cable (not null
# modem), usually through the Prolific USB adapter Clearpath ships. systemd/99-huskyloc.rules
# gives it the stable name /dev/husky (add the user to `dialout`). Stop any ROS husky_base:
# two hosts on one serial line corrupt each other's frames. See docs/husky-base.md, "A200".

base:
  backend: a200
  cmd_timeout_s: 0.25       # no new command for this long -> zeros on the wire (next pump cycle)
  command_rate_hz: 20       # SET_DIFF_WHEEL_SPEEDS every 50 ms, zeros when idle (spec §6.6)
  max_linear_mps: 1.0       # body limits, clamped before the side speeds are computed
  max_angular_radps: 2.0
  a200:
    url: /dev/husky         # or hwgrep://067b:2303 (first Prolific adapter), spy:///dev/husky to hexdump
    baudrate: 115200
    track_width_m: 0.555    # Clearpath's effective track (DOC-A200) ...
    skid_multiplier: 1.875  # ... times this = 1.04 m used for commands and odometry; calibrate
    max_speed_mps: 1.0      # per side; sent as SET_MAX_SPEED, side ratio kept when saturating
    max_accel_mps2: 5.0     # ramp sent with every command and as SET_MAX_ACCEL (husky_base: 5.0)
    subscription_hz: 50     # encoder stream -> odometry
    safety_hz: 10           # safety flags: e-stop / lockout are seen within ~100 ms
    status_hz: 1            # voltages, currents, temperatures and power
    ack_timeout_s: 0.2      # husky_base: 200 ms, 3 retries, then give up on that frame
    ack_retries: 3
    ack_match: type         # UNCONFIRMED that the firmware echoes the type; "any" if start-up fails
    connect_timeout_s: 5.0
    reconnect_backoff_s: 0.5
    reconnect_backoff_max_s: 5.0
    silence_timeout_s: 1.0  # no frame from the MCU this long -> disconnected, reopen the port
    jump_guard_m: 0.165     # encoder steps beyond this (+ what 2x max speed allows) are glitches

beacon:
  backend: marvelmind
  url: /dev/marvelmind      # udev symlink, see systemd/
  address: null             # hedgehog address of the robot; null = the only one seen

camera:
  backend: v4l2
  device: /dev/huskyloc-camera
  width: 640
  height: 480
  fps: 30
