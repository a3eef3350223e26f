"""Clearpath Husky base drivers, without ROS.

- A200: RS-232 with Clearpath's Horizon protocol. The pure codec is :mod:`~drivers.husky.crc`,
  :mod:`~drivers.husky.horizon` (framing, push parser), :mod:`~drivers.husky.horizon_codes`
  (type codes, flag bits, fixed point), :mod:`~drivers.husky.horizon_commands` and
  :mod:`~drivers.husky.horizon_data` (payloads), :mod:`~drivers.husky.horizon_messages` (frame
  to payload class, and the one import for all of them);
  :mod:`~drivers.husky.odometry` integrates encoder readings; the transport is
  :mod:`~drivers.husky.horizon_link` (pyserial) and :mod:`~drivers.husky.a200` the
  :class:`drivers.contracts.Base` facade. The fake MCU is :mod:`drivers.fake.husky_a200`.
- A300: Lynx motor controllers over CAN (:mod:`drivers.husky.a300`).
- :mod:`drivers.husky.kinematics`: skid-steer kinematics shared by both.

Nothing is imported here, so ``import drivers.husky`` never pulls in pyserial or python-can.
"""

__all__: list[str] = []
