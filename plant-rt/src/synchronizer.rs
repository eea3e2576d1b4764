//! The three double-sided synchronizers (Lovas 2006 phases): each sleeve, driven by the
//! shift finger through a compliant linkage, meets the blocker ring, which holds it while
//! the cone friction brings the gear to the output-shaft speed, then passes the indexed
//! ring to the gear's dog teeth. Their chamfers guide the sleeve into a tooth gap, turning
//! the gear by the residual slip; against too much slip the sleeve rides them back and
//! ratchets from tooth to tooth (a clash). Positions are sleeve travel `s = |x_sh|` from
//! neutral, where the shift shaft's detent holds the finger.
//!
//! # Dog engagement by tooth phase
//! Each gear's dog teeth turn against the sleeve's at the gear's slip; the sleeve keeps,
//! per side, the angle `delta` of its tooth from the middle of the gear's nearest tooth
//! gap, in `[-p/2, p/2)` with `p = 2 pi / z` the tooth pitch. The tips are roofs with faces
//! at `beta` to the axis. With `D = p/2 - |delta|` the angle between the sleeve tooth's
//! apex and the gear tooth's nearest apex and `a = (p - backlash/r) / 2`, the roofs overlap
//! while `D < a`, and the sleeve tip can go `r D / tan(beta)` past `dog_contact_m` before it
//! touches a face: a stop that moves with the phase. Within the backlash (`D >= a`) there
//! is no stop; `r a / tan(beta)` past dog contact the flanks overlap and the gear is
//! engaged. Pressed on a face with force `F`, the sleeve turns the gear towards the gap
//! with `F r (1 - mu tan beta) / (tan beta + mu)` (guided in, within half a pitch); a face
//! that the slip drives against the sleeve pushes it back with the friction reversed,
//! `F r (1 + mu tan beta) / (tan beta - mu)`, against that slip. A tooth apex passing the
//! sleeve's tip while the tips overlap is one ratchet: a dog clash.
//!
//! Everything here acts on one [`SleeveState`] at a time, in the plant's sub-step (see
//! [`crate::plant`]): the active sleeve moves after the actuators, the shafts then take
//! its cone and chamfer torques, and last the ring's release, the tooth phases, the
//! latches and the phases are updated.

use crate::params::{GearParams, PlantParams, SynchronizerParams};
use crate::plant::GEARS;

/// Synchronizer phase of one sleeve (Lovas 2006), along the sleeve travel `s = |x|`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SyncPhase {
    /// Inside the neutral detent.
    #[default]
    Neutral,
    /// Between the detent and ring contact (or on a side without a gear).
    FreeTravel,
    /// Ring contact, not yet synchronized: the blocker ring stops the sleeve and the cone
    /// torque works on the slip.
    Synchronizing,
    /// Synchronized: the ring indexes and the sleeve passes towards the dog teeth and over
    /// their chamfers.
    Indexing,
    /// The flanks of the sleeve teeth overlap the gear's dog teeth: torque passes.
    DogEngagement,
    /// Fully engaged.
    Engaged,
}

/// One synchronizer sleeve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SleeveState {
    /// Sleeve position along `x_sh`, m (sign picks the side).
    pub position_m: f64,
    /// Phase.
    pub phase: SyncPhase,
    /// Gear on the side the sleeve is displaced to (0 = none / unused side).
    pub gear: i32,
    /// The ring has synchronized during this approach (reset below ring contact).
    pub synchronized: bool,
    /// Dog teeth are engaged (torque path closed).
    pub engaged: bool,
    /// The sleeve rides the dog chamfers back against the slip (a clash in progress: each
    /// tooth apex that passes it is one ratchet, [`crate::state::Counters::dog_clashes`]).
    pub clashing: bool,
    /// Tooth phase `delta` of the sleeve against the gear on its plus (`[0]`) and minus
    /// (`[1]`) side: the angle of a sleeve tooth from the middle of the gear's nearest tooth
    /// gap, in `[-p/2, p/2)`, rad (held while that side is engaged).
    pub dog_phase_rad: [f64; 2],
    /// Torque the dog chamfers put on the gear of the displaced side, output side, N m
    /// (towards its tooth gap; the sleeve and the output shaft take the opposite).
    pub dog_torque_n_m: f64,
    /// Sleeve speed, m/s.
    pub speed_m_s: f64,
    /// Force the shift linkage transmits to the sleeve, N, positive towards `+x` (0 while
    /// the sleeve is not the one the shift finger is in).
    pub linkage_force_n: f64,
    /// Slip of the gear on the displaced side, output side, rad/s.
    pub slip_rad_s: f64,
    /// Axial force on the cone, N: the force the linkage transmits while the blocker ring
    /// holds the sleeve, the indexing force while the sleeve passes the ring.
    pub axial_force_n: f64,
    /// Cone torque on the output shaft, N m.
    pub cone_torque_n_m: f64,
}

/// Whether `gear`'s blocker ring is held blocking by an injected fault
/// ([`crate::Plant::set_engagements_blocked`]): it does not index, however well
/// synchronized.
fn ring_blocked(gear: i32, blocked: &[bool; GEARS]) -> bool {
    usize::try_from(gear - 1)
        .ok()
        .and_then(|k| blocked.get(k))
        .is_some_and(|&b| b)
}

/// Triangular detent around 0 of width `w` and stiffness `k`: (force towards -x, potential).
#[inline]
pub(crate) fn detent(x: f64, k: f64, w: f64) -> (f64, f64) {
    let a = x.abs();
    if a <= 0.5 * w {
        (k * x, 0.5 * k * x * x)
    } else if a < w {
        (
            k * (w - a) * x.signum(),
            0.25 * k * w * w - 0.5 * k * (w - a) * (w - a),
        )
    } else {
        (0.0, 0.25 * k * w * w)
    }
}

/// What the sleeve's axial motion leaves for the shafts in one sub-step.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SleeveContact {
    /// Cone contact: gear ratio and torque capacity, N m.
    pub(crate) cone: Option<(f64, f64)>,
    /// Axial cone force, N.
    pub(crate) axial_force_n: f64,
    /// Dog chamfer contact: gear ratio and the torque on the gear, output side, N m.
    pub(crate) dog: Option<(f64, f64)>,
    /// The sleeve rides the dog chamfers back against the slip.
    pub(crate) clash: bool,
}

/// What drives and loads the active sleeve in a sub-step, from the rest of the plant.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SleeveDrive {
    /// Shift actuator position (after its sub-step), m.
    pub(crate) finger_position_m: f64,
    /// Shift actuator speed (after its sub-step), m/s.
    pub(crate) finger_speed_m_s: f64,
    /// Input shaft (countershaft) speed, rad/s.
    pub(crate) input_rad_s: f64,
    /// Output shaft speed, rad/s.
    pub(crate) output_rad_s: f64,
    /// Torque in the driveline torsion spring, N m: it loads engaged dog flanks.
    pub(crate) torsion_torque_n_m: f64,
}

/// What [`Synchronizers::update_sleeve`] tells the rest of the plant.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SleeveUpdate {
    /// The dog teeth closed or opened in this sub-step.
    pub(crate) engagement_changed: bool,
    /// The gear the sleeve now carries torque for, if engaged.
    pub(crate) engaged_gear: Option<i32>,
}

/// The sleeve on its way along the travel at the start of a sub-step.
#[derive(Clone, Copy, Debug)]
struct Approach {
    /// Linkage force if the sleeve stood still this sub-step, N, towards `+x`.
    push: f64,
    /// `+1` or `-1`: the side the sleeve is on, or, at 0, the one it is pushed to.
    side: f64,
    /// Ratio of the gear on that side (`None`: an unused side).
    ratio: Option<f64>,
    /// Sleeve travel towards that side, m.
    travel: f64,
    /// Slip of that gear, output side, rad/s.
    slip: f64,
    /// The ring has synchronized and the sleeve passes it towards the dog teeth.
    indexing: bool,
}

/// Where the sleeve ends a sub-step.
#[derive(Clone, Copy, Debug)]
struct Slide {
    /// New position, m.
    position_m: f64,
    /// Speed over the sub-step, m/s.
    speed_m_s: f64,
    /// Force on the stop the sleeve rests against, N (0 when free).
    reaction_n: f64,
}

/// The three synchronizers: their geometry, the gear on each sleeve side, and the
/// constants derived from them once.
#[derive(Clone, Debug)]
pub(crate) struct Synchronizers {
    y: SynchronizerParams,
    gears: GearParams,
    /// Cone torque per N of axial force: `n mu_c R_c / sin(alpha)`, m.
    cone_torque_per_n_m: f64,
    /// Index torque of the blocker chamfers per N of axial force:
    /// `r (1 - mu_b tan beta) / (mu_b + tan beta)`, m.
    index_torque_per_n_m: f64,
    /// The dog teeth's geometry, derived once.
    dogs: DogTeeth,
    /// Axial force per N m on the loaded flanks that resists shifting out,
    /// `(tan gamma + mu) / ((1 - mu tan gamma) r)`, 1/m.
    flank_hold_per_n_m: f64,
    /// Sleeve travel from which the flanks overlap (the gear is engaged): dog contact plus
    /// the chamfer depth, m.
    flanks_m: f64,
    /// `integrator.dissipation`.
    dissipative: bool,
}

/// The dog teeth of one gear against the sleeve's, by tooth phase (module docs).
#[derive(Clone, Copy, Debug)]
struct DogTeeth {
    /// Tooth pitch `p = 2 pi / z`, rad.
    pitch_rad: f64,
    /// Angular width of a tooth, `a = (p - backlash / r) / 2`, rad: the roofs overlap while
    /// the apexes are less than `a` apart.
    tooth_rad: f64,
    /// Axial travel per rad of apex distance on the roof faces, `r / tan(beta)`, m/rad.
    axial_per_rad_m: f64,
    /// Torque on the gear per N of axial force while the sleeve guides it towards the gap,
    /// `r (1 - mu tan beta) / (tan beta + mu)`, m.
    guide_in_per_n_m: f64,
    /// The same while the slip drives the faces against the sleeve (it rides back, the
    /// friction reversed), `r (1 + mu tan beta) / (tan beta - mu)`, m.
    ride_back_per_n_m: f64,
}

impl DogTeeth {
    /// The dog teeth of `y`; `dissipative` false drops the chamfer friction.
    fn new(y: &SynchronizerParams, dissipative: bool) -> Self {
        let r = y.dog_radius_m;
        let pitch_rad = std::f64::consts::TAU / f64::from(y.dog_teeth.max(1));
        let tan_beta = y.chamfer_angle_deg.to_radians().tan();
        let mu = if dissipative { y.dog_friction } else { 0.0 };
        Self {
            pitch_rad,
            tooth_rad: 0.5 * (pitch_rad - y.dog_backlash_m / r),
            axial_per_rad_m: r / tan_beta,
            guide_in_per_n_m: r * (1.0 - mu * tan_beta) / (tan_beta + mu),
            ride_back_per_n_m: r * (1.0 + mu * tan_beta) / (tan_beta - mu),
        }
    }

    /// How far past dog contact the sleeve tip can go at tooth phase `delta` before it
    /// touches a roof face, m; `None` within the backlash (no face in the way).
    fn stop_beyond_contact_m(&self, delta: f64) -> Option<f64> {
        let apart = 0.5 * self.pitch_rad - delta.abs();
        (apart < self.tooth_rad).then(|| self.axial_per_rad_m * apart.max(0.0))
    }

    /// Torque on the gear (output side) of a sleeve pressing a roof face with `force_n` at
    /// phase `delta` and slip `slip`: towards the gap; guided in while the slip turns the
    /// gap towards the sleeve, riding back against it otherwise.
    fn torque_n_m(&self, delta: f64, slip: f64, force_n: f64) -> (f64, bool) {
        let towards_gap = if delta >= 0.0 { 1.0 } else { -1.0 };
        let riding_back = towards_gap * slip < 0.0;
        let per_n = if riding_back {
            self.ride_back_per_n_m
        } else {
            self.guide_in_per_n_m
        };
        (towards_gap * per_n * force_n, riding_back)
    }

    /// The phase `delta` after the gear slipped by `slip h` against the sleeve, wrapped into
    /// `[-p/2, p/2)`, and how many tooth apexes passed the sleeve's (signed).
    fn turn(&self, delta: f64, slip: f64, h: f64) -> (f64, i64) {
        let p = self.pitch_rad;
        let unwrapped = delta + 0.5 * p - slip * h;
        let turns = (unwrapped / p).floor();
        if !turns.is_finite() {
            return (delta, 0);
        }
        // At most a few apexes per sub-step at any real slip: the cast cannot saturate.
        (unwrapped - turns * p - 0.5 * p, turns as i64)
    }
}

impl Synchronizers {
    /// The synchronizers of the plant `p`.
    pub(crate) fn new(p: &PlantParams) -> Self {
        let y = &p.synchronizer;
        let tan_beta = y.chamfer_angle_deg.to_radians().tan();
        let index_torque_per_n_m = y.dog_radius_m * (1.0 - y.chamfer_friction * tan_beta)
            / (y.chamfer_friction + tan_beta);
        Self {
            y: y.clone(),
            gears: p.gears.clone(),
            cone_torque_per_n_m: y.cone_torque_per_n_m(),
            index_torque_per_n_m,
            dogs: DogTeeth::new(y, p.integrator.dissipation),
            flank_hold_per_n_m: {
                let tan_gamma = y.dog_back_taper_deg.to_radians().tan();
                (tan_gamma + y.dog_friction) / ((1.0 - y.dog_friction * tan_gamma) * y.dog_radius_m)
            },
            flanks_m: y.dog_contact_m + y.dog_chamfer_depth_m(),
            dissipative: p.integrator.dissipation,
        }
    }

    /// Gear on the plus (`x >= 0`) or minus side of sleeve `g` (0: the side is unused).
    fn side_gear(&self, g: usize, plus: bool) -> i32 {
        if plus {
            self.gears.sleeve_plus_gear[g]
        } else {
            self.gears.sleeve_minus_gear[g]
        }
    }

    /// Shift linkage stiffness and damping (0 without dissipation).
    fn linkage(&self) -> (f64, f64) {
        let c_l = if self.dissipative {
            self.y.linkage_damping_n_s_per_m
        } else {
            0.0
        };
        (self.y.linkage_stiffness_n_per_m, c_l)
    }

    /// Moves the active sleeve `g` over a sub-step `h`, after the actuators: a massless
    /// body between the linkage (spring-damper to the shift finger) and what resists it.
    /// The resistances are solved implicitly at velocity level: Coulomb-type (indexing
    /// force, loaded dog flanks) and the unilateral stops (blocker ring while
    /// unsynchronized, the dog chamfers by tooth phase, the end stop). At a stop the sleeve
    /// rests and the linkage force is the force on the stop: on the ring, the cone's axial
    /// force; on the dog chamfers, what turns the gear.
    pub(crate) fn advance(
        &self,
        g: usize,
        sleeve: &mut SleeveState,
        drive: &SleeveDrive,
        h: f64,
    ) -> SleeveContact {
        let a = self.approach(g, sleeve, drive);
        let resistance = self.resistance_n(sleeve, &a, drive.torsion_torque_n_m);
        let (stop, on_dogs) = self.stop_ahead(sleeve, &a);
        let (k_l, c_l) = self.linkage();
        // F(v) = push - (k_l h + c_l) v: the linkage force falls as the sleeve moves.
        let compliance = k_l * h + c_l;
        let slide = slide(sleeve.position_m, &a, resistance, compliance, stop, h);
        let contact = self.contact(sleeve, &a, &slide, on_dogs);
        sleeve.position_m = slide.position_m;
        sleeve.speed_m_s = slide.speed_m_s;
        sleeve.linkage_force_n = a.push - compliance * slide.speed_m_s;
        contact
    }

    /// Side, gear, travel and slip of sleeve `g` as the sub-step starts.
    fn approach(&self, g: usize, sleeve: &SleeveState, drive: &SleeveDrive) -> Approach {
        let y = &self.y;
        let (k_l, c_l) = self.linkage();
        let x_s = sleeve.position_m;
        let push = k_l * (drive.finger_position_m - x_s) + c_l * drive.finger_speed_m_s;
        let side = if x_s > 0.0 || (x_s == 0.0 && push >= 0.0) {
            1.0
        } else {
            -1.0
        };
        let ratio = self.gears.ratio(self.side_gear(g, side > 0.0));
        let travel = side * x_s;
        let slip = ratio.map_or(0.0, |i| drive.input_rad_s / i - drive.output_rad_s);
        let indexing = ratio.is_some()
            && sleeve.synchronized
            && !sleeve.engaged
            && travel >= y.ring_contact_m
            && travel < y.dog_contact_m;
        Approach {
            push,
            side,
            ratio,
            travel,
            slip,
            indexing,
        }
    }

    /// Coulomb-type resistance along the travel, N: the indexing force while the sleeve
    /// passes the ring, and the loaded dog flanks' friction and back taper (they resist
    /// shifting out under torque: the torque cut is needed). The taper only ever pulls
    /// into the gear, where the end stop holds the sleeve, so it acts as a resistance.
    fn resistance_n(&self, sleeve: &SleeveState, a: &Approach, torsion_torque_n_m: f64) -> f64 {
        let y = &self.y;
        let mut resistance = 0.0;
        if self.dissipative {
            if a.indexing {
                resistance += y.index_force_n;
            }
            if sleeve.engaged {
                resistance += self.flank_hold_per_n_m * torsion_torque_n_m.abs();
            }
        }
        resistance
    }

    /// The stop ahead along the travel, and whether it is a dog chamfer: the ring while
    /// unsynchronized; past it, until the flanks engage, the roof face of the gear's
    /// nearest dog tooth, `r D / tan(beta)` past dog contact (module docs; none within the
    /// backlash); else the end stop. The chamfer stop moves with the tooth phase: it can
    /// be behind the sleeve, which it then pushes back.
    fn stop_ahead(&self, sleeve: &SleeveState, a: &Approach) -> (f64, bool) {
        let y = &self.y;
        if a.ratio.is_none() || sleeve.engaged {
            return (y.end_stop_m, false);
        }
        if !sleeve.synchronized && a.travel <= y.ring_contact_m + 1e-12 {
            return (y.ring_contact_m, false);
        }
        let delta = sleeve.dog_phase_rad[side_index(a.side)];
        match self.dogs.stop_beyond_contact_m(delta) {
            Some(beyond) => (y.dog_contact_m + beyond, true),
            None => (y.end_stop_m, false),
        }
    }

    /// What the sleeve's move leaves for the shafts: the axial force on the cone (the
    /// reaction on the ring while unsynchronized, the residual indexing force while it
    /// passes) with the cone's torque capacity, and the dog chamfers' torque on the gear
    /// while the sleeve presses them (`on_dogs`).
    fn contact(
        &self,
        sleeve: &SleeveState,
        a: &Approach,
        slide: &Slide,
        on_dogs: bool,
    ) -> SleeveContact {
        let y = &self.y;
        let mut contact = SleeveContact::default();
        if a.ratio.is_some()
            && !sleeve.synchronized
            && a.side * slide.position_m >= y.ring_contact_m
        {
            contact.axial_force_n = slide.reaction_n;
        } else if a.indexing {
            // The sleeve turns the ring back and passes; the residual axial force keeps
            // the cone lightly loaded.
            contact.axial_force_n = y.index_force_n;
        }
        if let Some(i) = a.ratio {
            if contact.axial_force_n > 0.0 {
                contact.cone = Some((i, self.cone_torque_per_n_m * contact.axial_force_n));
            }
            if on_dogs && slide.reaction_n > 0.0 {
                let delta = sleeve.dog_phase_rad[side_index(a.side)];
                let (torque, riding_back) = self.dogs.torque_n_m(delta, a.slip, slide.reaction_n);
                contact.dog = Some((i, torque));
                contact.clash = riding_back;
            }
        }
        contact
    }

    /// After the shafts' sub-step: the active sleeve's cone load and the torque the cone
    /// carried (`cone_torque_n_m`), and the blocker ring's release.
    pub(crate) fn settle_ring(
        &self,
        sleeve: &mut SleeveState,
        contact: &SleeveContact,
        cone_torque_n_m: f64,
        blocked: &[bool; GEARS],
    ) {
        let index_torque = self.index_torque_per_n_m * contact.axial_force_n;
        sleeve.axial_force_n = contact.axial_force_n;
        sleeve.cone_torque_n_m = cone_torque_n_m;
        sleeve.dog_torque_n_m = contact.dog.map_or(0.0, |(_, t)| t);
        sleeve.clashing = contact.clash;
        // Blocking condition: the chamfers turn the ring back (and let the sleeve pass)
        // once the torque the cone carries falls below their index torque: while the cone
        // slips it carries its capacity, which exceeds the index torque in a blocking
        // design; once it sticks, only the drag.
        if contact.axial_force_n > 0.0
            && !sleeve.synchronized
            && sleeve.cone_torque_n_m.abs() < index_torque
            && !ring_blocked(sleeve.gear, blocked)
        {
            sleeve.synchronized = true;
        }
    }

    /// Turns sleeve `g`'s tooth phases by the slip of each side's gear over a sub-step `h`
    /// (a side that is engaged keeps its phase); returns the ratchets: tooth apexes that
    /// passed the sleeve's while its tips pressed the gear's (at or past dog contact, not
    /// engaged), each one a dog clash.
    pub(crate) fn turn_dogs(
        &self,
        g: usize,
        sleeve: &mut SleeveState,
        input_rad_s: f64,
        output_rad_s: f64,
        h: f64,
    ) -> u64 {
        let y = &self.y;
        let mut ratchets = 0;
        for (k, plus) in [(0, true), (1, false)] {
            let Some(i) = self.gears.ratio(self.side_gear(g, plus)) else {
                continue;
            };
            let on_this_side = (sleeve.position_m >= 0.0) == plus;
            if sleeve.engaged && on_this_side {
                continue;
            }
            let slip = input_rad_s / i - output_rad_s;
            let (delta, turns) = self.dogs.turn(sleeve.dog_phase_rad[k], slip, h);
            sleeve.dog_phase_rad[k] = delta;
            if on_this_side && sleeve.position_m.abs() >= y.dog_contact_m - 1e-9 {
                ratchets += turns.unsigned_abs();
            }
        }
        ratchets
    }

    /// Updates sleeve `g`'s discrete modes after a sub-step, from its position and the
    /// shaft speeds: the gear on its side, slip, the synchronized latch (set on the
    /// `active` sleeve when the slip is small, reset below ring contact), the dog
    /// engagement and the phase. A sleeve the finger is not in rests without loads.
    pub(crate) fn update_sleeve(
        &self,
        g: usize,
        sleeve: &mut SleeveState,
        active: bool,
        (input_rad_s, output_rad_s): (f64, f64),
        blocked: &[bool; GEARS],
    ) -> SleeveUpdate {
        let y = &self.y;
        let x = sleeve.position_m;
        let gear = self.side_gear(g, x >= 0.0);
        let ratio = self.gears.ratio(gear);
        let travel = x.abs();
        sleeve.gear = if travel > y.detent_width_m { gear } else { 0 };
        sleeve.slip_rad_s = ratio.map_or(0.0, |i| input_rad_s / i - output_rad_s);
        if ratio.is_none() || travel < y.ring_contact_m {
            sleeve.synchronized = false;
        } else if active
            && !sleeve.synchronized
            && sleeve.slip_rad_s.abs() < y.sync_speed_tolerance_rad_s
            && !ring_blocked(gear, blocked)
        {
            sleeve.synchronized = true;
        }
        let was_engaged = sleeve.engaged;
        // The chamfer stop lets the sleeve this far only through a tooth gap.
        sleeve.engaged = ratio.is_some() && travel >= self.flanks_m;
        if !active {
            sleeve.speed_m_s = 0.0;
            sleeve.linkage_force_n = 0.0;
            sleeve.clashing = false;
            sleeve.axial_force_n = 0.0;
            sleeve.cone_torque_n_m = 0.0;
            sleeve.dog_torque_n_m = 0.0;
        }
        sleeve.phase = self.phase_of(sleeve, travel, ratio.is_some());
        SleeveUpdate {
            engagement_changed: sleeve.engaged != was_engaged,
            engaged_gear: sleeve.engaged.then_some(gear),
        }
    }

    /// The phase of `sleeve` at `travel` (`has_gear`: its side carries a gear).
    fn phase_of(&self, sleeve: &SleeveState, travel: f64, has_gear: bool) -> SyncPhase {
        let y = &self.y;
        if travel < y.detent_width_m {
            SyncPhase::Neutral
        } else if !has_gear || travel < y.ring_contact_m {
            SyncPhase::FreeTravel
        } else if sleeve.engaged {
            if travel >= y.engaged_m {
                SyncPhase::Engaged
            } else {
                SyncPhase::DogEngagement
            }
        } else if sleeve.synchronized {
            SyncPhase::Indexing
        } else {
            SyncPhase::Synchronizing
        }
    }
}

/// Index of side `side` (`+1` plus, `-1` minus) in [`SleeveState::dog_phase_rad`].
fn side_index(side: f64) -> usize {
    usize::from(side < 0.0)
}

/// The sleeve's move over a sub-step `h` from `x_s`: it moves if the push overcomes the
/// `resistance` (the linkage force falling by `compliance` per m/s of sleeve speed), and
/// rests at `stop` if it would pass it, pressing on it with what the linkage still
/// transmits.
fn slide(x_s: f64, a: &Approach, resistance: f64, compliance: f64, stop: f64, h: f64) -> Slide {
    let push = a.push;
    let mut v_s = if push.abs() <= resistance {
        0.0
    } else {
        (push - resistance * push.signum()) / compliance
    };
    let mut x_new = x_s + h * v_s;
    let mut reaction = 0.0;
    if a.side * x_new > stop {
        x_new = a.side * stop;
        v_s = (x_new - x_s) / h;
        reaction = (a.side * (push - compliance * v_s)).max(0.0);
    }
    Slide {
        position_m: x_new,
        speed_m_s: v_s,
        reaction_n: reaction,
    }
}
