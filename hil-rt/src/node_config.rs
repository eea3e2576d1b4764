//! What the plant and controller processes share in reading their node configuration: the
//! error type (naming the key) and the range checks.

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
