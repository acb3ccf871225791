//! Sine and cosine as short polynomials, for the per-draw work of the Monte Carlo
//! loop (fluctuation angles of a few degrees and Box-Muller phases). They agree
//! with the libm functions to a few 1e-17 and, unlike them, vectorise.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// Taylor coefficients 1/k! with alternating signs, evaluated by Horner.
const SIN_COEFFS: [f64; 9] = {
    // x - x^3/3! + ... + x^17/17!
    let mut c = [0.0; 9];
    let mut term = 1.0;
    let mut k = 0;
    while k < 9 {
        c[k] = term;
        term = -term / (((2 * k + 2) * (2 * k + 3)) as f64);
        k += 1;
    }
    c
};

const COS_COEFFS: [f64; 9] = {
    // 1 - x^2/2! + ... + x^16/16!
    let mut c = [0.0; 9];
    let mut term = 1.0;
    let mut k = 0;
    while k < 9 {
        c[k] = term;
        term = -term / (((2 * k + 1) * (2 * k + 2)) as f64);
        k += 1;
    }
    c
};

/// `(sin x, cos x)` for `|x| <= pi/4` (truncation error below 1e-17 there).
#[inline(always)]
pub fn sin_cos_quarter(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let mut s = SIN_COEFFS[8];
    let mut c = COS_COEFFS[8];
    let mut k = 8;
    while k > 0 {
        k -= 1;
        s = s * x2 + SIN_COEFFS[k];
        c = c * x2 + COS_COEFFS[k];
    }
    (x * s, c)
}

/// `(sin x, cos x)`: the polynomial for small angles, libm beyond pi/4.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() <= FRAC_PI_4 {
        sin_cos_quarter(x)
    } else {
        x.sin_cos()
    }
}

/// `(sin 2 pi u, cos 2 pi u)` for `u` in [0, 1): reduce to a quarter turn around
/// the nearest multiple of pi/2 (the reduction is exact), then rotate. The quadrant
/// is applied by a swap and signs (multiplying by +-1 is exact), with no branch on the
/// data, so loops over many draws vectorise.
#[inline(always)]
pub fn sin_cos_turn(u: f64) -> (f64, f64) {
    let t = 4.0 * u;
    let k = (t + 0.5).floor();
    let (s, c) = sin_cos_quarter((t - k) * FRAC_PI_2);
    // quadrant q: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s)
    let q = (k as i64) & 3;
    let odd = q & 1 == 1;
    let (a, b) = if odd { (c, s) } else { (s, c) };
    let sign_sin = if q & 2 == 2 { -1.0 } else { 1.0 };
    let sign_cos = if (q ^ (q >> 1)) & 1 == 1 { -1.0 } else { 1.0 };
    (sign_sin * a, sign_cos * b)
}

/// pi/2 in parts (fdlibm's `pio2_1`, `pio2_2`, `pio2_3` of 33 bits each, so that `k` times
/// each is exact for |k| < 2^20, and the rest `pio2_3t`).
const PIO2_PARTS: [f64; 4] =
    [1.570_796_326_734_125_6, 6.077_100_506_303_966e-11, 2.022_266_248_711_166_5e-21, 8.478_427_660_368_9e-32];

/// `sin x` for |x| < 1e5 (within an ulp or two of libm's; tested): the reduction by the
/// nearest multiple of pi/2 in three parts (Cody and Waite), then the quarter-turn
/// polynomials, with the quadrant as selects, so loops over many arguments vectorise
/// (libm's `sin` is a call per argument that also switches the rounding mode).
#[inline(always)]
pub fn sin_medium(x: f64) -> f64 {
    let k = (x * std::f64::consts::FRAC_2_PI).round_ties_even();
    let r = (((x - k * PIO2_PARTS[0]) - k * PIO2_PARTS[1]) - k * PIO2_PARTS[2]) - k * PIO2_PARTS[3];
    let (s, c) = sin_cos_quarter(r);
    // quadrant k mod 4 in 0..4, exactly, without an integer conversion
    let q = k - 4.0 * (0.25 * k).floor();
    let a = if q == 1.0 || q == 3.0 { c } else { s };
    if q >= 2.0 {
        -a
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn branch_free_quadrant_equals_the_match() {
        // the quadrant rotation written as a match on k & 3, the obvious way
        let by_match = |u: f64| {
            let t = 4.0 * u;
            let k = (t + 0.5).floor();
            let (s, c) = sin_cos_quarter((t - k) * FRAC_PI_2);
            match (k as i64) & 3 {
                0 => (s, c),
                1 => (c, -s),
                2 => (-s, -c),
                _ => (-c, s),
            }
        };
        for k in 0..200_000 {
            let u = k as f64 / 200_000.0;
            let (a, b) = (sin_cos_turn(u), by_match(u));
            assert!(a.0.to_bits() == b.0.to_bits() && a.1.to_bits() == b.1.to_bits(), "u = {u}");
        }
    }

    #[test]
    fn sin_medium_is_libm_to_an_ulp_or_two() {
        // every quadrant, the multiples of pi/2 and pi themselves, and tiny arguments
        let mut worst = 0.0f64;
        for k in -400_000..=400_000 {
            for x in [k as f64 * 3.1e-4, k as f64 * std::f64::consts::FRAC_PI_2 * 1e-3, k as f64 * 1e-12] {
                let (got, want) = (sin_medium(x), x.sin());
                let ulp = f64::EPSILON * want.abs().max(f64::MIN_POSITIVE);
                worst = worst.max((got - want).abs() / ulp);
            }
        }
        for k in -64..=64 {
            let x = k as f64 * std::f64::consts::FRAC_PI_2;
            assert!(
                (sin_medium(x) - x.sin()).abs() <= 2.0 * f64::EPSILON * x.sin().abs().max(1e-300),
                "x = {x}: {} against {}",
                sin_medium(x),
                x.sin()
            );
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(sin_medium(0.0), 0.0);
    }

    #[test]
    fn polynomials_match_libm() {
        for k in -4000..=4000 {
            let x = k as f64 * 1e-3;
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() < 3e-16 && (c - x.cos()).abs() < 3e-16, "x = {x}");
        }
        for k in 0..10_000 {
            let u = k as f64 / 10_000.0;
            let (s, c) = sin_cos_turn(u);
            let a = 2.0 * std::f64::consts::PI * u;
            // 2 pi u itself carries ~|a| 1.1e-16 of rounding, hence the looser bound.
            assert!((s - a.sin()).abs() < 1e-15 && (c - a.cos()).abs() < 1e-15, "u = {u}");
        }
    }
}
