//! The capacity type of the solver: a small numeric trait implemented for `f32`, `f64`, `i32`
//! and `i64`.

use std::fmt::{Debug, Display};
use std::ops::{Add, AddAssign, Neg, Sub, SubAssign};

/// A number usable as an edge capacity (and flow value).
///
/// Integer capacities give exact flows; overflow of the total flow is the caller's concern
/// (debug builds panic, release builds wrap). Float capacities must be finite.
pub trait Capacity:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Debug
    + Display
    + Send
    + Sync
    + 'static
{
    /// The additive identity.
    const ZERO: Self;

    /// `true` for values the solver accepts (finite for floats; always for integers).
    fn is_valid(self) -> bool;

    /// Lossy conversion used in error messages and reports.
    fn to_f64(self) -> f64;

    /// Parses a decimal number (DIMACS files); `None` when the text is not a valid value.
    fn parse_decimal(text: &str) -> Option<Self>;

    /// The smaller of two values.
    #[inline(always)]
    fn min_of(self, other: Self) -> Self {
        if other < self {
            other
        } else {
            self
        }
    }
}

macro_rules! impl_float {
    ($t:ty) => {
        impl Capacity for $t {
            const ZERO: Self = 0.0;
            #[inline(always)]
            fn is_valid(self) -> bool {
                self.is_finite()
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn parse_decimal(text: &str) -> Option<Self> {
                text.parse::<$t>().ok().filter(|v| v.is_finite())
            }
        }
    };
}

macro_rules! impl_int {
    ($t:ty) => {
        impl Capacity for $t {
            const ZERO: Self = 0;
            #[inline(always)]
            fn is_valid(self) -> bool {
                true
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn parse_decimal(text: &str) -> Option<Self> {
                text.parse::<$t>().ok()
            }
        }
    };
}

impl_float!(f32);
impl_float!(f64);
impl_int!(i32);
impl_int!(i64);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validity_and_parsing() {
        assert!(!f64::NAN.is_valid());
        assert!(!f32::INFINITY.is_valid());
        assert!(1.5f64.is_valid());
        assert_eq!(<i64 as Capacity>::parse_decimal("-42"), Some(-42));
        assert_eq!(<i64 as Capacity>::parse_decimal("4.2"), None);
        assert_eq!(<f64 as Capacity>::parse_decimal("4.5"), Some(4.5));
        assert_eq!(<f64 as Capacity>::parse_decimal("inf"), None);
        assert_eq!(3i32.min_of(-2), -2);
        assert_eq!(2.0f32.min_of(7.0), 2.0);
    }
}
