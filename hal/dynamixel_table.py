"""What the Dynamixel registers mean: angles <-> ticks, and the one health decoder.

The addresses themselves are the servo catalogue's (`polypod.boards.servos`), asked
by role. Here: the status error bits of each protocol, the spans read for health,
joint angle <-> goal ticks, and `decode_status` / `error_names`, which the backend,
`calibrate check` and `doctor` all use to read position, voltage, temperature and
errors out of a reply.
"""
from __future__ import annotations

import math

from polypod.boards.servos import MODELS, ServoModel

# status error bits, AX-12A (Protocol 1.0)
AX_ERR_VOLTAGE, AX_ERR_ANGLE, AX_ERR_OVERHEAT, AX_ERR_RANGE = 0x01, 0x02, 0x04, 0x08
AX_ERR_CHECKSUM, AX_ERR_OVERLOAD, AX_ERR_INSTRUCTION = 0x10, 0x20, 0x40
AX_BAD_READ = AX_ERR_RANGE | AX_ERR_CHECKSUM | AX_ERR_INSTRUCTION     # the reply carries no usable data
AX_BAD_WRITE = AX_BAD_READ | AX_ERR_ANGLE                              # the write was refused
# Protocol 2.0: status error byte, and the hardware error status register's bits
XL_ALERT = 0x80          # status error bit 7: read the hardware error status
XL_ERRNUM_MASK = 0x7F    # status error number (result fail, CRC, access, ...)
XL_HW_VOLTAGE, XL_HW_OVERHEAT, XL_HW_ENCODER, XL_HW_SHOCK, XL_HW_OVERLOAD = 0x01, 0x04, 0x08, 0x10, 0x20

AX_ERROR_NAMES = ((AX_ERR_OVERLOAD, "overload"), (AX_ERR_OVERHEAT, "overheat"), (AX_ERR_VOLTAGE, "input voltage"))
# what makes a servo refuse an instruction: AX-12A status bits, XL430 status error numbers
AX_REFUSAL_NAMES = ((AX_ERR_ANGLE, "angle limit error"), (AX_ERR_RANGE, "range error"),
                    (AX_ERR_CHECKSUM, "checksum error"), (AX_ERR_INSTRUCTION, "instruction error"))
XL_ERRNUM_NAMES = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error",
                   5: "data length error", 6: "data limit error", 7: "access error"}
# every AX-12A status bit, as its alarm LED and shutdown registers select them
AX_STATUS_BIT_NAMES = ((AX_ERR_VOLTAGE, "input voltage"), (AX_ERR_ANGLE, "angle limit"), (AX_ERR_OVERHEAT, "overheat"),
                       (AX_ERR_RANGE, "range"), (AX_ERR_CHECKSUM, "checksum"), (AX_ERR_OVERLOAD, "overload"),
                       (AX_ERR_INSTRUCTION, "instruction"))
AX_HW_BITS = AX_ERR_OVERLOAD | AX_ERR_OVERHEAT | AX_ERR_VOLTAGE
XL_ERROR_NAMES = ((XL_HW_OVERLOAD, "overload"), (XL_HW_OVERHEAT, "overheat"), (XL_HW_VOLTAGE, "input voltage"),
                  (XL_HW_ENCODER, "encoder"), (XL_HW_SHOCK, "electrical shock"))


def _span(first, last) -> tuple[int, int]:
    return first.addr, last.addr + last.size - first.addr


def health_span(m: ServoModel) -> tuple[int, int]:
    """(address, size) of one read that brings position, voltage and temperature
    (AX-12A: 36..43, X series: 132..146)."""
    return _span(m.role("present"), m.role("temperature"))


def voltage_span(m: ServoModel) -> tuple[int, int]:
    """(address, size) of one read that brings voltage and temperature (X series: 144..146)."""
    return _span(m.role("voltage"), m.role("temperature"))


def signed32(value: int) -> int:
    """A Protocol 2.0 present position is signed 32-bit; the SDK hands it back unsigned."""
    return value - (1 << 32) if value >= 1 << 31 else value


def decode_status(m: ServoModel, addr: int, size: int, value: int) -> tuple[int | None, float | None, float | None]:
    """(present ticks, input voltage V, temperature C) out of a read of `size` bytes
    from `addr`; None for what the read did not cover."""
    def field(at: int, n: int) -> int | None:
        if addr <= at and at + n <= addr + size:
            return (value >> (8 * (at - addr))) & ((1 << (8 * n)) - 1)
        return None
    present, voltage, temperature = m.role("present"), m.role("voltage"), m.role("temperature")
    ticks = field(present.addr, present.size)
    if ticks is not None and present.signed:
        ticks = signed32(ticks)
    volt = field(voltage.addr, voltage.size)
    temp = field(temperature.addr, temperature.size)
    return ticks, None if volt is None else volt / 10.0, None if temp is None else float(temp)


def error_names(protocol: int, status_error: int, hardware_error: int = 0) -> list[str]:
    """What a servo reports wrong. AX-12A: from the status error byte of any reply.
    Protocol 2.0: from its hardware error status register (`hardware_error`, read when a
    status has XL_ALERT set; -1 when the alert's cause could not be read)."""
    if protocol == 1:
        return [n for bit, n in AX_ERROR_NAMES if status_error & bit]
    names = [n for bit, n in XL_ERROR_NAMES if hardware_error > 0 and hardware_error & bit]
    return names or (["hardware alert"] if hardware_error else [])


def judge(errors: list[str], voltage_v: float | None, min_voltage_v: float) -> list[str]:
    """What is wrong with a servo: its reported errors, and an input voltage below the
    board's minimum (the loop, `calibrate check` and `doctor` judge alike)."""
    if voltage_v is not None and voltage_v < min_voltage_v and "input voltage" not in errors:
        errors = errors + [f"input voltage {voltage_v:.1f} V below {min_voltage_v:g} V"]
    return errors


def refusal_text(protocol: int, status_error: int) -> str:
    """Why a servo refused an instruction, from its status error byte ("" if it did not)."""
    if protocol == 2:
        n = status_error & XL_ERRNUM_MASK
        return XL_ERRNUM_NAMES.get(n, f"error {n}") if n else ""
    return ", ".join(name for bit, name in AX_REFUSAL_NAMES if status_error & bit)


# ------------------------------------------------------------------ angles <-> ticks
def joint_to_ticks(joint, angle_rad: float) -> tuple[int, bool]:
    """Goal ticks of a joint angle, clamped to the joint's limits: (ticks, clamped).

    servo angle = centre + orientation x (joint angle + calibrated offset)."""
    m = MODELS[joint.model]
    clamped = False
    if angle_rad < joint.min_rad:
        angle_rad, clamped = joint.min_rad, True
    elif angle_rad > joint.max_rad:
        angle_rad, clamped = joint.max_rad, True
    ticks = math.floor(m.centre_ticks + joint.orientation * (angle_rad + joint.offset_rad) * m.ticks_per_rad + 0.5)
    return min(m.max_ticks, max(0, ticks)), clamped


def ticks_to_joint(joint, ticks: int) -> float:
    m = MODELS[joint.model]
    return joint.orientation * (ticks - m.centre_ticks) / m.ticks_per_rad - joint.offset_rad
