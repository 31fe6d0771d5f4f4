//! The range of every number a user gives: a [`Real`] or [`Whole`] range with the name of
//! what it measures, so that the CLI's option parsers and the Python package's argument
//! checks refuse the same values with the same words. Values outside a range would panic,
//! allocate without bound, loop for ages or give meaningless numbers further down.
//!
//! The ranges of quantities that several front ends take live here; a range only one
//! command needs is defined beside its option with the same types. Named values (a scene
//! layout, a weighting) are read the same way through [`Choice`].
#![warn(clippy::unwrap_used, clippy::expect_used)]

mod choice;
pub mod text;

use std::fmt;

pub use choice::{parse_choice, write_choice, Choice, UnknownChoice};

/// A value outside its range, or text that is not a number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{given} is not {what} in {range}")]
pub struct OutOfRange {
    /// The value as given (never a rounded or overflowed form of it).
    pub given: String,
    pub what: &'static str,
    pub range: String,
}

pub type Result<T> = std::result::Result<T, OutOfRange>;

/// A range of real numbers; NaN is in none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Real {
    pub what: &'static str,
    pub lo: f64,
    pub lo_open: bool,
    pub hi: f64,
    pub hi_open: bool,
}

impl Real {
    /// [lo, hi].
    pub const fn closed(what: &'static str, lo: f64, hi: f64) -> Self {
        Self { what, lo, lo_open: false, hi, hi_open: false }
    }

    /// (lo, hi]: lengths, rates, factors, whose 0 means nothing.
    pub const fn above(what: &'static str, lo: f64, hi: f64) -> Self {
        Self { what, lo, lo_open: true, hi, hi_open: false }
    }

    /// (lo, hi).
    pub const fn open(what: &'static str, lo: f64, hi: f64) -> Self {
        Self { what, lo, lo_open: true, hi, hi_open: true }
    }

    /// The same range for another quantity.
    pub const fn named(self, what: &'static str) -> Self {
        Self { what, ..self }
    }

    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_open { v > self.lo } else { v >= self.lo };
        let below = if self.hi_open { v < self.hi } else { v <= self.hi };
        above && below
    }

    /// `v` if it is in range.
    pub fn check(&self, v: f64) -> Result<f64> {
        if self.contains(v) {
            Ok(v)
        } else {
            Err(self.refuse(format_real(v)))
        }
    }

    /// Parses `text` (surrounding spaces allowed) and checks it.
    pub fn parse(&self, text: &str) -> Result<f64> {
        match text.trim().parse::<f64>() {
            Ok(v) if self.contains(v) => Ok(v),
            _ => Err(self.refuse(text.trim().to_owned())),
        }
    }

    /// As [`Real::parse`], as an `f32` (the range must lie within `f32`'s).
    pub fn parse_f32(&self, text: &str) -> Result<f32> {
        self.parse(text).map(|v| v as f32)
    }

    fn refuse(&self, given: String) -> OutOfRange {
        OutOfRange { given, what: self.what, range: self.to_string() }
    }
}

impl fmt::Display for Real {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_open { '(' } else { '[' },
            format_real(self.lo),
            format_real(self.hi),
            if self.hi_open { ')' } else { ']' }
        )
    }
}

/// A number as a person writes it: `0.05`, `1e6`, `inf`.
fn format_real(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// A range of whole numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Whole {
    pub what: &'static str,
    pub lo: i128,
    pub hi: i128,
}

impl Whole {
    /// [lo, hi].
    pub const fn new(what: &'static str, lo: i128, hi: i128) -> Self {
        Self { what, lo, hi }
    }

    /// The same range for another quantity.
    pub const fn named(self, what: &'static str) -> Self {
        Self { what, ..self }
    }

    /// The range with another lower end.
    pub const fn with_lo(self, lo: i128) -> Self {
        Self { lo, ..self }
    }

    pub fn contains(&self, v: i128) -> bool {
        (self.lo..=self.hi).contains(&v)
    }

    /// `v` if it is in range, as the type the caller holds it in.
    pub fn check<T: TryFrom<i128>>(&self, v: i128) -> Result<T> {
        if self.contains(v) {
            T::try_from(v).map_err(|_| self.refuse(v.to_string()))
        } else {
            Err(self.refuse(v.to_string()))
        }
    }

    /// Parses `text` (digits with an optional sign; `_` separators allowed) and checks it.
    pub fn parse<T: TryFrom<i128>>(&self, text: &str) -> Result<T> {
        let t = text.trim();
        match t.replace('_', "").parse::<i128>() {
            Ok(v) if self.contains(v) => T::try_from(v).map_err(|_| self.refuse(t.to_owned())),
            _ => Err(self.refuse(t.to_owned())),
        }
    }

    fn refuse(&self, given: String) -> OutOfRange {
        OutOfRange { given, what: self.what, range: self.to_string() }
    }
}

impl fmt::Display for Whole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}, {}]", self.lo, self.hi)
    }
}

/// The largest count of anything a user asks for: frames, points, pairs, steps (well
/// beyond any real job, and far from where products of two counts overflow a `u64`).
pub const MAX_COUNT: i128 = 1 << 40;

/// A count of at least 1.
pub const fn count(what: &'static str) -> Whole {
    Whole::new(what, 1, MAX_COUNT)
}

/// A count that may be 0 (which turns something off).
pub const fn count_or_zero(what: &'static str) -> Whole {
    Whole::new(what, 0, MAX_COUNT)
}

/// A seed: any `u64`.
pub const SEED: Whole = Whole::new("a seed", 0, u64::MAX as i128);

/// A probability or a share.
pub const SHARE: Real = Real::closed("a share", 0.0, 1.0);

/// A metric length in scene units: lengths beyond 1e6 (1,000 km in metres) are no scene's.
pub const LENGTH: Real = Real::above("a length", 0.0, 1e6);

/// A metric NSO or normal-support radius, in scene units.
pub const METRIC_RADIUS: Real = Real::above("a radius in scene units", 0.0, 1e6);

/// A radius relative to depth (as a fraction, 0.025 for `2.5%`).
pub const RELATIVE_RADIUS: Real = Real::open("a share of the depth", 0.0, 1.0);

/// Metres per scene unit.
pub const METRIC_SCALE: Real = Real::above("a scale in metres per scene unit", 0.0, 1e9);

/// Depth units per metre of a 16-bit depth image (1000 for millimetres, 5000 for TUM).
pub const DEPTH_SCALE: Real = Real::above("a number of depth units per metre", 0.0, 1e9);

/// An overlap (NSO, NBO, frustum overlap).
pub const OVERLAP: Real = Real::closed("an overlap", 0.0, 1.0);

/// A focal length or principal point coordinate in pixels.
pub const PIXELS: Real = Real::above("a length in pixels", 0.0, 1e7);

/// An image side in pixels (above it, one frame alone would not fit in memory).
pub const IMAGE_SIDE: Whole = Whole::new("an image side in pixels", 1, 16_384);

/// Threads of a pool.
pub const THREADS: Whole = Whole::new("a number of threads", 1, 1024);

/// Embedding dimensions D (a box has 2·D numbers).
pub const DIMENSION: Whole = Whole::new("an embedding dimension", 1, 4096);

/// Network input sides: a multiple of the backbone's stride 32 is not needed, but at least
/// 32 pixels (five halvings) and at most 4,096.
pub const INPUT_SIDE: Whole = Whole::new("an input side in pixels", 32, 4096);

/// Images embedded in one forward pass: above it a batch of decoded images alone needs
/// gigabytes.
pub const IMAGE_BATCH: Whole = Whole::new("a number of images", 1, 4096);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_hostile_value_is_refused_by_the_usual_ranges_naming_what_and_where() {
        for text in ["0", "-1", "NaN", "nan", "inf", "-inf", "1e308", "18446744073709551615", "x", ""] {
            let err = LENGTH.parse(text).unwrap_err();
            assert_eq!(err.given, text);
            assert!(err.to_string().contains("a length in (0, 1e6]"), "{err}");
        }
        assert_eq!(LENGTH.parse(" 0.05 ").unwrap(), 0.05);
        assert_eq!(LENGTH.parse("1e6").unwrap(), 1e6);
        // The text given, not its f32 overflow ("inf").
        assert_eq!(METRIC_RADIUS.parse_f32("1e308").unwrap_err().given, "1e308");
        assert!(SHARE.parse("0").is_ok() && SHARE.parse("1").is_ok() && SHARE.parse("1.0001").is_err());
        assert!(RELATIVE_RADIUS.parse("1").is_err() && RELATIVE_RADIUS.check(f64::NAN).is_err());
    }

    #[test]
    fn whole_numbers_fit_the_type_asked_for_and_overflow_is_a_range_error() {
        let points = count("a number of points");
        assert_eq!(points.parse::<usize>("5_000").unwrap(), 5000);
        for text in [
            "0",
            "-1",
            "1.5",
            "NaN",
            "inf",
            "18446744073709551615",
            "340282366920938463463374607431768211456",
        ] {
            let err = points.parse::<usize>(text).unwrap_err();
            assert_eq!(err.to_string(), format!("{text} is not a number of points in [1, 1099511627776]"));
        }
        assert_eq!(SEED.parse::<u64>("18446744073709551615").unwrap(), u64::MAX);
        assert!(SEED.parse::<u64>("18446744073709551616").is_err());
        // A range wider than the type: refused, not wrapped.
        assert!(Whole::new("x", 0, 1 << 20).parse::<u16>("70000").is_err());
        assert_eq!(THREADS.check::<usize>(0).unwrap_err().range, "[1, 1024]");
    }

    #[test]
    fn ranges_print_as_intervals() {
        assert_eq!(SHARE.to_string(), "[0, 1]");
        assert_eq!(RELATIVE_RADIUS.to_string(), "(0, 1)");
        assert_eq!(Real::above("x", 0.0, f64::INFINITY).to_string(), "(0, inf]");
        assert_eq!(Real::closed("x", 1e-9, 0.5).to_string(), "[1e-9, 0.5]");
    }
}
