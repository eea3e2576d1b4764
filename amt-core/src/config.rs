//! What every configuration loader shares: the node-configuration error type (naming the
//! key), range checks, the key at a parser error's position and the rewording of serde's
//! messages.

use serde::de::DeserializeOwned;

/// Errors of a process's node configuration.
#[derive(Debug, thiserror::Error)]
pub enum NodeConfigError {
    /// Not valid TOML, a missing key or an unknown key (the message names the process and
    /// the key).
    #[error("{0}")]
    Parse(String),
    /// A value out of range.
    #[error("{key}: {reason}")]
    Invalid {
        /// Dotted key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Parses a node configuration of process `node` (`"plant"`, `"ctrl"`); unknown keys are
/// rejected by the target type's `deny_unknown_fields`.
pub fn parse_node_config<T: DeserializeOwned>(
    node: &str,
    text: &str,
) -> Result<T, NodeConfigError> {
    toml::from_str(text).map_err(|e| NodeConfigError::Parse(format!("{node} node config: {e}")))
}

/// `v` must be finite and > 0.
pub fn positive(key: &'static str, v: f64) -> Result<(), NodeConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(NodeConfigError::Invalid {
            key,
            reason: format!("must be > 0, got {v}"),
        })
    }
}

/// `v` must lie in (0, 1].
pub fn fraction(key: &'static str, v: f64) -> Result<(), NodeConfigError> {
    if v.is_finite() && v > 0.0 && v <= 1.0 {
        Ok(())
    } else {
        Err(NodeConfigError::Invalid {
            key,
            reason: format!("must be in (0, 1], got {v}"),
        })
    }
}

/// Rewords serde's integer-range messages (`invalid value: integer `-1`, expected usize`)
/// into what is wrong with the value; other messages pass through. Shared by every config
/// loader (plant parameters, controller calibration, MPC settings).
pub fn explain_serde_message(message: &str) -> String {
    let max = |ty: &str| match ty {
        "u8" => Some(u64::from(u8::MAX)),
        "u16" => Some(u64::from(u16::MAX)),
        "u32" => Some(u64::from(u32::MAX)),
        "u64" | "usize" => Some(u64::MAX),
        _ => None,
    };
    if let Some(rest) = message.strip_prefix("invalid value: integer `")
        && let Some((value, ty)) = rest.split_once("`, expected ")
        && let Some(max) = max(ty)
    {
        return if value.starts_with('-') {
            format!("must be a whole number >= 0, got {value}")
        } else {
            format!("must be a whole number in 0..={max}, got {value}")
        };
    }
    message.to_owned()
}

/// The dotted key at byte `offset` of a TOML document, for parser errors that carry only a
/// span (`duplicate key`, syntax errors): the table the offset lies in (array-of-tables
/// entries by index, `lookup.gears[4]`), plus the key of its `key = value` line, or the
/// header itself when the offset lies on a header (a table defined twice).
pub fn key_at(doc: &str, offset: usize) -> Option<String> {
    let offset = offset.min(doc.len());
    let mut table = String::new();
    let mut entries: Vec<(String, usize)> = Vec::new();
    let mut start = 0;
    for line in doc.split_inclusive('\n') {
        let end = start + line.len();
        let t = line.trim();
        let header = header_of(t).map(|(name, array)| {
            if !array {
                return name;
            }
            let count = match entries.iter_mut().find(|(n, _)| *n == name) {
                Some((_, c)) => {
                    *c += 1;
                    *c
                }
                None => {
                    entries.push((name.clone(), 0));
                    0
                }
            };
            format!("{name}[{count}]")
        });
        let on_line = offset >= start && (offset < end || end == doc.len());
        if let Some(h) = header {
            table = h;
            if on_line {
                return Some(table);
            }
        } else if on_line {
            let leaf = (!t.starts_with('#'))
                .then(|| t.split_once('='))
                .flatten()
                .map(|(key, _)| {
                    key.split('.')
                        .map(|part| part.trim().trim_matches(|c| c == '"' || c == '\''))
                        .collect::<Vec<_>>()
                        .join(".")
                })
                .filter(|key| !key.is_empty());
            return match (table.is_empty(), leaf) {
                (true, leaf) => leaf,
                (false, Some(leaf)) => Some(format!("{table}.{leaf}")),
                (false, None) => Some(table),
            };
        }
        start = end;
    }
    (!table.is_empty()).then_some(table)
}

/// The table name of a `[table]` or `[[array]]` header line (trimmed), and whether it is
/// an array of tables.
fn header_of(line: &str) -> Option<(String, bool)> {
    let (inner, array) = match line.strip_prefix("[[") {
        Some(rest) => (rest.split("]]").next()?, true),
        None => (line.strip_prefix('[')?.split(']').next()?, false),
    };
    Some((inner.trim().to_owned(), array))
}
