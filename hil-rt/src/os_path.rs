//! Paths in the run specification, exactly as the operating system has them.
//!
//! A Linux path is bytes, not text: a folder name that is not UTF-8 must reach the children
//! unchanged. With `#[serde(with = "hil_rt::os_path")]` (or `os_path::option`) a path is
//! written as a JSON string when it is UTF-8 and as `{"unix_bytes": [...]}` otherwise, and
//! read back from either.

use std::ffi::OsString;
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer, Serialize, Serializer};

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Repr {
    Text(String),
    Bytes { unix_bytes: Vec<u8> },
}

impl Repr {
    fn of(path: &Path) -> Self {
        match path.to_str() {
            Some(text) => Repr::Text(text.to_owned()),
            None => Repr::Bytes {
                unix_bytes: path.as_os_str().as_bytes().to_vec(),
            },
        }
    }

    fn path(self) -> PathBuf {
        match self {
            Repr::Text(text) => PathBuf::from(text),
            Repr::Bytes { unix_bytes } => PathBuf::from(OsString::from_vec(unix_bytes)),
        }
    }
}

/// Serializes a path (see the [module docs](self)).
pub fn serialize<S: Serializer>(path: &Path, serializer: S) -> Result<S::Ok, S::Error> {
    Repr::of(path).serialize(serializer)
}

/// Deserializes a path (see the [module docs](self)).
pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<PathBuf, D::Error> {
    Repr::deserialize(deserializer).map(Repr::path)
}

/// The same for `Option<PathBuf>` (`null` when absent).
pub mod option {
    use super::*;

    /// Serializes an optional path.
    pub fn serialize<S: Serializer>(
        path: &Option<PathBuf>,
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        path.as_deref().map(Repr::of).serialize(serializer)
    }

    /// Deserializes an optional path.
    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<PathBuf>, D::Error> {
        Option::<Repr>::deserialize(deserializer).map(|r| r.map(Repr::path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Paths {
        #[serde(with = "super")]
        out: PathBuf,
        #[serde(with = "super::option")]
        config: Option<PathBuf>,
    }

    #[test]
    fn utf8_and_non_utf8_paths_round_trip_exactly() {
        let odd = PathBuf::from(OsString::from_vec(b"/tmp/run-\xff\xfe".to_vec()));
        for value in [
            Paths {
                out: PathBuf::from("/tmp/plain"),
                config: None,
            },
            Paths {
                out: odd.clone(),
                config: Some(odd.join("ctrl.toml")),
            },
        ] {
            let json = serde_json::to_string(&value).expect("serialize");
            let back: Paths = serde_json::from_str(&json).expect("deserialize");
            assert_eq!(back, value, "{json}");
        }
        let json = serde_json::to_string(&Paths {
            out: PathBuf::from("/tmp/plain"),
            config: None,
        })
        .expect("serialize");
        assert_eq!(json, r#"{"out":"/tmp/plain","config":null}"#);
    }
}
