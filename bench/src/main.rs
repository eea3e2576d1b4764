//! `mpc-bench`: solve-time percentiles of the MPC's QP backends (see the crate docs).

use std::time::Instant;

use amt_core::controller::ActuatorCalibration;
use amt_mpc::{
    Backend, CondensedQp, ControlModel, Deadline, Discretization, FastRiccati, Formulation,
    HorizonLayout, MpcConfig, MpcController, QpConstants, QpProblem, build_solver,
};
use anyhow::Context;
use bench::export::QpSource;
use bench::tune::{self, CRITERIA, ClarabelChoice, EntryResult};
use bench::{
    RecordedInput, ReplaySource, ShiftReplay, random_inputs, record_model_shift,
    record_plant_shift, unconstrained_solve,
};
use clap::{Parser, ValueEnum};
use ctrl_rt::supervisor::SHIFT_SEQUENCE;
use ctrl_rt::{Controller, CtrlConfig};
use hdrhistogram::Histogram;

/// Command-line flags.
#[derive(Parser, Debug)]
#[command(about = "Benchmark the MPC QP backends (condensed/sparse Clarabel, fast)")]
struct Args {
    /// Horizons to run.
    #[arg(long, value_delimiter = ',', default_value = "5,10,15,20,30")]
    horizons: Vec<usize>,
    /// Random problems per horizon and backend.
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Backends: fast (Riccati path when eligible), fast-dense, clarabel-condensed,
    /// clarabel-sparse (both at the project's Clarabel settings: the defaults),
    /// clarabel-fastest (Clarabel at the fastest settings that still agree with the
    /// reference: tuned per horizon on the `--tune-samples` subset, or `--clarabel-settings`).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "fast,fast-dense,clarabel-condensed,clarabel-sparse,clarabel-fastest"
    )]
    backends: Vec<String>,
    /// Discretization: euler or exact.
    #[arg(long, default_value = "euler")]
    discretization: String,
    /// Synchronizer law of the model (`model.synchronizer.law`): blocking (the hybrid
    /// prediction, the default) or paper (eq. 3, which couples clutch and shift).
    #[arg(long, default_value = "blocking")]
    synchronizer_law: String,
    /// Move blocking as a list of block lengths per horizon, e.g. "20:1,1,2,4,4,8";
    /// horizons without an entry are unblocked.
    #[arg(long)]
    move_blocks: Vec<String>,
    /// Pin the benchmark thread to this CPU core (reports whether it took effect).
    #[arg(long)]
    core: Option<usize>,
    /// Solver tolerance override.
    #[arg(long)]
    tolerance: Option<f64>,
    /// Skip the closed-loop replay workload.
    #[arg(long)]
    no_replay: bool,
    /// Where the gear-shift replay is recorded: `plant` = the shift-1-2 scenario on the
    /// detailed plant with the real TCU (as `amt-hil shift-1-2 --controller mpc`); `model` =
    /// the MPC's own control-oriented model with a scripted sequencer (stand-in).
    #[arg(long, value_enum, default_value_t = ReplaySourceArg::Plant)]
    replay_source: ReplaySourceArg,
    /// Time with the thread's CPU-time clock instead of the monotonic wall clock: on a
    /// shared machine this leaves out time the thread was preempted.
    #[arg(long)]
    cpu_time: bool,
    /// Seed of the random workload.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Instead of the backend table, print what each structural choice buys: Clarabel
    /// settings and formulations, the fast backend's group split, Riccati vs dense Newton
    /// steps, tolerance and move blocking, each as a ratio to the Clarabel reference.
    #[arg(long)]
    ablation: bool,
    /// Instead of timing, write the QPs of both workloads (the random problems and the
    /// replay) at every horizon to this directory, one `qps-<workload>-N<h>.json` each, in
    /// the `amt-hil-qp` format (docs/mpc.md), with the fast and Clarabel solutions.
    #[arg(long)]
    export_qps: Option<std::path::PathBuf>,
    /// Instead of the backend table, time the grid of Clarabel settings (formulation x
    /// equilibration x iterative refinement x LDL x tolerance) with the fast backend beside
    /// it on the tuning subset, print each with its agreement with the reference, and name
    /// the fastest that agrees.
    #[arg(long)]
    clarabel_tune: bool,
    /// Size of the timed tuning subset: this many of the random problems (the first ones)
    /// plus this many replay steps spread evenly over the replay.
    #[arg(long, default_value_t = 20)]
    tune_samples: usize,
    /// Size of the tuning's verification set (untimed, same construction): the candidates
    /// that agree on the timed subset are checked on it, fastest first, until one agrees.
    #[arg(long, default_value_t = 200)]
    tune_verify: usize,
    /// Settings of the clarabel-fastest row instead of tuning them, in the form the tuning
    /// prints: "formulation=sparse,equilibrate=off,iterative_refinement=off,
    /// direct_solve_method=qdldl,static_regularization=1e-10,tolerance=1e-8".
    #[arg(long)]
    clarabel_settings: Option<ClarabelChoice>,
}

/// One configuration of the `--ablation` table.
struct Variant {
    /// What the row changes.
    label: &'static str,
    /// Backend name as `--backends` takes it.
    backend: &'static str,
    /// The change, applied to the default configuration.
    tweak: fn(&mut MpcConfig),
}

/// The `--ablation` rows; the first is the reference the ratios divide by.
const VARIANTS: [Variant; 11] = [
    Variant {
        label: "clarabel condensed (reference)",
        backend: "clarabel-condensed",
        tweak: |_| {},
    },
    Variant {
        label: "clarabel condensed, no iter. refinement",
        backend: "clarabel-condensed",
        tweak: |c| c.mpc.solver.clarabel_iterative_refinement = false,
    },
    Variant {
        label: "clarabel condensed, no equilibration",
        backend: "clarabel-condensed",
        tweak: |c| c.mpc.solver.clarabel_equilibrate = false,
    },
    Variant {
        label: "clarabel condensed, tolerance 1e-6",
        backend: "clarabel-condensed",
        tweak: |c| c.mpc.solver.tolerance = 1e-6,
    },
    Variant {
        label: "clarabel sparse (states as variables)",
        backend: "clarabel-sparse",
        tweak: |_| {},
    },
    Variant {
        label: "fast dense IPM, one joint QP",
        backend: "fast-dense",
        tweak: |c| c.mpc.solver.fast_split_groups = false,
    },
    Variant {
        label: "fast dense IPM, split into groups",
        backend: "fast-dense",
        tweak: |_| {},
    },
    Variant {
        label: "fast Riccati IPM, one joint QP",
        backend: "fast",
        tweak: |c| c.mpc.solver.fast_split_groups = false,
    },
    Variant {
        label: "fast Riccati IPM, split (default)",
        backend: "fast",
        tweak: |_| {},
    },
    Variant {
        label: "fast Riccati IPM, split, tolerance 1e-6",
        backend: "fast",
        tweak: |c| c.mpc.solver.tolerance = 1e-6,
    },
    Variant {
        label: "fast, move blocking 1,1,2,4,.. (dense)",
        backend: "fast",
        tweak: |c| c.mpc.move_blocks = doubling_blocks(c.mpc.horizon_steps),
    },
];

/// Move blocks 1, 1, 2, 4, 8, ... summing to `horizon` (the last one cut short).
fn doubling_blocks(horizon: usize) -> Vec<usize> {
    let mut blocks = Vec::new();
    let (mut left, mut len) = (horizon, 1usize);
    while left > 0 {
        let b = len.min(left);
        blocks.push(b);
        left -= b;
        if blocks.len() > 1 {
            len *= 2;
        }
    }
    blocks
}

/// Runs the `--ablation` variants at every horizon and prints them.
fn ablation(
    base: &MpcConfig,
    calibration: &ActuatorCalibration,
    horizons: &[usize],
    random: &[RecordedInput],
    replay: &[RecordedInput],
    cpu_time: bool,
) -> anyhow::Result<()> {
    println!(
        "{:>3} {:<41} {:<8} | {:>9} {:>9} {:>9} | {:>4} | {:>9} {:>9}",
        "N", "choice", "workload", "p50 us", "p99 us", "p99.9 us", "it50", "p50 ratio", "p99 ratio"
    );
    for &n in horizons {
        let mut reference: [Option<(f64, f64)>; 2] = [None, None];
        let floor_cfg = config_for(base, "fast", n, &[])?;
        let floor = floor_row(&floor_cfg, calibration, random, cpu_time)?;
        let lqr_floor = riccati_floor_row(&floor_cfg, calibration, random, cpu_time)?;
        for v in &VARIANTS {
            let mut cfg = base.clone();
            cfg.mpc.horizon_steps = n;
            (v.tweak)(&mut cfg);
            let blocks = cfg.mpc.move_blocks.clone();
            let mut cfg = config_for(&cfg, v.backend, n, &blocks)?;
            cfg.mpc.time_budget_s = 0.0;
            let mut rows = vec![random_row(&cfg, calibration, random, v.backend, cpu_time)?];
            if !replay.is_empty() {
                rows.push(replay_row(&cfg, calibration, replay, v.backend, cpu_time)?);
            }
            for (slot, r) in rows.iter().enumerate() {
                let (p50, p99) = (us(&r.solve, 0.5), us(&r.solve, 0.99));
                let (r50, r99) = *reference[slot].get_or_insert((p50, p99));
                println!(
                    "{:>3} {:<41} {:<8} | {:>9.1} {:>9.1} {:>9.1} | {:>4} | {:>8.1}x {:>8.1}x{}",
                    n,
                    v.label,
                    r.workload,
                    p50,
                    p99,
                    us(&r.solve, 0.999),
                    r.iters.value_at_quantile(0.5),
                    r50 / p50,
                    r99 / p99,
                    if r.unsolved > 0 {
                        format!("  ({} unsolved)", r.unsolved)
                    } else {
                        String::new()
                    }
                );
            }
        }
        for (label, r) in [
            ("unconstrained, Cholesky of condensed H", &floor),
            ("unconstrained, one Riccati pass (floor)", &lqr_floor),
        ] {
            println!(
                "{:>3} {:<41} {:<8} | {:>9.1} {:>9.1} {:>9.1} | {:>4} |",
                n,
                label,
                "random",
                us(&r.solve, 0.5),
                us(&r.solve, 0.99),
                us(&r.solve, 0.999),
                1
            );
        }
    }
    Ok(())
}

/// `--replay-source` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ReplaySourceArg {
    /// Detailed plant (plant-rt) with the TCU.
    Plant,
    /// The MPC's control-oriented model (stand-in).
    Model,
}

/// Time after the shift's last phase that the replay keeps, s.
const REPLAY_HOLD_S: f64 = 0.2;

/// Records the replay and prints its header line.
fn record_replay(
    base: &MpcConfig,
    ctrl: &CtrlConfig,
    source: ReplaySourceArg,
) -> anyhow::Result<ShiftReplay> {
    let replay = match source {
        ReplaySourceArg::Plant => record_plant_shift(
            &plant_rt::PlantParams::default_embedded(),
            ctrl,
            base,
            REPLAY_HOLD_S,
        )?,
        ReplaySourceArg::Model => record_model_shift(
            base,
            &ctrl.actuators,
            4000,
            (REPLAY_HOLD_S / 1e-3).round() as usize,
        )?,
    };
    let what = match replay.source {
        ReplaySource::Plant => {
            "shift-1-2 on the detailed plant (plant-rt) with the TCU, as `amt-hil shift-1-2 --controller mpc`"
        }
        ReplaySource::Model => "1->2 upshift on the control-oriented stand-in plant",
    };
    let phases: Vec<String> = SHIFT_SEQUENCE
        .iter()
        .zip(replay.phase_end_s)
        .map(|(p, end)| match end {
            Some(t) => format!("{} {:.0}", p.name(), t * 1e3),
            None => format!("{} -", p.name()),
        })
        .collect();
    println!(
        "replay source: {what} ({:?} backend, {:?}, N = {}); {}; phase ends (ms): {}; {} steps recorded ({} ms hold), {} fallbacks",
        base.mpc.backend,
        base.mpc.formulation,
        base.mpc.horizon_steps,
        if replay.completed {
            "shift completed"
        } else {
            "SHIFT DID NOT COMPLETE"
        },
        phases.join(", "),
        replay.inputs.len(),
        (REPLAY_HOLD_S * 1e3).round(),
        replay.controller_stats.fallbacks,
    );
    Ok(replay)
}

/// The thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), ns.
struct ThreadCpuClock;

impl amt_core::Clock for ThreadCpuClock {
    fn now_ns(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        if rc != 0 {
            return 0;
        }
        (ts.tv_sec as u64).saturating_mul(1_000_000_000) + ts.tv_nsec as u64
    }
}

fn clock(cpu_time: bool) -> Box<dyn amt_core::Clock> {
    if cpu_time {
        Box::new(ThreadCpuClock)
    } else {
        Box::new(amt_core::MonotonicClock)
    }
}

struct Row {
    horizon: usize,
    backend: String,
    workload: &'static str,
    solve: Histogram<u64>,
    build: Histogram<u64>,
    iters: Histogram<u64>,
    unsolved: usize,
    setup_us: f64,
    /// Clarabel's settings, spelled out (Clarabel rows only).
    settings: Option<String>,
}

fn hist() -> anyhow::Result<Histogram<u64>> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).context("histogram")
}

fn config_for(
    base: &MpcConfig,
    backend: &str,
    horizon: usize,
    blocks: &[usize],
) -> anyhow::Result<MpcConfig> {
    let mut c = base.clone();
    c.mpc.horizon_steps = horizon;
    c.mpc.move_blocks = blocks.to_vec();
    c.mpc.time_budget_s = 0.0;
    let (b, f) = match backend {
        "fast" => (Backend::Fast, Formulation::Condensed),
        "fast-dense" => (Backend::FastDense, Formulation::Condensed),
        "clarabel-condensed" => (Backend::Clarabel, Formulation::Condensed),
        "clarabel-sparse" => (Backend::Clarabel, Formulation::Sparse),
        other => anyhow::bail!("unknown backend {other}"),
    };
    c.mpc.backend = b;
    c.mpc.formulation = f;
    c.validate()?;
    Ok(c)
}

/// How one solve of a timed workload went: solved or not, and its iterations.
struct Outcome {
    solved: bool,
    iterations: u32,
}

/// Times `solve` on every input: the per-step build (linearization, discretization, and
/// condensing when `condense`) and the solve itself, each on `clock`.
#[allow(clippy::too_many_arguments)]
fn time_inputs(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    backend: &str,
    setup_us: f64,
    condense: bool,
    cpu_time: bool,
    mut solve: impl FnMut(&QpProblem<'_>, &Deadline<'_>) -> Outcome,
) -> anyhow::Result<Row> {
    let model = ControlModel::new(&cfg.model, calibration);
    let layout = HorizonLayout::new(&cfg.mpc);
    let constants = QpConstants::new(cfg, calibration);
    let mut qp = CondensedQp::new(&layout);
    let clock = clock(cpu_time);
    let deadline = Deadline {
        clock: clock.as_ref(),
        at_ns: None,
    };
    let mut row = Row {
        horizon: layout.steps,
        backend: backend.to_string(),
        workload: "random",
        solve: hist()?,
        build: hist()?,
        iters: hist()?,
        unsolved: 0,
        setup_us,
        settings: clarabel_settings(cfg),
    };
    for inp in inputs {
        let t0 = clock.now_ns();
        let step = inp.step_data(&model, cfg);
        if condense {
            qp.build(&layout, &constants, &step);
        }
        let t1 = clock.now_ns();
        let problem = QpProblem {
            layout: &layout,
            constants: &constants,
            step: &step,
            condensed: &qp,
        };
        let outcome = solve(&problem, &deadline);
        let t2 = clock.now_ns();
        row.build.record((t1 - t0).max(1))?;
        row.solve.record((t2 - t1).max(1))?;
        row.iters.record(u64::from(outcome.iterations).max(1))?;
        if !outcome.solved {
            row.unsolved += 1;
        }
    }
    Ok(row)
}

/// A backend on random problems.
fn random_row(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    name: &str,
    cpu_time: bool,
) -> anyhow::Result<Row> {
    let model = ControlModel::new(&cfg.model, calibration);
    let layout = HorizonLayout::new(&cfg.mpc);
    let constants = QpConstants::new(cfg, calibration);
    let t = Instant::now();
    let mut solver = build_solver(cfg, &layout, &constants, &model)?;
    let setup_us = t.elapsed().as_secs_f64() * 1e6;
    let condense = solver.needs_condensed();
    time_inputs(
        cfg,
        calibration,
        inputs,
        name,
        setup_us,
        condense,
        cpu_time,
        |problem, deadline| {
            let report = solver.solve(problem, deadline);
            Outcome {
                solved: report.status.is_solved(),
                iterations: report.iterations,
            }
        },
    )
}

/// The unconstrained solve by a Cholesky of the condensed Hessian.
fn floor_row(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    cpu_time: bool,
) -> anyhow::Result<Row> {
    let n = HorizonLayout::new(&cfg.mpc).blocks() * amt_mpc::model::NU;
    let (mut h, mut z) = (vec![0.0; n * n], vec![0.0; n]);
    time_inputs(
        cfg,
        calibration,
        inputs,
        "unconstrained",
        0.0,
        true,
        cpu_time,
        |problem, _| {
            h.copy_from_slice(&problem.condensed.h);
            Outcome {
                solved: unconstrained_solve(&mut h, &problem.condensed.f, &mut z),
                iterations: 1,
            }
        },
    )
}

/// The unconstrained solve by one Riccati pass per group (the fast backend's own floor).
fn riccati_floor_row(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    cpu_time: bool,
) -> anyhow::Result<Row> {
    let layout = HorizonLayout::new(&cfg.mpc);
    let constants = QpConstants::new(cfg, calibration);
    let mut riccati = FastRiccati::new(&layout, &constants, &cfg.mpc.solver)
        .context("the Riccati floor needs an unblocked horizon without a rate weight")?;
    time_inputs(
        cfg,
        calibration,
        inputs,
        "unconstrained-lqr",
        0.0,
        false,
        cpu_time,
        |problem, _| Outcome {
            solved: riccati
                .solve_unconstrained(problem)
                .iter()
                .all(|v| v.is_finite()),
            iterations: 1,
        },
    )
}

fn replay_row(
    cfg: &MpcConfig,
    calibration: &ActuatorCalibration,
    inputs: &[RecordedInput],
    name: &str,
    cpu_time: bool,
) -> anyhow::Result<Row> {
    let t = Instant::now();
    let mut ctrl = MpcController::new(cfg, calibration, clock(cpu_time))?;
    let setup_us = t.elapsed().as_secs_f64() * 1e6;
    let mut row = Row {
        horizon: cfg.mpc.horizon_steps,
        backend: name.to_string(),
        workload: "replay",
        solve: hist()?,
        build: hist()?,
        iters: hist()?,
        unsolved: 0,
        setup_us,
        settings: clarabel_settings(cfg),
    };
    for inp in inputs {
        ctrl.update(&inp.as_input());
        let s = ctrl.last_solve();
        row.solve.record(s.solve_ns.max(1))?;
        row.build.record(s.build_ns.max(1))?;
        row.iters.record(u64::from(s.iterations).max(1))?;
        if !s.status.is_solved() {
            row.unsolved += 1;
        }
    }
    Ok(row)
}

/// Clarabel's settings of a configuration in words, for a Clarabel backend.
fn clarabel_settings(cfg: &MpcConfig) -> Option<String> {
    (cfg.mpc.backend == Backend::Clarabel).then(|| ClarabelChoice::of(cfg).describe())
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

fn print_rows(rows: &[Row]) {
    println!(
        "{:>3} {:<19} {:<8} {:>6} | {:>9} {:>9} {:>9} {:>9} | {:>5} {:>5} | {:>9} {:>10} {:>8}",
        "N",
        "backend",
        "workload",
        "count",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "max us",
        "it50",
        "itmax",
        "build p50",
        "setup us",
        "unsolved"
    );
    let mut legend: Vec<(String, String)> = Vec::new();
    for r in rows {
        if let Some(s) = &r.settings {
            let key = format!("N = {} {}", r.horizon, r.backend);
            if !legend.iter().any(|(k, _)| *k == key) {
                legend.push((key, s.clone()));
            }
        }
        println!(
            "{:>3} {:<19} {:<8} {:>6} | {:>9.1} {:>9.1} {:>9.1} {:>9.1} | {:>5} {:>5} | {:>9.1} {:>10.0} {:>8}",
            r.horizon,
            r.backend,
            r.workload,
            r.solve.len(),
            us(&r.solve, 0.5),
            us(&r.solve, 0.99),
            us(&r.solve, 0.999),
            r.solve.max() as f64 / 1e3,
            r.iters.value_at_quantile(0.5),
            r.iters.max(),
            us(&r.build, 0.5),
            r.setup_us,
            r.unsolved
        );
    }
    if !legend.is_empty() {
        println!("clarabel settings of the rows above:");
        for (key, s) in legend {
            println!("  {key}: {s}");
        }
    }
}

/// The anchors timed interleaved on the whole workloads (fast, Clarabel defaults, Clarabel
/// fastest, each problem solved by the three in turn): medians, p99 and their ratios.
fn print_ratios(anchors: &[(usize, &str, Vec<EntryResult>)]) {
    if anchors.is_empty() {
        return;
    }
    println!(
        "anchors interleaved on the whole workloads (each problem solved by fast, clarabel \
         defaults = clarabel-condensed, clarabel fastest in turn; ratio = Clarabel's time / fast's):"
    );
    println!(
        "{:>3} {:<8} | {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>9} | {:>17} | {:>17} | {:>17} | unsolved / worst violation (fast, defaults, fastest)",
        "N",
        "workload",
        "fast p50",
        "fast p99",
        "dflt p50",
        "dflt p99",
        "fstst p50",
        "fstst p99",
        "defaults/fast",
        "fastest/fast",
        "defaults/fastest",
    );
    for (n, workload, r) in anchors {
        let [fast, defaults, fastest] = &r[..] else {
            continue;
        };
        let ratio = |a: &EntryResult, b: &EntryResult| {
            format!(
                "{:>7.1}x {:>7.1}x",
                a.quantile_us(0.5) / b.quantile_us(0.5),
                a.quantile_us(0.99) / b.quantile_us(0.99)
            )
        };
        let health = |e: &EntryResult| {
            format!(
                "{} / {:.0e}",
                e.agreement.unsolved, e.agreement.worst_violation
            )
        };
        println!(
            "{:>3} {:<8} | {:>9.1} {:>9.1} | {:>9.1} {:>9.1} | {:>9.1} {:>9.1} | {} | {} | {} | {}, {}, {}",
            n,
            workload,
            fast.quantile_us(0.5),
            fast.quantile_us(0.99),
            defaults.quantile_us(0.5),
            defaults.quantile_us(0.99),
            fastest.quantile_us(0.5),
            fastest.quantile_us(0.99),
            ratio(defaults, fast),
            ratio(fastest, fast),
            ratio(defaults, fastest),
            health(fast),
            health(defaults),
            health(fastest),
        );
    }
}

fn parse_blocks(specs: &[String]) -> anyhow::Result<Vec<(usize, Vec<usize>)>> {
    specs
        .iter()
        .map(|s| {
            let (n, list) = s
                .split_once(':')
                .context("move block spec is N:l1,l2,...")?;
            let lens = list
                .split(',')
                .map(|v| v.trim().parse::<usize>())
                .collect::<Result<Vec<_>, _>>()?;
            Ok((n.trim().parse()?, lens))
        })
        .collect()
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if let Some(core) = args.core {
        let pinned = core_pin(core);
        println!("pinned to core {core}: {pinned}");
    }
    let mut base = MpcConfig::default_config()?;
    // The MPC takes the supply voltage and the motors from the TCU's calibration.
    let ctrl = CtrlConfig::default_embedded().context("embedded controller config")?;
    let calibration = &ctrl.actuators;
    base.mpc.discretization = match args.discretization.as_str() {
        "euler" => Discretization::Euler,
        "exact" => Discretization::Exact,
        other => anyhow::bail!("unknown discretization {other}"),
    };
    base.model.synchronizer.law = match args.synchronizer_law.as_str() {
        "blocking" => amt_mpc::SynchronizerLaw::Blocking,
        "paper" => amt_mpc::SynchronizerLaw::Paper,
        other => anyhow::bail!("--synchronizer-law: unknown law {other} (blocking or paper)"),
    };
    if let Some(t) = args.tolerance {
        base.mpc.solver.tolerance = t;
    }
    let blocks = parse_blocks(&args.move_blocks)?;
    let random = random_inputs(&base, calibration, args.samples, args.seed);
    let replay = if args.no_replay {
        Vec::new()
    } else {
        record_replay(&base, &ctrl, args.replay_source)?.inputs
    };
    if let Some(dir) = &args.export_qps {
        return export_qps(&args, &base, calibration, &blocks, &random, &replay, dir);
    }
    if args.clarabel_tune {
        print_clock_line(&args, &base, replay.len());
        for &n in &args.horizons {
            let blk = blocks_for(&blocks, n);
            let tuned = tune_clarabel(&args, &base, calibration, n, &blk, &random, &replay)?;
            print_tune_table(n, &tuned);
        }
        return Ok(());
    }
    if args.ablation {
        print_clock_line(&args, &base, replay.len());
        return ablation(
            &base,
            calibration,
            &args.horizons,
            &random,
            &replay,
            args.cpu_time,
        );
    }
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut anchors = Vec::new();
    for &n in &args.horizons {
        let blk = blocks_for(&blocks, n);
        let fastest = if !args.backends.iter().any(|b| b == "clarabel-fastest") {
            None
        } else if let Some(choice) = args.clarabel_settings {
            notes.push(format!(
                "N = {n}: clarabel-fastest = {} (given by --clarabel-settings; not tuned)",
                choice.describe()
            ));
            Some(choice)
        } else {
            let tuned = tune_clarabel(&args, &base, calibration, n, &blk, &random, &replay)?;
            notes.push(tune_note(n, &tuned));
            Some(tuned.choice())
        };
        let floor_cfg = config_for(&base, "fast", n, &blk)?;
        if let Some(choice) = fastest {
            let defaults = config_for(&base, "clarabel-condensed", n, &blk)?;
            let configs = [floor_cfg.clone(), defaults.clone(), choice.apply(&defaults)];
            let clock = clock(args.cpu_time);
            for (workload, inputs) in [("random", &random), ("replay", &replay)] {
                if inputs.is_empty() {
                    continue;
                }
                let r =
                    tune::time_interleaved(&configs, calibration, inputs, None, clock.as_ref())?;
                anchors.push((n, workload, r));
            }
        }
        rows.push(floor_row(&floor_cfg, calibration, &random, args.cpu_time)?);
        if blk.is_empty() {
            rows.push(riccati_floor_row(
                &floor_cfg,
                calibration,
                &random,
                args.cpu_time,
            )?);
        }
        for b in &args.backends {
            let cfg = match (b.as_str(), fastest) {
                ("clarabel-fastest", Some(choice)) => {
                    let c = choice.apply(&config_for(&base, "clarabel-condensed", n, &blk)?);
                    c.validate()?;
                    c
                }
                _ => config_for(&base, b, n, &blk)?,
            };
            rows.push(random_row(&cfg, calibration, &random, b, args.cpu_time)?);
            if !replay.is_empty() {
                rows.push(replay_row(&cfg, calibration, &replay, b, args.cpu_time)?);
            }
        }
    }
    print_clock_line(&args, &base, replay.len());
    for note in &notes {
        println!("{note}");
    }
    print_rows(&rows);
    print_ratios(&anchors);
    Ok(())
}

/// The move blocks given for horizon `n` (empty: unblocked).
fn blocks_for(blocks: &[(usize, Vec<usize>)], n: usize) -> Vec<usize> {
    blocks
        .iter()
        .find(|(h, _)| *h == n)
        .map(|(_, b)| b.clone())
        .unwrap_or_default()
}

/// What one horizon's tuning measured: the grid and the fast backend beside it.
struct Tuned {
    /// The candidates, in grid order (the project's settings among them).
    candidates: Vec<ClarabelChoice>,
    /// Their results, same order.
    results: Vec<EntryResult>,
    /// The fast backend on the same problems, interleaved with them.
    fast: EntryResult,
    /// Index of the project's Clarabel settings in `candidates`.
    defaults: usize,
    /// Index of the fastest candidate that agrees with the reference.
    best: usize,
    /// Random problems and replay steps in the timed subset.
    problems: (usize, usize),
    /// Agreement on the verification set of the candidates checked there, by index.
    verified: Vec<Option<tune::Agreement>>,
    /// The fast backend's agreement on the verification set.
    fast_verified: tune::Agreement,
    /// Random problems and replay steps in the verification set.
    verify_problems: (usize, usize),
}

impl Tuned {
    fn choice(&self) -> ClarabelChoice {
        self.candidates[self.best]
    }
}

/// Times the grid of Clarabel settings (and the fast backend) on the tuning subset at
/// horizon `n` and picks the fastest that agrees with the reference.
fn tune_clarabel(
    args: &Args,
    base: &MpcConfig,
    calibration: &ActuatorCalibration,
    n: usize,
    blk: &[usize],
    random: &[RecordedInput],
    replay: &[RecordedInput],
) -> anyhow::Result<Tuned> {
    anyhow::ensure!(args.tune_samples > 0, "--tune-samples must be at least 1");
    let clarabel = config_for(base, "clarabel-condensed", n, blk)?;
    let defaults_choice = ClarabelChoice::of(&clarabel);
    let mut candidates = ClarabelChoice::grid();
    let defaults = match candidates.iter().position(|c| *c == defaults_choice) {
        Some(i) => i,
        None => {
            candidates.insert(0, defaults_choice);
            0
        }
    };
    let subset = tune::tune_subset(random, replay, args.tune_samples);
    let problems = (
        args.tune_samples.min(random.len()),
        args.tune_samples.min(replay.len()),
    );
    let reference = tune::reference_objectives(&clarabel, calibration, &subset, &CRITERIA)
        .with_context(|| format!("reference solves at N = {n}"))?;
    let mut configs: Vec<MpcConfig> = candidates.iter().map(|c| c.apply(&clarabel)).collect();
    configs.push(config_for(base, "fast", n, blk)?);
    let clock = clock(args.cpu_time);
    let mut results = tune::time_interleaved(
        &configs,
        calibration,
        &subset,
        Some(&reference),
        clock.as_ref(),
    )?;
    let fast = results.pop().context("the fast backend's result")?;
    // Verify the candidates that agree on the timed subset, fastest first, on the larger
    // untimed set.
    let verify = tune::tune_subset(random, replay, args.tune_verify);
    let verify_problems = (
        args.tune_verify.min(random.len()),
        args.tune_verify.min(replay.len()),
    );
    let verify_reference =
        tune::reference_objectives(&clarabel, calibration, &verify, &CRITERIA)
            .with_context(|| format!("reference solves of the verification set at N = {n}"))?;
    let mut verified = vec![None; candidates.len()];
    let mut best = None;
    for i in tune::agreeing_fastest_first(&results, &CRITERIA) {
        let a = tune::agreement_of(&configs[i], calibration, &verify, &verify_reference)?;
        verified[i] = Some(a);
        if a.passes(&CRITERIA) {
            best = Some(i);
            break;
        }
    }
    let best = best.with_context(|| {
        format!("N = {n}: no Clarabel setting agrees with the reference, not even the defaults")
    })?;
    let fast_cfg = configs.last().context("the fast backend's config")?;
    let fast_verified = tune::agreement_of(fast_cfg, calibration, &verify, &verify_reference)?;
    Ok(Tuned {
        candidates,
        results,
        fast,
        defaults,
        best,
        problems,
        verified,
        fast_verified,
        verify_problems,
    })
}

/// One line per horizon above the backend table: which settings the clarabel-fastest row
/// runs and how the tuning found them.
fn tune_note(n: usize, t: &Tuned) -> String {
    let (b, d) = (&t.results[t.best], &t.results[t.defaults]);
    let agreeing = t
        .results
        .iter()
        .filter(|r| r.agreement.passes(&CRITERIA))
        .count();
    format!(
        "N = {n}: clarabel-fastest = {} [{}]: {} settings timed on {} random + {} replay problems, \
         {agreeing} agreed there, the fastest of them that also agreed on {} + {} more is this one \
         (tuning p50 / p99 {:.1} / {:.1} us, defaults {:.1} / {:.1} us, fast {:.1} / {:.1} us)",
        t.choice().describe(),
        t.choice(),
        t.candidates.len(),
        t.problems.0,
        t.problems.1,
        t.verify_problems.0,
        t.verify_problems.1,
        b.quantile_us(0.5),
        b.quantile_us(0.99),
        d.quantile_us(0.5),
        d.quantile_us(0.99),
        t.fast.quantile_us(0.5),
        t.fast.quantile_us(0.99),
    )
}

/// `--clarabel-tune`: every candidate of one horizon, fastest first.
fn print_tune_table(n: usize, t: &Tuned) {
    println!(
        "N = {n}: {} Clarabel settings and the fast backend, interleaved on {} random + {} replay \
         problems; agreement with Clarabel condensed (project settings) at {:e}: objective within \
         {:e} relative to 1 + |J|, violation <= {:e}, every solve solved (almost = AlmostSolved, \
         counted as solved and checked); those that agree are verified fastest first on {} random \
         + {} replay problems until one agrees (verified: the worst objective / violation there)",
        t.candidates.len(),
        t.problems.0,
        t.problems.1,
        CRITERIA.reference_tolerance,
        CRITERIA.objective_rel,
        CRITERIA.violation,
        t.verify_problems.0,
        t.verify_problems.1,
    );
    println!(
        "{:>3} {:<110} | {:>9} {:>9} | {:>4} | {:>9} {:>9} {:>6} {:>6} | {:<5} | {:>9} | verified",
        "N",
        "settings",
        "p50 us",
        "p99 us",
        "it50",
        "obj rel",
        "viol",
        "almost",
        "failed",
        "agree",
        "vs defaults p50",
    );
    let d50 = t.results[t.defaults].quantile_us(0.5);
    let mut order: Vec<usize> = (0..t.results.len()).collect();
    order.sort_by(|&a, &b| {
        t.results[a]
            .quantile_us(0.5)
            .partial_cmp(&t.results[b].quantile_us(0.5))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let line = |label: &str, r: &EntryResult, verified: Option<tune::Agreement>, mark: &str| {
        let verified = verified.map_or(String::new(), |a| {
            format!(
                "{} {:.1e} / {:.1e}{}",
                if a.passes(&CRITERIA) { "yes" } else { "no" },
                a.worst_objective_rel,
                a.worst_violation,
                if a.unsolved > 0 {
                    format!(", {} failed", a.unsolved)
                } else {
                    String::new()
                }
            )
        });
        println!(
            "{:>3} {:<110} | {:>9.1} {:>9.1} | {:>4} | {:>9.1e} {:>9.1e} {:>6} {:>6} | {:<5} | {:>14.2}x | {}{}",
            n,
            label,
            r.quantile_us(0.5),
            r.quantile_us(0.99),
            r.median_iterations(),
            r.agreement.worst_objective_rel,
            r.agreement.worst_violation,
            r.agreement.almost_solved,
            r.agreement.unsolved,
            if r.agreement.passes(&CRITERIA) {
                "yes"
            } else {
                "no"
            },
            d50 / r.quantile_us(0.5),
            verified,
            mark
        );
    };
    line(
        "fast backend (Riccati), project settings",
        &t.fast,
        Some(t.fast_verified),
        "",
    );
    for i in order {
        let mark = match (i == t.best, i == t.defaults) {
            (true, true) => "  <- fastest; the defaults",
            (true, false) => "  <- fastest",
            (false, true) => "  <- defaults",
            (false, false) => "",
        };
        line(
            &t.candidates[i].describe(),
            &t.results[i],
            t.verified[i],
            mark,
        );
    }
    println!("N = {n}: clarabel fastest = {}", t.choice().describe());
    println!("N = {n}: --clarabel-settings {}", t.choice());
    println!(
        "N = {n}: in mpc.toml:\n{}",
        t.choice()
            .toml()
            .lines()
            .map(|l| format!("    {l}"))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// `--export-qps`: writes one file per workload and horizon and prints what it wrote.
fn export_qps(
    args: &Args,
    base: &MpcConfig,
    calibration: &ActuatorCalibration,
    blocks: &[(usize, Vec<usize>)],
    random: &[RecordedInput],
    replay: &[RecordedInput],
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let recorded_on = match args.replay_source {
        ReplaySourceArg::Plant => "plant",
        ReplaySourceArg::Model => "model",
    };
    for &n in &args.horizons {
        let blk = blocks_for(blocks, n);
        let cfg = config_for(base, "fast", n, &blk)?;
        let sets = [
            ("random", random, QpSource::Random { seed: args.seed }),
            (
                "replay",
                replay,
                QpSource::Replay {
                    recorded_on: recorded_on.to_string(),
                },
            ),
        ];
        for (workload, inputs, source) in sets {
            if inputs.is_empty() {
                continue;
            }
            let set = bench::export::export_qps(&cfg, calibration, inputs, source)?;
            let path = dir.join(format!("qps-{workload}-N{n}.json"));
            let file = std::fs::File::create(&path)
                .with_context(|| format!("create {}", path.display()))?;
            let mut w = std::io::BufWriter::new(file);
            serde_json::to_writer(&mut w, &set)?;
            std::io::Write::flush(&mut w)?;
            let unsolved = set
                .problems
                .iter()
                .filter(|p| p.solution.status != "Solved")
                .count();
            println!(
                "{}: {} problems, n = {}, m = {}, config {}, {} not Solved by the fast backend",
                path.display(),
                set.problems.len(),
                set.n,
                set.m,
                set.settings.config_hash,
                unsolved
            );
        }
    }
    Ok(())
}

/// The line saying how the table was measured.
fn print_clock_line(args: &Args, base: &MpcConfig, replay_steps: usize) {
    println!(
        "clock: {}; discretization {:?}, synchronizer law {:?}, tolerance {:e}, samples {} random{}",
        if args.cpu_time {
            "thread CPU time"
        } else {
            "monotonic wall clock"
        },
        base.mpc.discretization,
        base.model.synchronizer.law,
        base.mpc.solver.tolerance,
        args.samples,
        if replay_steps == 0 {
            String::new()
        } else {
            format!(" + {} replay steps", replay_steps)
        }
    );
}

/// Pins the benchmark thread to one core; false when that core does not exist or the
/// kernel refused.
fn core_pin(core: usize) -> bool {
    core_affinity::get_core_ids()
        .and_then(|ids| ids.into_iter().find(|c| c.id == core))
        .is_some_and(core_affinity::set_for_current)
}
