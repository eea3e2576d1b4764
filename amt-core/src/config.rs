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

/// The configuration documents `--set` can address, by the name its keys start with.
pub mod documents {
    /// The plant parameters (`plant.toml`).
    pub const PLANT: &str = "plant";
    /// The plant process's node configuration.
    pub const PLANT_NODE: &str = "plant-rt";
    /// The TCU calibration (`ctrl.toml`).
    pub const CTRL: &str = "ctrl";
    /// The MPC settings (`mpc.toml`).
    pub const MPC: &str = "mpc";
    /// The controller process's node configuration.
    pub const CTRL_NODE: &str = "ctrl-rt";
    /// Every document, in the order the README lists them.
    pub const ALL: [&str; 5] = [PLANT, PLANT_NODE, CTRL, MPC, CTRL_NODE];
}

/// A configuration problem found while layering a user's file and `--set` overrides on the
/// embedded defaults.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LayerError {
    /// The user's file is not valid TOML.
    #[error("{key}: {message}")]
    Syntax {
        /// The dotted key where the parser stopped (`<document>` when unknown).
        key: String,
        /// The parser's message.
        message: String,
    },
    /// A `--set` argument is not `document.key=value`, or names no known document.
    #[error("--set {arg}: {reason}")]
    BadSet {
        /// The argument as given.
        arg: String,
        /// What is wrong.
        reason: String,
    },
    /// A user's file or `--set` puts a table where the defaults have a value, or a value
    /// under a key whose parent is not a table.
    #[error("{key}: {reason}")]
    Shape {
        /// The dotted key.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// One `--set document.key=value` override: `plant.clutch.spring_n_per_m=2e5`,
/// `ctrl-rt.wait.strategy=event`, `mpc.mpc.horizon_steps=20`.
///
/// The value is read as a TOML value (`3`, `1e-3`, `true`, `"text"`, `[1, 2]`); anything
/// that is not one is taken as a string, so `strategy=event` needs no quotes.
#[derive(Clone, Debug, PartialEq)]
pub struct SetOverride {
    /// The document the key belongs to (`plant`, `plant-rt`, `ctrl`, `mpc`, `ctrl-rt`).
    pub document: String,
    /// The dotted key inside the document.
    pub key: String,
    /// The value.
    pub value: toml::Value,
    /// The argument as given (for error messages).
    pub arg: String,
}

impl std::str::FromStr for SetOverride {
    type Err = LayerError;

    fn from_str(arg: &str) -> Result<Self, Self::Err> {
        let bad = |reason: &str| LayerError::BadSet {
            arg: arg.to_owned(),
            reason: reason.to_owned(),
        };
        let (path, value) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected document.key=value"))?;
        let path = path.trim();
        let (document, key) = path.split_once('.').ok_or_else(|| {
            bad("expected document.key=value (e.g. plant.clutch.spring_n_per_m=2e5)")
        })?;
        if document.is_empty() || key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(bad("empty part in the key"));
        }
        let value = value.trim();
        let value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
            Ok(mut t) => t
                .remove("v")
                .unwrap_or_else(|| toml::Value::String(value.to_owned())),
            Err(_) => toml::Value::String(value.to_owned()),
        };
        Ok(Self {
            document: document.to_owned(),
            key: key.to_owned(),
            value,
            arg: arg.to_owned(),
        })
    }
}

/// Checks that every override names one of `documents` (the error lists them).
pub fn check_documents(sets: &[SetOverride], documents: &[&str]) -> Result<(), LayerError> {
    match sets
        .iter()
        .find(|s| !documents.contains(&s.document.as_str()))
    {
        Some(s) => Err(LayerError::BadSet {
            arg: s.arg.clone(),
            reason: format!(
                "unknown document `{}` here (known: {})",
                s.document,
                documents.join(", ")
            ),
        }),
        None => Ok(()),
    }
}

/// The text of configuration `document`: the embedded `default_text`, overlaid by the
/// user's file (`user_text`, which holds only what it changes) and then by the `--set`
/// overrides of that document. Tables merge key by key; any other value (arrays included)
/// replaces the default. The result is parsed and validated by the document's own loader,
/// so a misspelt key or a bad value is reported there, by name.
///
/// Without a file and overrides, the embedded text is returned as it is.
pub fn layered(
    document: &str,
    default_text: &str,
    user_text: Option<&str>,
    sets: &[SetOverride],
) -> Result<String, LayerError> {
    let mine: Vec<&SetOverride> = sets.iter().filter(|s| s.document == document).collect();
    if user_text.is_none() && mine.is_empty() {
        return Ok(default_text.to_owned());
    }
    let parse = |text: &str| -> Result<toml::Table, LayerError> {
        text.parse::<toml::Table>().map_err(|e| LayerError::Syntax {
            key: e
                .span()
                .and_then(|span| key_at(text, span.start))
                .unwrap_or_else(|| "<document>".to_owned()),
            message: e.message().to_owned(),
        })
    };
    let mut table = parse(default_text)?;
    if let Some(text) = user_text {
        overlay(&mut table, parse(text)?, "")?;
    }
    for set in mine {
        set_key(&mut table, &set.key, set.value.clone())?;
    }
    Ok(table.to_string())
}

fn overlay(base: &mut toml::Table, user: toml::Table, prefix: &str) -> Result<(), LayerError> {
    for (key, value) in user {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => overlay(b, u, &path)?,
            (Some(b), toml::Value::Table(_)) if !b.is_table() => {
                return Err(LayerError::Shape {
                    key: path,
                    reason: "is a value in the defaults, not a table".to_owned(),
                });
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
    Ok(())
}

fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), LayerError> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let leaf = parts.pop().unwrap_or_default();
    let mut node = table;
    let mut path = String::new();
    for part in parts {
        if !path.is_empty() {
            path.push('.');
        }
        path.push_str(part);
        let entry = node
            .entry(part.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        node = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(LayerError::Shape {
                    key: path,
                    reason: "is a value, not a table: cannot set a key under it".to_owned(),
                });
            }
        };
    }
    node.insert(leaf.to_owned(), value);
    Ok(())
}

#[cfg(test)]
mod layer_tests {
    use super::*;

    const DEFAULTS: &str = "top = 1\n[a]\nx = 1.5\ny = \"s\"\nlist = [1, 2]\n[a.b]\nz = true\n";

    fn sets(args: &[&str]) -> Vec<SetOverride> {
        args.iter().map(|a| a.parse().expect(a)).collect()
    }

    #[test]
    fn no_file_and_no_override_gives_the_embedded_text_unchanged() {
        assert_eq!(layered("d", DEFAULTS, None, &[]).unwrap(), DEFAULTS);
        // Overrides of another document do not touch this one.
        assert_eq!(
            layered("d", DEFAULTS, None, &sets(&["other.a.x=3"])).unwrap(),
            DEFAULTS
        );
    }

    #[test]
    fn a_partial_file_changes_only_its_keys_and_arrays_are_replaced_whole() {
        let text = layered("d", DEFAULTS, Some("[a]\nx = 2.0\nlist = [7]\n"), &[]).unwrap();
        let t: toml::Table = text.parse().unwrap();
        assert_eq!(t["top"].as_integer(), Some(1));
        assert_eq!(t["a"]["x"].as_float(), Some(2.0));
        assert_eq!(t["a"]["y"].as_str(), Some("s"));
        assert_eq!(t["a"]["list"].as_array().map(Vec::len), Some(1));
        assert_eq!(t["a"]["b"]["z"].as_bool(), Some(true));
    }

    #[test]
    fn set_overrides_win_over_the_file_and_read_toml_values() {
        let s = sets(&[
            "d.a.x=3e-3",
            "d.a.y=event",
            "d.a.b.z=false",
            "d.a.list=[4, 5]",
        ]);
        let text = layered("d", DEFAULTS, Some("[a]\nx = 2.0\n"), &s).unwrap();
        let t: toml::Table = text.parse().unwrap();
        assert_eq!(t["a"]["x"].as_float(), Some(3e-3));
        assert_eq!(t["a"]["y"].as_str(), Some("event"));
        assert_eq!(t["a"]["b"]["z"].as_bool(), Some(false));
        assert_eq!(t["a"]["list"].as_array().map(Vec::len), Some(2));
    }

    #[test]
    fn floats_survive_layering_bit_for_bit() {
        let defaults = "a = 0.1\nb = 1e-9\nc = 123456.789012345\nd = 5e7\n";
        let text = layered("d", defaults, Some("e = 1\n"), &[]).unwrap();
        let t: toml::Table = text.parse().unwrap();
        for (k, v) in [
            ("a", 0.1_f64),
            ("b", 1e-9),
            ("c", 123456.789012345),
            ("d", 5e7),
        ] {
            assert_eq!(t[k].as_float().map(f64::to_bits), Some(v.to_bits()), "{k}");
        }
    }

    #[test]
    fn bad_input_is_named() {
        let e = "plant".parse::<SetOverride>().unwrap_err().to_string();
        assert!(
            e.contains("--set plant") && e.contains("document.key=value"),
            "{e}"
        );
        let e = "plant=3".parse::<SetOverride>().unwrap_err().to_string();
        assert!(e.contains("document.key=value"), "{e}");
        let e = check_documents(&sets(&["plnt.a=1"]), &["plant", "ctrl"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("plnt") && e.contains("plant, ctrl"), "{e}");
        let e = layered("d", DEFAULTS, Some("[a]\nx = = 1\n"), &[])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("a.x"), "{e}");
        let e = layered("d", DEFAULTS, Some("[top]\nq = 1\n"), &[])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("top:"), "{e}");
        let e = layered("d", DEFAULTS, None, &sets(&["d.top.q=1"]))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("top:"), "{e}");
    }
}
