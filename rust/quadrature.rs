//! Deterministic outage by polar quadrature over the shared fluctuation (issue 6).
//!
//! Every link sees the same `Theta = (Theta_x, Theta_y)`, i.i.d. `N(0, sigma^2)`.
//! In polar form `Theta = r (cos w, sin w)` the direction `w` is uniform on
//! `[0, 2 pi)` and the radius `r` is Rayleigh(sigma), independent of `w`, so
//!
//! `Pr[gamma_i < gamma_th | LoS] = (1 / 2 pi) int_0^{2 pi} M_i(w) dw`,
//! `M_i(w) = sum over outage intervals [a, b] along the ray of exp(-a^2/2s^2) - exp(-b^2/2s^2)`.
//!
//! Per direction the outage intervals come from the sign of
//! `f_i(r) = S_i - gamma_th (I_i + N_i)`, evaluated by [`LinkSet::block_powers`]
//! (the Monte Carlo kernel, so the physics has one source of truth; `f < 0` is
//! exactly the Monte Carlo outage test `S < gamma_th (I + N)`):
//! 1. a uniform scan `r_k = k h` on `[0, r_max]`; `r_max` puts the Rayleigh tail
//!    `exp(-r_max^2 / 2 sigma^2)` at `atol / 100`;
//! 2. every sign change between scan points is a bracket; every scan point that
//!    is a local extremum of `f` toward zero whose parabola through its
//!    neighbours predicts a crossing (or a much deeper dip) is probed by
//!    successive parabolic interpolation, which finds narrow outage dips (near a
//!    null of the desired beam) and narrow non-outage bumps between scan points;
//! 3. each bracket is refined by the Illinois variant of regula falsi with a
//!    bisection safeguard, until the Rayleigh mass inside it is below
//!    `1e-3 max(atol, rtol q)`;
//! 4. the exact Rayleigh masses of the outage intervals are summed (the state
//!    at `r_max` is taken to hold beyond it; the tail mass is added to the error).
//!
//! Directions are `w_k = 2 pi k / n` (periodic trapezoid rule). Level `l`
//! uses `n = 16 * 2^l` directions and a scan step of `lobe / d_l` with
//! `lobe = 2 / N_max` radians (one side-lobe width of the largest array: every
//! direction cosine moves by at most `|dTheta|`) and `d_l = min(4 * 2^l, 32)`
//! points per lobe (for N = 20: 5.7 deg / d_l, 0.36 deg at level 2). Once the
//! scan density is capped, a level reuses the previous level's directions (its
//! even ones) and computes only the new ones.
//!
//! Error control: the error estimate of level `l`, the analogue of a Monte
//! Carlo standard error, is `max(|q_l - q_(l-1)|, |q_(l-1) - q_(l-2)| / 2)` plus
//! the tail mass, per link and LoS state; the last difference alone can be small
//! by chance while the level errors still oscillate, so the estimate assumes no
//! better than first-order convergence per doubling. Refinement stops when every
//! estimate is within `max(atol, rtol q)`, but not before level 2 (64 against 32
//! directions) and not before the directions put 4 points on every side-lobe
//! width at radius 3 sigma (`n >= 2 pi 3 sigma 4 / lobe`; coarser levels can
//! agree by chance). No level is started beyond `max_levels` or when it would
//! take the work past `WORK_BUDGET` (about 3 s); the estimate then reports
//! `converged = false` with the error estimate of the last level.
//!
//! Scan resolution and what it can miss: an outage interval (or a gap in one)
//! narrower than the scan step whose dip does not show in three neighbouring
//! scan points as a parabola crossing zero (or falling below a quarter of the
//! middle point's value) is missed at one level; the next level halves the step
//! (down to lobe / 32) and doubles the directions, and the level comparison
//! turns a miss into a large error estimate and another level.
//!
//! Determinism: directions are cut into fixed chunks of `CHUNK_DIRS`; each chunk
//! is computed alone and the per-direction masses are summed in index order, so
//! the result is bit-identical at any thread count.

use std::f64::consts::PI;

use rayon::prelude::*;

use crate::antenna::LANES;
use crate::cancel::Cancel;
use crate::channel::{FluctuationBlock, LinkSet};
use crate::error::{CoreError, Result};
use crate::memory;
use crate::outage::{Job, OutageEstimate};
use crate::scenario::{Geometry, Scenario};

/// Default relative tolerance on every conditional outage.
pub const DEFAULT_RTOL: f64 = 1e-3;
/// Default absolute tolerance on every conditional outage.
pub const DEFAULT_ATOL: f64 = 1e-12;
/// Smallest accepted absolute tolerance (the Rayleigh tail is cut at `atol / 100`).
pub const MIN_ATOL: f64 = 1e-15;
/// Largest accepted tolerance (absolute or relative).
pub const MAX_TOL: f64 = 0.5;
/// Default and largest number of refinement levels (level 10 has 16384 directions).
pub const DEFAULT_MAX_LEVELS: u32 = 10;
pub const MAX_LEVELS: u32 = 12;

const FIRST_DIRECTIONS: usize = 16;
const FIRST_SCAN_DENSITY: usize = 4;
const MAX_SCAN_DENSITY: usize = 32;
const MIN_STOP_LEVEL: u32 = 2;
const DIRECTIONS_PER_LOBE: f64 = 4.0;
const MIN_SCAN_INTERVALS: usize = 8;
const CHUNK_DIRS: usize = 8;
const PROBE_ROUNDS: u32 = 6;
const MAX_ROOT_ITERATIONS: u32 = 100;
/// Work after which no further level is started, in units of one pattern
/// recurrence step: 3e7 SINR evaluations of six links with N = 20 (about 3 s).
pub const WORK_BUDGET: f64 = 3e7 * 36.0 * 20.0;

/// Quadrature settings.
#[derive(Debug, Clone, Copy)]
pub struct QuadratureOptions {
    pub geometry: Geometry,
    /// Relative tolerance on `Pr[outage | LoS]` (and `| NLoS`), in [0, 0.5].
    pub rtol: f64,
    /// Absolute tolerance on the same, in [1e-15, 0.5].
    pub atol: f64,
    /// Most refinement levels, in [2, 12].
    pub max_levels: u32,
}

impl QuadratureOptions {
    pub fn new(geometry: Geometry) -> Self {
        QuadratureOptions { geometry, rtol: DEFAULT_RTOL, atol: DEFAULT_ATOL, max_levels: DEFAULT_MAX_LEVELS }
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.rtol.is_finite() && (0.0..=MAX_TOL).contains(&self.rtol)) {
            return Err(CoreError::out_of_range("rtol", self.rtol, &format!("[0, {MAX_TOL}]")));
        }
        if !(self.atol.is_finite() && (MIN_ATOL..=MAX_TOL).contains(&self.atol)) {
            return Err(CoreError::out_of_range("atol", self.atol, &format!("[{MIN_ATOL:e}, {MAX_TOL}]")));
        }
        if !(MIN_STOP_LEVEL..=MAX_LEVELS).contains(&self.max_levels) {
            return Err(CoreError::out_of_range(
                "max_levels",
                self.max_levels,
                &format!("an integer in [{MIN_STOP_LEVEL}, {MAX_LEVELS}]"),
            ));
        }
        Ok(())
    }
}

/// Outage of one topology by quadrature.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadratureEstimate {
    /// `per_link`, `outage_given_los`, `p_los` as for Monte Carlo; `stderr` holds
    /// the error estimate of `per_link`; `samples` counts SINR evaluations (one
    /// fluctuation point, all links), over all levels.
    pub estimate: OutageEstimate,
    /// Error estimate of `outage_given_los`.
    pub error_given_los: Vec<f64>,
    /// `Pr[gamma_i < gamma_th | NLoS]` (1 when NLoS is blocked).
    pub outage_given_nlos: Vec<f64>,
    /// Error estimate of `outage_given_nlos` (0 when blocked).
    pub error_given_nlos: Vec<f64>,
    /// Index of the last level computed (0 when `sigma_theta = 0`).
    pub levels: u32,
    /// Directions of the last level.
    pub directions: usize,
    /// Radial scan step of the last level, rad.
    pub scan_step_rad: f64,
    /// Radial cut-off, rad.
    pub r_max_rad: f64,
    /// Whether the error estimate reached `max(atol, rtol q)` everywhere.
    pub converged: bool,
}

/// `f` of every link and LoS state for fluctuation points `pts`, laid out
/// `(point, state, link)`; `noise[c * m + i]` is the noise of link i in state c.
fn eval_points(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the variant is compiled for.
            return unsafe { eval_points_avx512(links, noise, pts, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe { eval_points_avx2(links, noise, pts, out) };
        }
    }
    eval_points_generic(links, noise, pts, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn eval_points_avx512(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], out: &mut [f64]) {
    eval_points_generic(links, noise, pts, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn eval_points_avx2(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], out: &mut [f64]) {
    eval_points_generic(links, noise, pts, out)
}

#[inline(always)]
fn eval_points_generic(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], out: &mut [f64]) {
    let m = links.m;
    let nc = noise.len() / m;
    let th = links.gamma_th;
    let mut sig = vec![[0.0; LANES]; m];
    let mut int = vec![[0.0; LANES]; m];
    let mut tx = [0.0; LANES];
    let mut ty = [0.0; LANES];
    for (b, chunk) in pts.chunks(LANES).enumerate() {
        for (l, p) in chunk.iter().enumerate() {
            tx[l] = p[0];
            ty[l] = p[1];
        }
        let block = FluctuationBlock::from_angles(&tx[..chunk.len()], &ty[..chunk.len()]);
        links.block_powers(&block, &mut sig, &mut int);
        for l in 0..chunk.len() {
            let base = (b * LANES + l) * nc * m;
            for c in 0..nc {
                for i in 0..m {
                    // Same expression as the Monte Carlo test S < th (I + N).
                    out[base + c * m + i] = sig[i][l] - th * (int[i][l] + noise[c * m + i]);
                }
            }
        }
    }
}

/// `f` of one (state, link) item per point: `items[n] = c * m + i` for `pts[n]`.
/// Points are grouped by link so each block evaluates one link's `m` patterns
/// ([`LinkSet::link_powers`]) instead of all `m^2`; the values are bit-identical to
/// the matching entries of [`eval_points`].
fn eval_items(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], items: &[usize], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the variant is compiled for.
            return unsafe { eval_items_avx512(links, noise, pts, items, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe { eval_items_avx2(links, noise, pts, items, out) };
        }
    }
    eval_items_generic(links, noise, pts, items, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn eval_items_avx512(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], items: &[usize], out: &mut [f64]) {
    eval_items_generic(links, noise, pts, items, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn eval_items_avx2(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], items: &[usize], out: &mut [f64]) {
    eval_items_generic(links, noise, pts, items, out)
}

#[inline(always)]
fn eval_items_generic(links: &LinkSet, noise: &[f64], pts: &[[f64; 2]], items: &[usize], out: &mut [f64]) {
    let m = links.m;
    let th = links.gamma_th;
    let mut tx = [0.0; LANES];
    let mut ty = [0.0; LANES];
    for i in 0..m {
        let idx: Vec<usize> = (0..pts.len()).filter(|&n| items[n] % m == i).collect();
        for chunk in idx.chunks(LANES) {
            for (l, &n) in chunk.iter().enumerate() {
                tx[l] = pts[n][0];
                ty[l] = pts[n][1];
            }
            let block = FluctuationBlock::from_angles(&tx[..chunk.len()], &ty[..chunk.len()]);
            let (sig, int) = links.link_powers(i, &block);
            for (l, &n) in chunk.iter().enumerate() {
                // Same expression as the Monte Carlo test S < th (I + N).
                out[n] = sig[l] - th * (int[l] + noise[items[n]]);
            }
        }
    }
}

/// Rayleigh survival `exp(-r^2 / 2 sigma^2)`.
#[inline]
fn tail(r: f64, inv_2s2: f64) -> f64 {
    (-r * r * inv_2s2).exp()
}

/// Rayleigh mass of `[a, b]`, `a <= b`, without cancellation for close ends.
#[inline]
fn mass(a: f64, b: f64, inv_2s2: f64) -> f64 {
    -tail(a, inv_2s2) * (-(b - a) * (b + a) * inv_2s2).exp_m1()
}

/// What one level needs to compute a chunk of directions.
struct Plan<'a> {
    links: &'a LinkSet,
    /// Noise per (state, link), transmit-referred.
    noise: Vec<f64>,
    nc: usize,
    inv_2s2: f64,
    /// Scan intervals and step.
    k: usize,
    h: f64,
    /// Mass tolerance per bracket, per (state, link).
    tau: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Bracket {
    item: usize,
    a: f64,
    b: f64,
    fa: f64,
    fb: f64,
    side: i8,
    iterations: u32,
    width_check: f64,
    bisect: bool,
    /// First proposal (NaN: the secant).
    guess: f64,
}

#[derive(Debug, Clone, Copy)]
struct Probe {
    item: usize,
    x: [f64; 3],
    f: [f64; 3],
    /// +1 for a dip of a positive f toward 0, -1 for a bump of a negative f.
    s: f64,
    rounds: u32,
}

/// Vertex `(t, p(t))` of the parabola through three points, if it opens away from zero
/// in the direction of `s` (a minimum for `s = +1`, a maximum for `s = -1`).
fn vertex(x: &[f64; 3], f: &[f64; 3], s: f64) -> Option<(f64, f64)> {
    let d01 = (f[1] - f[0]) / (x[1] - x[0]);
    let d12 = (f[2] - f[1]) / (x[2] - x[1]);
    let d012 = (d12 - d01) / (x[2] - x[0]);
    // written so that a NaN curvature (coincident points) also declines
    if s * d012 <= 0.0 || d012.is_nan() {
        return None;
    }
    let t = 0.5 * (x[0] + x[1]) - d01 / (2.0 * d012);
    let v = f[0] + d01 * (t - x[0]) + d012 * (t - x[0]) * (t - x[1]);
    (t.is_finite() && v.is_finite()).then_some((t, v))
}

/// A probe continues while its parabola predicts a crossing or a dip much
/// deeper than the best point seen (the scan under-resolves it).
fn probe_wanted(x: &[f64; 3], f: &[f64; 3], s: f64) -> Option<f64> {
    let (t, v) = vertex(x, f, s)?;
    (s * v < 0.25 * s * f[1]).then_some(t)
}

/// Keeps a probe point strictly inside the bracket and away from the middle point.
fn probe_point(p: &Probe, t: f64) -> f64 {
    let [x0, x1, x2] = p.x;
    let min_gap = 1e-3 * (x2 - x0);
    if !(t > x0 + min_gap && t < x2 - min_gap) || (t - x1).abs() < min_gap {
        // golden-section step into the larger side
        return if x2 - x1 > x1 - x0 { x1 + 0.381_966 * (x2 - x1) } else { x1 - 0.381_966 * (x1 - x0) };
    }
    t
}

/// First guess for the root in scan interval `[j h, (j+1) h]`: inverse cubic
/// interpolation `r(f)` through the scan points `j-1..=j+2` (clipped to the
/// scan), where `f` is strictly monotone over them; NaN otherwise. Its error
/// is O(h^4) against O(h^2) for the secant, which saves Illinois steps.
fn inverse_interpolation(j: usize, k: usize, h: f64, f: impl Fn(usize) -> f64) -> f64 {
    let lo = j.saturating_sub(1);
    let hi = (j + 2).min(k);
    let idx: Vec<usize> = (lo..=hi).collect();
    let fs: Vec<f64> = idx.iter().map(|&i| f(i)).collect();
    let rising = fs[fs.len() - 1] > fs[0];
    if !fs.windows(2).all(|w| if rising { w[1] > w[0] } else { w[1] < w[0] }) {
        return f64::NAN;
    }
    // Lagrange form of r(f) at f = 0
    let mut r = 0.0;
    for (a, &ia) in idx.iter().enumerate() {
        let mut w = ia as f64 * h;
        for (b, _) in idx.iter().enumerate() {
            if a != b {
                w *= (0.0 - fs[b]) / (fs[a] - fs[b]);
            }
        }
        r += w;
    }
    r
}

/// Conditional outage masses of each direction of a chunk: `(state, link)` per
/// direction, and the number of SINR evaluations.
fn chunk_masses(plan: &Plan<'_>, dirs: &[(f64, f64)]) -> (Vec<f64>, u64) {
    let links = plan.links;
    let (m, nc, k) = (links.m, plan.nc, plan.k);
    let per_point = nc * m;
    let items = dirs.len() * per_point;
    let item_dir = |item: usize| item / per_point;
    let item_cm = |item: usize| item % per_point;
    let point = |d: usize, r: f64| [r * dirs[d].0, r * dirs[d].1];
    let mut evals = 0u64;

    // 1. scan
    let mut pts = Vec::with_capacity(dirs.len() * (k + 1));
    for d in 0..dirs.len() {
        for j in 0..=k {
            pts.push(point(d, j as f64 * plan.h));
        }
    }
    let mut scan = vec![0.0; pts.len() * per_point];
    eval_points(links, &plan.noise, &pts, &mut scan);
    evals += pts.len() as u64;
    let f_at = |d: usize, j: usize, cm: usize| scan[(d * (k + 1) + j) * per_point + cm];

    // 2. brackets from sign changes, probes at extrema toward zero
    let mut brackets = Vec::new();
    let mut probes = Vec::new();
    for item in 0..items {
        let (d, cm) = (item_dir(item), item_cm(item));
        for j in 0..k {
            let (fa, fb) = (f_at(d, j, cm), f_at(d, j + 1, cm));
            if (fa < 0.0) != (fb < 0.0) {
                let (a, b) = (j as f64 * plan.h, (j + 1) as f64 * plan.h);
                let guess = inverse_interpolation(j, k, plan.h, |jj| f_at(d, jj, cm));
                brackets.push(Bracket {
                    item,
                    a,
                    b,
                    fa,
                    fb,
                    side: 0,
                    iterations: 0,
                    width_check: b - a,
                    bisect: false,
                    guess,
                });
            }
        }
        for j in 1..k {
            let f = [f_at(d, j - 1, cm), f_at(d, j, cm), f_at(d, j + 1, cm)];
            let neg = f[1] < 0.0;
            if (f[0] < 0.0) != neg || (f[2] < 0.0) != neg {
                continue;
            }
            if !(f[1].abs() < f[0].abs() && f[1].abs() <= f[2].abs()) {
                continue;
            }
            let s = if neg { -1.0 } else { 1.0 };
            let x = [(j - 1) as f64 * plan.h, j as f64 * plan.h, (j + 1) as f64 * plan.h];
            if probe_wanted(&x, &f, s).is_some() {
                probes.push(Probe { item, x, f, s, rounds: 0 });
            }
        }
    }

    // 3. probes: successive parabolic interpolation, all probes of the chunk batched
    let mut active: Vec<Probe> = probes;
    let mut values = Vec::new();
    while !active.is_empty() {
        let mut props = Vec::with_capacity(active.len());
        let mut prop_items = Vec::with_capacity(active.len());
        let mut ts = Vec::with_capacity(active.len());
        let mut keep = Vec::with_capacity(active.len());
        for p in &active {
            if let Some(t) = probe_wanted(&p.x, &p.f, p.s) {
                if p.rounds < PROBE_ROUNDS {
                    let t = probe_point(p, t);
                    ts.push(t);
                    props.push(point(item_dir(p.item), t));
                    prop_items.push(item_cm(p.item));
                    keep.push(*p);
                }
            }
        }
        if keep.is_empty() {
            break;
        }
        values.resize(props.len(), 0.0);
        eval_items(links, &plan.noise, &props, &prop_items, &mut values);
        evals += props.len() as u64;
        active.clear();
        for (n, mut p) in keep.into_iter().enumerate() {
            let t = ts[n];
            let ft = values[n];
            let [x0, x1, x2] = p.x;
            if (ft < 0.0) != (p.s < 0.0) {
                // crossing found: two brackets around t
                let (lo, flo, hi, fhi) = if t < x1 { (x0, p.f[0], x1, p.f[1]) } else { (x1, p.f[1], x2, p.f[2]) };
                for (a, fa, b, fb) in [(lo, flo, t, ft), (t, ft, hi, fhi)] {
                    brackets.push(Bracket {
                        item: p.item,
                        a,
                        b,
                        fa,
                        fb,
                        side: 0,
                        iterations: 0,
                        width_check: b - a,
                        bisect: false,
                        guess: f64::NAN,
                    });
                }
                continue;
            }
            let closer = p.s * ft < p.s * p.f[1];
            (p.x, p.f) = match (t < x1, closer) {
                (true, true) => ([x0, t, x1], [p.f[0], ft, p.f[1]]),
                (true, false) => ([t, x1, x2], [ft, p.f[1], p.f[2]]),
                (false, true) => ([x1, t, x2], [p.f[1], ft, p.f[2]]),
                (false, false) => ([x0, x1, t], [p.f[0], p.f[1], ft]),
            };
            p.rounds += 1;
            active.push(p);
        }
    }

    // 4. Illinois refinement of all brackets of the chunk, batched
    let mut roots: Vec<(usize, f64)> = Vec::with_capacity(brackets.len());
    let mut live: Vec<Bracket> = brackets;
    while !live.is_empty() {
        let mut props = Vec::with_capacity(live.len());
        let mut prop_items = Vec::with_capacity(live.len());
        let mut xs = Vec::with_capacity(live.len());
        for br in &live {
            let secant = (br.a * br.fb - br.b * br.fa) / (br.fb - br.fa);
            let x = if br.iterations == 0 && br.guess > br.a && br.guess < br.b {
                br.guess
            } else if br.bisect || !(secant > br.a && secant < br.b) {
                0.5 * (br.a + br.b)
            } else {
                secant
            };
            xs.push(x);
            props.push(point(item_dir(br.item), x));
            prop_items.push(item_cm(br.item));
        }
        values.resize(props.len(), 0.0);
        eval_items(links, &plan.noise, &props, &prop_items, &mut values);
        evals += props.len() as u64;
        let mut next = Vec::with_capacity(live.len());
        for (n, mut br) in live.into_iter().enumerate() {
            let x = xs[n];
            let fx = values[n];
            if (fx < 0.0) == (br.fa < 0.0) {
                br.a = x;
                br.fa = fx;
                if br.side == -1 {
                    br.fb *= 0.5;
                }
                br.side = -1;
            } else {
                br.b = x;
                br.fb = fx;
                if br.side == 1 {
                    br.fa *= 0.5;
                }
                br.side = 1;
            }
            br.iterations += 1;
            br.bisect = false;
            if br.iterations % 4 == 0 {
                // safeguard: four steps must at least halve the bracket
                let w = br.b - br.a;
                br.bisect = w > 0.5 * br.width_check;
                br.width_check = w;
            }
            let tau = plan.tau[item_cm(br.item)];
            let tiny = br.b - br.a <= 4.0 * f64::EPSILON * br.b.abs().max(f64::MIN_POSITIVE);
            if mass(br.a, br.b, plan.inv_2s2) <= tau || tiny || br.iterations >= MAX_ROOT_ITERATIONS {
                let secant = (br.a * br.fb - br.b * br.fa) / (br.fb - br.fa);
                let r = if secant >= br.a && secant <= br.b { secant } else { 0.5 * (br.a + br.b) };
                roots.push((br.item, r));
            } else {
                next.push(br);
            }
        }
        live = next;
    }

    // 5. masses of the outage intervals, item by item
    roots.sort_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
    let mut out = vec![0.0; items];
    let mut r = 0;
    for (item, slot) in out.iter_mut().enumerate() {
        let (d, cm) = (item_dir(item), item_cm(item));
        let mut inside = f_at(d, 0, cm) < 0.0;
        let mut start = 0.0;
        let mut total = 0.0;
        while r < roots.len() && roots[r].0 == item {
            let x = roots[r].1;
            if inside {
                total += mass(start, x, plan.inv_2s2);
            }
            inside = !inside;
            start = x;
            r += 1;
        }
        if inside {
            total += tail(start, plan.inv_2s2);
        }
        *slot = total;
    }
    (out, evals)
}

/// Noise per (state, link): LoS, then NLoS when it is not blocked.
fn state_noise(links: &LinkSet) -> Vec<f64> {
    let mut noise = links.noise_los.clone();
    if let Some(f) = links.nlos_noise_factor {
        noise.extend(links.noise_los.iter().map(|n| n * f));
    }
    noise
}

/// Outage of one topology by polar quadrature (parallel over directions).
pub fn outage_quadrature(sc: &Scenario, job: &Job, opts: &QuadratureOptions) -> Result<QuadratureEstimate> {
    Ok(outage_quadrature_batch(sc, std::slice::from_ref(job), opts)?.remove(0))
}

/// Quadrature outage of many topologies (each refined on its own; parallel over
/// topologies and directions).
pub fn outage_quadrature_batch(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
) -> Result<Vec<QuadratureEstimate>> {
    outage_quadrature_batch_with_cancel(sc, jobs, opts, &Cancel::never())
}

/// [`outage_quadrature_batch`] with a [`Cancel`] token polled before every level and
/// every chunk of directions.
pub fn outage_quadrature_batch_with_cancel(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
    cancel: &Cancel,
) -> Result<Vec<QuadratureEstimate>> {
    sc.validate()?;
    opts.validate()?;
    let m_max = jobs.iter().map(|j| j.topology.len()).max().unwrap_or(0);
    // per job its link set; per running job the masses of two levels, (directions, state, link)
    let level_bytes = 3.0 * 8.0 * (FIRST_DIRECTIONS << opts.max_levels) as f64 * 2.0 * m_max as f64;
    let running = rayon::current_num_threads().min(jobs.len()) as f64;
    memory::check("jobs", jobs.len(), jobs.len() as f64 * memory::job_bytes(m_max) + running * level_bytes)?;
    let links: Vec<LinkSet> = jobs
        .iter()
        .enumerate()
        .map(|(k, j)| {
            cancel.check()?;
            LinkSet::new(sc, &j.topology, j.antennas.as_deref(), opts.geometry).map_err(|e| {
                if jobs.len() > 1 {
                    CoreError::Invalid(format!("job {k}: {e}"))
                } else {
                    e
                }
            })
        })
        .collect::<Result<_>>()?;
    links.par_iter().map(|l| estimate(sc, l, opts, cancel)).collect()
}

fn estimate(sc: &Scenario, links: &LinkSet, opts: &QuadratureOptions, cancel: &Cancel) -> Result<QuadratureEstimate> {
    let m = links.m;
    let noise = state_noise(links);
    let nc = noise.len() / m;
    let sigma = sc.sigma_theta_rad();

    if sigma == 0.0 {
        // No fluctuation: the outage indicator at boresight, exactly.
        let mut f = vec![0.0; nc * m];
        eval_points(links, &noise, &[[0.0, 0.0]], &mut f);
        let q: Vec<f64> = f.iter().map(|&v| if v < 0.0 { 1.0 } else { 0.0 }).collect();
        return Ok(finish(links, &q, &vec![0.0; nc * m], 1, 0, 1, 0.0, 0.0, true));
    }

    let tail_mass = 0.01 * opts.atol;
    let r_max = sigma * (-2.0 * tail_mass.ln()).sqrt();
    let n_max = links.n_tx.iter().copied().max().unwrap_or(1).max(1);
    let lobe = 2.0 / n_max as f64;
    let inv_2s2 = 0.5 / (sigma * sigma);

    // Levels may stop only once the directions resolve the angular structure:
    // at radius r a side lobe spans lobe / r radians of w, and the trapezoid rule
    // needs a few points per lobe there to be in its convergent regime (before
    // that two levels can agree by chance). r_eff = 3 sigma carries all but 1e-4
    // of the Rayleigh mass; 4 points per lobe width.
    let r_eff = (3.0 * sigma).min(r_max);
    // one SINR evaluation: m^2 patterns, each a recurrence of N_max steps
    let work_per_eval = (m * m) as f64 * n_max as f64;
    let n_resolve = 2.0 * PI * r_eff * DIRECTIONS_PER_LOBE / lobe;
    let mut min_stop = MIN_STOP_LEVEL;
    while ((FIRST_DIRECTIONS << min_stop) as f64) < n_resolve && min_stop < MAX_LEVELS {
        min_stop += 1;
    }
    let mut prev: Option<Vec<f64>> = None;
    let mut diff_prev: Option<Vec<f64>> = None;
    // per-direction masses of the last level and its scan size, reused when the
    // next level keeps the scan (the directions of level l are the even ones of l + 1)
    let mut last: Option<(usize, Vec<f64>)> = None;
    let mut q = vec![0.0; nc * m];
    let mut err = vec![f64::INFINITY; nc * m];
    let mut evals = 0u64;
    let mut converged = false;
    let (mut level, mut done) = (0, 0);
    let (mut n_dirs, mut h) = (FIRST_DIRECTIONS, 0.0);
    loop {
        cancel.check()?;
        let n = FIRST_DIRECTIONS << level;
        let density = (FIRST_SCAN_DENSITY << level).min(MAX_SCAN_DENSITY);
        let k = ((r_max * density as f64 / lobe).ceil() as usize).max(MIN_SCAN_INTERVALS);
        let reuse = last.as_ref().filter(|(k_last, _)| *k_last == k).map(|(_, v)| v);
        let fresh: Vec<usize> = if reuse.is_some() { (1..n).step_by(2).collect() } else { (0..n).collect() };
        // The next level would exceed the work budget (its scan plus about as
        // much again for the roots): report the last one, unconverged. Levels 0
        // and 1 always run, to have an error estimate.
        if level >= 2 && (evals + 2 * (fresh.len() * (k + 1)) as u64) as f64 * work_per_eval > WORK_BUDGET {
            break;
        }
        (n_dirs, h) = (n, r_max / k as f64);
        let tau: Vec<f64> =
            (0..nc * m).map(|cm| 1e-3 * opts.atol.max(opts.rtol * prev.as_ref().map_or(0.0, |p| p[cm]))).collect();
        let plan = Plan { links, noise: noise.clone(), nc, inv_2s2, k, h, tau };
        let dirs: Vec<(f64, f64)> = fresh
            .iter()
            .map(|&j| {
                let w = 2.0 * PI * j as f64 / n as f64;
                (w.cos(), w.sin())
            })
            .collect();
        let parts: Vec<(Vec<f64>, u64)> = dirs
            .par_chunks(CHUNK_DIRS)
            .map(|chunk| if cancel.is_cancelled() { (Vec::new(), 0) } else { chunk_masses(&plan, chunk) })
            .collect();
        cancel.check()?;
        let mut computed = Vec::with_capacity(fresh.len() * nc * m);
        for (masses, e) in parts {
            evals += e;
            computed.extend(masses);
        }
        let per_dir: Vec<f64> = match reuse {
            // interleave: even directions from the last level, odd ones new
            Some(old) => (0..n)
                .flat_map(|j| {
                    let src = if j % 2 == 0 { &old[(j / 2) * nc * m..] } else { &computed[(j / 2) * nc * m..] };
                    src[..nc * m].iter().copied()
                })
                .collect(),
            None => computed,
        };
        // fixed-order reduction: direction by direction
        let mut sum = vec![0.0; nc * m];
        for d in per_dir.chunks(nc * m) {
            for (s, v) in sum.iter_mut().zip(d) {
                *s += v;
            }
        }
        q = sum.iter().map(|s| s / n as f64).collect();
        done = level;
        if let Some(p) = &prev {
            // The last difference alone can be small by chance (the level errors
            // oscillate while side-lobe features are being resolved): the error
            // estimate is the larger of it and half the difference before, i.e.
            // it assumes no better than first-order convergence per doubling.
            let diff: Vec<f64> = q.iter().zip(p).map(|(a, b)| (a - b).abs()).collect();
            err = diff
                .iter()
                .enumerate()
                .map(|(cm, d)| d.max(0.5 * diff_prev.as_ref().map_or(0.0, |v: &Vec<f64>| v[cm])) + tail_mass)
                .collect();
            diff_prev = Some(diff);
            let ok = q.iter().zip(&err).all(|(v, e)| *e <= opts.atol.max(opts.rtol * v));
            if ok && level >= min_stop {
                converged = true;
                break;
            }
        }
        if level >= opts.max_levels {
            break;
        }
        prev = Some(q.clone());
        last = Some((k, per_dir));
        level += 1;
    }
    Ok(finish(links, &q, &err, evals, done, n_dirs, h, r_max, converged))
}

#[allow(clippy::too_many_arguments)]
fn finish(
    links: &LinkSet,
    q: &[f64],
    err: &[f64],
    evals: u64,
    levels: u32,
    directions: usize,
    scan_step_rad: f64,
    r_max_rad: f64,
    converged: bool,
) -> QuadratureEstimate {
    let m = links.m;
    let p_los = links.budget.p_los.clone();
    let blocked = links.nlos_noise_factor.is_none();
    let q_los = q[..m].to_vec();
    let e_los = err[..m].to_vec();
    let (q_nlos, e_nlos) = if blocked { (vec![1.0; m], vec![0.0; m]) } else { (q[m..].to_vec(), err[m..].to_vec()) };
    let per_link: Vec<f64> = (0..m).map(|i| p_los[i] * q_los[i] + (1.0 - p_los[i]) * q_nlos[i]).collect();
    let stderr: Vec<f64> = (0..m).map(|i| p_los[i] * e_los[i] + (1.0 - p_los[i]) * e_nlos[i]).collect();
    QuadratureEstimate {
        estimate: OutageEstimate { per_link, stderr, outage_given_los: q_los, p_los, samples: evals },
        error_given_los: e_los,
        outage_given_nlos: q_nlos,
        error_given_nlos: e_nlos,
        levels,
        directions,
        scan_step_rad,
        r_max_rad,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Topology;
    use crate::outage::{outage, McOptions};

    fn job(uav: [f64; 3], sbs: Vec<[f64; 2]>) -> Job {
        Job { topology: Topology::new(uav, sbs).unwrap(), antennas: None }
    }

    /// `D_N(psi)^2` from the sine ratio (not the core's Chebyshev recurrence).
    fn dirichlet2(n: u32, psi: f64) -> f64 {
        let s = (0.5 * psi).sin();
        if s.abs() < 1e-300 {
            return 1.0;
        }
        let d = (n as f64 * 0.5 * psi).sin() / (n as f64 * s);
        d * d
    }

    #[test]
    fn mass_is_accurate_for_close_ends() {
        let inv = 0.5;
        let (a, b) = (1.0, 1.0 + 1e-9);
        // derivative of -exp(-r^2/2) is r exp(-r^2/2)
        let want = 1e-9 * (-0.5f64).exp();
        assert!((mass(a, b, inv) - want).abs() < 1e-6 * want);
    }

    #[test]
    fn zero_sigma_is_the_boresight_indicator() {
        let sc = Scenario { sigma_theta_deg: 0.0, ..Scenario::default() };
        let j = job([75.0, 75.0, 80.0], vec![[70.0, 70.0], [140.0, 10.0]]);
        let q = outage_quadrature(&sc, &j, &QuadratureOptions::new(Geometry::Exact3d)).unwrap();
        let mc = outage(&sc, &j, &McOptions { samples: 64, seed: 0, geometry: Geometry::Exact3d }).unwrap();
        assert_eq!(q.estimate.outage_given_los, mc.outage_given_los);
        assert!(q.converged && q.estimate.stderr.iter().all(|&e| e == 0.0));
    }

    /// One SBS straight below, no interference: along each direction the gain
    /// falls monotonically over the main lobe, so the outage is the Rayleigh mass
    /// beyond the radius where `G_a = c`, found here by bisection on the sine-ratio
    /// Dirichlet kernel and integrated by a fine trapezoid rule in w.
    #[test]
    fn single_link_matches_the_main_lobe_contour() {
        for (geometry, sigma_deg, c) in [(Geometry::Exact3d, 0.4, 0.5), (Geometry::Paper, 0.5, 0.3)] {
            let base = Scenario { sigma_theta_deg: sigma_deg, ..Scenario::default() };
            let j = job([75.0, 75.0, 60.0], vec![[75.0, 75.0]]);
            let links = LinkSet::new(&base, &j.topology, None, geometry).unwrap();
            // choose gamma_th so that outage <=> G_a < c
            let gamma_db = 10.0 * (c * links.tx_weight[0] / links.noise_los[0]).log10();
            let sc = Scenario { gamma_th_db: gamma_db, ..base };
            let links = LinkSet::new(&sc, &j.topology, None, geometry).unwrap();
            let c_exact = links.gamma_th * links.noise_los[0] / links.tx_weight[0];
            let n = 20;
            let gain = |tx: f64, ty: f64| match geometry {
                // SBS below: x' = e_x, y' = -e_y; R^T(-e_z) = (sin ty, -cos ty sin tx, .)
                Geometry::Exact3d => dirichlet2(n, PI * ty.sin()) * dirichlet2(n, PI * ty.cos() * tx.sin()),
                Geometry::Paper => dirichlet2(n, PI * tx.sin()) * dirichlet2(n, PI * ty.sin()),
            };
            let sigma = sc.sigma_theta_rad();
            let nw = 2048;
            let mut want = 0.0;
            for kw in 0..nw {
                let w = 2.0 * PI * kw as f64 / nw as f64;
                let (mut lo, mut hi) = (0.0, 0.09);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if gain(mid * w.cos(), mid * w.sin()) < c_exact {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                want += (-(0.5 * (lo + hi)).powi(2) / (2.0 * sigma * sigma)).exp() / nw as f64;
            }
            let opts = QuadratureOptions { rtol: 1e-6, atol: 1e-15, ..QuadratureOptions::new(geometry) };
            let got = outage_quadrature(&sc, &j, &opts).unwrap();
            let q = got.estimate.outage_given_los[0];
            assert!(got.converged, "{geometry:?}");
            assert!(want > 1e-12 && want < 1e-5, "{geometry:?}: reference {want}");
            assert!(((q - want) / want).abs() < 1e-6, "{geometry:?}: quadrature {q} reference {want}");
        }
    }

    #[test]
    fn agrees_with_monte_carlo() {
        let sc = Scenario::default();
        let sbs = vec![[60.0, 50.0], [120.0, 90.0], [20.0, 130.0], [100.0, 20.0]];
        for geometry in [Geometry::Exact3d, Geometry::Paper] {
            let j = job([70.0, 75.0, 70.0], sbs.clone());
            let q = outage_quadrature(&sc, &j, &QuadratureOptions::new(geometry)).unwrap();
            let mc = outage(&sc, &j, &McOptions { samples: 400_000, seed: 5, geometry }).unwrap();
            assert!(q.converged);
            for i in 0..sbs.len() {
                let (a, b) = (q.estimate.outage_given_los[i], mc.outage_given_los[i]);
                let se = (b * (1.0 - b) / 400_000.0).sqrt().max(1.0 / 400_000.0);
                assert!((a - b).abs() < 4.0 * se, "{geometry:?} link {i}: quadrature {a} mc {b} se {se}");
            }
        }
    }

    #[test]
    fn result_is_independent_of_the_thread_count() {
        let sc = Scenario { nlos_loss_db: Some(10.0), ..Scenario::default() };
        let j = job([70.0, 75.0, 90.0], vec![[60.0, 50.0], [120.0, 90.0], [20.0, 130.0]]);
        let opts = QuadratureOptions::new(Geometry::Exact3d);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| outage_quadrature(&sc, &j, &opts).unwrap())
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn options_are_validated() {
        let sc = Scenario::default();
        let j = job([70.0, 75.0, 90.0], vec![[60.0, 50.0]]);
        for (o, field) in [
            (QuadratureOptions { rtol: -1.0, ..QuadratureOptions::new(Geometry::Paper) }, "rtol"),
            (QuadratureOptions { atol: 0.0, ..QuadratureOptions::new(Geometry::Paper) }, "atol"),
            (QuadratureOptions { atol: f64::NAN, ..QuadratureOptions::new(Geometry::Paper) }, "atol"),
            (QuadratureOptions { max_levels: 1, ..QuadratureOptions::new(Geometry::Paper) }, "max_levels"),
        ] {
            let msg = outage_quadrature(&sc, &j, &o).unwrap_err().to_string();
            assert!(msg.contains(field), "{msg}");
        }
    }
}
