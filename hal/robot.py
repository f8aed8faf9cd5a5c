"""The hardware HAL: the board's Dynamixel buses and MPR121 toe sensors behind one `Hal`."""
from __future__ import annotations

from polypod.hal.dynamixel import DynamixelJoints
from polypod.hal.interfaces import Hal, MonotonicClock
from polypod.hal.mpr121 import Mpr121Contacts, Mpr121Settings


class HardwareHal(Hal):
    """`is_simulated=False`; the clock is the wall clock unless one is injected (tests).

    Options: `sync_read_xl` reads XL430 present positions every tick by one sync read
    (off by default: the AX-12A round-robin is the only per-tick read); `sysfs_root`
    where the USB latency timer is looked up; `mpr121` the sensors' front-end settings.
    """

    def __init__(self, board, clock=None, *, sync_read_xl: bool | None = None, sysfs_root: str = "/sys",
                 mpr121: Mpr121Settings | None = None):
        clock = clock or MonotonicClock()
        if sync_read_xl is None:
            sync_read_xl = board.sync_read_present
        joints = DynamixelJoints(board, clock, self._emit, sync_read_xl=sync_read_xl, sysfs_root=sysfs_root)
        contacts = Mpr121Contacts(board, clock, self._emit, mpr121)
        super().__init__(board=board, clock=clock, joints=joints, contacts=contacts, is_simulated=False)

    def _emit(self, kind: str, **data) -> None:
        self.emit(kind, **data)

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
