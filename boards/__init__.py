"""Board files: one TOML file per robot, turned into validated, immutable config.

A board is data, never code: every value the firmware and the backends use comes from
here.  Degrees in the file, radians in the config (fields ending `_rad`).  Loading
validates everything and fails with ONE line naming the file, the key and what is
allowed (`BoardError`).  Standard library only.

    config       the config types (Board, Joint, Leg, GaitSection, ...)
    schema       every key of a board file: type, default, check, what is allowed
    loader       name or path -> Board (overrides, validation)
    calibration  the calibration file beside the board: format, validator, read, write
    servos       the servo catalogue (range, resolution, protocol, speed, control table)
"""
from polypod.boards.calibration import (  # noqa: F401
    DEFAULT_THRESHOLD_COUNTS, MAX_OFFSET_DEG, calibration_path_for, check_calibration, format_calibration,
    read_calibration, write_calibration,
)
from polypod.boards.config import (  # noqa: F401
    ROLES, Board, BoardError, Bus, Chip, Controller, GaitSection, Geometry, Joint, Leg, Loop, Safety, Sensors,
    check_writable, is_shipped,
)
from polypod.boards.loader import (  # noqa: F401
    BOARDS_DIR, apply_override, board_names, build_board, load_board, resolve,
)
from polypod.boards.schema import A_V_CAP_DEG, CONTROLLER_MODES, SERVO_POLICIES  # noqa: F401
