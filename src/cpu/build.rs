//! How the firmware was built: the pricing terms that turn drivebench's own
//! firmware (sparse rows, IQmath inlined, everything in 0-wait SARAM) into
//! the thesis build (the estimators compiled from C, code and constant tables
//! in flash on the 100 MHz F2811), so the cost model can be compared with the
//! thesis' measured ~22 µs per 1 ms frame (§6.3.6) term by term.
//!
//! A [`Build`] says which terms apply; [`CostTable::priced`] folds them into
//! the table's per-operation cycles (so the ledger's charge stays one array
//! read and one add) and sets the [`Pricing`] the emulated CPU applies where
//! a term is not per operation (dense rows). The values the firmware computes
//! never depend on the build: only the cycles do.
//!
//! The terms' sizes are entries of `data/c28x_builds.toml`, each with its
//! basis and source, like the cost table's.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cost::{Basis, CostTable, Op};
pub use super::pricing::Pricing;
use crate::util::config::{self, ConfigError};

pub const SHIPPED_BUILDS_TOML: &str = include_str!("../../data/c28x_builds.toml");

/// One term's size with its basis and source.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub key: &'static str,
    /// Cycles, or a percentage for `flash_fetch`.
    pub amount: u32,
    pub basis: Basis,
    pub source: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTerm {
    #[serde(default)]
    cycles: Option<i64>,
    #[serde(default)]
    percent: Option<i64>,
    basis: Basis,
    source: String,
}

/// The build terms of `data/c28x_builds.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildTerms {
    /// Per inline IQ operation: the result to a stack local and back.
    pub c_temporary: Term,
    /// Per IQmath routine called from C: argument and result moves.
    pub c_call_setup: Term,
    /// Per multiply: its constant operand read from flash.
    pub flash_data_wait: Term,
    /// Per taken branch, call and return: the prefetch refilled from flash.
    pub flash_refill: Term,
    /// Linear code from flash, % more cycles on every operation.
    pub flash_fetch: Term,
    /// The build these terms were measured on, when the file says (a file
    /// written by `drivebench costs --fit` does).
    pub build: Option<Build>,
    /// How well the terms predict measurements, when they were fitted.
    pub fit: Option<FitNote>,
}

/// What a fitted build-terms file says about its fit (`[fit]`, written by
/// `drivebench costs --fit`): the model's known error on that build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitNote {
    /// The measured build, as the measurement file describes it.
    pub description: String,
    /// The measurement file the terms were fitted to.
    pub measurements_file: String,
    /// Measurements fitted.
    pub measurements: usize,
    /// Leave-one-out prediction error, RMS, cycles (absent when some
    /// measurement cannot be left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loo_rms_cycles: Option<f64>,
    /// Leave-one-out prediction error, RMS, % of the measured value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loo_rms_percent: Option<f64>,
}

const KEYS: [(&str, bool); 5] = [
    ("c_temporary", false),
    ("c_call_setup", false),
    ("flash_data_wait", false),
    ("flash_refill", false),
    ("flash_fetch", true),
];

impl BuildTerms {
    pub fn shipped() -> BuildTerms {
        BuildTerms::from_toml_str(SHIPPED_BUILDS_TOML, Path::new("data/c28x_builds.toml"))
            .expect("the shipped build terms are valid (tested)")
    }

    pub fn load(file: &Path) -> Result<BuildTerms, ConfigError> {
        BuildTerms::from_toml_str(&config::read_text(file)?, file)
    }

    pub fn from_toml_str(text: &str, file: &Path) -> Result<BuildTerms, ConfigError> {
        let mut table: toml::Table = config::parse_toml(text, file)?;
        let build: Option<Build> = section(&mut table, "build", file)?;
        let fit: Option<FitNote> = section(&mut table, "fit", file)?;
        let mut raw: BTreeMap<String, FileTerm> =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    file: file.to_path_buf(),
                    message: e.to_string().trim_end().to_string(),
                })?;
        if let Some(unknown) = raw.keys().find(|k| !KEYS.iter().any(|(key, _)| key == k)) {
            let known: Vec<&str> = KEYS.iter().map(|(k, _)| *k).collect();
            return Err(ConfigError::invalid(
                file,
                unknown.clone(),
                format!("unknown build term (known: {})", known.join(", ")),
            ));
        }
        let mut terms = KEYS.iter().map(|&(key, is_percent)| {
            let t = raw.remove(key).ok_or_else(|| {
                ConfigError::invalid(file, key, "missing entry: every build term needs a size")
            })?;
            let (field, value) = match (is_percent, t.cycles, t.percent) {
                (false, Some(c), None) => ("cycles", c),
                (true, None, Some(p)) => ("percent", p),
                _ => {
                    let want = if is_percent { "percent" } else { "cycles" };
                    return Err(ConfigError::invalid(
                        file,
                        key,
                        format!("give `{want}` (and only it)"),
                    ));
                }
            };
            let amount = u32::try_from(value).map_err(|_| {
                ConfigError::invalid(
                    file,
                    format!("{key}.{field}"),
                    format!("must be a whole number >= 0, got {value}"),
                )
            })?;
            if t.source.trim().is_empty() {
                return Err(ConfigError::invalid(
                    file,
                    format!("{key}.source"),
                    "every term needs its source or reasoning",
                ));
            }
            Ok(Term {
                key,
                amount,
                basis: t.basis,
                source: t.source.trim().to_string(),
            })
        });
        let mut next = || terms.next().expect("one per key");
        Ok(BuildTerms {
            c_temporary: next()?,
            c_call_setup: next()?,
            flash_data_wait: next()?,
            flash_refill: next()?,
            flash_fetch: next()?,
            build,
            fit,
        })
    }

    /// The file `from_toml_str` reads back: each term with its basis and
    /// source, then `[build]` and `[fit]` when present.
    pub fn to_toml(&self, header: &str) -> String {
        let mut out: String = header.lines().map(|l| format!("# {l}\n")).collect();
        for t in self.all() {
            let field = if t.key == "flash_fetch" {
                "percent"
            } else {
                "cycles"
            };
            out.push_str(&format!(
                "\n[{}]\n{field} = {}\nbasis = {}\nsource = {}\n",
                t.key,
                t.amount,
                toml::Value::from(t.basis.name()),
                toml::Value::from(t.source.as_str())
            ));
        }
        let mut extra = toml::Table::new();
        if let Some(b) = &self.build {
            extra.insert("build".into(), toml::Value::try_from(b).expect("flags"));
        }
        if let Some(f) = &self.fit {
            extra.insert("fit".into(), toml::Value::try_from(f).expect("note"));
        }
        if !extra.is_empty() {
            out.push('\n');
            out.push_str(&toml::to_string(&extra).expect("tables serialise"));
        }
        out
    }

    /// Every term, in file order.
    pub fn all(&self) -> [&Term; 5] {
        [
            &self.c_temporary,
            &self.c_call_setup,
            &self.flash_data_wait,
            &self.flash_refill,
            &self.flash_fetch,
        ]
    }
}

/// Removes and reads the section `[key]` of `table`, if present.
fn section<T: serde::de::DeserializeOwned>(
    table: &mut toml::Table,
    key: &str,
    file: &Path,
) -> Result<Option<T>, ConfigError> {
    table
        .remove(key)
        .map(|v| {
            v.try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    file: file.to_path_buf(),
                    message: format!("[{key}]: {}", e.to_string().trim_end()),
                })
        })
        .transpose()
}

/// Which build terms apply. [`Build::FIRMWARE`] (none) is the cost table as
/// it stands; [`Build::THESIS_C`] is all of them. In a file (`[build]` of a
/// measurement or fitted build-terms file) every flag must be given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Build {
    /// Matrix rows as a generic C loop: every entry multiplied, zeros
    /// included, with a loop back-edge per entry.
    pub dense_rows: bool,
    /// Stack temporaries of compiled C ([`BuildTerms::c_temporary`]).
    pub c_temporaries: bool,
    /// Argument set-up of IQmath calls from C.
    pub c_calls: bool,
    /// Constant tables in flash.
    pub flash_data: bool,
    /// Code in flash: prefetch refills and linear-fetch stalls.
    pub flash_code: bool,
    /// kf5 rows in the direct form on θm and dv, positions wrapped as they
    /// grow (§6.2.3: "the software has to be able to deal with this when
    /// they wrap around"; §6.5.2 names the position difference as the later
    /// simplification): [`Optimisation::PositionDifference`] undone.
    pub direct_positions: bool,
    /// Divides where the thesis' equations divide: the correction "divided
    /// by 5" (§6.2.5) and R⁻¹ of (6.46): [`Optimisation::Reciprocals`] undone.
    pub divides: bool,
    /// The mass-corrected matrices (6.52–6.55) and 1/m_load (6.51)
    /// recomputed every 1 ms step. The thesis says the opposite: "just one
    /// multiplication is required for each entry in the matrices when the
    /// new mass is obtained" (§6.3.5), "this only has to be done once after
    /// each time the vehicle moves away from stationary" (§8.1). So it is
    /// not part of [`Build::THESIS`]; it is priced only to bound what an
    /// implementation that did it would cost.
    #[serde(default)]
    pub mass_correction_every_step: bool,
}

impl Build {
    pub const FIRMWARE: Build = Build {
        dense_rows: false,
        c_temporaries: false,
        c_calls: false,
        flash_data: false,
        flash_code: false,
        direct_positions: false,
        divides: false,
        mass_correction_every_step: false,
    };
    /// drivebench's algorithm compiled as the thesis' C build: every build
    /// term of `data/c28x_builds.toml`.
    pub const THESIS_C: Build = Build {
        dense_rows: true,
        c_temporaries: true,
        c_calls: true,
        flash_data: true,
        flash_code: true,
        direct_positions: false,
        divides: false,
        mass_correction_every_step: false,
    };
    /// The thesis-faithful variant: the thesis C build with the algorithm as
    /// the thesis writes it where it differs from drivebench's optimised
    /// firmware (see [`Build::direct_positions`], [`Build::divides`] and
    /// `crate::costs::thesis::READINGS`).
    pub const THESIS: Build = Build {
        direct_positions: true,
        divides: true,
        ..Build::THESIS_C
    };

    /// The builds `--build` names, with what each is.
    pub const NAMED: [(&'static str, Build, &'static str); 3] = [
        (
            "firmware",
            Build::FIRMWARE,
            "drivebench's firmware: sparse rows, inline IQmath, code and constants in 0-wait SARAM",
        ),
        (
            "thesis-c",
            Build::THESIS_C,
            "drivebench's algorithm as the thesis' C build: dense rows, compiled-C temporaries and calls, code and constants in flash",
        ),
        (
            "thesis",
            Build::THESIS,
            "thesis-faithful: the thesis-c build with direct-form positions (§6.2.3) and divides for 1/5 and R⁻¹ (§6.2.5, 6.46)",
        ),
    ];

    /// The builds `--build` names.
    pub fn parse(name: &str) -> Result<Build, String> {
        Build::NAMED
            .iter()
            .find(|(n, _, _)| *n == name)
            .map(|(_, b, _)| *b)
            .ok_or_else(|| {
                let known: Vec<&str> = Build::NAMED.iter().map(|(n, _, _)| *n).collect();
                format!("unknown build `{name}` (known: {})", known.join(", "))
            })
    }

    /// The name and description of a named build, if this is one.
    pub fn named(self) -> Option<(&'static str, &'static str)> {
        Build::NAMED
            .iter()
            .find(|(_, b, _)| *b == self)
            .map(|(n, _, d)| (*n, *d))
    }

    /// Whether `term` (a key of `data/c28x_builds.toml`) applies to this
    /// build.
    pub fn applies(self, term: &str) -> bool {
        match term {
            "c_temporary" => self.c_temporaries,
            "c_call_setup" => self.c_calls,
            "flash_data_wait" => self.flash_data,
            "flash_refill" | "flash_fetch" => self.flash_code,
            _ => false,
        }
    }

    /// From the firmware to the thesis build one term at a time: each step's
    /// name and the build with every term up to it.
    pub fn steps() -> [(&'static str, Build); 6] {
        let firmware = Build::FIRMWARE;
        let dense = Build {
            dense_rows: true,
            ..firmware
        };
        let temporaries = Build {
            c_temporaries: true,
            ..dense
        };
        let calls = Build {
            c_calls: true,
            ..temporaries
        };
        let data = Build {
            flash_data: true,
            ..calls
        };
        let code = Build {
            flash_code: true,
            ..data
        };
        [
            (
                "drivebench firmware (sparse rows, inline IQmath, SARAM)",
                firmware,
            ),
            ("+ dense matrix rows in C loops (zeros multiplied)", dense),
            ("+ compiled-C stack temporaries", temporaries),
            ("+ IQmath calls from C (argument set-up)", calls),
            ("+ constant tables in flash (3 wait states)", data),
            ("+ code in flash (prefetch refills, linear fetch)", code),
        ]
    }
}

impl Build {
    /// From the thesis-c build to the thesis-faithful variant one reading
    /// of the thesis' algorithm at a time (each cited in its name).
    pub fn readings() -> [(&'static str, Build); 4] {
        let direct = Build {
            direct_positions: true,
            ..Build::THESIS_C
        };
        [
            ("thesis-c build (the last step above)", Build::THESIS_C),
            (
                "+ direct-form positions, θm and dv wrapped (§6.2.3)",
                direct,
            ),
            (
                "+ divides: correction / 5 (§6.2.5), R⁻¹ (6.46)",
                Build::THESIS,
            ),
            (
                "bound, contradicted by §6.3.5/§8.1: mass matrices every 1 ms",
                Build {
                    mass_correction_every_step: true,
                    ..Build::THESIS
                },
            ),
        ]
    }
}

/// The thesis' optimisations of the firmware blocks (§6.2.5, §6.5.2) whose
/// saving the cost model can price by undoing them (the 4-state form is a
/// pipeline of its own, `kf4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Optimisation {
    /// Zero entries of A_d, B_d and K are left out of the code.
    SparseRows,
    /// kf5/kf6 rows on Δ = θm − dv instead of θm and dv.
    PositionDifference,
    /// 1/λ (6.46) and the 1/5 of the spread correction multiplied, not
    /// divided.
    Reciprocals,
}

impl Optimisation {
    pub const ALL: [Optimisation; 3] = [
        Optimisation::SparseRows,
        Optimisation::PositionDifference,
        Optimisation::Reciprocals,
    ];

    pub fn describe(self) -> &'static str {
        match self {
            Optimisation::SparseRows => "sparse rows (zero entries left out)",
            Optimisation::PositionDifference => "position-difference form (kf5/kf6 rows)",
            Optimisation::Reciprocals => "reciprocals for divides (1/λ, 1/5)",
        }
    }
}

/// Inline IQ operations (the stack-temporary term).
const INLINE: [Op; 7] = [
    Op::IqMpy,
    Op::Add,
    Op::Negate,
    Op::IqAbs,
    Op::IqSat,
    Op::QConvert,
    Op::IqMpyI32,
];
/// IQmath routines the C code calls.
const CALLED: [Op; 7] = [
    Op::IqDiv,
    Op::IqDivByZero,
    Op::IqRsmpy,
    Op::IqRsmpyLowQ,
    Op::IqRmpy,
    Op::IqSqrt,
    Op::IqMpyI32Int,
];
/// Discontinuities that refill the flash prefetch (the called routines
/// include their own LCR/LRETR).
const REFILLS: [(Op, u32); 11] = [
    (Op::BranchTaken, 1),
    (Op::Call, 1),
    (Op::Return, 1),
    (Op::LoopIteration, 1),
    (Op::IqDiv, 2),
    (Op::IqDivByZero, 2),
    (Op::IqRsmpy, 2),
    (Op::IqRsmpyLowQ, 2),
    (Op::IqRmpy, 2),
    (Op::IqSqrt, 2),
    (Op::IqMpyI32Int, 2),
];

impl CostTable {
    /// This table with `optimisation` undone, to price what it saves.
    pub fn without(&self, optimisation: Optimisation) -> CostTable {
        let mut p = self.pricing();
        match optimisation {
            Optimisation::SparseRows => p.dense_rows = true,
            Optimisation::PositionDifference => p.direct_positions = true,
            Optimisation::Reciprocals => p.divide_reciprocals = true,
        }
        self.with_pricing(*self.as_array(), p)
    }

    /// This table priced for `build`: the applicable terms of `terms` added
    /// to each operation's cycles.
    pub fn priced(&self, terms: &BuildTerms, build: Build) -> CostTable {
        let mut cycles = *self.as_array();
        for key in ADDITIVE {
            if build.applies(key) {
                let amount = terms.amount(key);
                for (c, w) in cycles.iter_mut().zip(additive_weights(key)) {
                    *c += w * amount;
                }
            }
        }
        if build.flash_code {
            for c in cycles.iter_mut() {
                *c += (*c * terms.flash_fetch.amount + 50) / 100;
            }
        }
        self.with_pricing(cycles, build.pricing(self.pricing()))
    }
}

/// The build terms that add whole cycles per operation (`flash_fetch`, the
/// other, stretches every operation by a percentage).
pub const ADDITIVE: [&str; 4] = [
    "c_temporary",
    "c_call_setup",
    "flash_data_wait",
    "flash_refill",
];

/// How many times an additive term is charged on each operation, indexed by
/// [`Op::index`]: priced cycles are the table's plus Σ amount × weight.
pub fn additive_weights(term: &str) -> [u32; Op::COUNT] {
    let mut w = [0u32; Op::COUNT];
    let mut set = |op: Op, n: u32| w[op.index()] += n;
    match term {
        "c_temporary" => INLINE.iter().for_each(|&op| set(op, 1)),
        "c_call_setup" => CALLED.iter().for_each(|&op| set(op, 1)),
        "flash_data_wait" => set(Op::IqMpy, 1),
        "flash_refill" => REFILLS.iter().for_each(|&(op, n)| set(op, n)),
        _ => {}
    }
    w
}

impl Build {
    /// The [`Pricing`] of this build on a table priced `base`.
    pub fn pricing(self, base: Pricing) -> Pricing {
        Pricing {
            dense_rows: self.dense_rows,
            direct_positions: base.direct_positions || self.direct_positions,
            divide_reciprocals: base.divide_reciprocals || self.divides,
            mass_correction_every_step: base.mass_correction_every_step
                || self.mass_correction_every_step,
        }
    }
}

impl BuildTerms {
    /// The size of the term `key`.
    pub fn amount(&self, key: &str) -> u32 {
        self.all()
            .iter()
            .find(|t| t.key == key)
            .map_or(0, |t| t.amount)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_terms_load_with_sources() {
        let t = BuildTerms::shipped();
        assert!(t.all().iter().all(|t| t.source.len() > 40));
        assert_eq!(t.flash_data_wait.amount, 3);
    }

    #[test]
    fn the_firmware_build_is_the_table_as_it_stands() {
        let costs = CostTable::shipped();
        let priced = costs.priced(&BuildTerms::shipped(), Build::FIRMWARE);
        assert_eq!(priced.as_array(), costs.as_array());
        assert_eq!(priced.pricing(), Pricing::default());
    }

    #[test]
    fn terms_add_where_they_apply() {
        let costs = CostTable::shipped();
        let terms = BuildTerms::shipped();
        let c = |b: Build, op: Op| costs.priced(&terms, b).cycles(op);
        let temps = Build {
            c_temporaries: true,
            ..Build::FIRMWARE
        };
        assert_eq!(c(temps, Op::IqMpy), costs.cycles(Op::IqMpy) + 2);
        assert_eq!(c(temps, Op::IqDiv), costs.cycles(Op::IqDiv));
        let calls = Build {
            c_calls: true,
            ..Build::FIRMWARE
        };
        assert_eq!(c(calls, Op::IqDiv), costs.cycles(Op::IqDiv) + 4);
        // code in flash: a taken branch refills (+3) and 11 % of 10 rounds to 1
        let flash = Build {
            flash_code: true,
            ..Build::FIRMWARE
        };
        assert_eq!(c(flash, Op::BranchTaken), 7 + 3 + 1);
        assert_eq!(c(flash, Op::Add), 1);
    }

    #[test]
    fn a_written_terms_file_reads_back_with_its_build_and_fit() {
        let mut t = BuildTerms::shipped();
        t.c_temporary.source = "fitted: 2.0 ± 0.1 from \"x\"".into();
        t.build = Some(Build::THESIS);
        t.fit = Some(FitNote {
            description: "C build".into(),
            measurements_file: "m.toml".into(),
            measurements: 12,
            loo_rms_cycles: Some(0.5),
            loo_rms_percent: None,
        });
        let text = t.to_toml("header\nlines");
        assert_eq!(
            BuildTerms::from_toml_str(&text, Path::new("f.toml")).unwrap(),
            t
        );
    }

    #[test]
    fn bad_terms_name_the_entry() {
        let bad = SHIPPED_BUILDS_TOML.replace("cycles = 3", "cycles = -3");
        let e = BuildTerms::from_toml_str(&bad, Path::new("b.toml")).unwrap_err();
        assert!(e.to_string().contains("flash_data_wait.cycles"), "{e}");
        let bad = format!(
            "{SHIPPED_BUILDS_TOML}\n[turbo]\ncycles = 1\nbasis = \"estimate\"\nsource = \"x\"\n"
        );
        let e = BuildTerms::from_toml_str(&bad, Path::new("b.toml")).unwrap_err();
        assert!(e.to_string().contains("turbo"), "{e}");
    }
}
