//! Exact decimal numbers for the `--env` override bands.
//!
//! A user types a band's edge as a decimal (`link_lengths.1=0.3675` for 1.05 x 0.35), so
//! the band is computed and compared in decimal: in f32, `0.35 * 1.05` rounds to
//! 0.36749998 and the decimal 0.3675 (whose nearest f32 is 0.36750001) fell outside it.
//! The genesis value enters as the shortest decimal that reads back as its f32 (what
//! genesis.json and `{}` show), the factors as the decimals written in the rule table.

use std::cmp::Ordering;
use std::fmt;

/// `(-1)^neg * mag * 10^-scale`, exactly; `mag` carries no trailing zero (so equal values
/// have equal fields) and zero is never negative.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Decimal {
    neg: bool,
    mag: u128,
    scale: i32,
}

impl Decimal {
    fn new(neg: bool, mut mag: u128, mut scale: i32) -> Option<Self> {
        if mag == 0 {
            return Some(Self {
                neg: false,
                mag: 0,
                scale: 0,
            });
        }
        while mag.is_multiple_of(10) {
            mag /= 10;
            scale = scale.checked_sub(1)?;
        }
        Some(Self { neg, mag, scale })
    }

    /// Parses the decimal forms `f32::from_str` accepts (`[+-]digits[.digits][e[+-]digits]`,
    /// either side of the point may be empty but not both), exactly. `None` for anything
    /// else (`inf`, `NaN`, junk) and for more significant digits than a `u128` holds.
    pub(crate) fn parse(s: &str) -> Option<Self> {
        let (neg, rest) = match s.as_bytes().first()? {
            b'-' => (true, &s[1..]),
            b'+' => (false, &s[1..]),
            _ => (false, s),
        };
        let (mantissa, exp) = match rest.find(['e', 'E']) {
            Some(i) => (&rest[..i], parse_exponent(&rest[i + 1..])?),
            None => (rest, 0),
        };
        let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
        let digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
        if (int.is_empty() && frac.is_empty()) || !digits(int) || !digits(frac) {
            return None;
        }
        // Trailing zeros of the fraction change nothing and need not fit.
        let frac = frac.trim_end_matches('0');
        let mut mag: u128 = 0;
        for b in int.bytes().chain(frac.bytes()) {
            mag = mag.checked_mul(10)?.checked_add(u128::from(b - b'0'))?;
        }
        let scale = i32::try_from(frac.len()).ok()?.checked_sub(exp)?;
        Self::new(neg, mag, scale)
    }

    /// The shortest decimal that reads back as `v` (Rust's `{}`, as genesis.json shows it);
    /// `None` if `v` is not finite.
    pub(crate) fn of_f32(v: f32) -> Option<Self> {
        Self::parse(&v.to_string())
    }

    /// The exact product; `None` if it needs more digits than a `u128` holds.
    pub(crate) fn checked_mul(self, other: Self) -> Option<Self> {
        Self::new(
            self.neg != other.neg,
            self.mag.checked_mul(other.mag)?,
            self.scale.checked_add(other.scale)?,
        )
    }

    /// `|self|` against `|other|`, exactly.
    fn cmp_magnitude(&self, other: &Self) -> Ordering {
        match self.scale.cmp(&other.scale) {
            Ordering::Equal => self.mag.cmp(&other.mag),
            // Fewer decimals: scale `self` up to `other`'s; if that overflows, `self` is
            // larger than any `u128` magnitude at `other`'s scale.
            Ordering::Less => scaled(self.mag, other.scale.abs_diff(self.scale))
                .map_or(Ordering::Greater, |m| m.cmp(&other.mag)),
            Ordering::Greater => other.cmp_magnitude(self).reverse(),
        }
    }
}

/// `mag * 10^by`, `None` on overflow.
fn scaled(mag: u128, by: u32) -> Option<u128> {
    mag.checked_mul(10u128.checked_pow(by)?)
}

/// `[+-]digits`.
fn parse_exponent(s: &str) -> Option<i32> {
    let digits = s.strip_prefix(['+', '-']).unwrap_or(s);
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    s.parse().ok()
}

impl Ord for Decimal {
    fn cmp(&self, other: &Self) -> Ordering {
        let sign = |d: &Self| match (d.neg, d.mag) {
            (_, 0) => 0,
            (true, _) => -1,
            (false, _) => 1,
        };
        match sign(self).cmp(&sign(other)) {
            Ordering::Equal if self.neg => self.cmp_magnitude(other).reverse(),
            Ordering::Equal => self.cmp_magnitude(other),
            unequal => unequal,
        }
    }
}

impl PartialOrd for Decimal {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl fmt::Display for Decimal {
    /// Plain decimal notation, as a user would type it: `0.3675`, `37500`, `-2.5`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.neg {
            f.write_str("-")?;
        }
        let digits = self.mag.to_string();
        let Ok(scale) = usize::try_from(self.scale) else {
            // A negative scale: trailing zeros.
            f.write_str(&digits)?;
            return (0..self.scale.unsigned_abs()).try_for_each(|_| f.write_str("0"));
        };
        if scale == 0 {
            return f.write_str(&digits);
        }
        let padded = format!("{digits:0>width$}", width = scale + 1);
        let (int, frac) = padded.split_at(padded.len() - scale);
        write!(f, "{int}.{frac}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(s: &str) -> Decimal {
        Decimal::parse(s).unwrap_or_else(|| panic!("{s} parses"))
    }

    #[test]
    fn parses_the_decimal_forms_f32_accepts_exactly() {
        for (text, shown) in [
            ("0.3675", "0.3675"),
            ("+0.3675", "0.3675"),
            ("-2.50", "-2.5"),
            (".5", "0.5"),
            ("5.", "5"),
            ("007", "7"),
            ("1e3", "1000"),
            ("1E-2", "0.01"),
            ("36.75e-2", "0.3675"),
            ("36000", "36000"),
            ("-0", "0"),
            ("0.000", "0"),
            ("1.000000000000000000000000000000000000000000000", "1"),
        ] {
            assert_eq!(d(text).to_string(), shown, "{text}");
            let f: f32 = text.parse().unwrap();
            assert_eq!(
                shown.parse::<f32>().unwrap(),
                f,
                "{text}: the same number f32 reads"
            );
        }
        for junk in [
            "", "-", ".", "e5", "1e", "1e+", "1.2.3", "0x10", "1,5", " 1", "inf", "NaN", "--1",
            "1e-+2",
        ] {
            assert_eq!(Decimal::parse(junk), None, "{junk:?}");
        }
        let too_many = "1".repeat(40);
        assert_eq!(Decimal::parse(&too_many), None);
    }

    #[test]
    fn compares_exactly_across_scales_and_signs() {
        assert_eq!(d("0.3675"), d("0.36750"));
        assert_eq!(d("0.3675"), d("3675e-4"));
        assert!(d("0.36750001") > d("0.3675"));
        assert!(d("0.36749999") < d("0.3675"));
        assert!(d("-1") < d("0"));
        assert!(d("-2") < d("-1.5"));
        assert!(d("0") < d("1e-40"));
        assert!(d("1e40") > d("340282366920938463463374607431768211455"));
        assert!(d("-1e40") < d("-3"));
        assert_eq!(d("1e-400").cmp(&d("0")), Ordering::Greater);
    }

    #[test]
    fn products_are_exact_and_f32_values_enter_as_their_shortest_decimal() {
        let b = Decimal::of_f32(0.35).unwrap();
        assert_eq!(b.to_string(), "0.35");
        assert_eq!(b.checked_mul(d("1.05")).unwrap().to_string(), "0.3675");
        assert_eq!(b.checked_mul(d("0.95")).unwrap().to_string(), "0.3325");
        assert_eq!(
            Decimal::of_f32(30_000.0)
                .unwrap()
                .checked_mul(d("1.25"))
                .unwrap()
                .to_string(),
            "37500"
        );
        assert_eq!(Decimal::of_f32(f32::MAX).unwrap(), d("3.4028235e38"));
        assert_eq!(Decimal::of_f32(f32::NAN), None);
    }
}
