//! Verdicts: what a scenario asserts about its run, checked against the run's `report.json`
//! and exit code, so every figure the report holds can be a pass/fail criterion.
//!
//! An assertion is `PATH OP VALUE`: `PATH` is a dotted path into `report.json` whose parts
//! may be indexed, `[N]` (from 0; `[-1]` is the last) or `[*]` (every element: all must
//! hold, and an empty list fails, so a run without shifts cannot pass a shift criterion);
//! `OP` is one of `<= < >= > == !=`; `VALUE` is a number, `true`, `false`, `null` or a
//! string (quoted or bare). Examples: `all_shifts[*].completed == true`,
//! `shift_quality.shifts[*].clutch_engage_peak_jerk_mps3 <= 10`, `vehicle.gears_used[-1]
//! == 5`. A failure names the assertion, the element, the value measured and the time it
//! belongs to (the `start_s` of the nearest enclosing object, a shift's start).

use std::fmt;
use std::str::FromStr;

use hil_rt::process::ExitCode;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// How a scenario's run is judged: the exit code it must end with and its assertions.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdicts {
    /// The exit code the run must end with (`success` unless the scenario expects a
    /// failure, e.g. `shift_not_completed` for a shift that must abort).
    pub exit: ExitCode,
    /// The assertions, in the file's order.
    pub assertions: Vec<Assertion>,
}

impl Default for Verdicts {
    fn default() -> Self {
        Self {
            exit: ExitCode::Success,
            assertions: Vec::new(),
        }
    }
}

/// One part of an assertion's path.
#[derive(Clone, Debug, PartialEq)]
enum Step {
    Field(String),
    Index(i64),
    Every,
}

/// A comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Le,
    Lt,
    Ge,
    Gt,
    Eq,
    Ne,
}

impl Op {
    /// Operators, longest first so `<=` is not read as `<`.
    const ALL: [(&'static str, Op); 6] = [
        ("<=", Op::Le),
        (">=", Op::Ge),
        ("==", Op::Eq),
        ("!=", Op::Ne),
        ("<", Op::Lt),
        (">", Op::Gt),
    ];
}

/// What an assertion compares with.
#[derive(Clone, Debug, PartialEq)]
enum Expected {
    Number(f64),
    Bool(bool),
    Null,
    Text(String),
}

/// One assertion, `PATH OP VALUE` (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct Assertion {
    text: String,
    path: Vec<Step>,
    op: Op,
    expected: Expected,
}

/// An assertion that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{text}`: {reason}")]
pub struct AssertionError {
    /// The assertion as written.
    pub text: String,
    /// What is wrong with it.
    pub reason: String,
}

impl FromStr for Assertion {
    type Err = AssertionError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let fail = |reason: &str| AssertionError {
            text: text.to_owned(),
            reason: reason.to_owned(),
        };
        let (at, token, op) = Op::ALL
            .iter()
            .filter_map(|(token, op)| text.find(token).map(|at| (at, *token, *op)))
            .min_by_key(|(at, token, _)| (*at, std::cmp::Reverse(token.len())))
            .ok_or_else(|| fail("expected PATH OP VALUE with OP one of <= < >= > == !="))?;
        let path = parse_path(text[..at].trim()).map_err(|r| fail(&r))?;
        let value = text[at + token.len()..].trim();
        if value.is_empty() {
            return Err(fail("no value after the operator"));
        }
        let expected = parse_expected(value);
        let ordered = matches!(op, Op::Le | Op::Lt | Op::Ge | Op::Gt);
        if ordered && !matches!(expected, Expected::Number(_)) {
            return Err(fail("<, <=, > and >= compare with a number"));
        }
        Ok(Self {
            text: text.trim().to_owned(),
            path,
            op,
            expected,
        })
    }
}

fn parse_path(text: &str) -> Result<Vec<Step>, String> {
    if text.is_empty() {
        return Err("no path before the operator".to_owned());
    }
    let mut steps = Vec::new();
    for part in text.split('.') {
        let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        let ok_name = |c: char| c.is_ascii_alphanumeric() || c == '_';
        if name.is_empty() || !name.chars().all(ok_name) {
            return Err(format!("`{part}` is not a field name (letters, digits, _)"));
        }
        steps.push(Step::Field(name.to_owned()));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .filter(|_| rest.starts_with('['))
                .ok_or_else(|| format!("`{part}`: expected [N] or [*]"))?;
            let index = &rest[1..close];
            steps.push(match index {
                "*" => Step::Every,
                n => Step::Index(
                    n.parse()
                        .map_err(|_| format!("`[{n}]`: expected an index or *"))?,
                ),
            });
            rest = &rest[close + 1..];
        }
    }
    Ok(steps)
}

fn parse_expected(value: &str) -> Expected {
    match value {
        "true" => Expected::Bool(true),
        "false" => Expected::Bool(false),
        "null" => Expected::Null,
        _ => match value.parse::<f64>() {
            Ok(v) => Expected::Number(v),
            Err(_) => Expected::Text(value.trim_matches(['"', '\'']).to_owned()),
        },
    }
}

impl fmt::Display for Assertion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// The outcome of one check (the exit code, or one assertion on one element).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictResult {
    /// The check as written (`exit == success`, or the assertion).
    pub check: String,
    /// Whether it held.
    pub passed: bool,
    /// The element it failed on (`all_shifts[3].completed`); absent when it passed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub element: Option<String>,
    /// The value measured there (JSON text); absent when there was none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured: Option<String>,
    /// Simulated time the failing element belongs to, s (a shift's start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_s: Option<f64>,
    /// Why it failed, in words; empty when it passed.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub message: String,
}

impl VerdictResult {
    fn pass(check: &str) -> Self {
        Self {
            check: check.to_owned(),
            passed: true,
            element: None,
            measured: None,
            at_s: None,
            message: String::new(),
        }
    }
}

impl Verdicts {
    /// Every check against a run's report (as JSON) and exit code: the exit code first,
    /// then each assertion in order.
    pub fn judge(&self, report: &Value, exit: ExitCode) -> Vec<VerdictResult> {
        let mut results = vec![exit_result(self.exit, exit)];
        results.extend(self.assertions.iter().map(|a| a.judge(report)));
        results
    }
}

fn exit_result(expected: ExitCode, exit: ExitCode) -> VerdictResult {
    let check = format!("exit == {}", expected.name());
    if exit == expected {
        return VerdictResult::pass(&check);
    }
    VerdictResult {
        check,
        passed: false,
        element: Some("exit".to_owned()),
        measured: Some(exit.name().to_owned()),
        at_s: None,
        message: format!(
            "the run ended with exit code {} ({}), expected {} ({})",
            exit.code(),
            exit.name(),
            expected.code(),
            expected.name()
        ),
    }
}

/// One value the path led to: where, what, and the start time of its nearest enclosing
/// object that has one.
struct Found<'a> {
    element: String,
    value: &'a Value,
    at_s: Option<f64>,
}

impl Assertion {
    /// Checks the assertion on `report`: it passes when it holds on every element its path
    /// leads to (and there is at least one).
    pub fn judge(&self, report: &Value) -> VerdictResult {
        let found = match resolve(report, &self.path) {
            Ok(found) => found,
            Err((element, message)) => {
                return VerdictResult {
                    check: self.text.clone(),
                    passed: false,
                    element: Some(element),
                    measured: None,
                    at_s: None,
                    message,
                };
            }
        };
        for f in found {
            if let Err(message) = self.holds(f.value) {
                return VerdictResult {
                    check: self.text.clone(),
                    passed: false,
                    element: Some(f.element),
                    measured: Some(f.value.to_string()),
                    at_s: f.at_s,
                    message,
                };
            }
        }
        VerdictResult::pass(&self.text)
    }

    fn holds(&self, value: &Value) -> Result<(), String> {
        let matches = match (&self.expected, value) {
            (Expected::Number(want), Value::Number(n)) => {
                let got = n.as_f64().unwrap_or(f64::NAN);
                match self.op {
                    Op::Le => got <= *want,
                    Op::Lt => got < *want,
                    Op::Ge => got >= *want,
                    Op::Gt => got > *want,
                    Op::Eq => got == *want,
                    Op::Ne => got != *want,
                }
            }
            (Expected::Number(_), other) => {
                return Err(format!("not a number: {other}"));
            }
            (expected, value) => {
                let equal = match (expected, value) {
                    (Expected::Bool(b), Value::Bool(v)) => b == v,
                    (Expected::Null, Value::Null) => true,
                    (Expected::Text(t), Value::String(v)) => t == v,
                    _ => false,
                };
                if self.op == Op::Eq { equal } else { !equal }
            }
        };
        if matches {
            Ok(())
        } else {
            Err(format!(
                "expected {} {}",
                self.op_token(),
                self.expected_text()
            ))
        }
    }

    fn op_token(&self) -> &'static str {
        Op::ALL
            .iter()
            .find(|(_, op)| *op == self.op)
            .map_or("?", |(token, _)| token)
    }

    fn expected_text(&self) -> String {
        match &self.expected {
            Expected::Number(v) => v.to_string(),
            Expected::Bool(b) => b.to_string(),
            Expected::Null => "null".to_owned(),
            Expected::Text(t) => format!("\"{t}\""),
        }
    }
}

/// The values `path` leads to in `root`, or the element where it broke off and why.
fn resolve<'a>(root: &'a Value, path: &[Step]) -> Result<Vec<Found<'a>>, (String, String)> {
    let mut current = vec![Found {
        element: String::new(),
        value: root,
        at_s: None,
    }];
    for step in path {
        let mut next = Vec::new();
        for f in current {
            let at_s = f.value.get("start_s").and_then(Value::as_f64).or(f.at_s);
            let child = |element: String, value: &'a Value| Found {
                element,
                value,
                at_s,
            };
            match (step, f.value) {
                (Step::Field(name), Value::Object(map)) => {
                    let element = if f.element.is_empty() {
                        name.clone()
                    } else {
                        format!("{}.{name}", f.element)
                    };
                    let value = map.get(name).ok_or_else(|| {
                        let keys: Vec<&str> = map.keys().map(String::as_str).collect();
                        (
                            element.clone(),
                            format!("no field `{name}` here (fields: {})", keys.join(", ")),
                        )
                    })?;
                    next.push(child(element, value));
                }
                (Step::Index(i), Value::Array(items)) => {
                    let len = items.len() as i64;
                    let index = if *i < 0 { len + i } else { *i };
                    let value = usize::try_from(index)
                        .ok()
                        .and_then(|k| items.get(k))
                        .ok_or_else(|| {
                            (
                                format!("{}[{i}]", f.element),
                                format!("no element [{i}]: the list has {len}"),
                            )
                        })?;
                    next.push(child(format!("{}[{index}]", f.element), value));
                }
                (Step::Every, Value::Array(items)) => {
                    if items.is_empty() {
                        return Err((
                            format!("{}[*]", f.element),
                            "the list is empty: nothing to check".to_owned(),
                        ));
                    }
                    for (k, value) in items.iter().enumerate() {
                        next.push(child(format!("{}[{k}]", f.element), value));
                    }
                }
                (step, value) => {
                    let wanted = match step {
                        Step::Field(_) => "an object",
                        _ => "a list",
                    };
                    return Err((
                        f.element.clone(),
                        format!("expected {wanted} here, found {value}"),
                    ));
                }
            }
        }
        current = next;
    }
    Ok(current)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> Value {
        serde_json::json!({
            "shifts": {"started": 2, "aborted": 0},
            "all_shifts": [
                {"start_s": 0.0, "completed": true, "total_s": 0.71},
                {"start_s": 12.5, "completed": false, "total_s": 1.4},
            ],
            "vehicle": {"gears_used": [1, 2, 3]},
            "mpc": null,
            "run": {"controller": "pid"},
        })
    }

    fn judge(text: &str) -> VerdictResult {
        text.parse::<Assertion>().expect("parses").judge(&report())
    }

    #[test]
    fn each_operator_and_value_kind_passes_and_fails() {
        for ok in [
            "shifts.aborted == 0",
            "shifts.started >= 2",
            "shifts.started > 1",
            "shifts.started < 3",
            "all_shifts[0].total_s <= 0.71",
            "all_shifts[*].total_s != 2",
            "all_shifts[0].completed == true",
            "all_shifts[-1].completed == false",
            "vehicle.gears_used[-1] == 3",
            "mpc == null",
            "run.controller == pid",
            "run.controller == \"pid\"",
            "run.controller != mpc",
        ] {
            assert!(judge(ok).passed, "{ok}: {:?}", judge(ok));
        }
        for bad in [
            "shifts.aborted != 0",
            "shifts.started < 2",
            "shifts.started > 2",
            "shifts.started >= 3",
            "all_shifts[0].total_s < 0.71",
            "all_shifts[*].completed == true",
            "mpc != null",
            "run.controller == mpc",
        ] {
            let r = judge(bad);
            assert!(!r.passed && !r.message.is_empty(), "{bad}: {r:?}");
        }
    }

    #[test]
    fn a_failure_names_the_element_the_value_and_its_time() {
        let r = judge("all_shifts[*].total_s <= 1.0");
        assert!(!r.passed);
        assert_eq!(r.element.as_deref(), Some("all_shifts[1].total_s"));
        assert_eq!(r.measured.as_deref(), Some("1.4"));
        assert_eq!(r.at_s, Some(12.5));
    }

    #[test]
    fn a_missing_field_an_empty_list_and_a_wrong_type_fail_with_a_reason() {
        let r = judge("shifts.abortd == 0");
        assert!(
            !r.passed && r.message.contains("no field `abortd`"),
            "{r:?}"
        );
        assert!(r.message.contains("aborted"), "lists the fields: {r:?}");
        let empty = serde_json::json!({"all_shifts": []});
        let r = "all_shifts[*].completed == true"
            .parse::<Assertion>()
            .expect("parses")
            .judge(&empty);
        assert!(!r.passed && r.message.contains("empty"), "{r:?}");
        let r = judge("all_shifts[5].completed == true");
        assert!(!r.passed && r.message.contains("has 2"), "{r:?}");
        let r = judge("run.controller <= 3");
        assert!(!r.passed && r.message.contains("not a number"), "{r:?}");
        let r = judge("shifts[0] == 1");
        assert!(!r.passed && r.message.contains("expected a list"), "{r:?}");
    }

    #[test]
    fn malformed_assertions_are_refused_with_the_reason() {
        for (text, reason) in [
            ("shifts.aborted", "expected PATH OP VALUE"),
            ("== 3", "no path"),
            ("shifts.aborted ==", "no value"),
            ("shifts..aborted == 0", "not a field name"),
            ("all_shifts[x].completed == true", "expected an index"),
            ("all_shifts[0.completed == true", "expected [N]"),
            ("run.controller <= pid", "compare with a number"),
        ] {
            let e = text.parse::<Assertion>().expect_err(text);
            assert!(e.to_string().contains(reason), "{text}: {e}");
        }
    }

    #[test]
    fn the_exit_code_is_checked_first() {
        let verdicts = Verdicts {
            exit: ExitCode::ShiftNotCompleted,
            assertions: vec!["shifts.aborted == 0".parse().expect("parses")],
        };
        let results = verdicts.judge(&report(), ExitCode::ShiftNotCompleted);
        assert!(results.iter().all(|r| r.passed), "{results:?}");
        let results = verdicts.judge(&report(), ExitCode::Success);
        assert!(!results[0].passed && results[0].message.contains("expected 3"));
    }
}
