//! What a firmware block declares about itself, in its own file: the
//! constants it loads from a calibration (entry name, shape, Q format, the
//! thesis equation it implements), the frame fields it shows (name, format,
//! unit), the task rates it runs on and the ledger blocks it charges.
//!
//! Everything that lists those elsewhere is derived from the declarations:
//! a pipeline is a list of blocks ([`PipelineKind::blocks`]); the
//! calibration entries of a model are the constants of the blocks its
//! pipelines run (`entries::entries_of`, `design::build::entries`); the loader
//! looks each constant up through its declaration (`crate::calibration::loader`); a
//! pipeline's frame fields, and so the snapshot and trace column order, are
//! the filter's states followed by its blocks' fields in block order.
//!
//! [`PipelineKind::blocks`]: super::pipeline::PipelineKind::blocks

use super::frame::Field;
use crate::cpu::Task;
use crate::q::QFormat;

/// The shape of a constant, in the sizes of the filter it runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Shape {
    /// One number.
    Scalar,
    /// N × T: a prediction, or its Jacobian, in the filter's row form
    /// (`firmware::kf`).
    Rows,
    /// N × M: a gain, or its Jacobian, on the measured outputs.
    Gain,
    /// A whole number (a count of samples or steps), no Q format.
    Count,
}

impl Shape {
    /// (rows, columns) for a filter of `(n, t, m)` states, prediction
    /// terms and outputs (`Filter::sizes`); `None` for a scalar or a count.
    pub const fn dims(self, (n, t, m): (usize, usize, usize)) -> Option<(usize, usize)> {
        match self {
            Shape::Rows => Some((n, t)),
            Shape::Gain => Some((n, m)),
            Shape::Scalar | Shape::Count => None,
        }
    }
}

/// One constant a block loads: the calibration entry that holds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Constant {
    /// The calibration entry's dotted name (`kf.gain.k`): its section, then
    /// its path in the section.
    pub entry: &'static str,
    pub shape: Shape,
    /// The one format the firmware holds it in (ignored for a count); a
    /// calibration that declares another is refused by the loader.
    pub format: QFormat,
    /// The thesis equation or section it implements (`(6.37)`).
    pub equation: &'static str,
}

impl Constant {
    pub const fn scalar(entry: &'static str, format: QFormat, equation: &'static str) -> Self {
        Constant {
            entry,
            shape: Shape::Scalar,
            format,
            equation,
        }
    }
    pub const fn rows(entry: &'static str, format: QFormat, equation: &'static str) -> Self {
        Constant {
            entry,
            shape: Shape::Rows,
            format,
            equation,
        }
    }
    pub const fn gain(entry: &'static str, format: QFormat, equation: &'static str) -> Self {
        Constant {
            entry,
            shape: Shape::Gain,
            format,
            equation,
        }
    }
    pub const fn count(entry: &'static str, equation: &'static str) -> Self {
        Constant {
            entry,
            shape: Shape::Count,
            format: QFormat::new_const(0),
            equation,
        }
    }

    /// The calibration section that holds it (`kf` of `kf.gain.k`).
    pub fn section(&self) -> &'static str {
        self.entry.split('.').next().unwrap_or(self.entry)
    }

    /// Whether it is a quantised entry (raw integers in a Q format), not a
    /// count.
    pub const fn is_quantised(&self) -> bool {
        !matches!(self.shape, Shape::Count)
    }
}

/// A firmware block's declaration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block {
    /// Its name (`kf`, `rls`).
    pub name: &'static str,
    /// What it implements, with the thesis section.
    pub doc: &'static str,
    /// The tasks it runs on.
    pub rates: &'static [Task],
    /// The ledger blocks it charges its cycles to (`ar.register_block`).
    pub ledger: &'static [&'static str],
    /// The constants it loads, in calibration order within their sections.
    pub constants: &'static [Constant],
    /// Its frame fields, in frame order: its own and those of the blocks it
    /// runs inside it (`parts`), where its frame shows them.
    pub fields: &'static [&'static [Field]],
    /// The blocks it runs inside it (the KF runs the stiction input): their
    /// constants and ledger blocks are part of it.
    pub parts: &'static [&'static Block],
}

impl Block {
    /// Its constants and its parts', depth first.
    pub fn all_constants(&self) -> Vec<&'static Constant> {
        let mut out: Vec<&'static Constant> = self.constants.iter().collect();
        for p in self.parts {
            out.extend(p.all_constants());
        }
        out
    }

    /// Its ledger blocks and its parts', depth first.
    pub fn all_ledger(&self) -> Vec<&'static str> {
        let mut out: Vec<&'static str> = self.ledger.to_vec();
        for p in self.parts {
            out.extend(p.all_ledger());
        }
        out
    }

    /// Its frame fields, in frame order.
    pub fn frame_fields(&self) -> impl Iterator<Item = &'static Field> {
        self.fields.iter().flat_map(|f| f.iter())
    }

    /// The declaration of constant `entry`, if it loads it.
    pub fn constant(&self, entry: &str) -> Option<&'static Constant> {
        self.all_constants().into_iter().find(|c| c.entry == entry)
    }
}

/// The calibration's sections in file order (the order of
/// `design::calibration::Calibration`'s fields): the entries of a
/// calibration are ordered by section, then as their blocks declare them.
pub const SECTIONS: &[&str] = &[
    "backlash_switch",
    "stiction",
    "kf",
    "traction",
    "mass_correction",
    "rls",
];

fn section_rank(c: &Constant) -> usize {
    SECTIONS
        .iter()
        .position(|s| *s == c.section())
        .unwrap_or(SECTIONS.len())
}

/// Orders constants as the calibration holds them (by [`SECTIONS`], then
/// in declaration order) and drops repeats.
pub(crate) fn in_calibration_order<'a>(
    constants: impl IntoIterator<Item = &'a &'static Constant>,
) -> Vec<&'static Constant> {
    let mut out: Vec<&'static Constant> = Vec::new();
    for c in constants {
        if !out.iter().any(|o| o.entry == c.entry) {
            out.push(c);
        }
    }
    out.sort_by_key(|c| section_rank(c));
    out
}
