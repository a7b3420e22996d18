//! The thesis' own numbers as data: the Q/R presets of Appendix A.1.2 and
//! A.1.5 (`data/presets/noise.toml`) and the Appendix A matrices
//! (`data/presets/appendix-a.toml`), compiled in and loaded with serde, plus
//! user Q and R files.
//!
//! A Q or R file is TOML with either a diagonal or a full matrix:
//! `q_diag = [..]` or `q = [[..], ..]` (and `r_diag` / `r`).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::DMatrix;
use serde::Deserialize;

use crate::design::calibration::ModelKind;
use crate::util::config::{self, ConfigError};

/// `data/presets/noise.toml`.
pub const NOISE_PRESETS_TOML: &str = include_str!("../../data/presets/noise.toml");
/// `data/presets/appendix-a.toml`.
pub const APPENDIX_A_TOML: &str = include_str!("../../data/presets/appendix-a.toml");

/// One named Q/R set.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoisePreset {
    pub source: String,
    pub q_diag: Vec<f64>,
    pub r_diag: Vec<f64>,
    /// The gain the thesis printed for this set, if any.
    #[serde(default)]
    pub thesis_k: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseFile {
    kf5: BTreeMap<String, NoisePreset>,
    kf4: BTreeMap<String, NoisePreset>,
    kf6: BTreeMap<String, NoisePreset>,
}

/// The presets of one model, by name.
pub fn noise_presets(kind: ModelKind) -> BTreeMap<String, NoisePreset> {
    let file: NoiseFile =
        toml::from_str(NOISE_PRESETS_TOML).expect("data/presets/noise.toml is valid (tested)");
    match kind {
        ModelKind::Kf5 => file.kf5,
        ModelKind::Kf4 => file.kf4,
        ModelKind::Kf6 => file.kf6,
    }
}

/// The default preset of each model (the thesis' best: GA for kf5; the only
/// printed set for kf4).
pub fn default_preset(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Kf5 | ModelKind::Kf6 => "genetic_algorithm",
        ModelKind::Kf4 => "trial_and_error",
    }
}

/// Appendix A matrices of one model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AppendixModel {
    pub a_d_contact: Vec<Vec<f64>>,
    pub a_d_backlash: Vec<Vec<f64>>,
    pub b_d: Vec<Vec<f64>>,
    pub c_d: Vec<Vec<f64>>,
    #[serde(default)]
    pub j_a_d_contact: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub j_b_d: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub j_k_trial_and_error: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct AppendixFile {
    kf5: AppendixModel,
    kf4: AppendixModel,
}

/// Appendix A.1–A.4, A.17–A.20 (kf5) or A.21–A.24 (kf4); none for kf6.
pub fn appendix(kind: ModelKind) -> Option<AppendixModel> {
    let file: AppendixFile =
        toml::from_str(APPENDIX_A_TOML).expect("data/presets/appendix-a.toml is valid (tested)");
    match kind {
        ModelKind::Kf5 => Some(file.kf5),
        ModelKind::Kf4 => Some(file.kf4),
        ModelKind::Kf6 => None,
    }
}

/// A Q or R matrix and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseMatrix {
    pub matrix: DMatrix<f64>,
    /// Preset name or file path.
    pub source: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseMatrixFile {
    #[serde(default)]
    q_diag: Option<Vec<f64>>,
    #[serde(default)]
    q: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    r_diag: Option<Vec<f64>>,
    #[serde(default)]
    r: Option<Vec<Vec<f64>>>,
}

/// Which of the two noise matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    Q,
    R,
}

/// Reads the Q (or R) matrix from a file, checking its size (`n`).
pub fn load_matrix(file: &Path, which: Which, n: usize) -> Result<NoiseMatrix, ConfigError> {
    let text = config::read_text(file)?;
    let f: NoiseMatrixFile = config::parse_toml(&text, file)?;
    let (name, diag, full) = match which {
        Which::Q => ("q", f.q_diag, f.q),
        Which::R => ("r", f.r_diag, f.r),
    };
    let matrix = match (diag, full) {
        (Some(_), Some(_)) => {
            return Err(ConfigError::invalid(
                file,
                name,
                format!("give either `{name}_diag` or `{name}`, not both"),
            ))
        }
        (None, None) => {
            return Err(ConfigError::invalid(
                file,
                format!("{name}_diag"),
                format!("missing: the file needs `{name}_diag = [..]` or `{name} = [[..]]`"),
            ))
        }
        (Some(d), None) => {
            if d.len() != n {
                return Err(ConfigError::invalid(
                    file,
                    format!("{name}_diag"),
                    format!("has {} entries, the model needs {n}", d.len()),
                ));
            }
            DMatrix::from_diagonal(&nalgebra::DVector::from_vec(d))
        }
        (None, Some(rows)) => {
            if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                return Err(ConfigError::invalid(file, name, format!("must be {n}x{n}")));
            }
            DMatrix::from_fn(n, n, |i, j| rows[i][j])
        }
    };
    Ok(NoiseMatrix {
        matrix,
        source: file.display().to_string(),
    })
}

/// Row-major nested vectors of a matrix.
pub fn to_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A matrix from row-major nested vectors (rows of equal length).
pub fn from_rows(rows: &[Vec<f64>]) -> DMatrix<f64> {
    let r = rows.len();
    let c = rows.first().map_or(0, Vec::len);
    DMatrix::from_fn(r, c, |i, j| rows[i][j])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_presets_parse_and_have_model_sizes() {
        for kind in [ModelKind::Kf5, ModelKind::Kf4, ModelKind::Kf6] {
            let p = noise_presets(kind);
            assert!(p.contains_key(default_preset(kind)), "{kind}");
            for (name, set) in &p {
                assert_eq!(set.q_diag.len(), kind.states(), "{kind} {name}");
                assert_eq!(set.r_diag.len(), kind.outputs(), "{kind} {name}");
            }
        }
        let names: Vec<_> = noise_presets(ModelKind::Kf5).into_keys().collect();
        assert_eq!(
            names,
            [
                "genetic_algorithm",
                "least_squares",
                "minimisation_search",
                "trial_and_error"
            ]
        );
        let a = appendix(ModelKind::Kf5).unwrap();
        assert_eq!(a.a_d_contact.len(), 5);
        assert_eq!(appendix(ModelKind::Kf4).unwrap().b_d.len(), 4);
    }
}
