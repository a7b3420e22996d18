//! The state frame of a 1 ms tick: every estimator state as the firmware
//! holds it, each field named, with its Q format and unit, so golden files
//! and reports can label it (`v_v`, I14Q18, rpm).

/// How a field's raw value is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// An IQ number with this many fraction bits.
    Q(u32),
    /// A counter.
    Count,
    /// A 0/1 flag or a small enumeration (mode).
    Flag,
}

/// One field of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Field {
    pub name: &'static str,
    pub format: Format,
    pub unit: &'static str,
    pub doc: &'static str,
}

impl Field {
    pub const fn q(name: &'static str, q: u32, unit: &'static str, doc: &'static str) -> Field {
        Field {
            name,
            format: Format::Q(q),
            unit,
            doc,
        }
    }
    pub const fn count(name: &'static str, doc: &'static str) -> Field {
        Field {
            name,
            format: Format::Count,
            unit: "",
            doc,
        }
    }
    pub const fn flag(name: &'static str, doc: &'static str) -> Field {
        Field {
            name,
            format: Format::Flag,
            unit: "",
            doc,
        }
    }

    /// The format as people write it (`I14Q18`, `count`, `flag`).
    pub fn format_name(&self) -> String {
        match self.format {
            Format::Q(q) => format!("I{}Q{}", 32 - q, q),
            Format::Count => "count".into(),
            Format::Flag => "flag".into(),
        }
    }
}
