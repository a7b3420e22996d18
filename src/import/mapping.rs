//! The mapping file of an import (`docs/import.md`): which column or CAN
//! signal of a vehicle log is the time, the torque demand, the Hall speed
//! and position, and any extra channel, with units and scale; and the
//! policies (jitter, gaps, missing Hall samples).

use serde::Deserialize;

/// What a log's samples are read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Csv,
    Candump,
}

/// The mapping file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    pub log: Log,
    pub time: Time,
    pub torque: Source,
    pub hall: Hall,
    #[serde(default)]
    pub extra: Vec<Extra>,
    #[serde(default)]
    pub policy: Policy,
}

/// The log as a whole.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Log {
    pub format: Format,
    /// The logging grid: the period the logger samples at, µs.
    pub period_us: u32,
    /// candump: the DBC message (by name) every mapped signal comes from.
    pub message: Option<String>,
    /// CSV: the field delimiter (default `,`).
    pub delimiter: Option<char>,
}

/// Where the time of a sample comes from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    /// CSV: the time column.
    pub column: Option<String>,
    /// candump: a signal of the message (a CPU timestamp); without it, the
    /// candump receive timestamp.
    pub signal: Option<String>,
    /// `s`, `ms`, `us` or `ns` (candump receive time: `s`).
    #[serde(default = "default_time_unit")]
    pub unit: String,
    /// The time of t = 0 in `unit`, or `"first"` (the first sample).
    #[serde(default)]
    pub epoch: Epoch,
    /// The counter wraps at this value (in `unit`): unwrapped.
    pub wrap: Option<f64>,
}

fn default_time_unit() -> String {
    "s".into()
}

/// t = 0 of the log.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Epoch {
    /// The first sample's time.
    #[default]
    First,
    /// This time, in the time unit.
    At(String),
}

impl<'de> Deserialize<'de> for Epoch {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            S(String),
            I(i64),
            F(f64),
        }
        match Raw::deserialize(d)? {
            Raw::S(s) if s == "first" => Ok(Epoch::First),
            Raw::S(s) => Err(serde::de::Error::custom(format!(
                "epoch `{s}`: use \"first\" or a number in the time unit"
            ))),
            Raw::I(i) => Ok(Epoch::At(i.to_string())),
            Raw::F(f) => Ok(Epoch::At(format!("{f}"))),
        }
    }
}

/// One value of a sample: a CSV column or a CAN signal, with its unit and
/// an optional scale (value = raw × scale, then the unit's conversion).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Source {
    pub column: Option<String>,
    pub signal: Option<String>,
    pub unit: String,
    #[serde(default = "one")]
    pub scale: f64,
    /// A counter that wraps at this raw value: unwrapped.
    pub wrap: Option<f64>,
}

fn one() -> f64 {
    1.0
}

/// The Hall sensor: speed, and the edges as a per-sample count or a
/// cumulative position counter.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hall {
    pub speed: Source,
    pub edges: Option<Source>,
    pub position: Option<Source>,
}

/// An optional channel field from the log.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extra {
    pub topic: String,
    pub field: String,
    #[serde(flatten)]
    pub source: Source,
}

/// What a Hall window gets when the log has no sample at its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MissingHall {
    /// No edge: the last speed with `edges = 0`, as the firmware would see
    /// a window without an edge (its stale-window bound).
    Stale,
    /// The previous window repeated, edges and all.
    Hold,
}

/// The limits of the import.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Policy {
    /// A sample's time may be off the logging grid by at most this, µs.
    #[serde(default = "default_jitter")]
    pub jitter_tolerance_us: u32,
    /// A gap between two samples over this is an error, ms.
    #[serde(default = "default_gap")]
    pub max_gap_ms: u32,
    #[serde(default = "default_missing")]
    pub missing_hall: MissingHall,
}

/// The largest `policy.max_gap_ms` a mapping may set, ms.
pub const MAX_GAP_LIMIT_MS: u32 = 10_000;

fn default_jitter() -> u32 {
    250
}
fn default_gap() -> u32 {
    50
}
fn default_missing() -> MissingHall {
    MissingHall::Stale
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            jitter_tolerance_us: default_jitter(),
            max_gap_ms: default_gap(),
            missing_hall: default_missing(),
        }
    }
}

/// Nanoseconds per time unit.
pub fn time_unit_ns(unit: &str) -> Option<i64> {
    match unit {
        "s" => Some(1_000_000_000),
        "ms" => Some(1_000_000),
        "us" | "µs" => Some(1_000),
        "ns" => Some(1),
        _ => None,
    }
}

/// The factor from a log unit to a recording field's unit, if the two are
/// the same quantity.
pub fn unit_factor(from: &str, to: &str) -> Option<f64> {
    if from == to {
        return Some(1.0);
    }
    let f = match (from, to) {
        ("mNm", "Nm") => 1e-3,
        ("rad/s", "rpm") => 60.0 / std::f64::consts::TAU,
        ("rps", "rpm") => 60.0,
        ("km/h", "m/s") => 1.0 / 3.6,
        ("g", "m/s^2") | ("g", "m/s²") => crate::vehicle::G,
        ("m/s2", "m/s^2") | ("m/s2", "m/s²") | ("m/s^2", "m/s²") | ("m/s²", "m/s^2") => 1.0,
        ("count", "edges") | ("count", "counts") | ("bool", "") | ("flag", "") => 1.0,
        _ => return None,
    };
    Some(f)
}

/// What a source names in the log, for messages.
impl Source {
    pub fn name(&self) -> String {
        match (&self.column, &self.signal) {
            (Some(c), _) => format!("column `{c}`"),
            (None, Some(s)) => format!("signal `{s}`"),
            (None, None) => "(nothing)".into(),
        }
    }
}

impl Mapping {
    /// Parses and checks a mapping file's text (`file` labels errors).
    pub fn parse(text: &str, file: &str) -> Result<Mapping, String> {
        let m: Mapping = toml::from_str(text).map_err(|e| format!("{file}: {e}"))?;
        m.validate().map_err(|e| format!("{file}: {e}"))?;
        Ok(m)
    }

    fn validate(&self) -> Result<(), String> {
        let p = self.log.period_us;
        if p == 0 || !(5000u32.is_multiple_of(p) || p.is_multiple_of(5000)) {
            return Err(format!(
                "log.period_us = {p}: the 5 ms Hall windows must fall on the logging grid \
                 (a period that divides 5000 µs or is a multiple of it)"
            ));
        }
        if time_unit_ns(&self.time.unit).is_none() {
            return Err(format!(
                "time.unit `{}`: use s, ms, us or ns",
                self.time.unit
            ));
        }
        if u64::from(self.policy.jitter_tolerance_us) * 2 >= u64::from(p) {
            return Err(format!(
                "policy.jitter_tolerance_us = {} is not under half the logging period ({p} µs): \
                 a sample could snap to either of two grid slots",
                self.policy.jitter_tolerance_us
            ));
        }
        if self.policy.max_gap_ms == 0 || self.policy.max_gap_ms > MAX_GAP_LIMIT_MS {
            return Err(format!(
                "policy.max_gap_ms = {}: use 1 to {MAX_GAP_LIMIT_MS} (a longer silence is not a dropout: split the log)",
                self.policy.max_gap_ms
            ));
        }
        let csv = self.log.format == Format::Csv;
        let check = |what: &str, s: &Source| -> Result<(), String> {
            match (csv, &s.column, &s.signal) {
                (true, Some(_), None) | (false, None, Some(_)) => {}
                (true, ..) => return Err(format!("{what}: a CSV log needs `column = \"…\"`")),
                (false, ..) => return Err(format!("{what}: a candump log needs `signal = \"…\"`")),
            }
            if !s.scale.is_finite() || s.scale == 0.0 {
                return Err(format!(
                    "{what}: scale {} is not a finite non-zero number",
                    s.scale
                ));
            }
            if let Some(w) = s.wrap {
                if !(w.is_finite() && w > 0.0) {
                    return Err(format!("{what}: wrap {w} is not a positive number"));
                }
            }
            Ok(())
        };
        match (csv, &self.time.column, &self.time.signal) {
            (true, Some(_), None) | (false, None, _) => {}
            (true, ..) => return Err("time: a CSV log needs `column = \"…\"`".into()),
            (false, Some(_), _) => {
                return Err("time: a candump log has no columns: `signal = \"…\"` or nothing (the receive time)".into())
            }
        }
        if !csv && self.log.message.is_none() {
            return Err("log.message: a candump log needs the DBC message's name".into());
        }
        if let Some(w) = self.time.wrap {
            if !(w.is_finite() && w > 0.0) {
                return Err(format!("time.wrap {w} is not a positive number"));
            }
        }
        check("torque", &self.torque)?;
        unit_factor(&self.torque.unit, "Nm").ok_or_else(|| {
            format!(
                "torque: unit `{}` is not a torque (Nm, mNm)",
                self.torque.unit
            )
        })?;
        check("hall.speed", &self.hall.speed)?;
        unit_factor(&self.hall.speed.unit, "rpm").ok_or_else(|| {
            format!(
                "hall.speed: unit `{}` is not a speed (rpm, rad/s, rps)",
                self.hall.speed.unit
            )
        })?;
        if self.hall.edges.is_none() && self.hall.position.is_none() {
            return Err(
                "hall: needs `edges` (a count per sample) or `position` (an edge counter): \
                        without them a window with no edge cannot be told from one with"
                    .into(),
            );
        }
        for (what, s) in [
            ("hall.edges", &self.hall.edges),
            ("hall.position", &self.hall.position),
        ] {
            if let Some(s) = s {
                check(what, s)?;
                unit_factor(&s.unit, "edges").ok_or_else(|| {
                    format!("{what}: unit `{}` is not a count (count, edges)", s.unit)
                })?;
            }
        }
        for (i, x) in self.extra.iter().enumerate() {
            let what = format!("extra[{i}] ({} {})", x.topic, x.field);
            check(&what, &x.source)?;
            let spec = crate::recording::schema::spec(&x.topic)
                .ok_or_else(|| format!("{what}: `{}` is not a drivebench topic", x.topic))?;
            if spec.required {
                return Err(format!(
                    "{what}: {} comes from torque/hall, not from an extra",
                    x.topic
                ));
            }
            let f = spec
                .fields
                .iter()
                .find(|f| f.name == x.field)
                .ok_or_else(|| format!("{what}: {} has no field `{}`", x.topic, x.field))?;
            let to = f.unit;
            unit_factor(&x.source.unit, to).ok_or_else(|| {
                format!(
                    "{what}: unit `{}` does not convert to the field's `{to}`",
                    x.source.unit
                )
            })?;
        }
        Ok(())
    }
}
