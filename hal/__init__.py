"""The hardware abstraction layer: what the firmware talks to, whatever the robot.

The firmware sees one `Hal` object with three parts and a lifecycle (ros2_control):
`configure()` talks to the devices, `activate()` turns torque on and accepts commands,
`deactivate()` turns torque off.  Angles are joint angles in radians in board joint
order (`board.joints`); contacts are one state per leg in board leg order (L1..LN,
R1..RN).  Backends live in `hal.dynamixel*`, `hal.mpr121` (real hardware) and
`polypod.sim` (simulators); `polypod.backends.build_hal` is the one place that builds one.
No hardware library is imported here.
"""
from polypod.hal.interfaces import (  # noqa: F401
    CONTACT, NO_CONTACT, UNKNOWN, Clock, ContactReading, Contacts, Hal, HalConfigError, HalError, HalFault,
    Joints, MonotonicClock, contact_state,
)
