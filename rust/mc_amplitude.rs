//! The Monte Carlo's antenna amplitudes: the bits of [`crate::antenna::amplitude_lanes`]
//! with its Chebyshev ladder carried at twice its values.
//!
//! The ladder of `amplitude_lanes` doubles `T_2k = 2 T_k^2 - 1` as `tt = t + t` then
//! `fma(tt, t, -1)`: an add and a fused multiply-add in a row, 7 cycles of latency a
//! doubling on AVX2 machines (3 + 4). Carried as `TT = 2 T` and `UU = 2 U` it is one fused
//! multiply-add, `TT' = fma(TT, TT, -2)`: the exact value is `4 T^2 - 2 = 2 (2 T^2 - 1)`,
//! and a factor of two commutes with the rounding (the binary exponent moves, the
//! significand stays), so `TT'` is exactly twice the `T'` of the plain ladder. The same
//! holds for every other operation (`UU TT = 2 round(U TT)`, `s UU = 2 round(s U)`,
//! `fma(x, UU, TT) = 2 fma(x, U, T)`), and the product `UU_x UU_y (1/(4 N^2))` is the plain
//! `U_x U_y (1/N^2)` to the last bit. The identity fails only where a value leaves the
//! normal range (below 2^-1021 or above 2^1023), which the ladder's values, `|T| <= 1` and
//! `|U| <= N` on `|x| <= 1`, and its rare tiny ones near a null (far above 1e-300) do not
//! reach. The quadrature keeps the plain ladder (`crate::antenna`).

use crate::antenna::cos_half_pi_fused;

/// The array side whose ladder is compiled for it (the default scenario's): unrolled, its
/// steps fixed and its last doubling's dead `T` dropped by the compiler.
pub const UNROLLED_N: u32 = 20;

/// `2 U_{n-1}(x)` for every lane, `n >= 2`: [`crate::antenna`]'s binary ladder on
/// `(T_k, U_{k-1})` with both carried doubled (module doc), so a doubling is a multiply
/// and one fused multiply-add and the add before it is gone.
#[inline(always)]
fn chebyshev_u_doubled<const L: usize>(n: u32, x: &[f64; L]) -> [f64; L] {
    // the default arrays' N as a constant: the ladder unrolled, its steps fixed
    if n == UNROLLED_N {
        ladder(UNROLLED_N, x)
    } else {
        ladder(n, x)
    }
}

#[inline(always)]
fn ladder<const L: usize>(n: u32, x: &[f64; L]) -> [f64; L] {
    // `s = 1 - x^2` as in the plain ladder; `T_1 = x` and `U_0 = 1` doubled
    let mut s = [0.0; L];
    let mut tt = [0.0; L];
    for l in 0..L {
        s[l] = (-x[l]).mul_add(x[l], 1.0);
        tt[l] = x[l] + x[l];
    }
    let mut uu = [2.0; L];
    // the bits of `n` below its leading one (the last doubling's `T` is dead for an even
    // `n`: leaving it out measured 4 % slower, the loop's code laid out worse)
    for bit in (0..31 - n.leading_zeros()).rev() {
        for l in 0..L {
            // 2 round(U tt) and 2 round(2 T^2 - 1)
            uu[l] *= tt[l];
            tt[l] = tt[l].mul_add(tt[l], -2.0);
        }
        if (n >> bit) & 1 == 1 {
            for l in 0..L {
                // plain: next = fma(x, t, -(s u)); u = fma(x, u, t); t = next; here
                // s uu = 2 round(s u), and both fused operations come out doubled
                let next = x[l].mul_add(tt[l], -(s[l] * uu[l]));
                uu[l] = x[l].mul_add(uu[l], tt[l]);
                tt[l] = next;
            }
        }
    }
    uu
}

/// `1/(4 N^2)`: `1/N^2` rounded, then divided by 4 (exact), so that `(2 Ux)(2 Uy)` times it
/// is `Ux Uy (1/N^2)` of the plain ladder to the last bit.
pub fn amplitude_scale(n: u32) -> f64 {
    0.25 * (1.0 / (n as f64 * n as f64))
}

/// [`crate::antenna::amplitude_lanes`] to the last bit, `n >= 1` (module doc); `scale` is
/// [`amplitude_scale`]`(n)`.
#[inline(always)]
pub fn amplitude_doubled<const L: usize>(n: u32, scale: f64, cx: &[f64; L], cy: &[f64; L]) -> [f64; L] {
    if n <= 1 {
        return [1.0; L];
    }
    let mut hx = [0.0; L];
    let mut hy = [0.0; L];
    for l in 0..L {
        hx[l] = cos_half_pi_fused(cx[l]);
        hy[l] = cos_half_pi_fused(cy[l]);
    }
    let ux = chebyshev_u_doubled(n, &hx);
    let uy = chebyshev_u_doubled(n, &hy);
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = ux[l] * uy[l] * scale;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::antenna::{amplitude_lanes, MAX_ELEMENTS};

    /// Direction cosines that reach every part of the ladder: boresight and exact zeros, the
    /// pattern's nulls `2k/n` and points a few ulps off them (tiny values of `U`), `|c|` up to
    /// and a little past 1, and a spread of ordinary values.
    fn cosines(n: u32, seed: u64) -> Vec<f64> {
        let mut v = vec![0.0, -0.0, 1.0, -1.0, 1.02, 1e-300, -1e-17, 0.5];
        for k in 1..n.min(40) {
            let null = 2.0 * k as f64 / n as f64;
            if null <= 1.0 {
                v.extend([null, -null, null * (1.0 + 4.0 * f64::EPSILON), null * (1.0 - 4.0 * f64::EPSILON)]);
            }
        }
        let mut state = seed;
        while v.len() % 16 != 0 || v.len() < 128 {
            // a 64-bit LCG: uniform on [-1.05, 1.05), then some squeezed near boresight
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            let c = 2.1 * u - 1.05;
            v.push(if v.len() % 3 == 0 { c * 1e-3 } else { c });
        }
        v
    }

    #[test]
    fn doubled_ladder_gives_the_plain_ladders_bits() {
        // against antenna::amplitude_lanes, the ladder at its own values: every N up to 64
        // and some up to MAX_ELEMENTS (every bit pattern of a short N, long ladders), every
        // lane of blocks of 16 whose x and y mix all the cosines above
        let mut checked = 0;
        for n in (1..=64).chain([100, 127, 128, 255, 333, 511, MAX_ELEMENTS]) {
            let c = cosines(n, u64::from(n));
            for (k, x) in c.chunks_exact(16).enumerate() {
                let cx: [f64; 16] = x.try_into().unwrap();
                let mut cy = cx;
                cy.rotate_left(k % 16 + 1);
                let (want, got) = (amplitude_lanes(n, &cx, &cy), amplitude_doubled(n, amplitude_scale(n), &cx, &cy));
                for l in 0..16 {
                    assert_eq!(got[l].to_bits(), want[l].to_bits(), "N = {n}, cx = {}, cy = {}", cx[l], cy[l]);
                    checked += 1;
                }
            }
        }
        assert!(checked > 8000, "{checked} lanes");
    }
}
