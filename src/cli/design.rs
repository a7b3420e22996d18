//! `drivebench design VEHICLE.toml --model kf5|kf4|kf6 [--q PRESET|FILE]
//! [--r FILE] [--gain-rate 1ms|5ms] -o CALIBRATION`: the offline design of
//! thesis §6.2–6.3 and Appendix A; prints a summary and writes the quantised
//! calibration atomically. `--json` prints the design (f64, firmware units)
//! on stdout, the summary then goes to stderr.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};

use crate::design::build::{self, Design, DesignOptions};
use crate::design::calibration::{GainRate, ModelKind};
use crate::design::dare::Detectability;
use crate::design::discretise::Method;
use crate::design::model::DesignVehicle;
use crate::design::presets::{self, NoiseMatrix, Which};
use crate::q::QFormat;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    Kf5,
    Kf4,
    Kf6,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RateArg {
    #[value(name = "1ms")]
    Ms1,
    #[value(name = "5ms")]
    Ms5,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Taylor series to the 5th order (6.7, 6.8), as the thesis.
    Taylor5,
    /// Exact matrix exponential.
    Expm,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The vehicle file (e.g. data/vehicles/thesis.toml, or
    /// data/vehicles/thesis-appendix.toml to reproduce Appendix A).
    vehicle: PathBuf,
    /// The estimator model.
    #[arg(long, value_enum)]
    model: ModelArg,
    /// Q: a preset name (kf5: trial_and_error, genetic_algorithm,
    /// least_squares, minimisation_search; kf4: trial_and_error; kf6:
    /// genetic_algorithm) or a TOML file with `q_diag = [..]` or `q = [[..]]`
    /// (and optionally R). Default: genetic_algorithm (kf4: trial_and_error).
    #[arg(long = "q", value_name = "PRESET|FILE")]
    q: Option<String>,
    /// R: a TOML file with `r_diag = [..]` or `r = [[..]]`. Default: the R of
    /// the Q preset or Q file, else of the model's default preset.
    #[arg(long = "r", value_name = "FILE")]
    r: Option<PathBuf>,
    /// Which discrete model the steady-state gain is designed on.
    #[arg(long, value_enum, default_value = "1ms")]
    gain_rate: RateArg,
    /// Discretisation method.
    #[arg(long, value_enum, default_value = "taylor5")]
    discretisation: MethodArg,
    /// Reject (A, C) pairs with unobservable modes on the unit circle too
    /// (the 5- and 6-state contact models have one).
    #[arg(long)]
    strict_detectability: bool,
    /// A Taylor series further than the tolerance from the exact matrix
    /// exponential is an error (exit 2) instead of replaced by it.
    #[arg(long)]
    no_expm_fallback: bool,
    /// A quantisation warning (an entry losing more than 1 %, or a non-zero
    /// value rounding to 0) is an error (exit 2); nothing is written.
    #[arg(long)]
    strict: bool,
    /// The Q format of an entry, ENTRY=FORMAT (`kf.gain.k=I14Q18`): the
    /// firmware holds every entry in one format, so any other is refused
    /// (exit 2) rather than written into a calibration no pipeline could
    /// load. Repeatable.
    #[arg(long = "format", value_name = "ENTRY=FORMAT")]
    formats: Vec<String>,
    /// Where to write the calibration.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    output: PathBuf,
    /// Why this design was made (which vehicle file, and why that one),
    /// recorded in the calibration as `meta.note`; `regenerate` keeps it.
    #[arg(long, value_name = "TEXT")]
    note: Option<String>,
    /// Print the design as JSON on stdout (summary on stderr).
    #[arg(long)]
    json: bool,
}

fn kind_of(m: ModelArg) -> ModelKind {
    match m {
        ModelArg::Kf5 => ModelKind::Kf5,
        ModelArg::Kf4 => ModelKind::Kf4,
        ModelArg::Kf6 => ModelKind::Kf6,
    }
}

fn diag(v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_vec(v.to_vec()))
}

/// Resolves `--q` and `--r` into matrices with their sources.
fn noise(
    kind: ModelKind,
    q: Option<&str>,
    r: Option<&Path>,
) -> Result<(NoiseMatrix, NoiseMatrix), BadInput> {
    let presets = presets::noise_presets(kind);
    let n = kind.states();
    let p = kind.outputs();
    let default_name = presets::default_preset(kind);
    let default = presets.get(default_name).ok_or_else(|| {
        BadInput(format!(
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
                return Err(BadInput(format!(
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

fn parse_formats(specs: &[String]) -> Result<BTreeMap<String, QFormat>, BadInput> {
    let mut out = BTreeMap::new();
    for s in specs {
        let (entry, fmt) = s.split_once('=').ok_or_else(|| {
            BadInput(format!(
                "--format `{s}`: write it as ENTRY=FORMAT, e.g. kf.gain.k=I20Q12"
            ))
        })?;
        let entry = entry.trim();
        let Some(held) = build::firmware_format(entry) else {
            let names: Vec<&str> = build::all_entries().iter().map(|c| c.entry).collect();
            return Err(BadInput(format!(
                "--format `{s}`: `{entry}` is not a calibration entry; entries are: {}",
                names.join(", ")
            )));
        };
        let f = QFormat::parse(fmt).map_err(|e| BadInput(format!("--format `{s}`: {e}")))?;
        if f != held {
            return Err(BadInput(format!(
                "--format `{s}`: the firmware holds `{entry}` in {held}, so a calibration with it in {f} could not be loaded"
            )));
        }
        out.insert(entry.to_string(), f);
    }
    Ok(out)
}

/// Builds the options from the command line (also used by tests to
/// regenerate shipped calibrations).
pub fn options(
    kind: ModelKind,
    q: Option<&str>,
    r: Option<&Path>,
    gain_rate: GainRate,
    method: Method,
    detectability: Detectability,
    formats: &[String],
) -> Result<DesignOptions, BadInput> {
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

fn fmt_row(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:>12.4e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The human summary.
pub fn summary(d: &Design, cal: &crate::design::calibration::Calibration) -> String {
    let mut s = String::new();
    let o = &d.options;
    let _ = writeln!(
        s,
        "design {} from {} ({}{}), gain on the {} model; Q {}, R {}",
        o.kind,
        d.vehicle.file.display(),
        o.method.name(),
        if o.method.order() > 0 {
            format!(" order {}", o.method.order())
        } else {
            String::new()
        },
        o.gain_rate,
        o.q.source,
        o.r.source
    );
    for (name, m) in [
        ("contact", &d.models.contact),
        ("backlash", &d.models.backlash),
    ] {
        let _ = writeln!(
            s,
            "  {name:<8} max |{} − expm|: A_d {:.3e}, B_d {:.3e} at 1 ms; A_d {:.3e}, B_d {:.3e} at 5 ms",
            o.method.name(),
            m.vs_expm_1ms.0,
            m.vs_expm_1ms.1,
            m.vs_expm_5ms.0,
            m.vs_expm_5ms.1
        );
        for rate in &m.expm_fallback {
            let _ = writeln!(
                s,
                "  warning: {name} {rate}: the {} series is more than {:e} (relative) from the exact exponential; the exponential is written (meta.expm_fallback; --no-expm-fallback makes this an error)",
                o.method.name(),
                build::TRUNCATION_TOLERANCE
            );
        }
    }
    let g = &d.gain;
    let _ = writeln!(s, "  gain K (contact, a-posteriori form of 6.37):");
    let thesis_k = match o.q.source.strip_prefix("preset:") {
        Some(name) if o.r.source == o.q.source => presets::noise_presets(o.kind)
            .get(name)
            .and_then(|p| p.thesis_k.clone()),
        _ => None,
    };
    for i in 0..g.k.nrows() {
        let row: Vec<f64> = (0..g.k.ncols()).map(|j| g.k[(i, j)]).collect();
        let mut line = format!("    {}", fmt_row(&row));
        if let Some(tk) = &thesis_k {
            let dev: Vec<String> = (0..row.len())
                .map(|j| format!("{:+.2}%", 100.0 * (row[j] - tk[i][j]) / tk[i][j]))
                .collect();
            let _ = write!(
                line,
                "   vs thesis {}  ({})",
                fmt_row(&tk[i]),
                dev.join(", ")
            );
        }
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "  DARE residual {:.3e} (relative, observable part), {} recursion steps",
        g.residual, g.iterations
    );
    let eig: Vec<String> = g
        .error_eigenvalues
        .iter()
        .map(|c| {
            if c.im.abs() < 1e-12 {
                format!("{:.6}", c.re)
            } else {
                format!("{:.6}{:+.6}i", c.re, c.im)
            }
        })
        .collect();
    let _ = writeln!(
        s,
        "  error dynamics (I − K C) A eigenvalues: [{}]; spectral radius {:.6}{}",
        eig.join(", "),
        g.spectral_radius,
        if g.unobservable_marginal.is_empty() {
            String::new()
        } else {
            format!(
                "; {} unobservable mode(s) on the unit circle left uncorrected (d_v/θ_bl split)",
                g.unobservable_marginal.len()
            )
        }
    );
    let _ = writeln!(
        s,
        "  Jacobians (6.47–6.50, in 1/m_v; m_v = {:.2} kg, +{} kg): worst relative error over 0–{} kg:",
        d.jacobians.mass_no_load,
        d.jacobians.load,
        build::ACCURACY_MAX_LOAD_KG
    );
    for w in &d.jacobian_accuracy {
        let _ = writeln!(
            s,
            "    {:<13} {:.3e} at [{}][{}], load {} kg",
            w.matrix, w.rel_error, w.row, w.col, w.load_kg
        );
    }
    let report = cal.quantisation_report();
    if let Some(worst) = report.first() {
        let _ = writeln!(
            s,
            "  quantisation: worst absolute error {:.3e} ({:.3} LSB of {}) at {}",
            worst.abs_error, worst.lsb, worst.format, worst.entry
        );
    }
    let mut significant: Vec<_> = report
        .iter()
        .filter(|e| e.value.abs() >= QFormat::parse(&e.format).map_or(0.0, |f| f.resolution()))
        .collect();
    significant.sort_by(|a, b| b.rel_error.total_cmp(&a.rel_error));
    if let Some(w) = significant.first() {
        let _ = writeln!(
            s,
            "  quantisation: worst relative error {:.3e} at {} ({:e} in {}, entries ≥ 1 LSB)",
            w.rel_error, w.entry, w.value, w.format
        );
    }
    let zeroed: Vec<&str> = report
        .iter()
        .filter(|e| e.value != 0.0 && e.represented == 0.0)
        .map(|e| e.entry.as_str())
        .collect();
    if !zeroed.is_empty() {
        let shown: Vec<&str> = zeroed.iter().take(6).copied().collect();
        let _ = writeln!(
            s,
            "  quantisation: {} non-zero entries are below half an LSB and load as 0 ({}{})",
            zeroed.len(),
            shown.join(", "),
            if zeroed.len() > shown.len() {
                ", …"
            } else {
                ""
            }
        );
    }
    s
}

/// An entry element losing more than this share of its value to
/// quantisation is warned about (an error with `--strict`).
pub const QUANTISATION_WARN_RELATIVE: f64 = 0.01;

/// The per-entry quantisation lines and the warnings.
struct Warnings {
    text: String,
    count: usize,
}

/// Per calibration entry its worst element's quantisation error, then one
/// warning per element that loses more than 1 % or rounds to 0 while its
/// real value does not.
fn quantisation_warnings(cal: &crate::design::calibration::Calibration) -> Warnings {
    let report = cal.quantisation_report();
    let entry_of = |e: &str| e.split('[').next().unwrap_or(e).to_string();
    let mut worst: Vec<(String, f64, f64, String)> = Vec::new();
    for e in &report {
        let name = entry_of(&e.entry);
        match worst.iter_mut().find(|w| w.0 == name) {
            Some(w) if e.rel_error > w.1 => *w = (name, e.rel_error, e.lsb, e.format.clone()),
            Some(_) => {}
            None => worst.push((name, e.rel_error, e.lsb, e.format.clone())),
        }
    }
    worst.sort_by(|a, b| a.0.cmp(&b.0));
    let mut s = String::from(
        "  quantisation per entry (worst element: relative error, LSB):
",
    );
    for (name, rel, lsb, format) in &worst {
        let _ = writeln!(s, "    {name:<40} {format:<7} {rel:>10.3e} {lsb:>6.3}");
    }
    let mut count = 0;
    for e in &report {
        let zeroed = e.value != 0.0 && e.represented == 0.0;
        if zeroed || e.rel_error > QUANTISATION_WARN_RELATIVE {
            count += 1;
            let why = if zeroed {
                "rounds to 0".to_string()
            } else {
                format!("loses {:.1} %", 100.0 * e.rel_error)
            };
            let _ = writeln!(
                s,
                "  warning: {} = {:e} {why} in {} (represented {:e})",
                e.entry, e.value, e.format, e.represented
            );
        }
    }
    Warnings { text: s, count }
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let kind = kind_of(args.model);
    let vehicle = DesignVehicle::load(&args.vehicle)?;
    let gain_rate = match args.gain_rate {
        RateArg::Ms1 => GainRate::Ms1,
        RateArg::Ms5 => GainRate::Ms5,
    };
    let method = match args.discretisation {
        MethodArg::Taylor5 => Method::THESIS,
        MethodArg::Expm => Method::Expm,
    };
    let detectability = if args.strict_detectability {
        Detectability::Strict
    } else {
        Detectability::AllowMarginal
    };
    let mut opts = options(
        kind,
        args.q.as_deref(),
        args.r.as_deref(),
        gain_rate,
        method,
        detectability,
        &args.formats,
    )?;
    opts.expm_fallback = !args.no_expm_fallback;
    let design = build::design(&vehicle, &opts)?;
    let mut cal = design.calibration().map_err(|e| {
        BadInput(format!(
            "{}: {kind} calibration (the design's constants in their Q formats): {e}",
            args.vehicle.display()
        ))
    })?;
    cal.meta.note = args.note.filter(|n| !n.trim().is_empty());
    let mut text = summary(&design, &cal);
    let warnings = quantisation_warnings(&cal);
    text.push_str(&warnings.text);
    if args.json {
        let mut json = design.to_json();
        if let Some(obj) = json.as_object_mut() {
            let report = cal.quantisation_report();
            obj.insert(
                "quantisation_worst".into(),
                serde_json::to_value(report.iter().take(10).collect::<Vec<_>>())
                    .unwrap_or(serde_json::Value::Null),
            );
        }
        let out = serde_json::to_string_pretty(&json)
            .map_err(|e| BadInput(format!("cannot print the design as JSON: {e}")))?;
        println!("{out}");
    }
    ctx.human(args.json).print(&text);
    if args.strict && warnings.count > 0 {
        return Err(BadInput(format!(
            "{}: {} quantisation warnings with --strict; {} not written (choose other formats with --format ENTRY=FORMAT)",
            args.vehicle.display(),
            warnings.count,
            args.output.display()
        )));
    }
    cal.save(&args.output)?;
    ctx.wrote(&args.output);
    Ok(Outcome::Success)
}

/// Re-runs the design a calibration's metadata records (vehicle file, model,
/// Q/R sources, gain rate, discretisation, format overrides; the note is
/// copied): the check that a shipped calibration is what the code generates.
pub fn regenerate(
    meta: &crate::design::calibration::Meta,
) -> Result<crate::design::calibration::Calibration, BadInput> {
    let vehicle = DesignVehicle::load(Path::new(&meta.vehicle_file))?;
    let source = |s: &str| -> Result<String, BadInput> {
        s.strip_prefix("preset:")
            .or_else(|| s.strip_prefix("file:"))
            .map(str::to_string)
            .ok_or_else(|| BadInput(format!("noise source `{s}` is neither preset: nor file:")))
    };
    let q = source(&meta.q_source)?;
    let r_path = meta.r_source.strip_prefix("file:").map(PathBuf::from);
    let method = match (meta.discretisation.as_str(), meta.taylor_order) {
        ("expm", _) => Method::Expm,
        ("taylor", order) => Method::Taylor { order },
        (other, _) => return Err(BadInput(format!("unknown discretisation `{other}`"))),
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
