//! Reading one process's section of the launcher's run specification (`run-spec.json`):
//! the plant reads `plant`, the controller `ctrl`, each with its own typed structure.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Why a run specification could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not JSON, has no such section, or a field of it is wrong.
    #[error("{path}: {field}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The field, dotted from the section (`plant.rate_hz`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

/// Reads section `section` of the run specification at `path` as a `T`; an error names
/// the field.
pub fn read_section<T: DeserializeOwned>(path: &Path, section: &str) -> Result<T, SpecError> {
    let parse = |field: String, message: String| SpecError::Parse {
        path: path.to_path_buf(),
        field,
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut document: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| parse("<document>".to_owned(), e.to_string()))?;
    let value = document
        .get_mut(section)
        .map(serde_json::Value::take)
        .ok_or_else(|| parse(section.to_owned(), "missing section".to_owned()))?;
    serde_path_to_error::deserialize(value).map_err(|e| {
        let field = match e.path().to_string().as_str() {
            "." => section.to_owned(),
            inner => format!("{section}.{inner}"),
        };
        parse(field, e.into_inner().to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Part {
        rate_hz: f64,
        name: String,
    }

    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hil-rt-spec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write");
        path
    }

    #[test]
    fn a_section_reads_as_its_type_and_the_other_sections_are_ignored() {
        let path = file(
            "ok.json",
            r#"{"plant": {"rate_hz": 1000.0, "name": "p"}, "ctrl": {"x": 1}}"#,
        );
        let part: Part = read_section(&path, "plant").expect("plant");
        assert_eq!(
            part,
            Part {
                rate_hz: 1000.0,
                name: "p".into()
            }
        );
    }

    #[test]
    fn errors_name_the_field_or_the_missing_section() {
        let path = file("bad.json", r#"{"plant": {"rate_hz": "fast", "name": "p"}}"#);
        let e = read_section::<Part>(&path, "plant")
            .unwrap_err()
            .to_string();
        assert!(e.contains("plant.rate_hz") && e.contains("fast"), "{e}");
        let e = read_section::<Part>(&path, "ctrl").unwrap_err().to_string();
        assert!(e.contains("ctrl: missing section"), "{e}");
        let path = file(
            "extra.json",
            r#"{"plant": {"rate_hz": 1, "name": "p", "z": 0}}"#,
        );
        let e = read_section::<Part>(&path, "plant")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `z`"), "{e}");
        let e = read_section::<Part>(Path::new("/nonexistent/run-spec.json"), "plant")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/run-spec.json"), "{e}");
    }
}
