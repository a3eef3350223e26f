# huskyloc on a real Clearpath Husky A300 (four Lynx motor controllers on CAN).
#
#   huskyloc <verb> --config config/husky-a300.yaml
#
# The motor bus ends at the A300's MCU, which bridges it to the robot computer over UDP
# (port 11412 <-> MCU 192.168.131.2); Clearpath's clearpath-vcan.service (socat + slcand) turns
# that into the SocketCAN interface `vcan0` at 1 Mbit/s (spec §9.2). huskyloc opens vcan0 with
# python-can's `socketcan` interface. Check the bridge is up first:
#   ip -details link show vcan0        # state UP
#   candump vcan0                      # feedback frames from nodes 0x65..0x68 (101..104)
# Stop any ROS 2 stack driving the same motors: two hosts sending demands fight each other
# (huskyloc reports "another host is sending velocity demands" in status faults).
# See docs/husky-base.md, "A300".

base:
  backend: a300
  cmd_timeout_s: 0.25       # no new command for this long -> zero demands on the wire
  command_rate_hz: 50       # the Clearpath controller loop rate (spec §9.4)
  max_linear_mps: 1.0       # hardware limit 2.0 m/s; keep lower indoors
  max_angular_radps: 1.5    # hardware limit 2.0 rad/s
  a300:
    interface: socketcan    # any python-can interface works, e.g. pcan / slcan with a USB adapter
    channel: vcan0
    bitrate: 1000000        # only for adapters that set it; socketcan takes it from the link
    wheel_radius_m: 0.1625
    track_width_m: 0.562    # wheel separation (A300 control.yaml) ...
    skid_multiplier: 1.75   # ... times this = effective track 0.98 m; calibrate on your floor
    max_accel_mps2: 4.0     # limits speeding up only; stopping is immediate
    feedback_timeout_s: 0.5 # a silent controller -> status disconnected, odometry stale
    protection_period_s: 1.0
    estop_flag_bit: 5       # UNCONFIRMED: 5 in the newer LynxStatus.msg, 4 in the older one
    feedback_sign: motor    # UNCONFIRMED: feedback velocity carries the demand's sign convention
    reconnect_backoff_s: 0.5
    connect_timeout_s: 2.0  # start-up fails unless all four controllers (101..104) answer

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
