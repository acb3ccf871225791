//! Uniform square array: Dirichlet kernel, normalised power pattern and the
//! normalisation G0(N) (docs/model.md#antenna). Element spacing is half a wavelength,
//! so the inter-element phase for a direction cosine `c` is `k d c = pi c`.

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::{Mutex, OnceLock};

/// Largest array side the core accepts; the recurrences stay accurate to ~1e-10 there.
pub const MAX_ELEMENTS: u32 = 512;

/// `U_{n-1}(x) / n`, the Chebyshev polynomial of the second kind, scaled.
///
/// With `x = cos(psi/2)` this is the Dirichlet kernel `sin(n psi/2) / (n sin(psi/2))`
/// without a division, so it is finite and exact at the removable singularities
/// (`sin(psi/2) = 0` gives `(+-1)^(n-1)`, whose square is 1).
#[inline(always)]
pub fn chebyshev_u_scaled(n: u32, x: f64) -> f64 {
    if n <= 1 {
        return 1.0;
    }
    let two_x = 2.0 * x;
    let mut prev = 1.0;
    let mut cur = two_x;
    for _ in 2..n {
        let next = two_x * cur - prev;
        prev = cur;
        cur = next;
    }
    cur / n as f64
}

/// Dirichlet kernel `D_N(psi) = sin(N psi/2) / (N sin(psi/2))` for any real phase `psi`.
#[inline]
pub fn dirichlet(n: u32, psi: f64) -> f64 {
    chebyshev_u_scaled(n, (0.5 * psi).cos())
}

/// Normalised power pattern `G_a = (D_N(psi_x) D_N(psi_y))^2`, in [0, 1].
#[inline]
pub fn power_pattern(n: u32, psi_x: f64, psi_y: f64) -> f64 {
    let d = dirichlet(n, psi_x) * dirichlet(n, psi_y);
    d * d
}

/// Taylor coefficients of `cos(pi c / 2)` in powers of `c^2`: `(-1)^k (pi/2)^(2k) / (2k)!`.
/// Eleven terms reach 2e-17 absolute on |c| <= 1 (the next term is (pi/2)^22/22!).
const COS_HALF_PI_COEFFS: [f64; 11] = {
    let mut c = [0.0; 11];
    let h2 = FRAC_PI_2 * FRAC_PI_2;
    let mut term = 1.0;
    let mut k = 0;
    while k < 11 {
        c[k] = term;
        // term_{k+1} = -term_k * (pi/2)^2 / ((2k+1)(2k+2))
        term = -term * h2 / (((2 * k + 1) * (2 * k + 2)) as f64);
        k += 1;
    }
    c
};

/// `cos(pi c / 2)` for a direction cosine `|c| <= 1` (slightly beyond is fine),
/// as a polynomial so that loops over many directions vectorise.
#[inline(always)]
pub fn cos_half_pi(c: f64) -> f64 {
    let c2 = c * c;
    let mut acc = COS_HALF_PI_COEFFS[10];
    let mut k = 10;
    while k > 0 {
        k -= 1;
        acc = acc * c2 + COS_HALF_PI_COEFFS[k];
    }
    acc
}

/// Power pattern for direction cosines `(cx, cy)` along the panel's x' and y' axes.
#[inline(always)]
pub fn pattern_from_cosines(n: u32, cx: f64, cy: f64) -> f64 {
    let d = chebyshev_u_scaled(n, cos_half_pi(cx)) * chebyshev_u_scaled(n, cos_half_pi(cy));
    d * d
}

/// Lanes processed together by the hot loops: wide enough for AVX-512 doubles.
pub const LANES: usize = 32;

/// [`cos_half_pi`] with fused multiply-adds (Horner steps `acc c^2 + a_k` in one
/// rounding each): for the vectorised kernels, where the FMA is one instruction.
#[inline(always)]
pub fn cos_half_pi_fused(c: f64) -> f64 {
    let c2 = c * c;
    let mut acc = COS_HALF_PI_COEFFS[10];
    let mut k = 10;
    while k > 0 {
        k -= 1;
        acc = acc.mul_add(c2, COS_HALF_PI_COEFFS[k]);
    }
    acc
}

/// `U_{n-1}(x)` for every lane, `n >= 2`, by a binary ladder on the pairs
/// `(T_k, U_{k-1})` (Chebyshev polynomials of both kinds) from `k = 1`:
/// doubling `T_2k = 2 T_k^2 - 1`, `U_2k-1 = 2 T_k U_k-1`, and stepping
/// `T_k+1 = x T_k - (1 - x^2) U_k-1`, `U_k = x U_k-1 + T_k`, following the bits of
/// `n`. For `n = 20` that is 4 doublings and one step, 13 fused operations against
/// 36 for the three-term recurrence, and a dependency chain 4 steps long instead
/// of 18. The branches follow `n`, not the data, so every lane runs the same code.
#[inline(always)]
fn chebyshev_u_lanes<const L: usize>(n: u32, x: &[f64; L]) -> [f64; L] {
    let mut s = [0.0; L];
    for l in 0..L {
        s[l] = (-x[l]).mul_add(x[l], 1.0);
    }
    let mut t = *x;
    let mut u = [1.0; L];
    for bit in (0..31 - n.leading_zeros()).rev() {
        for l in 0..L {
            let tt = t[l] + t[l];
            u[l] *= tt;
            t[l] = tt.mul_add(t[l], -1.0);
        }
        if (n >> bit) & 1 == 1 {
            for l in 0..L {
                let next = x[l].mul_add(t[l], -(s[l] * u[l]));
                u[l] = x[l].mul_add(u[l], t[l]);
                t[l] = next;
            }
        }
    }
    u
}

/// [`chebyshev_u_lanes`] for a constant `N`: the bits of `N` known when compiling, the ladder
/// unrolls into straight code with its state in registers; the operations that reach the
/// result are the same, in the same order (`1 * tt` at the first doubling folds to `tt`,
/// which is exact, and the last `t`, which nothing reads, goes), so the same bits.
#[inline(always)]
fn chebyshev_u_const<const L: usize, const N: u32>(x: &[f64; L]) -> [f64; L] {
    chebyshev_u_lanes(N, x)
}

/// Signed amplitude `D_N(pi cx) D_N(pi cy)` over a block of lanes, written so the
/// compiler keeps every lane in vector registers. Its square is the power pattern;
/// its sign flips across every null, which the quadrature uses to see null bands
/// narrower than its scan (docs/model.md#quadrature). Every lane is computed alone, so a
/// block of `L` lanes gives the same bits lane by lane as one of [`LANES`] (the quadrature's
/// root steps take blocks of 8 where a pass has few points).
#[inline(always)]
pub fn amplitude_lanes<const L: usize>(n: u32, cx: &[f64; L], cy: &[f64; L]) -> [f64; L] {
    if n <= 1 {
        return [1.0; L];
    }
    amplitude_block(n, cx, cy)
}

/// [`amplitude_lanes`] taken through the whole chain [`AMPLITUDE_SUB_LANES`] lanes at a
/// time, the ladders of the default array size (`N = 20`) compiled for it (see
/// [`amplitude_block_const_n`]); the same bits lane by lane: the quadrature's kernels.
#[inline(always)]
pub fn amplitude_lanes_in_parts<const L: usize>(n: u32, cx: &[f64; L], cy: &[f64; L]) -> [f64; L] {
    if n <= 1 {
        return [1.0; L];
    }
    if L <= AMPLITUDE_SUB_LANES || L % AMPLITUDE_SUB_LANES != 0 {
        return amplitude_block_const_n(n, cx, cy);
    }
    let mut out = [0.0; L];
    for ((o, x), y) in out
        .chunks_exact_mut(AMPLITUDE_SUB_LANES)
        .zip(cx.chunks_exact(AMPLITUDE_SUB_LANES))
        .zip(cy.chunks_exact(AMPLITUDE_SUB_LANES))
    {
        let part: &[f64; AMPLITUDE_SUB_LANES] = x.try_into().expect("a chunk of AMPLITUDE_SUB_LANES");
        let other: &[f64; AMPLITUDE_SUB_LANES] = y.try_into().expect("a chunk of AMPLITUDE_SUB_LANES");
        o.copy_from_slice(&amplitude_block_const_n(n, part, other));
    }
    out
}

/// Lanes that [`amplitude_lanes_in_parts`] takes through the whole chain at a time: with the
/// ladder's loop over the bits, its four arrays of 16 lanes filled the 16 AVX2 registers
/// (32 lanes spilled; by instruction count on the env flight's quadrature calls 16 lanes -2.9 %,
/// 8 lanes -1.3 %, 4 lanes +6 % against one pass). With the ladder unrolled for `N = 20`
/// ([`chebyshev_u_const`]) the two axes' straight code keeps more values live, and parts of
/// 8 do best: 200 bench positions at rtol 1e-2, 472.1e6 instructions with 16, 468.4e6 with 8,
/// 469.1e6 with one pass of 32; one-thread CPU time 0.98x that of 16-lane parts with the loop
/// (16-lane parts with the unrolled ladder: 1.01x). Every lane is computed alone, so the
/// sub-blocks give the same bits.
const AMPLITUDE_SUB_LANES: usize = 8;

/// [`amplitude_block`], its ladders through [`chebyshev_u_const`] for the default array size
/// (`N = 20`, the paper's; other sizes take the loop over the bits): the same bits. By
/// instruction count (callgrind, the 200 bench positions at rtol 1e-2) -3.4 %: the loop
/// over the bits costs a counter, a test and a reload of `-1` per doubling, and the first
/// doubling's `1 * tt` and the last `t` are work.
#[inline(always)]
fn amplitude_block_const_n<const L: usize>(n: u32, cx: &[f64; L], cy: &[f64; L]) -> [f64; L] {
    let mut hx = [0.0; L];
    let mut hy = [0.0; L];
    for l in 0..L {
        hx[l] = cos_half_pi_fused(cx[l]);
        hy[l] = cos_half_pi_fused(cy[l]);
    }
    let (ux, uy) = match n {
        20 => (chebyshev_u_const::<L, 20>(&hx), chebyshev_u_const::<L, 20>(&hy)),
        _ => (chebyshev_u_lanes(n, &hx), chebyshev_u_lanes(n, &hy)),
    };
    let inv_n2 = 1.0 / (n as f64 * n as f64);
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = ux[l] * uy[l] * inv_n2;
    }
    out
}

/// [`amplitude_lanes`] in one pass over all `L` lanes (`n >= 2`).
#[inline(always)]
fn amplitude_block<const L: usize>(n: u32, cx: &[f64; L], cy: &[f64; L]) -> [f64; L] {
    let mut hx = [0.0; L];
    let mut hy = [0.0; L];
    for l in 0..L {
        hx[l] = cos_half_pi_fused(cx[l]);
        hy[l] = cos_half_pi_fused(cy[l]);
    }
    let ux = chebyshev_u_lanes(n, &hx);
    let uy = chebyshev_u_lanes(n, &hy);
    let inv_n2 = 1.0 / (n as f64 * n as f64);
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = ux[l] * uy[l] * inv_n2;
    }
    out
}

/// [`pattern_from_cosines`] over a block of lanes: the square of [`amplitude_lanes`].
#[inline(always)]
pub fn pattern_lanes(n: u32, cx: &[f64; LANES], cy: &[f64; LANES]) -> [f64; LANES] {
    let a = amplitude_lanes(n, cx, cy);
    let mut out = [0.0; LANES];
    for l in 0..LANES {
        out[l] = a[l] * a[l];
    }
    out
}

/// `1/G0(N)` by the exact lattice-sum identity of docs/model.md#antenna:
/// `N^-4 sum_{p,q} (N-|p|)(N-|q|) sinc(pi sqrt(p^2+q^2))`.
pub fn inverse_g0_lattice(n: u32) -> f64 {
    let n_i = n as i64;
    let mut sum = 0.0;
    for p in 0..n_i {
        // p and -p (and q, -q) contribute alike: fold them with multiplicities.
        let mp = if p == 0 { 1.0 } else { 2.0 };
        let wp = (n_i - p) as f64;
        for q in 0..n_i {
            let mq = if q == 0 { 1.0 } else { 2.0 };
            let wq = (n_i - q) as f64;
            let x = PI * ((p * p + q * q) as f64).sqrt();
            let sinc = if x == 0.0 { 1.0 } else { x.sin() / x };
            sum += mp * mq * wp * wq * sinc;
        }
    }
    let n4 = (n as f64).powi(4);
    sum / n4
}

/// `G0(N)` from the lattice sum, cached per N (it enters every SINR).
pub fn g0(n: u32) -> f64 {
    static CACHE: OnceLock<Mutex<HashMap<u32, f64>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(v) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(&n) {
        return *v;
    }
    let v = 1.0 / inverse_g0_lattice(n);
    cache.lock().unwrap_or_else(|e| e.into_inner()).insert(n, v);
    v
}

/// Gauss-Legendre nodes and weights on [-1, 1] (Newton on the Legendre recurrence).
pub fn gauss_legendre(order: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = vec![0.0; order];
    let mut weights = vec![0.0; order];
    let nf = order as f64;
    for i in 0..order.div_ceil(2) {
        let mut x = (PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=order {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            dp = nf * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[i] = -x;
        nodes[order - 1 - i] = x;
        weights[i] = w;
        weights[order - 1 - i] = w;
    }
    (nodes, weights)
}

/// `integral of G_a over the full sphere` at a fixed resolution: composite
/// Gauss-Legendre in theta on [0, pi/2] (doubled: the pattern is symmetric about
/// the array plane) and the midpoint rule in phi on one quadrant (the pattern is
/// even in both direction cosines), which is the periodic trapezoid rule and
/// converges spectrally.
fn sphere_integral(n: u32, theta_panels: usize, phi_points: usize) -> f64 {
    const ORDER: usize = 16;
    let (gx, gw) = gauss_legendre(ORDER);
    let panel = FRAC_PI_2 / theta_panels as f64;
    let dphi = FRAC_PI_2 / phi_points as f64;
    let cos_sin_phi: Vec<(f64, f64)> = (0..phi_points)
        .map(|k| {
            let phi = (k as f64 + 0.5) * dphi;
            (phi.cos(), phi.sin())
        })
        .collect();
    let mut total = 0.0;
    for p in 0..theta_panels {
        let mid = (p as f64 + 0.5) * panel;
        for (x, w) in gx.iter().zip(&gw) {
            let theta = mid + 0.5 * panel * x;
            let st = theta.sin();
            let ring: f64 = cos_sin_phi.iter().map(|&(c, s)| pattern_from_cosines(n, st * c, st * s)).sum();
            total += 0.5 * panel * w * st * ring * dphi;
        }
    }
    // 2 hemispheres x 4 quadrants
    8.0 * total
}

/// `G0(N)` by quadrature over the sphere, refined by doubling both resolutions
/// until two levels agree to `rtol`. Returns `(G0, |last change| / value)`.
pub fn g0_quadrature(n: u32, rtol: f64) -> (f64, f64) {
    let mut panels = (n as usize).max(4);
    let mut phi = (4 * n as usize).max(16);
    let mut prev = sphere_integral(n, panels, phi);
    let mut rel = f64::INFINITY;
    for _ in 0..10 {
        panels *= 2;
        phi *= 2;
        let cur = sphere_integral(n, panels, phi);
        rel = ((cur - prev) / cur).abs();
        prev = cur;
        if rel <= rtol {
            break;
        }
    }
    (4.0 * PI / prev, rel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cos_half_pi_matches_std_cos() {
        for k in 0..=2000 {
            let c = -1.0 + k as f64 * 1e-3;
            let exact = (FRAC_PI_2 * c).cos();
            assert!((cos_half_pi(c) - exact).abs() < 4e-16, "c = {c}");
        }
    }

    #[test]
    fn chebyshev_kernel_matches_sine_ratio() {
        for n in [1u32, 2, 3, 7, 20, 33] {
            for k in 1..400 {
                let psi = -6.0 + k as f64 * 0.03 + 1e-3;
                let direct = (n as f64 * psi / 2.0).sin() / (n as f64 * (psi / 2.0).sin());
                assert!((dirichlet(n, psi) - direct).abs() < 1e-12, "n={n} psi={psi}");
            }
            assert_eq!(dirichlet(n, 0.0), 1.0);
            // Removable singularity at psi = 2 pi: |D| = 1.
            assert!((dirichlet(n, 2.0 * PI).abs() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn lanes_agree_with_scalar_pattern() {
        let cx: [f64; LANES] = std::array::from_fn(|l| [0.0, 0.01, -0.2, 0.5, 0.999, -1.0, 0.33, 0.1][l % 8]);
        let cy: [f64; LANES] = std::array::from_fn(|l| [0.0, -0.03, 0.2, 0.05, 0.0, 0.7, -0.33, 0.1][(l + 3) % 8]);
        for n in [1u32, 2, 20] {
            let out = pattern_lanes(n, &cx, &cy);
            for l in 0..LANES {
                let want = power_pattern(n, PI * cx[l], PI * cy[l]);
                assert!((out[l] - want).abs() < 1e-13, "n={n} lane={l}");
            }
        }
    }

    #[test]
    fn chebyshev_ladder_matches_the_recurrence() {
        // x = cos(pi c / 2) for c over [-1, 1], including the nulls and boresight
        let x: [f64; LANES] = std::array::from_fn(|l| (FRAC_PI_2 * (-1.0 + 2.0 * l as f64 / (LANES - 1) as f64)).cos());
        for n in 2..=MAX_ELEMENTS {
            let ladder = chebyshev_u_lanes(n, &x);
            for l in 0..LANES {
                let want = chebyshev_u_scaled(n, x[l]) * n as f64;
                assert!(
                    (ladder[l] - want).abs() <= 1e-12 * n as f64 * n as f64,
                    "n={n} x={} {} {want}",
                    x[l],
                    ladder[l]
                );
            }
        }
    }

    #[test]
    fn const_ladder_and_parts_are_the_ladder_bit_for_bit() {
        // the quadrature's amplitudes (the ladder compiled for N = 20, blocks in parts) against
        // the Monte Carlo's single pass, bit for bit, over cosines across [-1, 1] with the nulls,
        // boresight and both signs, for every size up to 64 (20 takes the constant ladder)
        let c = |k: usize| -1.0 + 2.0 * ((k * 7919) % 4001) as f64 / 4000.0;
        let x: [f64; 32] = std::array::from_fn(|l| (FRAC_PI_2 * c(l)).cos());
        let want = chebyshev_u_lanes(20, &x);
        let got = chebyshev_u_const::<32, 20>(&x);
        for l in 0..32 {
            assert_eq!(got[l].to_bits(), want[l].to_bits(), "lane {l}");
        }
        for n in 1..=64u32 {
            for shift in 0..50 {
                let cx: [f64; 32] = std::array::from_fn(|l| c(l + 32 * shift));
                let cy: [f64; 32] = std::array::from_fn(|l| c(l + 32 * shift + 1601));
                let (one, parts) = (amplitude_lanes(n, &cx, &cy), amplitude_lanes_in_parts(n, &cx, &cy));
                let small = amplitude_lanes_in_parts::<8>(n, cx[..8].try_into().unwrap(), cy[..8].try_into().unwrap());
                for l in 0..32 {
                    assert_eq!(parts[l].to_bits(), one[l].to_bits(), "n {n} lane {l}");
                }
                for l in 0..8 {
                    assert_eq!(small[l].to_bits(), one[l].to_bits(), "n {n} lane {l} (8 lanes)");
                }
            }
        }
    }

    #[test]
    fn g0_of_single_element_is_one() {
        assert!((g0(1) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn g0_lattice_sum_matches_quadrature() {
        for n in 1..=32u32 {
            let (q, _) = g0_quadrature(n, 1e-12);
            let l = g0(n);
            assert!(((q - l) / l).abs() < 1e-9, "n={n}: quadrature {q} lattice {l}");
        }
    }

    #[test]
    fn g0_of_20_matches_reference() {
        let v = g0(20);
        assert!((v - 609.988).abs() < 1e-3, "{v}");
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w) = gauss_legendre(16);
        // integral of x^30 over [-1,1] = 2/31 (degree 2*16-1 = 31 is exact)
        let s: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(30)).sum();
        assert!((s - 2.0 / 31.0).abs() < 1e-14);
    }
}
