//! Clarabel at its fastest settings on the benchmark's own problems: what
//! `mpc-bench --clarabel-tune` prints, and what the `clarabel-fastest` row of the backend
//! table runs.
//!
//! A small grid of Clarabel settings ([`ClarabelChoice::grid`]: formulation, Ruiz
//! equilibration, iterative refinement, sparse LDL, static regularization and tolerance,
//! every combination) is
//! timed on a subset of the workload, all candidates on each problem in turn (the order
//! rotates from problem to problem), so that a noisy machine slows them alike.
//!
//! "Fastest" means: the smallest median solve time among the candidates whose every
//! solution agrees with the reference ([`CRITERIA`]), both on the timed subset and on a
//! larger verification set (untimed: the candidates that agree on the timed subset are
//! checked there fastest first until one agrees). The reference is Clarabel on the
//! condensed QP at the project's settings and tolerance 1e-10. A candidate agrees when,
//! on every problem of the set,
//! - it reports a solution (`Solved` or `AlmostSolved`),
//! - its objective `1/2 z'Hz + f'z` is within 1e-6 of the reference's, relative to
//!   `1 + |reference|` (the bound `bench/tests/agreement.rs` holds the fast backend to at
//!   the default tolerance), and
//! - its plan violates no bound or row by more than 1e-6 in the QP's scaled units (a
//!   voltage as a fraction of the supply, a speed or torque as a fraction of its limit).
//!
//! Ties on the median go to the smaller p99. The solve time is the backend's `solve`
//! alone, as in the backend table (the condensed QP is built outside the timed region:
//! about 40 µs at N = 20, which only the condensed formulation needs).

use std::fmt;
use std::str::FromStr;

use amt_core::Clock;
use amt_core::controller::ActuatorCalibration;
use amt_mpc::{
    Backend, ClarabelLdl, CondensedQp, ControlModel, Deadline, Formulation, HorizonLayout,
    MpcBuildError, MpcConfig, QpConstants, QpProblem, QpSolver, QpStatus, build_solver,
};

use crate::RecordedInput;

/// When a candidate's solutions count as agreeing with the reference (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Criteria {
    /// Objective difference allowed, relative to `1 + |reference objective|`.
    pub objective_rel: f64,
    /// Largest bound or row violation allowed, scaled units.
    pub violation: f64,
    /// Tolerance of the reference solve (Clarabel condensed, the project's settings).
    pub reference_tolerance: f64,
}

/// The agreement criteria of the tuning (module docs).
pub const CRITERIA: Criteria = Criteria {
    objective_rel: 1e-6,
    violation: 1e-6,
    reference_tolerance: 1e-10,
};

/// Tolerances the grid tries (`tol_gap_abs`, `tol_gap_rel` and `tol_feas` alike): the
/// project's default 1e-8 and looser ones; the agreement criteria decide how loose is
/// still right.
pub const GRID_TOLERANCES: [f64; 3] = [1e-8, 1e-7, 1e-6];

/// Static regularizations the grid tries: Clarabel's default 1e-8 and 1e-10 (which
/// perturbs the Newton steps less when iterative refinement is off; smaller ones fail
/// factorizations on these problems).
pub const GRID_STATIC_REGULARIZATION: [f64; 2] = [1e-8, 1e-10];

/// One setting of Clarabel: the keys of `mpc.toml` it changes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClarabelChoice {
    /// `mpc.formulation`.
    pub formulation: Formulation,
    /// `mpc.solver.clarabel_equilibrate`.
    pub equilibrate: bool,
    /// `mpc.solver.clarabel_iterative_refinement`.
    pub iterative_refinement: bool,
    /// `mpc.solver.clarabel_direct_solve_method`.
    pub direct_solve_method: ClarabelLdl,
    /// `mpc.solver.clarabel_static_regularization`.
    pub static_regularization: f64,
    /// `mpc.solver.tolerance`.
    pub tolerance: f64,
}

/// A `--clarabel-settings` text that does not name a [`ClarabelChoice`].
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ChoiceParseError {
    /// An item is not `key=value`.
    #[error("\"{0}\" is not key=value")]
    NotKeyValue(String),
    /// A key the choice does not have.
    #[error(
        "unknown key \"{0}\" (formulation, equilibrate, iterative_refinement, \
         direct_solve_method, static_regularization, tolerance)"
    )]
    UnknownKey(String),
    /// A value the key does not take.
    #[error("{key}: \"{value}\" is not {expected}")]
    BadValue {
        /// The key.
        key: String,
        /// The value given.
        value: String,
        /// What it may be.
        expected: &'static str,
    },
    /// A key is missing.
    #[error("missing key \"{0}\"")]
    Missing(&'static str),
}

fn on_off(v: bool) -> &'static str {
    if v { "on" } else { "off" }
}

fn formulation_name(f: Formulation) -> &'static str {
    match f {
        Formulation::Condensed => "condensed",
        Formulation::Sparse => "sparse",
    }
}

impl ClarabelChoice {
    /// The Clarabel settings of a configuration.
    pub fn of(cfg: &MpcConfig) -> Self {
        let s = &cfg.mpc.solver;
        Self {
            formulation: cfg.mpc.formulation,
            equilibrate: s.clarabel_equilibrate,
            iterative_refinement: s.clarabel_iterative_refinement,
            direct_solve_method: s.clarabel_direct_solve_method,
            static_regularization: s.clarabel_static_regularization,
            tolerance: s.tolerance,
        }
    }

    /// `base` with the Clarabel backend at these settings (and no time budget).
    pub fn apply(&self, base: &MpcConfig) -> MpcConfig {
        let mut c = base.clone();
        c.mpc.backend = Backend::Clarabel;
        c.mpc.formulation = self.formulation;
        c.mpc.time_budget_s = 0.0;
        let s = &mut c.mpc.solver;
        s.clarabel_equilibrate = self.equilibrate;
        s.clarabel_iterative_refinement = self.iterative_refinement;
        s.clarabel_direct_solve_method = self.direct_solve_method;
        s.clarabel_static_regularization = self.static_regularization;
        s.tolerance = self.tolerance;
        c
    }

    /// Every combination of formulation, equilibration, iterative refinement, the LDL
    /// factorizations compiled in (`auto` is one of them, so it is left out),
    /// [`GRID_STATIC_REGULARIZATION`] and [`GRID_TOLERANCES`].
    pub fn grid() -> Vec<Self> {
        let mut grid = Vec::new();
        for formulation in [Formulation::Condensed, Formulation::Sparse] {
            for direct_solve_method in [ClarabelLdl::Qdldl, ClarabelLdl::Faer] {
                if !direct_solve_method.is_available() {
                    continue;
                }
                for equilibrate in [true, false] {
                    for iterative_refinement in [true, false] {
                        for static_regularization in GRID_STATIC_REGULARIZATION {
                            for tolerance in GRID_TOLERANCES {
                                grid.push(Self {
                                    formulation,
                                    equilibrate,
                                    iterative_refinement,
                                    direct_solve_method,
                                    static_regularization,
                                    tolerance,
                                });
                            }
                        }
                    }
                }
            }
        }
        grid
    }

    /// In words: "sparse, equilibration off, iterative refinement off, qdldl, static
    /// regularization 1e-10, tolerance 1e-8".
    pub fn describe(&self) -> String {
        format!(
            "{}, equilibration {}, iterative refinement {}, {}, static regularization {:e}, tolerance {:e}",
            formulation_name(self.formulation),
            on_off(self.equilibrate),
            on_off(self.iterative_refinement),
            self.direct_solve_method,
            self.static_regularization,
            self.tolerance
        )
    }

    /// The `mpc.toml` lines that select these settings (with `backend = "clarabel"`).
    pub fn toml(&self) -> String {
        format!(
            "[mpc]\nbackend = \"clarabel\"\nformulation = \"{}\"\n[mpc.solver]\ntolerance = {:e}\n\
             clarabel_iterative_refinement = {}\nclarabel_equilibrate = {}\n\
             clarabel_direct_solve_method = \"{}\"\nclarabel_static_regularization = {:e}\n",
            formulation_name(self.formulation),
            self.tolerance,
            self.iterative_refinement,
            self.equilibrate,
            self.direct_solve_method,
            self.static_regularization
        )
    }
}

/// `formulation=sparse,equilibrate=off,iterative_refinement=off,direct_solve_method=qdldl,
/// static_regularization=1e-10,tolerance=1e-8` (one line; what `--clarabel-settings` takes).
impl fmt::Display for ClarabelChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "formulation={},equilibrate={},iterative_refinement={},direct_solve_method={},\
             static_regularization={:e},tolerance={:e}",
            formulation_name(self.formulation),
            on_off(self.equilibrate),
            on_off(self.iterative_refinement),
            self.direct_solve_method,
            self.static_regularization,
            self.tolerance
        )
    }
}

impl FromStr for ClarabelChoice {
    type Err = ChoiceParseError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = |key: &str, value: &str, expected| ChoiceParseError::BadValue {
            key: key.to_string(),
            value: value.to_string(),
            expected,
        };
        let flag = |key: &str, value: &str| match value {
            "on" | "true" => Ok(true),
            "off" | "false" => Ok(false),
            _ => Err(bad(key, value, "on or off")),
        };
        let (mut formulation, mut equilibrate, mut refinement, mut ldl) = (None, None, None, None);
        let (mut regularization, mut tolerance) = (None, None);
        let number = |key: &str, value: &str, positive: bool| {
            let v: f64 = value
                .parse()
                .map_err(|_| bad(key, value, "a number >= 0"))?;
            if v.is_finite() && (v > 0.0 || (!positive && v == 0.0)) {
                Ok(v)
            } else if positive {
                Err(bad(key, value, "a positive number"))
            } else {
                Err(bad(key, value, "a number >= 0"))
            }
        };
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, value) = item
                .split_once('=')
                .ok_or_else(|| ChoiceParseError::NotKeyValue(item.to_string()))?;
            let (key, value) = (key.trim(), value.trim());
            match key {
                "formulation" => {
                    formulation = Some(match value {
                        "condensed" => Formulation::Condensed,
                        "sparse" => Formulation::Sparse,
                        _ => return Err(bad(key, value, "condensed or sparse")),
                    });
                }
                "equilibrate" => equilibrate = Some(flag(key, value)?),
                "iterative_refinement" => refinement = Some(flag(key, value)?),
                "direct_solve_method" => {
                    ldl = Some(
                        ClarabelLdl::ALL
                            .into_iter()
                            .find(|l| l.name() == value)
                            .ok_or_else(|| bad(key, value, "qdldl, faer or auto"))?,
                    );
                }
                "static_regularization" => regularization = Some(number(key, value, false)?),
                "tolerance" => tolerance = Some(number(key, value, true)?),
                _ => return Err(ChoiceParseError::UnknownKey(key.to_string())),
            }
        }
        Ok(Self {
            formulation: formulation.ok_or(ChoiceParseError::Missing("formulation"))?,
            equilibrate: equilibrate.ok_or(ChoiceParseError::Missing("equilibrate"))?,
            iterative_refinement: refinement
                .ok_or(ChoiceParseError::Missing("iterative_refinement"))?,
            direct_solve_method: ldl.ok_or(ChoiceParseError::Missing("direct_solve_method"))?,
            static_regularization: regularization
                .ok_or(ChoiceParseError::Missing("static_regularization"))?,
            tolerance: tolerance.ok_or(ChoiceParseError::Missing("tolerance"))?,
        })
    }
}

/// Why the tuning could not run.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// A solver could not be built.
    #[error(transparent)]
    Build(#[from] MpcBuildError),
    /// The reference did not solve a problem, so there is nothing to agree with.
    #[error(
        "the reference (Clarabel condensed at {tolerance:e}) did not solve problem {index}: {status:?}"
    )]
    ReferenceUnsolved {
        /// Position in the subset.
        index: usize,
        /// Reference tolerance.
        tolerance: f64,
        /// What the reference reported.
        status: QpStatus,
    },
    /// The configurations do not pose the same problems.
    #[error("the entries must share horizon, move blocks and discretization: {0}")]
    Mismatch(String),
    /// The reference has a different number of problems than the inputs.
    #[error("{references} reference objectives for {inputs} problems")]
    ReferenceLength {
        /// Reference objectives given.
        references: usize,
        /// Problems given.
        inputs: usize,
    },
}

/// How one configuration's solutions compare with the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agreement {
    /// Problems solved.
    pub problems: usize,
    /// Solves that did not report a solution.
    pub unsolved: usize,
    /// Solves that reported only Clarabel's reduced accuracy (`AlmostSolved`); they count
    /// as solutions, and their objectives and plans are checked like the others.
    pub almost_solved: usize,
    /// Largest objective difference, relative to `1 + |reference|`.
    pub worst_objective_rel: f64,
    /// Largest bound or row violation of a plan, scaled units.
    pub worst_violation: f64,
}

impl Agreement {
    /// Whether every solution agrees with the reference under `c`.
    pub fn passes(&self, c: &Criteria) -> bool {
        self.problems > 0
            && self.unsolved == 0
            && self.worst_objective_rel <= c.objective_rel
            && self.worst_violation <= c.violation
    }
}

/// One configuration's solve times and agreement over a subset.
#[derive(Clone, Debug)]
pub struct EntryResult {
    /// Solve times, ns, sorted ascending.
    pub solve_ns: Vec<u64>,
    /// Iterations per solve, sorted ascending.
    pub iterations: Vec<u32>,
    /// Agreement with the reference.
    pub agreement: Agreement,
}

impl EntryResult {
    /// Nearest-rank quantile of the solve time, µs (`q` in `[0, 1]`).
    pub fn quantile_us(&self, q: f64) -> f64 {
        nearest_rank(&self.solve_ns, q).map_or(f64::NAN, |v| v as f64 / 1e3)
    }

    /// Median iterations.
    pub fn median_iterations(&self) -> u32 {
        nearest_rank(&self.iterations, 0.5).unwrap_or(0)
    }
}

fn nearest_rank<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    sorted
        .get(rank.saturating_sub(1).min(sorted.len() - 1))
        .copied()
}

/// The reference objectives of `inputs`: Clarabel on the condensed QP at `cfg`'s Clarabel
/// settings and [`Criteria::reference_tolerance`].
pub fn reference_objectives(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    criteria: &Criteria,
) -> Result<Vec<f64>, TuneError> {
    let mut c = cfg.clone();
    c.mpc.backend = Backend::Clarabel;
    c.mpc.formulation = Formulation::Condensed;
    c.mpc.time_budget_s = 0.0;
    c.mpc.solver.tolerance = criteria.reference_tolerance;
    let model = ControlModel::new(&c.model, calibration);
    let layout = HorizonLayout::new(&c.mpc);
    let constants = QpConstants::new(&c, calibration);
    let mut solver = build_solver(&c, &layout, &constants, &model)?;
    let mut qp = CondensedQp::new(&layout);
    let clock = amt_core::ManualClock::default();
    let deadline = Deadline {
        clock: &clock,
        at_ns: None,
    };
    let mut out = Vec::with_capacity(inputs.len());
    for (index, inp) in inputs.iter().enumerate() {
        let step = inp.step_data(&model, &c);
        qp.build(&layout, &constants, &step);
        let problem = QpProblem {
            layout: &layout,
            constants: &constants,
            step: &step,
            condensed: &qp,
        };
        let report = solver.solve(&problem, &deadline);
        if report.status != QpStatus::Solved {
            return Err(TuneError::ReferenceUnsolved {
                index,
                tolerance: criteria.reference_tolerance,
                status: report.status,
            });
        }
        out.push(qp.objective(solver.solution()));
    }
    Ok(out)
}

/// Solves every input with every configuration, one configuration after the other on each
/// problem (starting one further along at every problem), timing each `solve` on `clock`,
/// and compares each solution with `reference` (from [`reference_objectives`]; `None`:
/// only the solve status and the violation are checked, the objective difference stays
/// 0). The configurations must pose the same QPs (horizon, move blocks, discretization,
/// model).
pub fn time_interleaved(
    configs: &[MpcConfig],
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    reference: Option<&[f64]>,
    clock: &dyn Clock,
) -> Result<Vec<EntryResult>, TuneError> {
    let Some(first) = configs.first() else {
        return Ok(Vec::new());
    };
    if let Some(reference) = reference
        && reference.len() != inputs.len()
    {
        return Err(TuneError::ReferenceLength {
            references: reference.len(),
            inputs: inputs.len(),
        });
    }
    for c in configs {
        let same = c.mpc.horizon_steps == first.mpc.horizon_steps
            && c.mpc.move_blocks == first.mpc.move_blocks
            && c.mpc.discretization == first.mpc.discretization
            && c.model == first.model
            && c.limits == first.limits
            && c.mpc.output_weight_per_mm2 == first.mpc.output_weight_per_mm2
            && c.mpc.input_weight_per_v2 == first.mpc.input_weight_per_v2
            && c.mpc.input_rate_weight_per_v2 == first.mpc.input_rate_weight_per_v2;
        if !same {
            return Err(TuneError::Mismatch(format!(
                "{:?} N = {} vs {:?} N = {}",
                c.mpc.backend, c.mpc.horizon_steps, first.mpc.backend, first.mpc.horizon_steps
            )));
        }
    }
    let model = ControlModel::new(&first.model, calibration);
    let layout = HorizonLayout::new(&first.mpc);
    let constants = QpConstants::new(first, calibration);
    let mut solvers = configs
        .iter()
        .map(|c| {
            let mut c = c.clone();
            c.mpc.time_budget_s = 0.0;
            build_solver(&c, &layout, &constants, &model)
        })
        .collect::<Result<Vec<Box<dyn QpSolver>>, _>>()?;
    let mut results: Vec<EntryResult> = configs
        .iter()
        .map(|_| EntryResult {
            solve_ns: Vec::with_capacity(inputs.len()),
            iterations: Vec::with_capacity(inputs.len()),
            agreement: Agreement {
                problems: 0,
                unsolved: 0,
                almost_solved: 0,
                worst_objective_rel: 0.0,
                worst_violation: 0.0,
            },
        })
        .collect();
    let deadline = Deadline { clock, at_ns: None };
    let mut qp = CondensedQp::new(&layout);
    let count = solvers.len();
    for (k, inp) in inputs.iter().enumerate() {
        let j_ref = reference.map(|r| r[k]);
        let step = inp.step_data(&model, first);
        qp.build(&layout, &constants, &step);
        let problem = QpProblem {
            layout: &layout,
            constants: &constants,
            step: &step,
            condensed: &qp,
        };
        for i in (0..count).map(|i| (i + k) % count) {
            let solver = &mut solvers[i];
            let t0 = clock.now_ns();
            let report = solver.solve(&problem, &deadline);
            let t1 = clock.now_ns();
            let z = solver.solution();
            let r = &mut results[i];
            r.solve_ns.push(t1.saturating_sub(t0).max(1));
            r.iterations.push(report.iterations);
            let a = &mut r.agreement;
            a.problems += 1;
            if !report.status.is_solved() {
                a.unsolved += 1;
                continue;
            }
            a.almost_solved += usize::from(report.status == QpStatus::AlmostSolved);
            if let Some(j_ref) = j_ref {
                let rel = (qp.objective(z) - j_ref).abs() / (1.0 + j_ref.abs());
                // A NaN objective must fail the criteria, not vanish in `max`.
                a.worst_objective_rel = if rel.is_nan() {
                    f64::INFINITY
                } else {
                    a.worst_objective_rel.max(rel)
                };
            }
            a.worst_violation = a.worst_violation.max(qp.max_violation(z));
        }
    }
    for r in &mut results {
        r.solve_ns.sort_unstable();
        r.iterations.sort_unstable();
    }
    Ok(results)
}

/// The indices of the results that agree under `criteria`, fastest first: smallest
/// median, then smallest p99.
pub fn agreeing_fastest_first(results: &[EntryResult], criteria: &Criteria) -> Vec<usize> {
    let mut order: Vec<usize> = (0..results.len())
        .filter(|&i| results[i].agreement.passes(criteria))
        .collect();
    let key = |i: usize| (results[i].quantile_us(0.5), results[i].quantile_us(0.99));
    order.sort_by(|&a, &b| {
        key(a)
            .partial_cmp(&key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    order
}

/// How one configuration's solutions of `inputs` agree with `reference` (from
/// [`reference_objectives`]); untimed.
pub fn agreement_of(
    config: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    reference: &[f64],
) -> Result<Agreement, TuneError> {
    let clock = amt_core::ManualClock::default();
    let results = time_interleaved(
        std::slice::from_ref(config),
        calibration,
        inputs,
        Some(reference),
        &clock,
    )?;
    results
        .first()
        .map(|r| r.agreement)
        .ok_or_else(|| TuneError::Mismatch("no result".to_string()))
}

/// The tuning subset: the first `count` random problems and `count` replay steps spread
/// evenly over the replay (fewer when a workload is shorter).
pub fn tune_subset(
    random: &[RecordedInput],
    replay: &[RecordedInput],
    count: usize,
) -> Vec<RecordedInput> {
    let mut out: Vec<RecordedInput> = random.iter().take(count).copied().collect();
    let take = count.min(replay.len());
    out.extend((0..take).map(|i| replay[i * replay.len() / take]));
    out
}
