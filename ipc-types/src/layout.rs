//! The wire contract as data: every payload's layout (field names, offsets, sizes, element
//! types) read off the Rust types with `offset_of!`, and the settings every iceoryx2 service
//! of a run is opened with.
//!
//! An outside controller's bindings come from here, not from hand copies: the Python
//! `ctypes` module ([`python_module`]) and the layout tables of `docs/interface.md`
//! ([`markdown_tables`]) are generated from [`payload_layouts`], the C header by cbindgen
//! from the same source; `ipc-types/tests/interface_files.rs` fails when any of them drifts
//! from the Rust layout (and regenerates them with `AMT_HIL_REGENERATE=1`).

use core::fmt::Write as _;
use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    ACTUATORS, ActuatorCommand, CLUTCH, CONTROLLER_KIND_EXTERNAL, CONTROLLER_KIND_MPC,
    CONTROLLER_KIND_PID, FAULT_COMMAND_HELD, FAULT_SAFE_STATE, FAULT_WATCHDOG, Heartbeat,
    PlantState, RUN_ABORTED, RUN_FINISHED, RUN_RUNNING, RUN_STARTING, RunControl, SCHEMA_VERSION,
    SELECT, SHIFT, Sensors, ShiftPhase,
};

/// The settings both processes open every service of a run with. iceoryx2 refuses a port
/// on a service opened with incompatible settings, so an outside process must use these.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServiceSettings {
    /// Publishers (event services: notifiers) per service: one, so a second plant or
    /// controller under the same run prefix is refused.
    pub max_publishers: usize,
    /// Subscribers (event services: listeners) per service.
    pub max_subscribers: usize,
    /// Nodes per service: plant, controller, a restarted controller, leftovers.
    pub max_nodes: usize,
    /// Samples a subscriber buffers, and the largest buffer a subscriber may ask for.
    pub subscriber_buffer_size: usize,
    /// Samples delivered to a late subscriber: none (history delivery allocates per send;
    /// the plant re-sends and heartbeats repeat instead).
    pub history_size: usize,
    /// A full subscriber buffer overwrites its oldest sample instead of blocking the sender.
    pub safe_overflow: bool,
    /// Samples a publisher may hold loaned at once.
    pub max_loaned_samples: usize,
}

/// The settings of every service of a run ([`crate::ServiceNames`]).
pub const SERVICE_SETTINGS: ServiceSettings = ServiceSettings {
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    subscriber_buffer_size: 8,
    history_size: 0,
    safe_overflow: true,
    max_loaned_samples: 2,
};

/// A scalar element on the wire (native byte order, little-endian on x86-64 and AArch64).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    /// IEEE 754 binary64.
    F64,
    /// Unsigned 64-bit integer.
    U64,
    /// Unsigned 32-bit integer.
    U32,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 8-bit integer.
    U8,
}

impl Scalar {
    /// The Rust type's name.
    pub fn rust_name(self) -> &'static str {
        match self {
            Scalar::F64 => "f64",
            Scalar::U64 => "u64",
            Scalar::U32 => "u32",
            Scalar::I32 => "i32",
            Scalar::U8 => "u8",
        }
    }

    /// The C type (`<stdint.h>`).
    pub fn c_name(self) -> &'static str {
        match self {
            Scalar::F64 => "double",
            Scalar::U64 => "uint64_t",
            Scalar::U32 => "uint32_t",
            Scalar::I32 => "int32_t",
            Scalar::U8 => "uint8_t",
        }
    }

    /// The Python `ctypes` type.
    pub fn ctypes_name(self) -> &'static str {
        match self {
            Scalar::F64 => "ctypes.c_double",
            Scalar::U64 => "ctypes.c_uint64",
            Scalar::U32 => "ctypes.c_uint32",
            Scalar::I32 => "ctypes.c_int32",
            Scalar::U8 => "ctypes.c_uint8",
        }
    }
}

/// What a field holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireType {
    /// One scalar.
    Scalar(Scalar),
    /// A fixed-size array of scalars.
    Array(Scalar, usize),
    /// A nested payload, by its Rust name.
    Struct(&'static str),
}

impl WireType {
    /// As the Rust source spells it.
    pub fn rust_name(self) -> String {
        match self {
            WireType::Scalar(s) => s.rust_name().to_owned(),
            WireType::Array(s, n) => format!("[{}; {n}]", s.rust_name()),
            WireType::Struct(name) => name.to_owned(),
        }
    }

    /// As a `ctypes` field type.
    pub fn ctypes_name(self) -> String {
        match self {
            WireType::Scalar(s) => s.ctypes_name().to_owned(),
            WireType::Array(s, n) => format!("{} * {n}", s.ctypes_name()),
            WireType::Struct(name) => name.to_owned(),
        }
    }
}

/// A type that may appear in a payload, and how.
pub trait Wire {
    /// Its wire type.
    const WIRE: WireType;
}

macro_rules! wire_scalar {
    ($($t:ty => $s:ident),*) => {$(
        impl Wire for $t {
            const WIRE: WireType = WireType::Scalar(Scalar::$s);
        }
        impl<const N: usize> Wire for [$t; N] {
            const WIRE: WireType = WireType::Array(Scalar::$s, N);
        }
    )*};
}
wire_scalar!(f64 => F64, u64 => U64, u32 => U32, i32 => I32, u8 => U8);

impl Wire for Sensors {
    const WIRE: WireType = WireType::Struct("Sensors");
}

/// One field of a payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    /// Its name (the same in Rust, C and Python).
    pub name: &'static str,
    /// Byte offset from the start of the payload.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
    /// What it holds.
    pub wire: WireType,
}

/// One payload's layout.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PayloadLayout {
    /// The Rust (and C, and Python) type name.
    pub name: &'static str,
    /// The iceoryx2 type name both sides must declare (it carries [`SCHEMA_VERSION`]).
    pub type_name: &'static str,
    /// Size in bytes.
    pub size: usize,
    /// Alignment in bytes.
    pub align: usize,
    /// Fields in declaration order.
    pub fields: Vec<FieldLayout>,
}

impl PayloadLayout {
    /// The first hole or overlap between consecutive fields (or after the last), as
    /// `(offset where it starts, what was expected there)`: the payloads declare their
    /// padding, so a hole means a field is missing from the layout table.
    pub fn first_gap(&self) -> Option<(usize, usize)> {
        let mut end = 0;
        for f in &self.fields {
            if f.offset != end {
                return Some((end, f.offset));
            }
            end = f.offset + f.size;
        }
        (end != self.size).then_some((end, self.size))
    }
}

/// A field's layout; `_field` only names the field's type (a non-capturing closure
/// `|s: &S| &s.field`), so a field's type in the table is always the Rust one.
fn field<S, T: Wire>(name: &'static str, offset: usize, _field: fn(&S) -> &T) -> FieldLayout {
    FieldLayout {
        name,
        offset,
        size: size_of::<T>(),
        wire: T::WIRE,
    }
}

macro_rules! payload_layout {
    ($ty:ident { $($f:ident),* $(,)? }) => {
        PayloadLayout {
            name: stringify!($ty),
            // SAFETY: `type_name` is unsafe only because implementors promise uniqueness;
            // reading it is harmless.
            type_name: unsafe { <$ty as ZeroCopySend>::type_name() },
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$(field(stringify!($f), offset_of!($ty, $f), |s: &$ty| &s.$f)),*],
        }
    };
}

/// Every payload of the runtime, nested ones first.
pub fn payload_layouts() -> Vec<PayloadLayout> {
    vec![
        payload_layout!(Sensors {
            position_m,
            motor_speed_rad_s,
            motor_current_a,
            engine_speed_rad_s,
            input_shaft_speed_rad_s,
            output_shaft_speed_rad_s,
            vehicle_speed_mps,
            accel_pedal,
            brake_pedal,
            engaged_gear,
            fault_flags,
            supply_voltage_v,
        }),
        payload_layout!(PlantState {
            schema_version,
            command_due,
            resend,
            reserved,
            tick,
            sim_time_s,
            plant_dt_s,
            control_dt_s,
            target_speed_mps,
            publish_ns,
            sensors,
        }),
        payload_layout!(ActuatorCommand {
            schema_version,
            controller_kind,
            torque_cut,
            phase,
            reserved,
            answers_tick,
            sequence,
            voltage_v,
            reference_m,
            target_gear,
            controller_pid,
            state_publish_ns,
            state_received_ns,
            compute_ns,
            publish_ns,
            engine_speed_request_rad_s,
        }),
        payload_layout!(RunControl {
            schema_version,
            run_state,
            tick,
            ticks_total,
            publish_ns,
            plant_pid,
            reserved,
        }),
        payload_layout!(Heartbeat {
            schema_version,
            controller_pid,
            sequence,
            publish_ns,
            controller_kind,
            reserved,
        }),
    ]
}

/// The named integer constants of the contract, `(name, value)`, as the bindings export them.
pub fn wire_constants() -> Vec<(String, u64)> {
    let mut constants: Vec<(String, u64)> = vec![
        ("SCHEMA_VERSION".into(), SCHEMA_VERSION.into()),
        ("CLUTCH".into(), CLUTCH as u64),
        ("SELECT".into(), SELECT as u64),
        ("SHIFT".into(), SHIFT as u64),
        ("ACTUATORS".into(), ACTUATORS as u64),
        ("RUN_STARTING".into(), RUN_STARTING.into()),
        ("RUN_RUNNING".into(), RUN_RUNNING.into()),
        ("RUN_FINISHED".into(), RUN_FINISHED.into()),
        ("RUN_ABORTED".into(), RUN_ABORTED.into()),
        ("FAULT_SAFE_STATE".into(), FAULT_SAFE_STATE.into()),
        ("FAULT_COMMAND_HELD".into(), FAULT_COMMAND_HELD.into()),
        ("FAULT_WATCHDOG".into(), FAULT_WATCHDOG.into()),
        ("CONTROLLER_KIND_PID".into(), CONTROLLER_KIND_PID.into()),
        ("CONTROLLER_KIND_MPC".into(), CONTROLLER_KIND_MPC.into()),
        (
            "CONTROLLER_KIND_EXTERNAL".into(),
            CONTROLLER_KIND_EXTERNAL.into(),
        ),
    ];
    for phase in ShiftPhase::ALL {
        let name = format!("PHASE_{}", phase.name().to_ascii_uppercase());
        constants.push((name, phase.code().into()));
    }
    constants
}

/// The Python module of `ctypes` structures (for the PyPI `iceoryx2` binding: each class
/// has the `type_name()` it needs), with the contract's constants and service settings.
pub fn python_module(layouts: &[PayloadLayout]) -> String {
    let mut py = String::from(
        "\"\"\"amt-hil wire contract: ctypes structures of the iceoryx2 payloads.\n\n\
         Generated from ipc-types (ipc-types/src/layout.rs) by\n\
         `AMT_HIL_REGENERATE=1 cargo test -p ipc-types --test interface_files`; do not edit.\n\
         Fields, units and the protocol: docs/interface.md.\n\"\"\"\n\nimport ctypes\n\n",
    );
    for (name, value) in wire_constants() {
        let _ = writeln!(py, "{name} = {value}");
    }
    let s = SERVICE_SETTINGS;
    let _ = write!(
        py,
        "\n# iceoryx2 settings of every service of a run (they must match).\n\
         MAX_PUBLISHERS = {}\nMAX_SUBSCRIBERS = {}\nMAX_NODES = {}\n\
         SUBSCRIBER_BUFFER_SIZE = {}\nHISTORY_SIZE = {}\nSAFE_OVERFLOW = {}\n\
         MAX_LOANED_SAMPLES = {}\n",
        s.max_publishers,
        s.max_subscribers,
        s.max_nodes,
        s.subscriber_buffer_size,
        s.history_size,
        if s.safe_overflow { "True" } else { "False" },
        s.max_loaned_samples,
    );
    for layout in layouts {
        let _ = write!(
            py,
            "\n\nclass {name}(ctypes.Structure):\n    \"\"\"{size} bytes, aligned to {align}.\"\"\"\n\n    _fields_ = [\n",
            name = layout.name,
            size = layout.size,
            align = layout.align,
        );
        for f in &layout.fields {
            let _ = writeln!(py, "        (\"{}\", {}),", f.name, f.wire.ctypes_name());
        }
        let _ = write!(
            py,
            "    ]\n\n    @staticmethod\n    def type_name() -> str:\n        \"\"\"The iceoryx2 type name.\"\"\"\n        return \"{}\"\n",
            layout.type_name
        );
    }
    py.push_str("\n\n# (name, size, alignment, ((field, offset, size), ...)) of every payload.\nLAYOUTS = (\n");
    for layout in layouts {
        let fields: Vec<String> = layout
            .fields
            .iter()
            .map(|f| format!("(\"{}\", {}, {})", f.name, f.offset, f.size))
            .collect();
        let _ = writeln!(
            py,
            "    ({}, {}, {}, ({},)),",
            layout.name,
            layout.size,
            layout.align,
            fields.join(", ")
        );
    }
    py.push_str(")\n");
    py
}

/// The layout tables of `docs/interface.md`: per payload, its type name, size and every
/// field's offset, size and type.
pub fn markdown_tables(layouts: &[PayloadLayout]) -> String {
    let mut md = String::new();
    for layout in layouts {
        let _ = write!(
            md,
            "#### `{}`\n\niceoryx2 type name `{}`, {} bytes, aligned to {}.\n\n\
             | offset | size | field | type |\n|---:|---:|---|---|\n",
            layout.name, layout.type_name, layout.size, layout.align
        );
        for f in &layout.fields {
            let _ = writeln!(
                md,
                "| {} | {} | `{}` | `{}` |",
                f.offset,
                f.size,
                f.name,
                f.wire.rust_name()
            );
        }
        md.push('\n');
    }
    let s = SERVICE_SETTINGS;
    let _ = write!(
        md,
        "#### Service settings\n\n\
         | setting | value |\n|---|---:|\n\
         | max publishers (event: notifiers) | {} |\n\
         | max subscribers (event: listeners) | {} |\n\
         | max nodes | {} |\n\
         | subscriber buffer size (and max buffer size) | {} |\n\
         | history size | {} |\n\
         | safe overflow | {} |\n\
         | max loaned samples per publisher | {} |\n",
        s.max_publishers,
        s.max_subscribers,
        s.max_nodes,
        s.subscriber_buffer_size,
        s.history_size,
        s.safe_overflow,
        s.max_loaned_samples,
    );
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_payload_is_covered_by_its_fields_without_a_hole() {
        for layout in payload_layouts() {
            assert_eq!(
                layout.first_gap(),
                None,
                "{}: a field is missing",
                layout.name
            );
        }
    }

    #[test]
    fn a_missing_field_shows_as_a_hole() {
        let mut layouts = payload_layouts();
        let command = &mut layouts[2];
        let sequence = command.fields.remove(6);
        assert_eq!(sequence.name, "sequence");
        // The hole starts where `answers_tick` ends and runs to `voltage_v`.
        assert_eq!(command.first_gap(), Some((16, 24)));
        // A missing last field leaves the payload's tail uncovered.
        let mut heartbeat = layouts[4].clone();
        heartbeat.fields.pop();
        assert_eq!(heartbeat.first_gap(), Some((25, 32)));
    }

    #[test]
    fn the_table_reads_the_rust_types() {
        let layouts = payload_layouts();
        let state = &layouts[1];
        assert_eq!(state.size, size_of::<PlantState>());
        let sensors = state.fields.last().unwrap();
        assert_eq!(
            (sensors.name, sensors.offset, sensors.wire),
            ("sensors", 56, WireType::Struct("Sensors"))
        );
        let voltage = layouts[2]
            .fields
            .iter()
            .find(|f| f.name == "voltage_v")
            .unwrap();
        assert_eq!(voltage.wire, WireType::Array(Scalar::F64, 3));
        assert_eq!(voltage.wire.ctypes_name(), "ctypes.c_double * 3");
        assert!(
            layouts
                .iter()
                .all(|l| l.type_name.ends_with(&format!("::v{SCHEMA_VERSION}")))
        );
    }

    #[test]
    fn the_python_module_declares_every_field_and_type_name() {
        let layouts = payload_layouts();
        let py = python_module(&layouts);
        for layout in &layouts {
            assert!(py.contains(&format!("class {}(ctypes.Structure):", layout.name)));
            assert!(py.contains(&format!("return \"{}\"", layout.type_name)));
            for f in &layout.fields {
                assert!(py.contains(&format!("(\"{}\", {}),", f.name, f.wire.ctypes_name())));
            }
        }
        assert!(py.contains(&format!("SCHEMA_VERSION = {SCHEMA_VERSION}")));
        assert!(py.contains("PHASE_SHIFT_IN = 4"));
    }
}
