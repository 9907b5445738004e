//! Numbers as the docs and the terminal tables write them: two significant digits, large
//! integers grouped by three, "–" for a value that was not measured.

use crate::run::acceptance::Unit;

/// `x` with two significant digits (no exponent; 0 as "0").
pub fn sig2(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (1 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

/// An integer with a thin space every three digits, as the docs write large numbers.
pub fn grouped(x: f64) -> String {
    let s = format!("{:.0}", x.abs());
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(' ');
        }
        out.push(c);
    }
    if x < 0.0 {
        out.insert(0, '−');
    }
    out
}

/// A measured value: two significant digits, from 1000 on grouped by three; NaN (not
/// measured) as "–".
pub fn value(x: f64) -> String {
    if x.is_nan() {
        "–".into()
    } else if x.abs() >= 1000.0 {
        grouped(x)
    } else {
        sig2(x)
    }
}

/// A limit as it is written: its shortest exact form ("0.1", "1"), from 1000 on grouped.
pub fn number(x: f64) -> String {
    if x.abs() >= 1000.0 && x.fract() == 0.0 {
        grouped(x)
    } else {
        format!("{x}")
    }
}

/// A measured value in `unit` (the value in SI units): "0.080 mm"; "–" when not measured.
pub fn with_unit(si: f64, unit: Unit) -> String {
    if si.is_nan() {
        return "–".into();
    }
    format!("{} {}", value(si * unit.per_si), unit.symbol)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_as_the_docs_write_them() {
        assert_eq!(sig2(0.07877), "0.079");
        assert_eq!(sig2(0.8164), "0.82");
        assert_eq!(sig2(9.177), "9.2");
        assert_eq!(sig2(0.0), "0");
        assert_eq!(grouped(2002.8), "2 003");
        assert_eq!(grouped(110610.0), "110 610");
        assert_eq!(grouped(999.0), "999");
        assert_eq!(value(1986.6), "1 987");
        assert_eq!(value(f64::NAN), "–");
        assert_eq!(number(6000.0), "6 000");
        assert_eq!(number(0.1), "0.1");
        assert_eq!(number(1.0), "1");
        assert_eq!(
            with_unit(7.9964e-5, crate::run::acceptance::MM),
            "0.080 mm".to_string()
        );
    }
}
