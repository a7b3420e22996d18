//! What `design` prints: the summary of a design (discretisation against
//! the exact exponential, the gain against the thesis' (6.37), the error
//! dynamics, the Jacobians' accuracy, §6.3) and the quantisation of its
//! calibration, entry by entry, with the warnings `--strict` refuses.

use std::fmt::Write as _;

use crate::design::build::{self, Design};
use crate::design::calibration::Calibration;
use crate::design::presets;
use crate::q::QFormat;

fn fmt_row(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:>12.4e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The human summary.
pub fn summary(d: &Design, cal: &Calibration) -> String {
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
pub struct Warnings {
    pub text: String,
    pub count: usize,
}

/// Per calibration entry its worst element's quantisation error, then one
/// warning per element that loses more than 1 % or rounds to 0 while its
/// real value does not.
pub fn quantisation_warnings(cal: &Calibration) -> Warnings {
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
