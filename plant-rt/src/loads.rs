//! Position-dependent loads on the three linkages in one sub-step, from the plant's state:
//! the end stops and gate walls as stiff penalty contacts, the clutch's springs, the
//! shift shaft's detent, and the shift linkage to the sleeve the finger drives (the
//! sleeve's own stops reach the actuator only through it).

use ipc_types::{ACTUATORS, CLUTCH, SELECT, SHIFT};

use crate::clutch::ClutchCharacteristic;
use crate::params::PlantParams;
use crate::state::PlantState;
use crate::synchronizer::detent;

/// Position-dependent loads of one sub-step.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Loads {
    /// Linear force on each linkage, positive towards -x, N.
    pub(crate) force_n: [f64; ACTUATORS],
    /// Extra viscous coefficient, N s/m.
    pub(crate) viscous_n_s_per_m: [f64; ACTUATORS],
    /// Coulomb friction level, N.
    pub(crate) coulomb_n: [f64; ACTUATORS],
    /// Potential energy of those loads, J.
    pub(crate) potential_j: [f64; ACTUATORS],
    /// Sleeve moved by the shift finger this sub-step.
    pub(crate) active_sleeve: Option<usize>,
}

/// The stiff spring-damper of every hard stop (`[contact]`; no damping without
/// dissipation).
#[derive(Clone, Copy, Debug)]
struct PenaltyContact {
    /// Stiffness, N/m.
    k: f64,
    /// Damping while penetrating, N s/m.
    c: f64,
}

impl PenaltyContact {
    /// The contacts of plant `p`.
    fn of(p: &PlantParams) -> Self {
        let c = if p.integrator.dissipation {
            p.contact.damping_n_s_per_m
        } else {
            0.0
        };
        Self {
            k: p.contact.stiffness_n_per_m,
            c,
        }
    }

    /// One-sided contact at penetration `depth` (> 0 inside): (elastic force, damping
    /// coefficient, potential).
    #[inline]
    fn at(self, depth: f64) -> (f64, f64, f64) {
        if depth > 0.0 {
            (self.k * depth, self.c, 0.5 * self.k * depth * depth)
        } else {
            (0.0, 0.0, 0.0)
        }
    }
}

impl Loads {
    /// The loads on the linkages of plant `p` (its clutch springs `clutch`) in state `s`,
    /// and the sleeve the shift finger drives.
    pub(crate) fn of(p: &PlantParams, clutch: &ClutchCharacteristic, s: &PlantState) -> Self {
        let contact = PenaltyContact::of(p);
        let mut l = Self::default();
        l.end_stops(p, s, contact);
        l.clutch_springs(clutch, s);
        let active = l.gate_interlock(p, s, contact);
        l.active_sleeve = active;
        l.shift_finger(p, s, active, contact);
        l
    }

    /// The end stops of every mechanism and its linkage friction.
    fn end_stops(&mut self, p: &PlantParams, s: &PlantState, contact: PenaltyContact) {
        let mech = [&p.mechanism.clutch, &p.mechanism.select, &p.mechanism.shift];
        for (a, mech_a) in mech.iter().enumerate() {
            let x = s.actuators[a].position_m;
            let (f_lo, c_lo, e_lo) = contact.at(mech_a.stop_min_m - x);
            let (f_hi, c_hi, e_hi) = contact.at(x - mech_a.stop_max_m);
            self.force_n[a] = f_hi - f_lo;
            self.viscous_n_s_per_m[a] = c_lo + c_hi;
            self.potential_j[a] = e_lo + e_hi;
            if p.integrator.dissipation {
                self.viscous_n_s_per_m[a] += mech_a.viscous_friction_n_s_per_m;
                self.coulomb_n[a] = mech_a.coulomb_friction_n;
            }
        }
    }

    /// Clutch: the springs' net load on the actuator (eq. 2d with the real characteristic:
    /// normally closed, the diaphragm's release force less the compensation spring;
    /// normally open, the clamp force plus the release spring).
    fn clutch_springs(&mut self, clutch: &ClutchCharacteristic, s: &PlantState) {
        let x_cl = s.actuators[CLUTCH].position_m;
        self.force_n[CLUTCH] += clutch.actuator_force_n(x_cl);
        self.potential_j[CLUTCH] += clutch.actuator_potential_j(x_cl);
    }

    /// Gate interlock: while the shift finger is out of the neutral channel, the walls of
    /// the gate it latched hold the selector. Returns the sleeve the shift finger drives:
    /// the latched gate's out of the channel, the one the select finger is in within it.
    fn gate_interlock(
        &mut self,
        p: &PlantParams,
        s: &PlantState,
        contact: PenaltyContact,
    ) -> Option<usize> {
        let sel = &p.select;
        let x_sel = s.actuators[SELECT].position_m;
        let x_sh = s.actuators[SHIFT].position_m;
        let out_of_channel = x_sh.abs() > sel.shift_neutral_window_m;
        if !out_of_channel {
            return s.selector.finger_gate;
        }
        if let Some(gate) = s
            .selector
            .latched_gate
            .and_then(|g| sel.gate_positions_m.get(g))
        {
            let (f_lo, c_lo, e_lo) = contact.at((gate - sel.gate_half_width_m) - x_sel);
            let (f_hi, c_hi, e_hi) = contact.at(x_sel - (gate + sel.gate_half_width_m));
            self.force_n[SELECT] += f_hi - f_lo;
            self.viscous_n_s_per_m[SELECT] += c_lo + c_hi;
            self.potential_j[SELECT] += e_lo + e_hi;
        }
        s.selector.latched_gate
    }

    /// Shift finger: the detent on the shift shaft, then the gate plate (between gates)
    /// or the compliant linkage to the `active` sleeve.
    fn shift_finger(
        &mut self,
        p: &PlantParams,
        s: &PlantState,
        active: Option<usize>,
        contact: PenaltyContact,
    ) {
        let y = &p.synchronizer;
        let x_sh = s.actuators[SHIFT].position_m;
        let (f_det, e_det) = detent(x_sh, y.detent_stiffness_n_per_m, y.detent_width_m);
        self.force_n[SHIFT] += f_det;
        self.potential_j[SHIFT] += e_det;
        match active.and_then(|g| s.sleeves.get(g)) {
            None => {
                // Between gates: the gate plate stops the finger at the neutral window.
                let window = p.select.shift_neutral_window_m;
                let (f, c, e) = contact.at(x_sh.abs() - window);
                self.force_n[SHIFT] += f * x_sh.signum();
                self.viscous_n_s_per_m[SHIFT] += c;
                self.potential_j[SHIFT] += e;
            }
            Some(sleeve) => {
                // The finger drives the sleeve through the compliant linkage; the sleeve's
                // own stops (ring, dogs) reach the actuator only through it.
                let k_l = y.linkage_stiffness_n_per_m;
                let c_l = if p.integrator.dissipation {
                    y.linkage_damping_n_s_per_m
                } else {
                    0.0
                };
                let deflection = x_sh - sleeve.position_m;
                self.force_n[SHIFT] += k_l * deflection - c_l * sleeve.speed_m_s;
                self.viscous_n_s_per_m[SHIFT] += c_l;
                self.potential_j[SHIFT] += 0.5 * k_l * deflection * deflection;
            }
        }
    }
}
