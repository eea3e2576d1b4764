//! What kind of clutch the actuator works: the one fact about the clutch that the plant,
//! the TCU and the MPC must agree on beyond numbers, because it decides what an unpowered
//! actuator does to the drive.

use serde::{Deserialize, Serialize};

/// How the clutch's springs hold it when its actuator applies no force.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutchConcept {
    /// A production dry clutch: the diaphragm spring clamps the disc, the actuator strokes
    /// the release bearing to open it. At rest (unpowered) the clutch is engaged.
    #[default]
    NormallyClosed,
    /// The paper's simplification: the actuator presses the clamp force itself and a
    /// release spring returns it. At rest (unpowered) the clutch is open.
    NormallyOpen,
}

impl ClutchConcept {
    /// The name as written in the configuration files.
    pub fn name(self) -> &'static str {
        match self {
            ClutchConcept::NormallyClosed => "normally_closed",
            ClutchConcept::NormallyOpen => "normally_open",
        }
    }

    /// Whether the clutch transmits torque when its actuator is unpowered.
    pub fn engaged_unpowered(self) -> bool {
        self == ClutchConcept::NormallyClosed
    }
}

impl std::fmt::Display for ClutchConcept {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct Doc {
        concept: ClutchConcept,
    }

    #[test]
    fn the_configuration_names_parse_and_an_unknown_one_is_refused() {
        for c in [ClutchConcept::NormallyClosed, ClutchConcept::NormallyOpen] {
            let doc: Doc = toml::from_str(&format!("concept = \"{c}\"")).expect("known name");
            assert_eq!(doc.concept, c);
        }
        let err = toml::from_str::<Doc>("concept = \"normally_ajar\"").err();
        assert!(err.is_some_and(|e| e.to_string().contains("normally_closed")));
    }
}
