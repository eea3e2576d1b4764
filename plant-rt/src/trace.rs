//! The driver's target speed over time: a constant or a piecewise-linear table such as the
//! FTP-75 cycle (embedded from `data/ftp75.csv`, parsed once at start-up).

use thiserror::Error;

/// The FTP-75 schedule as shipped in the repository (attribution in its `#` header lines).
pub const FTP75_CSV: &str = include_str!("../../data/ftp75.csv");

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

    /// Parses a CSV text: lines starting with `#` and a non-numeric header are skipped;
    /// `time_col` and `speed_col` (0-based) hold time in s and speed in m/s.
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
            let parse = |c: usize| {
                cols.get(c)
                    .and_then(|s| s.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
            };
            match (parse(time_col), parse(speed_col)) {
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
