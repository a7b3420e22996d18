//! IQ fixed-point numbers with TI C28x IQmath semantics: the number system of
//! the firmware world.
//!
//! An [`Iq<Q>`] is a 32-bit two's-complement integer read as `raw / 2^Q`
//! (TI's `_iqQ`). The format is part of the type, so `Iq<18> + Iq<23>` does
//! not compile: formats meet only through an explicit [`Iq::convert`].
//!
//! Arithmetic follows IQmath, not Rust: `_IQmpy` truncates toward −∞ and
//! wraps, `_IQrsmpy` rounds and saturates, `_IQdiv` saturates, add and
//! subtract wrap like the 32-bit ACC. Every operation returns an [`Outcome`]
//! carrying the [`Event`] it raised (wrap, saturation, domain), which the
//! firmware's [`Cpu`](crate::cpu::Cpu) counts and attributes to the block that
//! ran it: overflow is never silent.
//!
//! ```
//! use drivebench::q::{Iq, I14Q18};
//! let a = I14Q18::from_f64(1.5).unwrap();
//! assert_eq!(a.raw(), 393216);
//! let b = I14Q18::from_f64(-0.25).unwrap();
//! assert_eq!(a.mpy(b).value.to_f64(), -0.375);
//! // 8191 × 2 does not fit I14Q18: the product wraps, and says so
//! let big = I14Q18::from_f64(8191.0).unwrap();
//! let two = I14Q18::from_f64(2.0).unwrap();
//! assert!(big.mpy(two).event.is_some());
//! assert_eq!(big.rsmpy(two).value, I14Q18::MAX);
//! ```

mod format;
pub mod raw;

pub use format::{QError, QFormat};

/// What an operation did besides producing its value.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Event {
    /// The true result did not fit 32 bits and wrapped (two's complement).
    Wrap,
    /// The result was clamped to a limit (`_IQrsmpy`, `_IQdiv`, `_IQsat`).
    Saturate,
    /// The input was outside the function's domain (`_IQsqrt` of a negative).
    Domain,
}

impl Event {
    /// All events, in index order.
    pub const ALL: [Event; 3] = [Event::Wrap, Event::Saturate, Event::Domain];
    /// Number of event kinds.
    pub const COUNT: usize = 3;

    /// Dense index for counter arrays.
    #[inline(always)]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name, as in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Event::Wrap => "wrap",
            Event::Saturate => "saturate",
            Event::Domain => "domain",
        }
    }
}

/// The value an operation produced and the event it raised, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use = "an IQ operation's event must be recorded or explicitly ignored"]
pub struct Outcome<T> {
    pub value: T,
    pub event: Option<Event>,
}

impl<T> Outcome<T> {
    /// The value, dropping the event. For host code and tests only: the
    /// firmware records events through [`Cpu`](crate::cpu::Cpu).
    #[inline(always)]
    pub fn ignore_event(self) -> T {
        self.value
    }
}

/// A 32-bit IQ number with `Q` fraction bits, `1 <= Q <= 30` (TI's `_iqQ`).
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[repr(transparent)]
pub struct Iq<const Q: u32>(i32);

/// The default IQmath format, I16Q16 (range ±32768).
pub type I16Q16 = Iq<16>;
/// The Kalman filters' format (§6.2.3): range ±8192, LSB 3.815e-6.
pub type I14Q18 = Iq<18>;
/// The RLS mass estimator's format (§6.3.2): range ±256.
pub type I9Q23 = Iq<23>;
/// I2Q30: range ±2, for coefficients below one.
pub type I2Q30 = Iq<30>;

// `add`, `sub`, `neg` and `div` return an `Outcome` carrying the event; the
// std operator traits would have to drop it, so they are deliberately not
// implemented.
#[allow(clippy::should_implement_trait)]
impl<const Q: u32> Iq<Q> {
    /// Rejects formats outside 1..=30 at compile time.
    const FORMAT_OK: () = assert!(Q >= 1 && Q <= 30, "IQ formats are Q1..=Q30");

    /// The format as a run-time value.
    pub const FORMAT: QFormat = QFormat::new_const(Q);
    /// Largest value, `0x7FFFFFFF`.
    pub const MAX: Self = Self::from_raw(i32::MAX);
    /// Smallest value, `0x80000000`.
    pub const MIN: Self = Self::from_raw(i32::MIN);
    /// Zero.
    pub const ZERO: Self = Self::from_raw(0);
    /// One LSB, 2^-Q.
    pub const LSB: Self = Self::from_raw(1);
    /// One, `1 << Q`.
    pub const ONE: Self = Self::from_raw(1 << Q);

    /// From the raw integer (the bits the DSP holds).
    #[inline(always)]
    pub const fn from_raw(raw: i32) -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::FORMAT_OK;
        Iq(raw)
    }

    /// The raw integer.
    #[inline(always)]
    pub const fn raw(self) -> i32 {
        self.0
    }

    /// The integer `n` in this format (`n << Q`); an error when `n` does not
    /// fit. Offline use.
    pub fn from_int(n: i32) -> Result<Self, QError> {
        Self::FORMAT.quantize(n as f64).map(Self::from_raw)
    }

    /// Offline conversion from f64: round to nearest (ties to even, as the
    /// `fixed` crate does), an error when the value does not fit. Never in the
    /// firmware world: the DSP has no FPU and every constant is converted
    /// before it is loaded.
    pub fn from_f64(x: f64) -> Result<Self, QError> {
        Self::FORMAT.quantize(x).map(Self::from_raw)
    }

    /// The real value represented, `raw / 2^Q`. Host side only.
    pub fn to_f64(self) -> f64 {
        Self::FORMAT.to_f64(self.0)
    }

    /// `self + rhs`, wrapping (event on wrap).
    #[inline(always)]
    pub fn add(self, rhs: Self) -> Outcome<Self> {
        Self::out(raw::add(self.0, rhs.0))
    }

    /// `self - rhs`, wrapping (event on wrap).
    #[inline(always)]
    pub fn sub(self, rhs: Self) -> Outcome<Self> {
        Self::out(raw::sub(self.0, rhs.0))
    }

    /// `-self`, wrapping for `MIN`.
    #[inline(always)]
    pub fn neg(self) -> Outcome<Self> {
        Self::out(raw::neg(self.0))
    }

    /// Modular addition where wrapping is the intent (an angle or position
    /// counter that is meant to wrap): no event.
    #[inline(always)]
    pub fn wrapping_add(self, rhs: Self) -> Self {
        Iq(self.0.wrapping_add(rhs.0))
    }

    /// Modular subtraction where wrapping is the intent: no event. The
    /// difference of two wrapped positions is right whenever the true
    /// difference is within range.
    #[inline(always)]
    pub fn wrapping_sub(self, rhs: Self) -> Self {
        Iq(self.0.wrapping_sub(rhs.0))
    }

    /// `_IQmpy`: truncating multiply, wraps on overflow.
    #[inline(always)]
    pub fn mpy(self, rhs: Self) -> Outcome<Self> {
        Self::out(raw::mpy(self.0, rhs.0, Q))
    }

    /// `_IQmpyIQX`: times a number in another format `B`, the product in
    /// format `R` (`Q + B >= R`); truncating, wraps on overflow.
    #[inline(always)]
    pub fn mpy_iqx<const B: u32, const R: u32>(self, rhs: Iq<B>) -> Outcome<Iq<R>> {
        let (v, event) = raw::mpy_iqx(self.0, Q, rhs.raw(), B, R);
        Outcome {
            value: Iq::<R>::from_raw(v),
            event,
        }
    }

    /// `_IQrmpy`: rounded multiply, wraps on overflow.
    #[inline(always)]
    pub fn rmpy(self, rhs: Self) -> Outcome<Self> {
        Self::out(raw::rmpy(self.0, rhs.0, Q))
    }

    /// `_IQNrmpy` with N = `Q + B − R`: times a number in another format
    /// `B`, rounded to nearest into format `R` (`Q + B > R`); wraps on
    /// overflow.
    #[inline(always)]
    pub fn rmpy_iqx<const B: u32, const R: u32>(self, rhs: Iq<B>) -> Outcome<Iq<R>> {
        let (v, event) = raw::rmpy_iqx(self.0, Q, rhs.raw(), B, R);
        Outcome {
            value: Iq::<R>::from_raw(v),
            event,
        }
    }

    /// `_IQrsmpy`: rounded, saturated multiply.
    #[inline(always)]
    pub fn rsmpy(self, rhs: Self) -> Outcome<Self> {
        Self::out(raw::rsmpy(self.0, rhs.0, Q))
    }

    /// `_IQdiv`: rounded, saturated divide; `x / 0` gives `MAX`.
    #[inline(always)]
    pub fn div(self, den: Self) -> Outcome<Self> {
        Self::out(raw::div(self.0, den.0, Q))
    }

    /// `_IQsqrt`: rounded square root; 0 for inputs ≤ 0.
    #[inline(always)]
    pub fn sqrt(self) -> Outcome<Self> {
        Self::out(raw::sqrt(self.0, Q))
    }

    /// `_IQmpyI32`: times a plain integer, same format, wraps.
    #[inline(always)]
    pub fn mpy_i32(self, n: i32) -> Outcome<Self> {
        Self::out(raw::mpy_i32(self.0, n))
    }

    /// `_IQmpyI32int`: integer part of `self × n`, saturated.
    #[inline(always)]
    pub fn mpy_i32_int(self, n: i32) -> Outcome<i32> {
        let (value, event) = raw::mpy_i32_int(self.0, n, Q);
        Outcome { value, event }
    }

    /// `_IQtoIQN` / `_IQNtoIQ`: to another format; gaining fraction bits
    /// shifts left and can wrap, losing them truncates toward −∞.
    #[inline(always)]
    pub fn convert<const P: u32>(self) -> Outcome<Iq<P>> {
        let (v, event) = raw::convert(self.0, Q, P);
        Outcome {
            value: Iq::<P>::from_raw(v),
            event,
        }
    }

    /// `_IQsat(self, pos, neg)`: clamps into `[neg, pos]`.
    #[inline(always)]
    pub fn sat(self, pos: Self, neg: Self) -> Outcome<Self> {
        Self::out(raw::sat(self.0, pos.0, neg.0))
    }

    /// `_IQabs`: absolute value; `|MIN|` wraps to `MIN`.
    #[inline(always)]
    pub fn abs(self) -> Outcome<Self> {
        Self::out(raw::abs(self.0))
    }

    #[inline(always)]
    fn out((v, event): raw::Raw) -> Outcome<Self> {
        Outcome {
            value: Iq(v),
            event,
        }
    }
}

impl<const Q: u32> core::fmt::Debug for Iq<Q> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Iq<{Q}>({} = {:#010x})", self.0, self.0 as u32)
    }
}

/// Interoperation with the `fixed` crate, whose `FixedI32<Frac>` has the same
/// bits and whose multiply also truncates toward −∞.
macro_rules! fixed_interop {
    ($($q:literal => $frac:ident),* $(,)?) => {$(
        impl From<Iq<$q>> for fixed::FixedI32<fixed::types::extra::$frac> {
            #[inline(always)]
            fn from(x: Iq<$q>) -> Self {
                Self::from_bits(x.raw())
            }
        }
        impl From<fixed::FixedI32<fixed::types::extra::$frac>> for Iq<$q> {
            #[inline(always)]
            fn from(x: fixed::FixedI32<fixed::types::extra::$frac>) -> Self {
                Iq::from_raw(x.to_bits())
            }
        }
    )*};
}

fixed_interop!(
    1 => U1, 2 => U2, 3 => U3, 4 => U4, 5 => U5, 6 => U6, 7 => U7, 8 => U8, 9 => U9, 10 => U10,
    11 => U11, 12 => U12, 13 => U13, 14 => U14, 15 => U15, 16 => U16, 17 => U17, 18 => U18,
    19 => U19, 20 => U20, 21 => U21, 22 => U22, 23 => U23, 24 => U24, 25 => U25, 26 => U26,
    27 => U27, 28 => U28, 29 => U29, 30 => U30,
);
