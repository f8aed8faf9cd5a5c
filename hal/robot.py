"""The hardware HAL: the drivers the board names, composed behind one `Hal`.

The board declares its hardware (ros2_control's hardware components): each bus its
`driver` (dynamixel), the toe sensors theirs (`sensors.driver`: mpr121, ads1115); the
registry `hal.drivers` maps the names to the drivers, and each driver has checked
its own section as the board loaded. Here the bus budget is checked, once, before
anything is opened: a loop rate the buses cannot carry is refused in one line.

Whatever a driver or the library under it raises (`termios.error`,
`serial.SerialException`, an `OSError` of a vanished adapter, a library's own bug)
reaches the firmware as a `HalFault` naming the device, so a run ends in the safe
stop and exit 3, never in a traceback."""
from __future__ import annotations

import functools
import inspect

from polypod.hal.budget import check_rate, read_allowance_ms
from polypod.hal.drivers import contacts_class, joints_class
from polypod.hal.i2c_contacts import bus_path
from polypod.hal.interfaces import Hal, HalError, HalFault, MonotonicClock


def describe(e: BaseException) -> str:
    """One line for an exception from a device library: `termios.error: Input/output error (errno 5)`."""
    kind = type(e)
    name = kind.__name__ if kind.__module__ == "builtins" else f"{kind.__module__.split('.')[0]}.{kind.__name__}"
    if len(e.args) == 2 and isinstance(e.args[0], int) and not isinstance(e, OSError):
        return f"{name}: {e.args[1]} (errno {e.args[0]})"      # termios.error carries (errno, text)
    return f"{name}: {e}" if str(e) else name


class Guarded:
    """A HAL part whose calls turn any exception but a HalError into a HalFault naming `where`."""

    def __init__(self, part, where: str, source: str):
        self._part, self._where, self._source = part, where, source

    def __getattr__(self, name):
        value = getattr(self._part, name)
        if not callable(value):
            return value

        @functools.wraps(value)
        def call(*args, **kwargs):
            try:
                return value(*args, **kwargs)
            except HalError:
                raise
            except Exception as e:
                raise HalFault(f"{self._where}: {describe(e)}: check the adapter, its cable and its power",
                               self._source) from e
        if inspect.ismethod(value) and value.__self__ is self._part:
            setattr(self, name, call)   # made once: the loop calls read and write every tick
        return call


class HardwareHal(Hal):
    """`is_simulated=False`; the clock is the wall clock unless one is injected (tests).

    Options: `sync_read_xl` reads the Protocol 2.0 servos' present positions every tick
    by one sync read (off by default: the 1.0 round-robin is the only per-tick read);
    `sysfs_root` where the USB latency timer is looked up; `mocap` a motion-capture feed
    file (hal/mocap.py): the head's pose, and the odometry of its position.
    """

    def __init__(self, board, clock=None, *, sync_read_xl: bool | None = None, sysfs_root: str = "/sys",
                 mocap: str | None = None):
        clock = clock or MonotonicClock()
        if sync_read_xl is None:
            sync_read_xl = board.sync_read_present
        check_rate(board, sync_read_xl)
        buses = ", ".join(f"{b.name} ({b.device})" for b in board.buses)
        # one driver serves every bus (the schema has one bus driver, dynamixel, today)
        joints = joints_class(board.buses[0])(board, clock, self.emit, sync_read_xl=sync_read_xl,
                                              sysfs_root=sysfs_root,
                                              read_allowance_ms=read_allowance_ms(board, sync_read_xl))
        joints = Guarded(joints, f"Dynamixel bus {buses}", board.buses[0].name if len(board.buses) == 1 else "dynamixel")
        i2c = bus_path(board.sensors.i2c_bus)
        contacts = Guarded(contacts_class(board)(board, clock, self.emit), f"I2C bus {i2c}", i2c)
        super().__init__(board=board, clock=clock, joints=joints, contacts=contacts, is_simulated=False)
        self._feed = None
        if mocap:
            from polypod.hal.mocap import PoseFeed
            self._feed = PoseFeed(mocap, said=lambda text: self.emit("mocap", message=text))

    def read(self):
        self.joints.request()     # the servo's reply travels while the toes are read
        return self.contacts.read(), self.joints.read()

    def head_pose(self) -> tuple[float, ...] | None:
        return None if self._feed is None else self._feed.pose()

    def odometry_m(self) -> tuple[float, float] | None:
        """The motion capture's head position, where there is one: over a cycle the head
        moves as the body centre does, within the body's sway."""
        pose = self.head_pose()
        return None if pose is None else (pose[0], pose[1])

    def configure(self) -> None:
        self.joints.configure()
        try:
            self.contacts.configure()
        except BaseException:
            self.joints.close()
            raise

    def activate(self) -> None:
        self.joints.activate()

    def deactivate(self) -> None:
        self.joints.deactivate()

    def close(self) -> None:
        self.joints.close()
        self.contacts.close()

    def health(self) -> dict:
        j, c = self.joints.health(), self.contacts.health()
        return {"servos": j["servos"], "counts_by_electrode": c["counts_by_electrode"], "chips": c["chips"],
                "counters": {**j["counters"], **c["counters"]}, "clamps_by_joint": j["clamps_by_joint"]}
