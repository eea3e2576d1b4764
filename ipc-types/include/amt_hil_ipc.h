/* amt-hil wire contract: the iceoryx2 payloads and their constants.
 * Generated from ipc-types/src/lib.rs by cbindgen (AMT_HIL_REGENERATE=1 cargo test -p ipc-types --test interface_files); do not edit.
 * Fields, units and the protocol: docs/interface.md. */

#ifndef AMT_HIL_IPC_H
#define AMT_HIL_IPC_H

#include <stdint.h>

/**
 * Index of the clutch actuator in per-actuator arrays.
 */
#define CLUTCH 0

/**
 * Index of the synchro-select actuator in per-actuator arrays.
 */
#define SELECT 1

/**
 * Index of the synchro-shift actuator in per-actuator arrays.
 */
#define SHIFT 2

/**
 * Number of actuators.
 */
#define ACTUATORS 3

/**
 * Version of the message layouts below; bump on any change of a payload.
 */
#define SCHEMA_VERSION 3

/**
 * `Sensors::fault_flags`: the plant is in its safe state (zero motor voltage) because the
 * controller missed too many deadlines or went silent.
 */
#define FAULT_SAFE_STATE (1 << 16)

/**
 * `Sensors::fault_flags`: the plant applied the previous command again this tick (the answer
 * to the last state was late: zero-order hold).
 */
#define FAULT_COMMAND_HELD (1 << 17)

/**
 * `Sensors::fault_flags`: the command watchdog expired (no command for the configured time).
 */
#define FAULT_WATCHDOG (1 << 18)

/**
 * `controller_kind` of [`ActuatorCommand`] and [`Heartbeat`]: the project's cascaded PID.
 */
#define CONTROLLER_KIND_PID 1

/**
 * `controller_kind`: the project's MPC.
 */
#define CONTROLLER_KIND_MPC 2

/**
 * `controller_kind`: a controller this project did not write (an outside client of a
 * served plant, `amt-hil serve`); the plant records the value it gets either way.
 */
#define CONTROLLER_KIND_EXTERNAL 3

/**
 * `RunControl::run_state`: the plant is waiting for a controller.
 */
#define RUN_STARTING 0

/**
 * `RunControl::run_state`: ticks are running.
 */
#define RUN_RUNNING 1

/**
 * `RunControl::run_state`: the scenario ended normally; controllers should exit.
 */
#define RUN_FINISHED 2

/**
 * `RunControl::run_state`: the plant stopped early (signal, fault); controllers should exit.
 */
#define RUN_ABORTED 3

/**
 * Longest run prefix accepted (keeps service names well inside iceoryx2's limits).
 */
#define MAX_RUN_PREFIX_LEN 48

/**
 * What the TCU measures on the AMT, once per tick.
 */
typedef struct Sensors {
  /**
   * Actuator positions `[clutch, select, shift]`, m (linear travel after the mechanism).
   */
  double position_m[ACTUATORS];
  /**
   * Actuator motor speeds `[clutch, select, shift]`, rad/s (before the mechanism).
   */
  double motor_speed_rad_s[ACTUATORS];
  /**
   * Actuator motor armature currents `[clutch, select, shift]`, A.
   */
  double motor_current_a[ACTUATORS];
  /**
   * Clutch input side speed (engine + e-motor, `w_c`), rad/s.
   */
  double engine_speed_rad_s;
  /**
   * Clutch output side / countershaft speed (`w_ics`), rad/s.
   */
  double input_shaft_speed_rad_s;
  /**
   * Gearbox output shaft speed (`w_os`), rad/s.
   */
  double output_shaft_speed_rad_s;
  /**
   * Vehicle longitudinal speed, m/s.
   */
  double vehicle_speed_mps;
  /**
   * Driver accelerator pedal, 0..=1.
   */
  double accel_pedal;
  /**
   * Driver brake pedal, 0..=1.
   */
  double brake_pedal;
  /**
   * Gear whose dog teeth are engaged: 0 = neutral, 1..=5 forward gears.
   */
  int32_t engaged_gear;
  /**
   * Plant fault flags (bit set, see the `FAULT_*` constants).
   */
  uint32_t fault_flags;
  /**
   * The actuators' supply (bus) voltage as the TCU's ADC reads it, V: what the motors'
   * H-bridges switch (a command is a duty cycle of the nominal supply).
   */
  double supply_voltage_v;
} Sensors;

/**
 * The plant's state after tick `tick`, as published to the controller.
 */
typedef struct PlantState {
  /**
   * [`SCHEMA_VERSION`] of the sender.
   */
  uint32_t schema_version;
  /**
   * 1 when the plant expects an answer to this state (every controller-divisor-th tick),
   * 0 otherwise.
   */
  uint8_t command_due;
  /**
   * 1 when this state is a re-send of one already published (lock-step start-up, so a
   * controller that attached late still gets it); the controller must not step twice.
   */
  uint8_t resend;
  /**
   * Explicit padding (always 0), keeps the layout free of implicit holes.
   */
  uint8_t reserved[2];
  /**
   * Plant tick number (0 = initial state).
   */
  uint64_t tick;
  /**
   * Simulated time of this state, s.
   */
  double sim_time_s;
  /**
   * Plant step, s (the controller uses the same bits as the plant: determinism).
   */
  double plant_dt_s;
  /**
   * Control step, s (plant step × controller divisor).
   */
  double control_dt_s;
  /**
   * Driver's target speed at `sim_time_s`, m/s (logged by the plant; TCUs do not see it).
   */
  double target_speed_mps;
  /**
   * When the plant handed the sample to iceoryx2, ns on `CLOCK_MONOTONIC`.
   */
  uint64_t publish_ns;
  /**
   * What the TCU measures.
   */
  struct Sensors sensors;
} PlantState;

/**
 * The controller's answer to one [`PlantState`].
 */
typedef struct ActuatorCommand {
  /**
   * [`SCHEMA_VERSION`] of the sender.
   */
  uint32_t schema_version;
  /**
   * Which controller computed it (the `CONTROLLER_KIND_*` constants: 1 = PID, 2 = MPC,
   * 3 = an outside controller).
   */
  uint8_t controller_kind;
  /**
   * 1 = ask the powertrain to cut drive torque (shift in progress), 0 = normal.
   */
  uint8_t torque_cut;
  /**
   * Shift phase code ([`ShiftPhase::code`]), for the plant's log and shift-quality
   * measurement.
   */
  uint8_t phase;
  /**
   * Explicit padding (always 0).
   */
  uint8_t reserved;
  /**
   * The plant tick whose state this answers.
   */
  uint64_t answers_tick;
  /**
   * Commands published by this controller process so far (starts at 1; restarts at 1 when
   * a new controller process attaches).
   */
  uint64_t sequence;
  /**
   * Motor voltages `[clutch, select, shift]`, V.
   */
  double voltage_v[ACTUATORS];
  /**
   * Reference positions from the supervisory layer, m (for the plant's log).
   */
  double reference_m[ACTUATORS];
  /**
   * Gear the supervisor is heading for (0 = none).
   */
  int32_t target_gear;
  /**
   * Process id of the controller (tells a restarted controller from the old one; the
   * plant checks it with `kill(pid, 0)`, so only a pid of the plant's PID namespace
   * works: a controller elsewhere sends 0 and is judged by its heartbeat).
   */
  uint32_t controller_pid;
  /**
   * The answered state's `publish_ns`, echoed (so the plant can time late answers too).
   */
  uint64_t state_publish_ns;
  /**
   * When the controller got the state, ns on `CLOCK_MONOTONIC`.
   */
  uint64_t state_received_ns;
  /**
   * Controller compute time for this answer (supervisor + actuator controller), ns.
   */
  uint64_t compute_ns;
  /**
   * When the controller handed the command to iceoryx2, ns on `CLOCK_MONOTONIC`.
   */
  uint64_t publish_ns;
  /**
   * Speed the TCU asks the powertrain to hold on the clutch input side during a shift
   * (ctrl-rt: from shift-out until the clutch has locked), rad/s; 0 = no request
   * (torque control). Anything
   * else that is not a finite positive speed is rejected and counted by the plant.
   */
  double engine_speed_request_rad_s;
} ActuatorCommand;

/**
 * The plant's run state, published on change and periodically.
 */
typedef struct RunControl {
  /**
   * [`SCHEMA_VERSION`] of the sender.
   */
  uint32_t schema_version;
  /**
   * One of the `RUN_*` constants.
   */
  uint32_t run_state;
  /**
   * Last tick published.
   */
  uint64_t tick;
  /**
   * Ticks the scenario will run in total.
   */
  uint64_t ticks_total;
  /**
   * When published, ns on `CLOCK_MONOTONIC`.
   */
  uint64_t publish_ns;
  /**
   * Process id of the plant.
   */
  uint32_t plant_pid;
  /**
   * Explicit padding (always 0).
   */
  uint32_t reserved;
} RunControl;

/**
 * The controller's sign of life, published at start-up and while it waits for states.
 */
typedef struct Heartbeat {
  /**
   * [`SCHEMA_VERSION`] of the sender.
   */
  uint32_t schema_version;
  /**
   * Process id of the controller, for the plant's liveness check (`kill(pid, 0)`, same
   * PID namespace; 0 = none: the heartbeat's silence decides, see docs/interface.md).
   */
  uint32_t controller_pid;
  /**
   * Heartbeats sent by this process so far.
   */
  uint64_t sequence;
  /**
   * When published, ns on `CLOCK_MONOTONIC`.
   */
  uint64_t publish_ns;
  /**
   * Which controller it runs (the `CONTROLLER_KIND_*` constants: 1 = PID, 2 = MPC,
   * 3 = an outside controller).
   */
  uint8_t controller_kind;
  /**
   * Explicit padding (always 0).
   */
  uint8_t reserved[7];
} Heartbeat;

#endif  /* AMT_HIL_IPC_H */
