"""The hardware drivers a board can name, by the names it uses: a bus's
`buses.NAME.driver` and the toe sensors' `sensors.driver`.

A bus driver is a joints backend (`DynamixelJoints`): its lifecycle (configure,
activate, deactivate, close), `request` (this tick's reads sent ahead, so the replies
travel while the toes are read), `read`, `write` and `health`.

A toe-sensor driver is a module of `polypod.hal` with its contacts backend class
(`I2CContacts`'s subclass, named here), `identify(bus, address)` (what `doctor` asks
of a chip) and `i2c_transactions(board, bits_ms)` (its part of the bus budget). The
board's catalogue record of the same name (`polypod.boards.sensors`) holds what needs
no talking to it. Modules are imported only when a board names them.
"""
from __future__ import annotations

import importlib

BUS_DRIVERS = {"dynamixel": ("polypod.hal.dynamixel", "DynamixelJoints")}
SENSOR_DRIVERS = {"mpr121": ("polypod.hal.mpr121", "Mpr121Contacts"),
                  "ads1115": ("polypod.hal.ads1115", "Ads1115Contacts")}


def sensor_module(board):
    """The driver module of the board's toe sensors."""
    return importlib.import_module(SENSOR_DRIVERS[board.sensors.driver][0])


def contacts_class(board):
    module, name = SENSOR_DRIVERS[board.sensors.driver]
    return getattr(importlib.import_module(module), name)


def joints_class(bus):
    module, name = BUS_DRIVERS[bus.driver]
    return getattr(importlib.import_module(module), name)
