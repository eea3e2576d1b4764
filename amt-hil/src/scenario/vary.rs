//! What a scenario varies across a campaign's cases: a sweep (one case per value) or a
//! spread drawn per seed (uniform in a range, or within ± a fraction of the value in force),
//! so a campaign reports each controller's distribution over plants that differ the way
//! real ones do (motor resistance, synchronizer friction) rather than one nominal plant.

use amt_core::config::{Document, SetOverride, documents, layered};
use amt_mpc::MpcConfig;
use ctrl_rt::CtrlConfig;
use plant_rt::PlantParams;
use rand::{Rng, SeedableRng};
use sha2::{Digest, Sha256};

/// How one key varies.
#[derive(Clone, Debug, PartialEq)]
pub enum Variation {
    /// A sweep: one case per value, in order.
    Values(Vec<toml::Value>),
    /// Uniform in `[min, max]`, drawn per seed.
    Range {
        /// Lowest value.
        min: f64,
        /// Highest value.
        max: f64,
    },
    /// Uniform within `base × (1 ± fraction)`, drawn per seed; `base` is the key's value in
    /// force for the scenario (the embedded default with the scenario's overrides).
    Spread {
        /// The relative half-width, 0 < fraction < 1.
        fraction: f64,
        /// The value it spreads around.
        base: f64,
    },
}

/// One varied key: `document.key` and how.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    /// The document (`plant`, `ctrl`, `mpc`).
    pub document: String,
    /// The dotted key inside it.
    pub key: String,
    /// How it varies.
    pub variation: Variation,
}

impl Vary {
    /// Whether it is drawn per seed (not swept).
    pub fn is_drawn(&self) -> bool {
        !matches!(self.variation, Variation::Values(_))
    }

    /// The key's last part, for case labels (`cone_friction`).
    pub fn short_name(&self) -> &str {
        self.key.rsplit('.').next().unwrap_or(&self.key)
    }
}

/// The value of `document.key` in force with `sets` applied to the embedded default, as a
/// number; the error says why not.
pub fn value_in_force(document: &str, key: &str, sets: &[SetOverride]) -> Result<f64, String> {
    let default_text = match document {
        documents::PLANT => PlantParams::DEFAULT_TOML,
        documents::CTRL => CtrlConfig::DEFAULT_TOML,
        documents::MPC => MpcConfig::DEFAULT_TOML,
        other => {
            return Err(format!(
                "a spread needs a number of plant, ctrl or mpc, not {other}"
            ));
        }
    };
    let text = layered(document, default_text, None, sets).map_err(|e| e.to_string())?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
    let mut value = None;
    let mut current = &table;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        match current.get(*part) {
            Some(toml::Value::Table(inner)) if i + 1 < parts.len() => current = inner,
            Some(leaf) if i + 1 == parts.len() => value = Some(leaf),
            _ => return Err(format!("no key `{key}` in the {document} document")),
        }
    }
    match value {
        Some(toml::Value::Float(v)) => Ok(*v),
        Some(toml::Value::Integer(v)) => Ok(*v as f64),
        Some(other) => Err(format!("`{key}` is {other}, not a number")),
        None => Err(format!("no key `{key}` in the {document} document")),
    }
}

/// The overrides of one seed's draw: the same for every controller (a fair comparison),
/// a different but reproducible draw per scenario and seed.
pub fn draw(scenario: &str, seed: u64, varies: &[Vary]) -> Vec<SetOverride> {
    let digest = Sha256::digest(format!("{scenario}/{seed}").as_bytes());
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&digest[..8]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(u64::from_le_bytes(bytes));
    varies
        .iter()
        .filter_map(|v| {
            let (lo, hi) = match v.variation {
                Variation::Range { min, max } => (min, max),
                Variation::Spread { fraction, base } => {
                    let (a, b) = (base * (1.0 - fraction), base * (1.0 + fraction));
                    (a.min(b), a.max(b))
                }
                Variation::Values(_) => return None,
            };
            let value: f64 = rng.random_range(lo..=hi);
            Some(SetOverride::new(&v.document, &v.key, value))
        })
        .collect()
}

/// Every point of the sweeps: the cartesian product of the swept keys' values, in file
/// order (one empty point when nothing is swept).
pub fn sweep_points(varies: &[Vary]) -> Vec<Vec<SetOverride>> {
    let mut points: Vec<Vec<SetOverride>> = vec![Vec::new()];
    for v in varies {
        let Variation::Values(values) = &v.variation else {
            continue;
        };
        points = points
            .into_iter()
            .flat_map(|point| {
                values.iter().map(move |value| {
                    let mut next = point.clone();
                    next.push(SetOverride::new(&v.document, &v.key, value.clone()));
                    next
                })
            })
            .collect();
    }
    points
}
