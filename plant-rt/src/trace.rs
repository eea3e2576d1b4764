//! The driver's target speed over time: a constant or a piecewise-linear table such as the
//! FTP-75 cycle (embedded from `data/ftp75.csv`, parsed once at start-up).
//!
//! Every target speed must be finite and within `0..=`[`MAX_TRACE_SPEED_MPS`]; every time
//! finite and strictly increasing. [`TraceSpec`] names a trace (the `--trace` argument, the
//! run specification's `trace`) and [`TraceSpec::load`] builds it;
//! [`SpeedTrace::validate`] checks a trace built in code (the plant calls it).

use thiserror::Error;

/// The FTP-75 schedule as shipped in the repository (attribution in its `#` header lines).
pub const FTP75_CSV: &str = include_str!("../../data/ftp75.csv");

/// Highest target speed a trace may ask for, m/s (100 m/s = 360 km/h: above any road
/// vehicle's top speed, so a real trace never hits it; it keeps a typo such as `1e9` from
/// reaching the driver model). Speeds are >= 0: the plant has no reverse gear.
pub const MAX_TRACE_SPEED_MPS: f64 = 100.0;

/// A speed trace could not be built.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum TraceError {
    /// A data line did not hold the expected numbers.
    #[error("line {line}: {reason}")]
    Parse {
        /// 1-based line number in the CSV text.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// Times must strictly increase.
    #[error("line {line}: time must strictly increase")]
    NonMonotonic {
        /// 1-based line number in the CSV text.
        line: usize,
    },
    /// Fewer than two samples.
    #[error("a speed trace needs at least two samples")]
    TooShort,
    /// The `--trace` argument is not `ftp75` or `constant:<m/s>` with a valid speed.
    #[error("--trace {arg}: {reason}")]
    Arg {
        /// The argument as given.
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A constant trace's speed is not finite or outside `0..=MAX_TRACE_SPEED_MPS`.
    #[error("constant speed trace: target must be in [0, {MAX_TRACE_SPEED_MPS}] m/s, got {0}")]
    Constant(f64),
    /// A sample of a table built in code is invalid (a CSV reports [`TraceError::Parse`]).
    #[error("speed trace sample {index}: {reason}")]
    Sample {
        /// 0-based sample index.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Ok` if `v` is a valid target speed.
fn speed_ok(v: f64) -> bool {
    v.is_finite() && (0.0..=MAX_TRACE_SPEED_MPS).contains(&v)
}

fn speed_reason(v: f64) -> String {
    format!("target speed must be in [0, {MAX_TRACE_SPEED_MPS}] m/s, got {v}")
}

/// Which trace the driver follows: `ftp75` or `constant:<m/s>` as a run names it (the
/// `--trace` argument and the run specification's `trace`, in that spelling), or a table of
/// samples that a scenario file gave (the run specification's `trace` as
/// `{"time_s": [...], "speed_mps": [...]}`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "TraceSpecRepr", into = "TraceSpecRepr")]
pub enum TraceSpec {
    /// The FTP-75 cycle ([`FTP75_CSV`]).
    Ftp75,
    /// A constant target speed, m/s (finite, in `0..=`[`MAX_TRACE_SPEED_MPS`]).
    Constant(f64),
    /// Piecewise-linear samples (a ramp, a trace file), checked by
    /// [`SpeedTrace::validate`] when loaded; held at the last value after the end.
    Table {
        /// Sample times, s, strictly increasing.
        time_s: Vec<f64>,
        /// Target speeds at those times, m/s.
        speed_mps: Vec<f64>,
    },
}

impl TraceSpec {
    /// The trace itself.
    pub fn load(&self) -> Result<SpeedTrace, TraceError> {
        match self {
            TraceSpec::Ftp75 => SpeedTrace::ftp75(),
            TraceSpec::Constant(v) => Ok(SpeedTrace::Constant(*v)),
            TraceSpec::Table { time_s, speed_mps } => {
                let trace = SpeedTrace::Table {
                    time_s: time_s.clone(),
                    speed_mps: speed_mps.clone(),
                };
                trace.validate().map(|()| trace)
            }
        }
    }
}

impl std::fmt::Display for TraceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TraceSpec::Ftp75 => f.write_str("ftp75"),
            TraceSpec::Constant(v) => write!(f, "constant:{v}"),
            TraceSpec::Table { time_s, .. } => write!(f, "table of {} samples", time_s.len()),
        }
    }
}

impl std::str::FromStr for TraceSpec {
    type Err = TraceError;

    /// `ftp75` or `constant:<m/s>` with a finite speed in `0..=`[`MAX_TRACE_SPEED_MPS`];
    /// the error names the argument (`--trace constant:nan: target speed must be in
    /// [0, 100] m/s, got NaN`).
    fn from_str(arg: &str) -> Result<Self, Self::Err> {
        let fail = |reason: String| TraceError::Arg {
            arg: arg.to_owned(),
            reason,
        };
        if arg == "ftp75" {
            return Ok(TraceSpec::Ftp75);
        }
        let Some(text) = arg.strip_prefix("constant:") else {
            return Err(fail("expected `ftp75` or `constant:<m/s>`".to_owned()));
        };
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| fail(format!("`{text}` is not a number")))?;
        if !speed_ok(v) {
            return Err(fail(speed_reason(v)));
        }
        Ok(TraceSpec::Constant(v))
    }
}

/// How a [`TraceSpec`] is written in the run specification: the named traces as their
/// argument string (as before tables existed), a table as its two columns.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
enum TraceSpecRepr {
    Named(String),
    Table {
        time_s: Vec<f64>,
        speed_mps: Vec<f64>,
    },
}

impl TryFrom<TraceSpecRepr> for TraceSpec {
    type Error = TraceError;

    fn try_from(repr: TraceSpecRepr) -> Result<Self, Self::Error> {
        match repr {
            TraceSpecRepr::Named(name) => name.parse(),
            TraceSpecRepr::Table { time_s, speed_mps } => {
                let spec = TraceSpec::Table { time_s, speed_mps };
                spec.load().map(|_| spec)
            }
        }
    }
}

impl From<TraceSpec> for TraceSpecRepr {
    fn from(spec: TraceSpec) -> Self {
        match spec {
            TraceSpec::Table { time_s, speed_mps } => TraceSpecRepr::Table { time_s, speed_mps },
            named => TraceSpecRepr::Named(named.to_string()),
        }
    }
}

/// Driver's target speed as a function of time.
#[derive(Clone, Debug, PartialEq)]
pub enum SpeedTrace {
    /// The same target speed forever, m/s.
    Constant(f64),
    /// Piecewise-linear samples; held at the last value after the end.
    Table {
        /// Sample times, s, strictly increasing.
        time_s: Vec<f64>,
        /// Target speeds at those times, m/s.
        speed_mps: Vec<f64>,
    },
}

impl SpeedTrace {
    /// The FTP-75 cycle (1874 s, 1 Hz) from the embedded CSV.
    pub fn ftp75() -> Result<Self, TraceError> {
        Self::from_csv(FTP75_CSV, 0, 2)
    }

    /// Parses the `--trace` argument and loads it ([`TraceSpec`]).
    pub fn from_arg(arg: &str) -> Result<Self, TraceError> {
        arg.parse::<TraceSpec>()?.load()
    }

    /// Checks a trace built in code: a constant speed, or a table of at least two samples
    /// with equal lengths, finite strictly increasing times and valid speeds.
    pub fn validate(&self) -> Result<(), TraceError> {
        match self {
            Self::Constant(v) => {
                if speed_ok(*v) {
                    Ok(())
                } else {
                    Err(TraceError::Constant(*v))
                }
            }
            Self::Table { time_s, speed_mps } => {
                if time_s.len() < 2 {
                    return Err(TraceError::TooShort);
                }
                if speed_mps.len() != time_s.len() {
                    return Err(TraceError::Sample {
                        index: time_s.len().min(speed_mps.len()),
                        reason: format!("{} times but {} speeds", time_s.len(), speed_mps.len()),
                    });
                }
                for (index, (&t, &v)) in time_s.iter().zip(speed_mps).enumerate() {
                    let reason = if !t.is_finite() {
                        format!("time must be finite, got {t}")
                    } else if index > 0 && t <= time_s[index - 1] {
                        "time must strictly increase".to_owned()
                    } else if !speed_ok(v) {
                        speed_reason(v)
                    } else {
                        continue;
                    };
                    return Err(TraceError::Sample { index, reason });
                }
                Ok(())
            }
        }
    }

    /// Parses a CSV text: lines starting with `#` and a non-numeric header are skipped;
    /// `time_col` and `speed_col` (0-based) hold time in s and speed in m/s. A number that
    /// is not finite, or a speed outside `0..=`[`MAX_TRACE_SPEED_MPS`], is an error.
    pub fn from_csv(text: &str, time_col: usize, speed_col: usize) -> Result<Self, TraceError> {
        let mut time_s = Vec::new();
        let mut speed_mps = Vec::new();
        let mut header_seen = false;
        for (n, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let parse = |c: usize| cols.get(c).and_then(|s| s.parse::<f64>().ok());
            match (parse(time_col), parse(speed_col)) {
                (Some(t), Some(v)) if !(t.is_finite() && speed_ok(v)) => {
                    let reason = if t.is_finite() {
                        speed_reason(v)
                    } else {
                        format!("time must be finite, got {t}")
                    };
                    return Err(TraceError::Parse {
                        line: n + 1,
                        reason,
                    });
                }
                (Some(t), Some(v)) => {
                    if time_s.last().is_some_and(|&last| t <= last) {
                        return Err(TraceError::NonMonotonic { line: n + 1 });
                    }
                    time_s.push(t);
                    speed_mps.push(v);
                }
                _ if !header_seen && time_s.is_empty() => header_seen = true,
                _ => {
                    return Err(TraceError::Parse {
                        line: n + 1,
                        reason: format!("expected numbers in columns {time_col} and {speed_col}"),
                    });
                }
            }
        }
        if time_s.len() < 2 {
            return Err(TraceError::TooShort);
        }
        Ok(Self::Table { time_s, speed_mps })
    }

    /// Segment `[i, i+1]` containing `t` (clamped to the table), or `None` for a constant.
    fn segment(&self, t_s: f64) -> Option<(f64, f64, f64, f64)> {
        match self {
            Self::Constant(_) => None,
            Self::Table { time_s, speed_mps } => {
                let upper = time_s
                    .partition_point(|&x| x <= t_s)
                    .clamp(1, time_s.len().saturating_sub(1).max(1));
                let (t0, t1) = (time_s.get(upper - 1)?, time_s.get(upper)?);
                let (v0, v1) = (speed_mps.get(upper - 1)?, speed_mps.get(upper)?);
                Some((*t0, *t1, *v0, *v1))
            }
        }
    }

    /// Target speed at time `t_s`, m/s (linear interpolation; clamped outside the table).
    pub fn target_mps(&self, t_s: f64) -> f64 {
        match self {
            Self::Constant(v) => *v,
            Self::Table { .. } => match self.segment(t_s) {
                Some((t0, t1, v0, v1)) => {
                    let a = ((t_s - t0) / (t1 - t0)).clamp(0.0, 1.0);
                    v0 + a * (v1 - v0)
                }
                None => 0.0,
            },
        }
    }

    /// Target acceleration at time `t_s` (slope of the current segment), m/s^2; 0 outside
    /// the table.
    pub fn target_accel_mps2(&self, t_s: f64) -> f64 {
        match self.segment(t_s) {
            Some((t0, t1, v0, v1)) if t_s >= t0 && t_s < t1 => (v1 - v0) / (t1 - t0),
            _ => 0.0,
        }
    }

    /// Length of the trace, s (`f64::INFINITY` for a constant).
    pub fn duration_s(&self) -> f64 {
        match self {
            Self::Constant(_) => f64::INFINITY,
            Self::Table { time_s, .. } => {
                time_s.last().copied().unwrap_or(0.0) - time_s.first().copied().unwrap_or(0.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ftp75_matches_published_figures() {
        let t = SpeedTrace::ftp75().unwrap();
        assert_eq!(t.duration_s(), 1874.0);
        let SpeedTrace::Table { time_s, speed_mps } = &t else {
            panic!("table")
        };
        assert_eq!(time_s.len(), 1875);
        let max = speed_mps.iter().copied().fold(0.0, f64::max);
        assert!((max - 25.35).abs() < 0.01, "max {max}");
        // Distance by the trapezoid rule: 17.77 km (MODEL-NOTES).
        let dist: f64 = time_s
            .windows(2)
            .zip(speed_mps.windows(2))
            .map(|(t, v)| (t[1] - t[0]) * 0.5 * (v[0] + v[1]))
            .sum();
        assert!((dist - 17_770.0).abs() < 30.0, "distance {dist}");
    }

    #[test]
    fn interpolates_and_clamps() {
        let t = SpeedTrace::from_csv("t,v\n0,0\n10,5\n", 0, 1).unwrap();
        assert_eq!(t.target_mps(5.0), 2.5);
        assert_eq!(t.target_mps(-1.0), 0.0);
        assert_eq!(t.target_mps(20.0), 5.0);
        assert_eq!(t.target_accel_mps2(3.0), 0.5);
        assert_eq!(t.target_accel_mps2(20.0), 0.0);
        assert_eq!(
            SpeedTrace::from_csv("0,0\n0,1\n", 0, 1),
            Err(TraceError::NonMonotonic { line: 2 })
        );
        assert!(matches!(
            SpeedTrace::from_csv("0,0\n1,x\n", 0, 1),
            Err(TraceError::Parse { line: 2, .. })
        ));
    }
}
