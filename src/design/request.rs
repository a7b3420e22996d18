//! A design as asked for, before it is run: the noise matrices from a
//! preset name or a TOML file (thesis Appendix A, §6.2.7's tuning), the Q
//! format overrides, the [`DesignOptions`] they make; and [`regenerate`],
//! the design a calibration's metadata records run again (the check that a
//! shipped calibration is what the code generates).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};

use crate::design::build::{self, DesignError, DesignOptions};
use crate::design::calibration::{Calibration, EntryError, GainRate, Meta, ModelKind};
use crate::design::dare::Detectability;
use crate::design::discretise::Method;
use crate::design::model::DesignVehicle;
use crate::design::presets::{self, NoiseMatrix, Which};
use crate::q::QFormat;
use crate::util::config::ConfigError;

/// A design that cannot be asked for or run: the message names the
/// option, file or entry.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Design(#[from] DesignError),
    #[error(transparent)]
    Entry(#[from] EntryError),
}

use RequestError::Invalid;

fn diag(v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_vec(v.to_vec()))
}

/// Resolves `--q` and `--r` into matrices with their sources.
fn noise(
    kind: ModelKind,
    q: Option<&str>,
    r: Option<&Path>,
) -> Result<(NoiseMatrix, NoiseMatrix), RequestError> {
    let presets = presets::noise_presets(kind);
    let n = kind.states();
    let p = kind.outputs();
    let default_name = presets::default_preset(kind);
    let default = presets.get(default_name).ok_or_else(|| {
        Invalid(format!(
            "no default noise preset `{default_name}` for {kind}"
        ))
    })?;
    let (q_m, r_from_q) = match q {
        None => (
            NoiseMatrix {
                matrix: diag(&default.q_diag),
                source: format!("preset:{default_name}"),
            },
            Some(NoiseMatrix {
                matrix: diag(&default.r_diag),
                source: format!("preset:{default_name}"),
            }),
        ),
        Some(name) if presets.contains_key(name) => {
            let set = &presets[name];
            (
                NoiseMatrix {
                    matrix: diag(&set.q_diag),
                    source: format!("preset:{name}"),
                },
                Some(NoiseMatrix {
                    matrix: diag(&set.r_diag),
                    source: format!("preset:{name}"),
                }),
            )
        }
        Some(file) => {
            let path = Path::new(file);
            if !path.exists() {
                return Err(Invalid(format!(
                    "--q `{file}` is neither a {kind} preset ({}) nor a file",
                    presets.keys().cloned().collect::<Vec<_>>().join(", ")
                )));
            }
            let qm = presets::load_matrix(path, Which::Q, n)?;
            let rm = presets::load_matrix(path, Which::R, p).ok();
            (
                NoiseMatrix {
                    source: format!("file:{}", qm.source),
                    ..qm
                },
                rm.map(|m| NoiseMatrix {
                    source: format!("file:{}", m.source),
                    ..m
                }),
            )
        }
    };
    let r_m = match r {
        Some(path) => {
            let m = presets::load_matrix(path, Which::R, p)?;
            NoiseMatrix {
                source: format!("file:{}", m.source),
                ..m
            }
        }
        None => r_from_q.unwrap_or(NoiseMatrix {
            matrix: diag(&default.r_diag),
            source: format!("preset:{default_name}"),
        }),
    };
    Ok((q_m, r_m))
}

/// `ENTRY=FORMAT` overrides: each must be the format the firmware holds
/// the entry in (any other could not be loaded).
fn parse_formats(specs: &[String]) -> Result<BTreeMap<String, QFormat>, RequestError> {
    let mut out = BTreeMap::new();
    for s in specs {
        let (entry, fmt) = s.split_once('=').ok_or_else(|| {
            Invalid(format!(
                "--format `{s}`: write it as ENTRY=FORMAT, e.g. kf.gain.k=I20Q12"
            ))
        })?;
        let entry = entry.trim();
        let Some(held) = build::firmware_format(entry) else {
            let names: Vec<&str> = build::all_entries().iter().map(|c| c.entry).collect();
            return Err(Invalid(format!(
                "--format `{s}`: `{entry}` is not a calibration entry; entries are: {}",
                names.join(", ")
            )));
        };
        let f = QFormat::parse(fmt).map_err(|e| Invalid(format!("--format `{s}`: {e}")))?;
        if f != held {
            return Err(Invalid(format!(
                "--format `{s}`: the firmware holds `{entry}` in {held}, so a calibration with it in {f} could not be loaded"
            )));
        }
        out.insert(entry.to_string(), f);
    }
    Ok(out)
}

/// The options of a design: `q` a preset name or a file (default the
/// model's default preset), `r` a file (default the R of `q`), `formats`
/// `ENTRY=FORMAT` overrides, each the format the firmware holds it in.
pub fn options(
    kind: ModelKind,
    q: Option<&str>,
    r: Option<&Path>,
    gain_rate: GainRate,
    method: Method,
    detectability: Detectability,
    formats: &[String],
) -> Result<DesignOptions, RequestError> {
    let (q, r) = noise(kind, q, r)?;
    Ok(DesignOptions {
        kind,
        method,
        gain_rate,
        detectability,
        q,
        r,
        jacobian_load_kg: 250.0,
        format_overrides: parse_formats(formats)?,
        expm_fallback: true,
    })
}

/// Re-runs the design a calibration's metadata records (vehicle file, model,
/// Q/R sources, gain rate, discretisation, format overrides; the note is
/// copied): the check that a shipped calibration is what the code generates.
pub fn regenerate(meta: &Meta) -> Result<Calibration, RequestError> {
    let vehicle = DesignVehicle::load(Path::new(&meta.vehicle_file))?;
    let source = |s: &str| -> Result<String, RequestError> {
        s.strip_prefix("preset:")
            .or_else(|| s.strip_prefix("file:"))
            .map(str::to_string)
            .ok_or_else(|| Invalid(format!("noise source `{s}` is neither preset: nor file:")))
    };
    let q = source(&meta.q_source)?;
    let r_path = meta.r_source.strip_prefix("file:").map(PathBuf::from);
    let method = match (meta.discretisation.as_str(), meta.taylor_order) {
        ("expm", _) => Method::Expm,
        ("taylor", order) => Method::Taylor { order },
        (other, _) => return Err(Invalid(format!("unknown discretisation `{other}`"))),
    };
    let formats: Vec<String> = meta
        .format_overrides
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    let opts = options(
        meta.model,
        Some(&q),
        r_path.as_deref(),
        meta.gain_rate,
        method,
        Detectability::AllowMarginal,
        &formats,
    )?;
    let design = build::design(&vehicle, &opts)?;
    let mut cal = design.calibration()?;
    cal.meta.note = meta.note.clone();
    Ok(cal)
}
