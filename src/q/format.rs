//! A Q format chosen at run time: its name, range and resolution, and the
//! offline conversion between real values and raw integers.

use std::fmt;

/// Why a value could not be put in a Q format.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QError {
    /// Q outside 1..=30.
    #[error("Q{0} is not an IQ format: Q must be between 1 and 30")]
    BadQ(u32),
    /// A format name that does not parse (`I14Q18`, `Q18` and `18` do).
    #[error("`{0}` is not a Q format (write it as I14Q18, Q18 or 18)")]
    BadName(String),
    /// NaN or infinity.
    #[error("{value} is not a finite number")]
    NotFinite { value: f64 },
    /// The value is outside the range of the format.
    #[error("{value} does not fit {format}: its range is {min} to {max}")]
    OutOfRange {
        value: f64,
        format: QFormat,
        min: f64,
        max: f64,
    },
}

/// A 32-bit IQ format with `q` fraction bits: `I{32-q}Q{q}` (the integer part
/// counts the sign bit, as the thesis writes I14Q18).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct QFormat {
    q: u32,
}

impl QFormat {
    /// A format, checked.
    pub fn new(q: u32) -> Result<QFormat, QError> {
        if (1..=30).contains(&q) {
            Ok(QFormat { q })
        } else {
            Err(QError::BadQ(q))
        }
    }

    /// For constants whose `q` was checked at compile time.
    pub(crate) const fn new_const(q: u32) -> QFormat {
        QFormat { q }
    }

    /// Parses `I14Q18`, `Q18`, `q18` or `18`.
    pub fn parse(name: &str) -> Result<QFormat, QError> {
        let bad = || QError::BadName(name.to_string());
        let s = name.trim();
        let digits = if let Some(i) = s.find(['Q', 'q']) {
            let (int_part, frac) = (&s[..i], &s[i + 1..]);
            let q: u32 = frac.parse().map_err(|_| bad())?;
            if !int_part.is_empty() {
                let int_bits: u32 = int_part
                    .strip_prefix(['I', 'i'])
                    .ok_or_else(bad)?
                    .parse()
                    .map_err(|_| bad())?;
                if int_bits + q != 32 {
                    return Err(bad());
                }
            }
            q
        } else {
            s.parse().map_err(|_| bad())?
        };
        QFormat::new(digits)
    }

    /// Fraction bits.
    pub const fn q(self) -> u32 {
        self.q
    }

    /// One LSB, 2^-q.
    pub fn resolution(self) -> f64 {
        (-(self.q as f64)).exp2()
    }

    /// The most negative value, −2^(31−q).
    pub fn min_value(self) -> f64 {
        self.to_f64(i32::MIN)
    }

    /// The most positive value, 2^(31−q) − 2^−q.
    pub fn max_value(self) -> f64 {
        self.to_f64(i32::MAX)
    }

    /// The real value of a raw integer in this format.
    pub fn to_f64(self, raw: i32) -> f64 {
        raw as f64 * self.resolution()
    }

    /// The raw integer nearest `x` (ties to even, like `fixed`'s
    /// `from_num`); an error when `x` is not finite or the rounded value does
    /// not fit 32 bits.
    pub fn quantize(self, x: f64) -> Result<i32, QError> {
        if !x.is_finite() {
            return Err(QError::NotFinite { value: x });
        }
        let scaled = (x * (self.q as f64).exp2()).round_ties_even();
        if scaled < i32::MIN as f64 || scaled > i32::MAX as f64 {
            return Err(QError::OutOfRange {
                value: x,
                format: self,
                min: self.min_value(),
                max: self.max_value(),
            });
        }
        Ok(scaled as i32)
    }
}

impl fmt::Display for QFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "I{}Q{}", 32 - self.q, self.q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print() {
        assert_eq!(QFormat::parse("I14Q18").unwrap().q(), 18);
        assert_eq!(QFormat::parse("Q23").unwrap().to_string(), "I9Q23");
        assert_eq!(QFormat::parse("16").unwrap().to_string(), "I16Q16");
        assert!(QFormat::parse("I15Q18").is_err());
        assert!(QFormat::parse("Q31").is_err());
        assert!(QFormat::parse("Q0").is_err());
        assert!(QFormat::parse("fast").is_err());
    }

    #[test]
    fn range_and_resolution_of_the_thesis_formats() {
        let kf = QFormat::parse("I14Q18").unwrap();
        assert_eq!(kf.min_value(), -8192.0);
        assert!((kf.resolution() - 3.815e-6).abs() < 1e-9);
        assert_eq!(kf.max_value(), 8192.0 - kf.resolution());
        let rls = QFormat::parse("I9Q23").unwrap();
        assert_eq!(rls.min_value(), -256.0);
    }

    #[test]
    fn quantize_rounds_to_nearest_and_refuses_what_does_not_fit() {
        let f = QFormat::new(18).unwrap();
        assert_eq!(f.quantize(1.5).unwrap(), 393216);
        assert_eq!(f.quantize(-1.5).unwrap(), -393216);
        // 0.4 LSB rounds down, 0.6 LSB rounds up, a tie goes to even
        assert_eq!(f.quantize(0.4 * f.resolution()).unwrap(), 0);
        assert_eq!(f.quantize(0.6 * f.resolution()).unwrap(), 1);
        assert_eq!(f.quantize(2.5 * f.resolution()).unwrap(), 2);
        assert_eq!(f.quantize(-8192.0).unwrap(), i32::MIN);
        assert!(matches!(f.quantize(8192.0), Err(QError::OutOfRange { .. })));
        assert!(matches!(
            f.quantize(f64::NAN),
            Err(QError::NotFinite { .. })
        ));
    }
}
