"""amt-hil wire contract: ctypes structures of the iceoryx2 payloads.

Generated from ipc-types (ipc-types/src/layout.rs) by
`AMT_HIL_REGENERATE=1 cargo test -p ipc-types --test interface_files`; do not edit.
Fields, units and the protocol: docs/interface.md.
"""

import ctypes

SCHEMA_VERSION = 3
CLUTCH = 0
SELECT = 1
SHIFT = 2
ACTUATORS = 3
RUN_STARTING = 0
RUN_RUNNING = 1
RUN_FINISHED = 2
RUN_ABORTED = 3
FAULT_SAFE_STATE = 65536
FAULT_COMMAND_HELD = 131072
FAULT_WATCHDOG = 262144
CONTROLLER_KIND_PID = 1
CONTROLLER_KIND_MPC = 2
CONTROLLER_KIND_EXTERNAL = 3
PHASE_IDLE = 0
PHASE_CLUTCH_DISENGAGE = 1
PHASE_SHIFT_OUT = 2
PHASE_SELECT = 3
PHASE_SHIFT_IN = 4
PHASE_CLUTCH_ENGAGE = 5
PHASE_ABORTED = 6

# iceoryx2 settings of every service of a run (they must match).
MAX_PUBLISHERS = 1
MAX_SUBSCRIBERS = 4
MAX_NODES = 8
SUBSCRIBER_BUFFER_SIZE = 8
HISTORY_SIZE = 0
SAFE_OVERFLOW = True
MAX_LOANED_SAMPLES = 2


class Sensors(ctypes.Structure):
    """136 bytes, aligned to 8."""

    _fields_ = [
        ("position_m", ctypes.c_double * 3),
        ("motor_speed_rad_s", ctypes.c_double * 3),
        ("motor_current_a", ctypes.c_double * 3),
        ("engine_speed_rad_s", ctypes.c_double),
        ("input_shaft_speed_rad_s", ctypes.c_double),
        ("output_shaft_speed_rad_s", ctypes.c_double),
        ("vehicle_speed_mps", ctypes.c_double),
        ("accel_pedal", ctypes.c_double),
        ("brake_pedal", ctypes.c_double),
        ("engaged_gear", ctypes.c_int32),
        ("fault_flags", ctypes.c_uint32),
        ("supply_voltage_v", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name."""
        return "amt_hil::Sensors::v3"


class PlantState(ctypes.Structure):
    """192 bytes, aligned to 8."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("command_due", ctypes.c_uint8),
        ("resend", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("tick", ctypes.c_uint64),
        ("sim_time_s", ctypes.c_double),
        ("plant_dt_s", ctypes.c_double),
        ("control_dt_s", ctypes.c_double),
        ("target_speed_mps", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("sensors", Sensors),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name."""
        return "amt_hil::PlantState::v3"


class ActuatorCommand(ctypes.Structure):
    """120 bytes, aligned to 8."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("controller_kind", ctypes.c_uint8),
        ("torque_cut", ctypes.c_uint8),
        ("phase", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8),
        ("answers_tick", ctypes.c_uint64),
        ("sequence", ctypes.c_uint64),
        ("voltage_v", ctypes.c_double * 3),
        ("reference_m", ctypes.c_double * 3),
        ("target_gear", ctypes.c_int32),
        ("controller_pid", ctypes.c_uint32),
        ("state_publish_ns", ctypes.c_uint64),
        ("state_received_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("engine_speed_request_rad_s", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name."""
        return "amt_hil::ActuatorCommand::v3"


class RunControl(ctypes.Structure):
    """40 bytes, aligned to 8."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("run_state", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("ticks_total", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("plant_pid", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name."""
        return "amt_hil::RunControl::v3"


class Heartbeat(ctypes.Structure):
    """32 bytes, aligned to 8."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("controller_pid", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("controller_kind", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 7),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name."""
        return "amt_hil::Heartbeat::v3"


# (name, size, alignment, ((field, offset, size), ...)) of every payload.
LAYOUTS = (
    (Sensors, 136, 8, (("position_m", 0, 24), ("motor_speed_rad_s", 24, 24), ("motor_current_a", 48, 24), ("engine_speed_rad_s", 72, 8), ("input_shaft_speed_rad_s", 80, 8), ("output_shaft_speed_rad_s", 88, 8), ("vehicle_speed_mps", 96, 8), ("accel_pedal", 104, 8), ("brake_pedal", 112, 8), ("engaged_gear", 120, 4), ("fault_flags", 124, 4), ("supply_voltage_v", 128, 8),)),
    (PlantState, 192, 8, (("schema_version", 0, 4), ("command_due", 4, 1), ("resend", 5, 1), ("reserved", 6, 2), ("tick", 8, 8), ("sim_time_s", 16, 8), ("plant_dt_s", 24, 8), ("control_dt_s", 32, 8), ("target_speed_mps", 40, 8), ("publish_ns", 48, 8), ("sensors", 56, 136),)),
    (ActuatorCommand, 120, 8, (("schema_version", 0, 4), ("controller_kind", 4, 1), ("torque_cut", 5, 1), ("phase", 6, 1), ("reserved", 7, 1), ("answers_tick", 8, 8), ("sequence", 16, 8), ("voltage_v", 24, 24), ("reference_m", 48, 24), ("target_gear", 72, 4), ("controller_pid", 76, 4), ("state_publish_ns", 80, 8), ("state_received_ns", 88, 8), ("compute_ns", 96, 8), ("publish_ns", 104, 8), ("engine_speed_request_rad_s", 112, 8),)),
    (RunControl, 40, 8, (("schema_version", 0, 4), ("run_state", 4, 4), ("tick", 8, 8), ("ticks_total", 16, 8), ("publish_ns", 24, 8), ("plant_pid", 32, 4), ("reserved", 36, 4),)),
    (Heartbeat, 32, 8, (("schema_version", 0, 4), ("controller_pid", 4, 4), ("sequence", 8, 8), ("publish_ns", 16, 8), ("controller_kind", 24, 1), ("reserved", 25, 7),)),
)
