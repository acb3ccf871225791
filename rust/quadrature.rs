//! Deterministic outage by polar quadrature over the shared fluctuation
//! (docs/model.md#quadrature).
//!
//! Every link sees the same `Theta = (Theta_x, Theta_y)`, i.i.d. `N(0, sigma^2)`.
//! In polar form `Theta = r (cos w, sin w)` the direction `w` is uniform on
//! `[0, 2 pi)` and the radius `r` is Rayleigh(sigma), independent of `w`, so
//!
//! `Pr[gamma_i < gamma_th | LoS] = (1 / 2 pi) int_0^{2 pi} M_i(w) dw`,
//! `M_i(w) = sum over outage intervals [a, b] along the ray of exp(-a^2/2s^2) - exp(-b^2/2s^2)`.
//!
//! Each link is integrated on its own (its own directions, cut-off and
//! convergence), from the LinkSet kernels that also drive the Monte Carlo, so the
//! physics has one source of truth.
//!
//! **Along a ray** (one link, one direction): the link is in outage in LoS state c
//! where `|phi| < tau_c`, with `phi = sqrt(P_i G0_i) D(psi_x) D(psi_y)` the signed
//! amplitude of the desired pattern and `tau_c = sqrt(gamma_th (I + N_c))`; that is
//! exactly `S < gamma_th (I + N_c)`. The two margins `phi - tau_c` and `phi + tau_c`
//! are smooth and every end of an outage interval is a simple zero of one of them.
//! Working with `S - gamma_th (I + N)` instead hides the narrow outage bands at the
//! nulls of the desired pattern (issue 12): `S` touches zero quadratically there,
//! and a band narrower than the scan step can lie between two scan points that
//! both show a comfortable margin. `phi` changes sign across the null, so the band
//! always shows as two sign changes of the margins.
//! 1. Scan `r_j = j h`, `h = min(lobe / 8, sigma / 2.5)`, `lobe = 2 / N_max` rad (one
//!    side-lobe width: every direction cosine moves by at most `|dTheta|`), a first
//!    block of up to 16 points (about 5 sigma, fewer once the link's outage so far
//!    says where the cut-off will be; `r = 0`, common to every ray, evaluated once)
//!    and then 4 at a time, until the Rayleigh tail beyond the last point is below
//!    `CUT max(atol, rtol M)` (3 %), `M` the larger of the ray's own rough outage
//!    mass and the link's outage from its earlier rounds (the link's error budget is
//!    `rtol q`, so a ray with little outage of its own need not be followed to
//!    `atol`); that tail is added to the error. Around boresight the scan skips the
//!    disc on which a bound proves the link out of outage with room to spare
//!    ([`certified_disc`]): every ray goes from `r = 0` straight to its edge.
//! 2. Interferer nulls: where an interferer carries most of `gamma_th (I + N)` in an
//!    outage stretch and its amplitude crosses zero (a sign change between samples,
//!    or a near miss seen by a parabola), its zero is located on that one pattern
//!    and sampled, since a narrow gap can open there. (No interferer can carry half of
//!    `gamma_th (I + N_c)` where `tau_c^2 < 2 gamma_th N_c`: such samples are screened
//!    out before their strongest interferer is looked for.)
//! 3. Every sign change of a margin between samples is a bracket; every extremum
//!    of a margin toward zero whose parabola through its neighbours predicts a
//!    crossing (or a much deeper dip) is probed by successive parabolic
//!    interpolation.
//! 4. Brackets are refined by Illinois steps (inverse-cubic start, bisection
//!    safeguard; after the first step the secant is moved a little toward the end
//!    that did not move, so that an accurate secant closes the bracket instead of
//!    approaching the root from one side) until the Rayleigh mass inside is below
//!    `ROOT_TOL max(atol, rtol M)` (2 %); the exact Rayleigh masses of the outage
//!    intervals are summed and the final bracket masses (the root lies inside) are
//!    added to the error.
//!
//! **Over directions**: `w = 2 pi key / 2^40` with dyadic keys; a round reuses every
//! direction computed before. A link starts with the periodic trapezoid rule on
//! `8 2^l` uniform directions (levels 1 and 2, 8 and 16 new directions, are one round
//! on level 0's outage: level 1 never stops a link). Where it has side-lobe structure (some ray with more
//! than one significant root, or a margin extremum within `NEAR tau` of zero),
//! `M(w)` is not smooth: where a ray becomes tangent to an outage boundary (two
//! roots merge, e.g. near the corners where null bands cross) it behaves like
//! `sqrt(|w - w_t|)` and the uniform rule converges erratically, two levels agreeing
//! by chance; and an island of the other state can sit between two rays. Such a
//! link goes adaptive once the uniform directions resolve side lobes: leaves `[a, b]`
//! with their midpoints, Simpson's rule on each, and as the error of a leaf twice the
//! larger of `|Simpson - trapezoid|` and `|Simpson - quartic|` (the quartic through
//! the neighbouring rays as well: three values can lie on a line, or the midpoint on
//! the chord, where `M` curves strongly); for a leaf whose rays differ in their
//! roots (a tangent ray inside), the larger of 4 times that and the width times the
//! spread of `M` over its rays. Leaves above an equal share of half the tolerance
//! are split until the estimates sum to within it, and leaves around a ray near a
//! feature until their rays are 1/8 of a side lobe apart there (an island missed
//! between them is at most about 0.06 lobe across).
//!
//! **Error control** per link and state: uniform rule, `max(|q_l - q_(l-1)|,
//! |q_(l-1) - q_(l-2)| / 2)` (no better than first-order convergence per doubling is
//! assumed); adaptive, the sum of the leaf estimates, and no less than what the last
//! round moved the result; plus, in both, the Rayleigh tail beyond the cut-offs and
//! the masses of the final root brackets. A
//! link stops when its estimate is within `max(atol, rtol q)`, not before level 2
//! (two differences) and not before the directions put 4 points on every side-lobe
//! width at radius 3 sigma (`n >= 2 pi 3 sigma 4 / lobe`; coarser grids can agree by
//! chance). No round is started beyond `max_levels` (adaptive: `3 max_levels`
//! rounds) or past `WORK_BUDGET` (6e7 SINR samples, a few seconds); the link
//! then reports `converged = false` with its last estimate. Checked against closed forms (the main-lobe
//! contour; the null bands of a link straight below, `tests/single_link_reference.py`)
//! and, for the angular rule, against a dense uniform grid on random scenarios
//! (`honesty_sweep`).
//!
//! Determinism: a link's new directions are cut into fixed chunks of
//! `CHUNK_DIRS`; each chunk is computed alone and the sums run over directions in
//! key order, so the result is bit-identical at any thread count.

use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

use rayon::prelude::*;

use crate::antenna::LANES;
use crate::cancel::Cancel;
use crate::channel::{FluctuationBlock, LinkSet};
use crate::error::{CoreError, Result};
use crate::geometry::Topology;
use crate::memory;
use crate::outage::{Job, OutageEstimate};
use crate::region::Region;
use crate::scenario::{Geometry, Scenario};
use crate::simd::dispatched;

/// Default relative tolerance on every conditional outage.
pub const DEFAULT_RTOL: f64 = 1e-3;
/// Default absolute tolerance on every conditional outage.
pub const DEFAULT_ATOL: f64 = 1e-12;
/// Smallest accepted absolute tolerance (the Rayleigh tail is cut at `atol / 100`).
pub const MIN_ATOL: f64 = 1e-15;
/// Largest accepted tolerance (absolute or relative).
pub const MAX_TOL: f64 = 0.5;
/// Default and largest number of refinement levels (level 10 has 16384 uniform directions).
pub const DEFAULT_MAX_LEVELS: u32 = 10;
pub const MAX_LEVELS: u32 = 12;

const FIRST_DIRECTIONS: u64 = 8;
const KEY_BITS: u32 = 40;
const FULL_TURN: u64 = 1 << KEY_BITS;
const SCAN_PER_LOBE: f64 = 8.0;
const SCAN_PER_SIGMA: f64 = 2.5;
/// Scan points per ray in the first block (two rays fill the `LANES` of one kernel
/// block); later blocks take half as many.
const SCAN_BLOCK: usize = 16;
/// The first block of a ray has at least this many radii (about 2.3 sigma, or 7/8 of a side lobe).
const MIN_FIRST_SCAN: usize = 8;
/// The scan of a ray stops where the Rayleigh tail is below `CUT max(atol, rtol M)`
/// (`M`: the larger of the ray's rough mass and the link's outage so far).
const CUT: f64 = 0.03;
/// Root brackets are refined until their Rayleigh mass is below `ROOT_TOL max(atol, rtol M)`;
/// that mass (the root lies inside) is added to the error estimate.
const ROOT_TOL: f64 = 2e-2;
/// After the first step a root proposal is the secant moved this fraction of the
/// bracket tolerance's width toward the end not moved last, so that an accurate
/// secant closes the bracket.
const NUDGE: f64 = 0.3;
const MIN_STOP_LEVEL: u32 = 2;
/// A link with side-lobe structure goes adaptive from this uniform level on (32 directions) at the earliest.
const FEATURED_START_LEVEL: u32 = 2;
/// Smallest accepted `max_levels`: level 2 is the first with a two-difference estimate.
const MIN_MAX_LEVELS: u32 = 2;
const DIRECTIONS_PER_LOBE: f64 = 4.0;
/// Directions per parallel task: a round of a link's rays (8, then 24 for levels 1 and 2
/// together) is one task, so that the root refinement of all of them shares each kernel
/// block of `LANES` points (fewer, fuller blocks than 8 directions a task).
const CHUNK_DIRS: usize = 32;
/// Links whose block amplitudes [`eval_link`] keeps on the stack.
const STACK_LINKS: usize = 8;
const PROBE_ROUNDS: u32 = 6;
const MAX_ROOT_ITERATIONS: u32 = 100;
/// A margin extremum within this fraction of `tau` of zero marks a ray as near a
/// feature: at the side-lobe-resolving spacing the ray nearest to an island centre
/// sees its peak amplitude reduced by at most about 2 dB (a factor 0.8).
const NEAR: f64 = 0.3;
/// Around a ray near a feature, rays are refined to this many side-lobe widths apart:
/// an island missed between them is then at most about 0.06 lobe across (its peak
/// within 2 % of the threshold).
const NEAR_SPACING: f64 = 0.125;
/// Most Illinois steps on an interferer's amplitude when locating its null.
const NULL_ITERATIONS: u32 = 60;
/// An interferer null matters where that interferer carries at least this share of
/// `gamma_th (I + N)` (otherwise the rest keeps the threshold smooth across its null
/// and any gap is as wide as a lobe, which the scan resolves) ...
const NULL_DOMINANT: f64 = 0.5;
/// ... and where, without that interferer, the signal would come within this factor
/// of the threshold (in power): then a narrow gap can open in an outage interval.
const NULL_RELEVANCE: f64 = 0.25;
/// Work after which no further round is started, in SINR samples summed over the
/// links of a call. A sample costs about the same whatever the number of links and
/// elements (the root and probe bookkeeping around it dominates): measured 140-160 ns
/// with 2 and with 6 links of N = 20, on 2 cores at load average 7-8, so the budget
/// is about 9 s there and a few seconds on an idle machine.
pub const WORK_BUDGET: f64 = 6e7;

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
        if !(MIN_MAX_LEVELS..=MAX_LEVELS).contains(&self.max_levels) {
            return Err(CoreError::out_of_range(
                "max_levels",
                self.max_levels,
                &format!("an integer in [{MIN_MAX_LEVELS}, {MAX_LEVELS}]"),
            ));
        }
        Ok(())
    }
}

/// Outage of one topology by quadrature.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadratureEstimate {
    /// `per_link`, `outage_given_los`, `p_los` as for Monte Carlo; `stderr` holds
    /// the error estimate of `per_link`; `samples` counts SINR evaluations in units
    /// of one fluctuation point for all links (`m` single-link evaluations), over
    /// all levels.
    pub estimate: OutageEstimate,
    /// Error estimate of `outage_given_los`.
    pub error_given_los: Vec<f64>,
    /// `Pr[gamma_i < gamma_th | NLoS]` (1 when NLoS is blocked).
    pub outage_given_nlos: Vec<f64>,
    /// Error estimate of `outage_given_nlos` (0 when blocked).
    pub error_given_nlos: Vec<f64>,
    /// Index of the last level computed, the largest over links (0 when `sigma_theta = 0`).
    pub levels: u32,
    /// Directions of the link that used the most.
    pub directions: usize,
    /// Radial scan step, rad.
    pub scan_step_rad: f64,
    /// Largest radius scanned, rad.
    pub r_max_rad: f64,
    /// Whether the error estimate reached `max(atol, rtol q)` everywhere.
    pub converged: bool,
}

/// What the quadrature keeps per fluctuation point and link: `phi`, `tau_c` per
/// LoS state and the signed amplitude of every antenna toward the SBS, laid out
/// `[phi, tau_0 .. tau_(nc-1), amp_0 .. amp_(m-1)]`.
struct Records {
    m: usize,
    nc: usize,
}

impl Records {
    fn stride(&self) -> usize {
        1 + self.nc + self.m
    }
}

/// Everything about one call that the rays of every link share.
struct Plan<'a> {
    links: &'a LinkSet,
    records: Records,
    /// `sqrt(P_i G0_i)` per link.
    sqrt_weight: Vec<f64>,
    /// Noise per (state, link), transmit-referred.
    noise: Vec<f64>,
    nc: usize,
    inv_2s2: f64,
    /// Radial scan step and the last scan index (the tail beyond `k_limit h` is below `atol / 100`).
    h: f64,
    k_limit: usize,
    /// `tail(j h)` for `j = 0..=k_limit`.
    tails: Vec<f64>,
    /// Per link, the scan index that follows `r = 0` on every ray: below it the link is
    /// provably out of outage (see [`certified_disc`]); 1 when no disc is certified.
    scan_from: Vec<usize>,
    rtol: f64,
    atol: f64,
}

impl<'a> Plan<'a> {
    /// `noise` per (state, link); scan step `h` up to `r_limit`.
    fn new(links: &'a LinkSet, noise: Vec<f64>, sigma: f64, h: f64, r_limit: f64, rtol: f64, atol: f64) -> Self {
        let (m, nc) = (links.m, noise.len() / links.m);
        let inv_2s2 = 0.5 / (sigma * sigma);
        let k_limit = (r_limit / h).ceil() as usize;
        let scan_from = (0..m).map(|i| certified_disc(links, &noise, i, h, k_limit)).collect();
        Plan {
            links,
            records: Records { m, nc },
            sqrt_weight: links.tx_weight.iter().map(|w| w.sqrt()).collect(),
            noise,
            nc,
            inv_2s2,
            h,
            k_limit,
            tails: (0..=k_limit).map(|j| tail(j as f64 * h, inv_2s2)).collect(),
            scan_from,
            rtol,
            atol,
        }
    }

    /// The tolerance a ray with outage mass `mass` works to.
    fn ray_tol(&self, mass: f64) -> f64 {
        self.atol.max(self.rtol * mass)
    }
}

/// Upper bound of `|D_N(pi c)|` over every `c` in `[-1, 1]` with `|c| >= c_min`: the
/// Dirichlet kernel's envelope `1 / (N sin(pi |c| / 2))` (its numerator is at most 1 and
/// `sin` grows on `[0, pi / 2]`), and never more than 1.
fn dirichlet_envelope(n: u32, c_min: f64) -> f64 {
    if n <= 1 || c_min <= 0.0 {
        return 1.0;
    }
    (1.0 / (n as f64 * (0.5 * PI * c_min.min(1.0)).sin())).min(1.0)
}

/// The largest scan index `k` (at least 1) such that on the whole disc `|Theta| <= k h`
/// link `i` is out of outage in every state with its margin `phi - tau_c` above
/// [`NEAR`] `tau_c`: the scan of every ray then goes from `r = 0` straight to `k h`, since
/// no margin changes sign inside and no extremum comes near zero there (a proof, not a
/// sample). Under a fluctuation of size `r` every direction cosine moves by at most `r`
/// (the body turns at unit angular speed along a ray, so the direction to an SBS moves
/// by an arc of at most `r`), and the desired direction starts at the panel's boresight
/// (`|c| <= r` jointly). Bounds:
/// - desired: `D_N(psi) >= 1 - (N^2 - 1) psi^2 / 24` (`D_N(0) = 1`, `D_N'(0) = 0` and
///   `|D_N''| <= (N^2 - 1) / 12`, the mean square of the kernel's frequencies), so
///   `phi >= sqrt(P G0) (1 - (N^2 - 1) pi^2 r^2 / 24)` while that is positive;
/// - interference: `|D_N(pi c)| <=` [`dirichlet_envelope`] at `|c| >= |c_0| - r`, per axis,
///   so `tau_c^2 <= gamma_th (sum_j P_j G0_j E_x^2 E_y^2 + N_c)`.
///
/// With both a relative slack of `1e-9`, far above the kernels' rounding.
fn certified_disc(links: &LinkSet, noise: &[f64], i: usize, h: f64, k_limit: usize) -> usize {
    let m = links.m;
    let nc = noise.len() / m;
    let (bx, by) = links.nominal_cosines(i, i);
    let boresight = bx.hypot(by);
    let n_i = links.n_tx[i] as f64;
    let cosines: Vec<(usize, f64, f64)> = (0..m)
        .filter(|&j| j != i)
        .map(|j| {
            let (cx, cy) = links.nominal_cosines(i, j);
            (j, cx.abs(), cy.abs())
        })
        .collect();
    let noise_max = (0..nc).map(|c| noise[c * m + i]).fold(0.0, f64::max);
    let holds = |r: f64| {
        let c = boresight + r;
        let low = 1.0 - (n_i * n_i - 1.0) * PI * PI * c * c / 24.0;
        if low <= 0.0 {
            return false;
        }
        let phi = links.tx_weight[i].sqrt() * low * (1.0 - 1e-9);
        let mut int = 0.0;
        for &(j, cx, cy) in &cosines {
            let n = links.n_tx[j];
            let e = dirichlet_envelope(n, cx - r) * dirichlet_envelope(n, cy - r);
            int += links.tx_weight[j] * e * e;
        }
        let tau = (links.gamma_th * (int + noise_max)).sqrt() * (1.0 + 1e-9);
        phi >= (1.0 + NEAR) * tau
    };
    let mut k = 1;
    while k < k_limit && holds((k + 1) as f64 * h) {
        k += 1;
    }
    k
}

/// `phi` and `tau_c` of link `i` for every lane of one block, from its amplitudes:
/// the interference of LinkSet::link_powers, term by term in the same order, so
/// the same bits, computed lane-parallel.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane `l` indexes several arrays in lock-step, as the vectoriser wants
fn margins_of_block<const L: usize>(plan: &Plan<'_>, i: usize, amp: &[[f64; L]]) -> ([f64; L], [[f64; L]; 2]) {
    let links = plan.links;
    let m = links.m;
    let mut int = [0.0; L];
    for (j, a) in amp.iter().enumerate().take(m) {
        if j != i {
            let w = links.tx_weight[j];
            for l in 0..L {
                int[l] = w.mul_add(a[l] * a[l], int[l]);
            }
        }
    }
    let mut phi = [0.0; L];
    let sw = plan.sqrt_weight[i];
    for l in 0..L {
        phi[l] = sw * amp[i][l];
    }
    let mut tau = [[0.0; L]; 2];
    for c in 0..plan.nc {
        let noise = plan.noise[c * m + i];
        for l in 0..L {
            tau[c][l] = (links.gamma_th * (int[l] + noise)).sqrt();
        }
    }
    (phi, tau)
}

/// Lanes of the blocks that take the points left after a pass's full blocks of `LANES`:
/// the root steps of a task's last passes have only a few brackets left (a pass of 5 points
/// costs a fifth of a 32-lane block so), and the scan's blocks end with a partial one.
/// Every lane is computed alone, so the results are the same bits whatever the block.
const SMALL_LANES: usize = 8;

/// What [`for_blocks`] does with each evaluated block (its first point's index, its
/// points, amplitudes, `phi` and `tau`). A trait with inlined methods rather than a
/// closure: a closure is a function of its own, compiled outside the dispatched kernel's
/// target features and called once per block.
trait Emit<const L: usize> {
    fn emit(&mut self, first: usize, n: usize, amp: &[[f64; L]], phi: &[f64; L], tau: &[[f64; L]; 2]);
}

/// Writes whole records (see [`write_records`]).
struct RecordsOut<'a> {
    out: &'a mut [f64],
    shape: (usize, usize, usize),
}

impl<const L: usize> Emit<L> for RecordsOut<'_> {
    #[inline(always)]
    fn emit(&mut self, first: usize, n: usize, amp: &[[f64; L]], phi: &[f64; L], tau: &[[f64; L]; 2]) {
        write_records(self.out, self.shape, first, n, amp, phi, tau);
    }
}

/// Writes `[phi, tau_0 .. tau_(nc-1)]` only (see [`write_margins`]).
struct MarginsOut<'a> {
    out: &'a mut [f64],
    nc: usize,
}

impl<const L: usize> Emit<L> for MarginsOut<'_> {
    #[inline(always)]
    fn emit(&mut self, first: usize, n: usize, _: &[[f64; L]], phi: &[f64; L], tau: &[[f64; L]; 2]) {
        write_margins(self.out, self.nc, first, n, phi, tau);
    }
}

/// Evaluates link `i`'s amplitudes at `pts` block by block and hands every block
/// (its first point's index, its points, amplitudes, `phi` and `tau`) to `emit`.
#[inline(always)]
fn for_blocks<const L: usize>(plan: &Plan<'_>, i: usize, pts: &[[f64; 2]], emit: &mut impl Emit<L>) {
    // the amplitudes of a block on the stack for up to STACK_LINKS links (no allocation per call)
    let mut stack = [[0.0; L]; STACK_LINKS];
    let mut heap = Vec::new();
    let amp: &mut [[f64; L]] = if plan.links.m <= STACK_LINKS {
        &mut stack[..plan.links.m]
    } else {
        heap.resize(plan.links.m, [0.0; L]);
        &mut heap
    };
    for (b, chunk) in pts.chunks(L).enumerate() {
        let block = FluctuationBlock::<L>::from_points(chunk);
        plan.links.link_amplitudes(i, &block, amp);
        let (phi, tau) = margins_of_block(plan, i, amp);
        emit.emit(b * L, chunk.len(), amp, &phi, &tau);
    }
}

/// Lanes of the last block of a pass when at most that many points are left after the
/// blocks of [`SMALL_LANES`]: a pass of 1-4 points (or 8 k + 1..4) fills 4 lanes instead of 8.
const TAIL_LANES: usize = 4;

/// Where the blocks of `pts` change size: `pts[..bulk]` goes in full blocks of `LANES`,
/// `pts[bulk..small]` in blocks of [`SMALL_LANES`], `pts[small..]` (at most [`TAIL_LANES`]
/// points) in one block of `TAIL_LANES`.
#[inline(always)]
fn block_split(pts: &[[f64; 2]]) -> (usize, usize) {
    let bulk = pts.len() - pts.len() % LANES;
    let rest = pts.len() - bulk;
    let tail = if rest % SMALL_LANES <= TAIL_LANES { rest % SMALL_LANES } else { 0 };
    (bulk, pts.len() - tail)
}

/// Writes the records of the `n` points of one block, the first at `out[0..]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn write_records<const L: usize>(
    out: &mut [f64],
    (stride, m, nc): (usize, usize, usize),
    first: usize,
    n: usize,
    amp: &[[f64; L]],
    phi: &[f64; L],
    tau: &[[f64; L]; 2],
) {
    let recs = &mut out[first * stride..(first + n) * stride];
    // four fields at a time: each point's four values are adjacent in its record, one
    // store of four where a field-by-field pass stores one value at a time
    let mut fields: [&[f64; L]; 3 + STACK_LINKS] = [phi; 3 + STACK_LINKS];
    let count = 1 + nc + m;
    if count > fields.len() {
        for (k, field) in std::iter::once(phi).chain(&tau[..nc]).chain(&amp[..m]).enumerate() {
            for (rec, &x) in recs.chunks_exact_mut(stride).zip(field) {
                rec[k] = x;
            }
        }
        return;
    }
    for (slot, field) in fields.iter_mut().zip(std::iter::once(phi).chain(&tau[..nc]).chain(&amp[..m])) {
        *slot = field;
    }
    let mut k = 0;
    while k + 4 <= count {
        let (a, b, c, d) = (fields[k], fields[k + 1], fields[k + 2], fields[k + 3]);
        for (l, rec) in recs.chunks_exact_mut(stride).enumerate() {
            rec[k..k + 4].copy_from_slice(&[a[l], b[l], c[l], d[l]]);
        }
        k += 4;
    }
    while k < count {
        for (rec, &x) in recs.chunks_exact_mut(stride).zip(fields[k]) {
            rec[k] = x;
        }
        k += 1;
    }
}

/// Writes `[phi, tau_0 .. tau_(nc-1)]` of the `n` points of one block.
#[inline(always)]
fn write_margins<const L: usize>(
    out: &mut [f64],
    nc: usize,
    first: usize,
    n: usize,
    phi: &[f64; L],
    tau: &[[f64; L]; 2],
) {
    let stride = 1 + nc;
    let recs = &mut out[first * stride..(first + n) * stride];
    for (k, field) in std::iter::once(phi).chain(&tau[..nc]).enumerate() {
        for (rec, &x) in recs.chunks_exact_mut(stride).zip(field) {
            rec[k] = x;
        }
    }
}

dispatched! {
    /// Records of link `i` at every point of `pts`, at `out[n stride..]`: one link's
    /// `m` patterns per point.
    fn eval_link(plan: &Plan<'_>, i: usize, pts: &[[f64; 2]], out: &mut [f64]) {
        let shape = (plan.records.stride(), plan.links.m, plan.nc);
        let (bulk, small) = block_split(pts);
        let (head, rest) = out.split_at_mut(bulk * shape.0);
        let (mid, tail) = rest.split_at_mut((small - bulk) * shape.0);
        for_blocks::<LANES>(plan, i, &pts[..bulk], &mut RecordsOut { out: head, shape });
        for_blocks::<SMALL_LANES>(plan, i, &pts[bulk..small], &mut RecordsOut { out: mid, shape });
        for_blocks::<TAIL_LANES>(plan, i, &pts[small..], &mut RecordsOut { out: tail, shape });
    }
}

dispatched! {
    /// `[phi, tau_0 .. tau_(nc-1)]` of link `i` at every point of `pts`, at
    /// `out[n (1 + nc)..]`: the part of a record that the margins need (root and
    /// probe steps), without the amplitudes.
    fn eval_margins(plan: &Plan<'_>, i: usize, pts: &[[f64; 2]], out: &mut [f64]) {
        let nc = plan.nc;
        let (bulk, small) = block_split(pts);
        let (head, rest) = out.split_at_mut(bulk * (1 + nc));
        let (mid, tail) = rest.split_at_mut((small - bulk) * (1 + nc));
        for_blocks::<LANES>(plan, i, &pts[..bulk], &mut MarginsOut { out: head, nc });
        for_blocks::<SMALL_LANES>(plan, i, &pts[bulk..small], &mut MarginsOut { out: mid, nc });
        for_blocks::<TAIL_LANES>(plan, i, &pts[small..], &mut MarginsOut { out: tail, nc });
    }
}

dispatched! {
    /// Signed amplitude of antenna `js[n]` toward SBS `i` at `pts[n]`.
    fn eval_pairs(links: &LinkSet, i: usize, pts: &[[f64; 2]], js: &[usize], out: &mut [f64]) {
        let mut tx = [0.0; LANES];
        let mut ty = [0.0; LANES];
        for j in 0..links.m {
            let idx: Vec<usize> = (0..pts.len()).filter(|&n| js[n] == j).collect();
            for chunk in idx.chunks(LANES) {
                for (l, &n) in chunk.iter().enumerate() {
                    tx[l] = pts[n][0];
                    ty[l] = pts[n][1];
                }
                let block = FluctuationBlock::<LANES>::from_angles(&tx[..chunk.len()], &ty[..chunk.len()]);
                let a = links.pair_amplitude(i, j, &block);
                for (l, &n) in chunk.iter().enumerate() {
                    out[n] = a[l];
                }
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
    mass_from_tail(tail(a, inv_2s2), a, b, inv_2s2)
}

/// [`mass`] with `tail(a)` given.
#[inline]
fn mass_from_tail(tail_a: f64, a: f64, b: f64, inv_2s2: f64) -> f64 {
    -tail_a * (-(b - a) * (b + a) * inv_2s2).exp_m1()
}

/// The samples along one ray: radii, their Rayleigh tails and records, sorted by radius.
#[derive(Debug, Clone, Default)]
struct Ray {
    r: Vec<f64>,
    tail: Vec<f64>,
    rec: Vec<f64>,
}

impl Ray {
    /// 1 where sample `n` is in outage in state c, else 0.
    #[inline]
    fn outside(&self, c: usize, stride: usize, n: usize) -> f64 {
        let rec = &self.rec[n * stride..n * stride + 2 + c];
        if rec[0].abs() < rec[1 + c] {
            1.0
        } else {
            0.0
        }
    }

    /// The terms of [`Self::rough_mass`] for the intervals between samples `lo..hi`.
    fn interval_terms(&self, c: usize, stride: usize, lo: usize, hi: usize) -> f64 {
        if lo >= hi {
            return 0.0;
        }
        // each sample's flag computed once, the same terms in the same order
        let flag = |rec: &[f64]| if rec[0].abs() < rec[1 + c] { 1.0 } else { 0.0 };
        let mut recs = self.rec[lo * stride..(hi + 1) * stride].chunks_exact(stride);
        let mut before = recs.next().map_or(0.0, flag);
        let mut total = 0.0;
        for (rec, t) in recs.zip(self.tail[lo..=hi].windows(2)) {
            let after = flag(rec);
            total += 0.5 * (before + after) * (t[0] - t[1]);
            before = after;
        }
        total
    }

    /// `(interval_terms(c, stride, 0, last), rough_mass(c, stride))` in one pass: each term
    /// computed once and added to both sums, in the same order.
    fn terms_and_rough_mass(&self, c: usize, stride: usize) -> (f64, f64) {
        let last = self.r.len() - 1;
        let (mut terms, mut total) = (0.0, self.outside(c, stride, last) * self.tail[last]);
        let flag = |rec: &[f64]| if rec[0].abs() < rec[1 + c] { 1.0 } else { 0.0 };
        let mut recs = self.rec.chunks_exact(stride);
        let mut before = recs.next().map_or(0.0, flag);
        for (rec, t) in recs.zip(self.tail.windows(2)) {
            let after = flag(rec);
            let term = 0.5 * (before + after) * (t[0] - t[1]);
            terms += term;
            total += term;
            before = after;
        }
        (terms, total)
    }

    /// Outage mass in state c from the samples alone (an interval between two
    /// samples counts by the share of its ends in outage): sets the ray's tolerances.
    fn rough_mass(&self, c: usize, stride: usize) -> f64 {
        let last = self.r.len() - 1;
        let mut total = self.outside(c, stride, last) * self.tail[last];
        // the same terms in the same order as `interval_terms`, each flag computed once
        let flag = |rec: &[f64]| if rec[0].abs() < rec[1 + c] { 1.0 } else { 0.0 };
        let mut recs = self.rec.chunks_exact(stride);
        let mut before = recs.next().map_or(0.0, flag);
        for (rec, t) in recs.zip(self.tail.windows(2)) {
            let after = flag(rec);
            total += 0.5 * (before + after) * (t[0] - t[1]);
            before = after;
        }
        total
    }
}

/// What one ray contributes: per state the outage mass, the Rayleigh tail beyond
/// its cut-off (an error bound: the state there is taken to hold beyond) and the
/// number of roots; and the single-link evaluations it took.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RayResult {
    mass: [f64; 2],
    tail: [f64; 2],
    roots: [u32; 2],
    /// Largest radius where a margin came within `NEAR` of zero at an extremum (0:
    /// nowhere): an island of the other state may lie close to this ray there, in a
    /// neighbouring direction.
    near_r: [f64; 2],
    r_end: f64,
    evals: u64,
}

/// A sign change of a smooth function `g` in `[a, b]`, refined by Illinois steps.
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

impl Bracket {
    fn new(item: usize, a: f64, fa: f64, b: f64, fb: f64, guess: f64) -> Self {
        Bracket { item, a, b, fa, fb, side: 0, iterations: 0, width_check: b - a, bisect: false, guess }
    }

    /// The next point to evaluate: the first guess, the midpoint (safeguard), or the
    /// secant moved by `nudge` toward the end that the last update left in place.
    /// Once the secant is accurate the bracket then closes around it in one step:
    /// otherwise the updates come from one side (the root is found long before the
    /// bracket is narrow) and the far end waits for the Illinois halving.
    fn proposal(&self, nudge: f64) -> f64 {
        let secant = (self.a * self.fb - self.b * self.fa) / (self.fb - self.fa);
        let nudged = match self.side {
            -1 => secant + nudge,
            1 => secant - nudge,
            _ => secant,
        };
        if self.iterations == 0 && self.guess > self.a && self.guess < self.b {
            self.guess
        } else if self.bisect || !(secant > self.a && secant < self.b) {
            0.5 * (self.a + self.b)
        } else if nudged > self.a && nudged < self.b {
            nudged
        } else {
            secant
        }
    }

    /// Illinois update with the value `fx` at `x`; a bisection whenever four steps
    /// did not halve the bracket.
    fn update(&mut self, x: f64, fx: f64) {
        if (fx < 0.0) == (self.fa < 0.0) {
            self.a = x;
            self.fa = fx;
            if self.side == -1 {
                self.fb *= 0.5;
            }
            self.side = -1;
        } else {
            self.b = x;
            self.fb = fx;
            if self.side == 1 {
                self.fa *= 0.5;
            }
            self.side = 1;
        }
        self.iterations += 1;
        self.bisect = false;
        if self.iterations % 4 == 0 {
            let w = self.b - self.a;
            self.bisect = w > 0.5 * self.width_check;
            self.width_check = w;
        }
    }

    fn root(&self) -> f64 {
        let secant = (self.a * self.fb - self.b * self.fa) / (self.fb - self.fa);
        if secant >= self.a && secant <= self.b {
            secant
        } else {
            0.5 * (self.a + self.b)
        }
    }

    fn tiny(&self) -> bool {
        self.b - self.a <= 4.0 * f64::EPSILON * self.b.abs().max(f64::MIN_POSITIVE)
    }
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

/// Whether three samples have their middle one as the extremum closest to zero,
/// all on one side of it; returns the side (+1 above, -1 below).
fn extremum_toward_zero(f: &[f64; 3]) -> Option<f64> {
    let neg = f[1] < 0.0;
    let same = (f[0] < 0.0) == neg && (f[2] < 0.0) == neg;
    (same && f[1].abs() < f[0].abs() && f[1].abs() <= f[2].abs()).then_some(if neg { -1.0 } else { 1.0 })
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

/// First guess for the root of `g` between samples `j` and `j + 1`: inverse cubic
/// interpolation `r(g)` through the samples `j-1..=j+2` (clipped to the ray), where
/// `g` is strictly monotone over them; NaN otherwise. Its error is O(h^4) against
/// O(h^2) for the secant, which saves Illinois steps.
fn inverse_interpolation(r: &[f64], g: &[f64], j: usize) -> f64 {
    let lo = j.saturating_sub(1);
    let hi = (j + 2).min(r.len() - 1);
    let (xs, fs) = (&r[lo..=hi], &g[lo..=hi]);
    let rising = fs[fs.len() - 1] > fs[0];
    if !fs.windows(2).all(|w| if rising { w[1] > w[0] } else { w[1] < w[0] }) {
        return f64::NAN;
    }
    // four samples but at a ray's ends: unrolled for each count, the same operations
    match xs.len() {
        4 => lagrange_at_zero::<4>(xs.try_into().unwrap(), fs.try_into().unwrap()),
        3 => lagrange_at_zero::<3>(xs.try_into().unwrap(), fs.try_into().unwrap()),
        _ => lagrange_at_zero::<2>(xs.try_into().unwrap(), fs.try_into().unwrap()),
    }
}

/// The Lagrange form of `r(g)` through `N` points at `g = 0`.
#[inline]
fn lagrange_at_zero<const N: usize>(xs: &[f64; N], fs: &[f64; N]) -> f64 {
    let mut out = 0.0;
    for a in 0..N {
        let mut w = xs[a];
        for b in 0..N {
            if a != b {
                w *= (0.0 - fs[b]) / (fs[a] - fs[b]);
            }
        }
        out += w;
    }
    out
}

/// Item of one link's chunk of rays: ray `d`, state `c` and which margin (`s = 0`:
/// `g = phi - tau_c`, `s = 1`: `g = phi + tau_c`). The link is in outage in state c
/// where `g_0 < 0 < g_1`; every zero of either margin is an end of an outage interval.
#[derive(Debug, Clone, Copy)]
struct Items {
    nc: usize,
}

impl Items {
    fn id(&self, d: usize, c: usize, s: usize) -> usize {
        (d * self.nc + c) * 2 + s
    }
    // `nc` is 1 (NLoS blocked) or 2: shifts and masks instead of divisions, which
    // cost more than the rest of a root step's bookkeeping
    fn ray(&self, item: usize) -> usize {
        debug_assert!(self.nc == 1 || self.nc == 2);
        item >> self.nc
    }
    fn state(&self, item: usize) -> usize {
        (item >> 1) & (self.nc - 1)
    }
    /// Output slot `(d, c)` of an item.
    fn slot(&self, item: usize) -> usize {
        item / 2
    }
    fn margin(&self, item: usize, rec: &[f64]) -> f64 {
        let tau = rec[1 + self.state(item)];
        if item % 2 == 0 {
            rec[0] - tau
        } else {
            rec[0] + tau
        }
    }
}

/// The rays of link `i` in directions `angles` (radians).
fn link_rays(plan: &Plan<'_>, i: usize, angles: &[f64], floor: [f64; 2]) -> Vec<RayResult> {
    let nc = plan.nc;
    let stride = plan.records.stride();
    // borrowed in place: a take and a set would move the two dozen vectors twice a chunk
    SCRATCH.with_borrow_mut(|sc| {
        let Scratch { dirs, evals, cuts, first, tau, significant, brackets, probes, near, margins, refine } = sc;
        dirs.clear();
        dirs.extend(angles.iter().map(|w| (w.cos(), w.sin())));
        evals.clear();
        evals.resize(dirs.len(), 0);
        let mut rays = scan(plan, i, dirs, floor, evals, first);
        cuts.clear();
        // and its tail: the scan's tails are `tail(j h)` of its radii `j h`
        cuts.extend(
            rays.iter().map(|ray| (ray.r.last().copied().unwrap_or(0.0), ray.tail.last().copied().unwrap_or(1.0))),
        );
        add_interferer_nulls(plan, i, dirs, &mut rays, evals);

        // per-ray tolerance of each state from its rough mass
        let items = Items { nc };
        tau.clear();
        tau.extend((0..dirs.len() * nc).map(|slot| {
            let (ray, c) = (&rays[slot / nc], slot % nc);
            // the scan's rough mass while the ray holds its first block's samples alone
            let (n, mass) = first[slot / nc];
            let mass = if n == ray.r.len() { mass[c] } else { ray.rough_mass(c, stride) };
            ROOT_TOL * plan.ray_tol(mass.max(floor[c]))
        }));

        // roots (and near extrema) beyond which the ray holds less than a tenth of its
        // tolerance do not count
        significant.clear();
        significant.extend(tau.iter().map(|t| 0.1 * t / ROOT_TOL));
        brackets_and_probes(&rays, items, stride, significant, (brackets, probes, near), margins);
        probe_and_refine(plan, i, dirs, items, (probes, brackets), tau, evals, refine);
        let roots = &refine.roots;

        // masses of the outage intervals: both margins' zeros toggle the state
        let mut out: Vec<RayResult> = (0..dirs.len())
            .map(|d| RayResult {
                mass: [0.0; 2],
                tail: [0.0; 2],
                roots: [0; 2],
                near_r: [0.0; 2],
                r_end: cuts[d].0,
                evals: evals[d],
            })
            .collect();
        let mut next = 0;
        for slot in 0..tau.len() {
            let (d, c) = (slot / nc, slot % nc);
            let first = &rays[d].rec[..stride];
            let mut inside = first[0].abs() < first[1 + c];
            // the tail at the last root kept for the next interval's mass and the last tail
            // (`tail(0) = 1` exactly)
            let (mut start, mut start_tail, mut total, mut count, mut unsure) = (0.0, 1.0, 0.0, 0, 0.0);
            while next < roots.len() && roots[next].0 == slot {
                let (x, width) = (roots[next].1, roots[next].2);
                unsure += width;
                if inside {
                    total += mass_from_tail(start_tail, start, x, plan.inv_2s2);
                }
                inside = !inside;
                (start, start_tail) = (x, tail(x, plan.inv_2s2));
                count += u32::from(start_tail >= significant[slot]);
                next += 1;
            }
            if inside {
                total += start_tail;
            }
            let r = &mut out[d];
            r.near_r[c] = near[slot];
            r.mass[c] = total;
            r.tail[c] = cuts[d].1 + unsure;
            r.roots[c] = count;
        }
        recycle(rays);
        out
    })
}

/// The buffers of one chunk's ray logic (see [`link_rays`]), kept per thread from chunk to
/// chunk instead of two dozen vectors allocated a chunk: each is cleared, or resized and
/// overwritten, before it is read.
#[derive(Default)]
struct Scratch {
    dirs: Vec<(f64, f64)>,
    evals: Vec<u64>,
    /// Per ray the last scan radius and its tail.
    cuts: Vec<(f64, f64)>,
    /// Per ray its samples after the scan's first block and their rough masses (see [`scan`]).
    first: Vec<(usize, [f64; 2])>,
    tau: Vec<f64>,
    significant: Vec<f64>,
    brackets: Vec<Bracket>,
    probes: Vec<Probe>,
    near: Vec<f64>,
    /// Both margins of one state along a ray ([`brackets_and_probes`]).
    margins: (Vec<f64>, Vec<f64>),
    refine: Refine,
}

/// The buffers of [`probe_and_refine`]; `roots` is its result.
#[derive(Default)]
struct Refine {
    roots: Vec<(usize, f64, f64)>,
    values: Vec<f64>,
    xs: Vec<f64>,
    props: Vec<[f64; 2]>,
    next: Vec<Bracket>,
    ts: Vec<f64>,
    keep: Vec<Probe>,
}

thread_local! {
    /// Emptied rays of this thread's earlier chunks, kept with their buffers: a chunk
    /// takes its rays from here instead of allocating three vectors per ray.
    static RAY_POOL: std::cell::RefCell<Vec<Ray>> = const { std::cell::RefCell::new(Vec::new()) };
    /// The buffers of this thread's scans (see [`scan`]).
    static SCAN_BUFFERS: std::cell::RefCell<ScanBuffers> = std::cell::RefCell::new(ScanBuffers::default());
    /// The buffers of this thread's chunks (see [`Scratch`]).
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Returns a chunk's rays to this thread's pool, emptied (at most a few chunks' worth).
fn recycle(mut rays: Vec<Ray>) {
    RAY_POOL.with_borrow_mut(|pool| {
        for ray in &mut rays {
            ray.r.clear();
            ray.tail.clear();
            ray.rec.clear();
        }
        if pool.len() < 4 * CHUNK_DIRS {
            pool.append(&mut rays);
        }
    });
}

/// Step 1: uniform samples of every ray, in blocks of `SCAN_BLOCK` radii, until the tail
/// beyond the last is below `CUT` of the ray's tolerance.
/// `first_block`: per ray its number of samples after the first block and their exact
/// [`Ray::rough_mass`] per state (computed in the pass of the block's interval terms): a
/// ray that still has that many samples needs no second pass for it.
fn scan(
    plan: &Plan<'_>,
    i: usize,
    dirs: &[(f64, f64)],
    floor: [f64; 2],
    evals: &mut [u64],
    first_block: &mut Vec<(usize, [f64; 2])>,
) -> Vec<Ray> {
    let stride = plan.records.stride();
    // every scan radius and a few interferer nulls (rays rarely pass 2 blocks; beyond,
    // they grow as needed): most rays never grow past their first allocation
    let cap = (plan.k_limit + 1).min(2 * SCAN_BLOCK) + SCAN_BLOCK / 4;
    let mut rays = RAY_POOL.with_borrow_mut(|pool| {
        let keep = pool.len().saturating_sub(dirs.len());
        let mut rays = pool.split_off(keep);
        rays.resize_with(dirs.len(), Ray::default);
        rays
    });
    for ray in &mut rays {
        ray.r.reserve(cap);
        ray.tail.reserve(cap);
        ray.rec.reserve(cap * stride);
    }
    // this thread's buffers from its earlier scans
    SCAN_BUFFERS.with_borrow_mut(|buffers| {
        let ScanBuffers { out, open, partial, radii, tails, pts, index } = buffers;
        open.clear();
        open.extend(0..dirs.len());
        first_block.clear();
        first_block.resize(dirs.len(), (0, [0.0; 2]));
        // per open ray and state, the interval terms of its rough mass so far (a screen for
        // the exact `Ray::rough_mass`, which decides only near the cut)
        partial.clear();
        partial.resize(dirs.len(), [0.0f64; 2]);
        let mut start = 0;
        // The first block reaches about 5 sigma, or only as far as the link's outage so far
        // needs (no ray of a round after the first stops before that radius); later blocks
        // extend in quarter steps.
        let cut = (0..plan.nc).map(|c| CUT * plan.ray_tol(floor[c])).fold(f64::INFINITY, f64::min);
        let needed = plan.tails.iter().position(|&t| t <= cut).map_or(SCAN_BLOCK, |k| k + 1);
        let first = needed.clamp(MIN_FIRST_SCAN, SCAN_BLOCK);
        // below `from h` the link is provably out of outage (`certified_disc`): the first block
        // is r = 0, then `from..end`
        let from = plan.scan_from[i];
        while !open.is_empty() {
            let end = if start == 0 { first.max(from + 1) } else { start + SCAN_BLOCK / 4 }.min(plan.k_limit + 1);
            // r = 0 is one point shared by every ray: evaluated once, as the last point of the block
            let skip = usize::from(start == 0);
            index.clear();
            if start == 0 {
                index.push(0);
                index.extend(from.min(end)..end);
            } else {
                index.extend(start..end);
            }
            radii.clear();
            radii.extend(index.iter().map(|&j| j as f64 * plan.h));
            tails.clear();
            tails.extend(index.iter().map(|&j| plan.tails[j]));
            let own = radii.len() - skip;
            pts.clear();
            for &d in open.iter() {
                let (c, s) = dirs[d];
                pts.extend(radii[skip..].iter().map(|&r| [r * c, r * s]));
            }
            if skip == 1 {
                pts.push([0.0, 0.0]);
            }
            if out.len() < pts.len() * stride {
                out.resize(pts.len() * stride, 0.0);
            }
            eval_link(plan, i, pts, &mut out[..pts.len() * stride]);
            let origin = &out[(pts.len() - skip) * stride..pts.len() * stride];
            for (o, &d) in open.iter().enumerate() {
                let block = &out[o * own * stride..(o + 1) * own * stride];
                let ray = &mut rays[d];
                let before = ray.r.len();
                ray.r.extend_from_slice(radii);
                ray.tail.extend_from_slice(tails);
                ray.rec.extend_from_slice(origin);
                ray.rec.extend_from_slice(block);
                evals[d] += own as u64;
                if before == 0 {
                    // the first block: its interval terms and the exact rough mass in one pass
                    let mut masses = [0.0; 2];
                    for (c, p) in partial[d].iter_mut().enumerate().take(plan.nc) {
                        let terms;
                        (terms, masses[c]) = ray.terms_and_rough_mass(c, stride);
                        *p += terms;
                    }
                    first_block[d] = (ray.r.len(), masses);
                } else {
                    for (c, p) in partial[d].iter_mut().enumerate().take(plan.nc) {
                        *p += ray.interval_terms(c, stride, before - 1, ray.r.len() - 1);
                    }
                }
            }
            if let Some(&d) = open.first() {
                evals[d] += skip as u64;
            }
            start = end;
            open.retain(|&d| {
                let ray = &rays[d];
                let t = *ray.tail.last().unwrap_or(&1.0);
                start <= plan.k_limit
                    && (0..plan.nc).any(|c| {
                        let last = ray.r.len() - 1;
                        let approx = partial[d][c] + ray.outside(c, stride, last) * ray.tail[last];
                        let bound = CUT * plan.ray_tol(approx.max(floor[c]));
                        // the screen's sum differs from the exact one by rounding only: decide
                        // on it unless t is that close to the cut
                        if (t - bound).abs() > 1e-9 * bound {
                            t > bound
                        } else {
                            t > CUT * plan.ray_tol(ray.rough_mass(c, stride).max(floor[c]))
                        }
                    })
            });
        }
    });
    rays
}

/// The buffers of this thread's scans (see [`scan`]).
#[derive(Default)]
struct ScanBuffers {
    /// The kernel's records: every entry the scan reads back is written first, so it is
    /// never cleared (no fill of fresh memory per scan).
    out: Vec<f64>,
    open: Vec<usize>,
    partial: Vec<[f64; 2]>,
    /// A block's radii and their tails, the same for every open ray.
    radii: Vec<f64>,
    tails: Vec<f64>,
    pts: Vec<[f64; 2]>,
    index: Vec<usize>,
}

/// Whether interferer `j`'s null matters at a sample with record `rec` (see
/// [`add_interferer_nulls`]): in some state the sample is in outage, `j` carries at
/// least [`NULL_DOMINANT`] of `gamma_th (I + N_c)` and, without `j`, the signal would
/// come within [`NULL_RELEVANCE`] of the threshold.
fn null_relevant(links: &LinkSet, nc: usize, j: usize, rec: &[f64]) -> bool {
    let (phi, a) = (rec[0], rec[1 + nc + j]);
    let removed = links.gamma_th * links.tx_weight[j] * a * a;
    (0..nc).any(|c| {
        let tau2 = rec[1 + c] * rec[1 + c];
        phi * phi < tau2 && removed >= NULL_DOMINANT * tau2 && phi * phi >= NULL_RELEVANCE * (tau2 - removed)
    })
}

/// Per state, the `tau_c^2` below which no interferer of link `i` can carry
/// [`NULL_DOMINANT`] (a half) of `gamma_th (I + N_c)`: that needs `I >= N_c`, so
/// `tau_c^2 >= 2 gamma_th N_c`; the screen is at 1.9 times `gamma_th N_c`, far from any
/// rounding of the sums, so it rejects only samples that [`null_relevant`] rejects.
fn null_screen(plan: &Plan<'_>, i: usize) -> [f64; 2] {
    let mut dominance = [f64::INFINITY; 2];
    for (c, floor) in dominance.iter_mut().enumerate().take(plan.nc) {
        *floor = 1.9 * plan.links.gamma_th * plan.noise[c * plan.links.m + i];
    }
    dominance
}

/// Which interferers' nulls can matter at a sample (see [`null_relevant`]). An antenna as
/// `u32`: 8 bytes a sample (16 with `usize`), which [`null_intervals`] writes for every sample.
#[derive(Debug, Clone, Copy, PartialEq)]
enum NullAt {
    /// No interferer is relevant there.
    None,
    /// Interferer j, the strongest, is relevant and no other can be: a relevant one
    /// carries half of `gamma_th (I + N_c)`, which another at least as strong leaves no
    /// room for (`I >= 2 P_j G0_j |a_j|^2`, and `N_c > 0`) ...
    One(u32),
    /// ... except where rounding could tie them: a second interferer above
    /// [`NULL_TIE`] times the noise (the comparisons then go interferer by interferer).
    /// `true`: the strongest is relevant.
    Any(bool),
}

/// A second-strongest interferer below this multiple of the noise `N_c` cannot pass
/// [`null_relevant`] next to the strongest: that needs `P_j G0_j |a_j|^2` above about
/// `N_c / (2 (m + 12) eps)`, at least 3e13 `N_c` for the 64 antennas a UAV may carry.
const NULL_TIE: f64 = 1e10;

/// Which interferers could matter at a sample: its strongest interferer if that one is
/// relevant there (no other can be, [`NullAt::One`]). `dominance` (from [`null_screen`])
/// skips the search for the strongest where no interferer can dominate; `[0.0; 2]` turns
/// the screen off. `tie`: [`NULL_TIE`] times the smallest noise of the link.
fn null_interferer(links: &LinkSet, i: usize, nc: usize, dominance: &[f64; 2], tie: f64, rec: &[f64]) -> NullAt {
    if !null_open(nc, dominance, rec) {
        return NullAt::None;
    }
    let mut strongest = 0;
    let (mut most, mut second) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    let (weights, amps) = (&links.tx_weight[..links.m], &rec[1 + nc..1 + nc + links.m]);
    for j in 0..links.m {
        // the link's own antenna as -inf, which neither comparison takes
        let w = if j == i { f64::NEG_INFINITY } else { weights[j] * amps[j] * amps[j] };
        if w > most {
            second = most;
            (strongest, most) = (j, w);
        } else if w > second {
            second = w;
        }
    }
    let relevant = null_relevant(links, nc, strongest, rec);
    if second >= tie {
        NullAt::Any(relevant)
    } else if relevant {
        NullAt::One(strongest as u32)
    } else {
        NullAt::None
    }
}

/// Whether the sample is in outage in some state where an interferer could dominate
/// (`dominance`, see [`null_screen`]): else [`null_interferer`] finds none.
#[inline]
fn null_open(nc: usize, dominance: &[f64; 2], rec: &[f64]) -> bool {
    // the screen first: it rejects most samples of a noise-limited link
    (0..nc).any(|c| {
        let tau2 = rec[1 + c] * rec[1 + c];
        tau2 >= dominance[c] && rec[0] * rec[0] < tau2
    })
}

/// Whether some interferer could matter at a sample: its strongest interferer is
/// relevant there (see [`null_interferer`]).
#[cfg(test)]
fn null_candidate(links: &LinkSet, i: usize, nc: usize, dominance: &[f64; 2], rec: &[f64]) -> bool {
    matches!(null_interferer(links, i, nc, dominance, f64::INFINITY, rec), NullAt::One(_) | NullAt::Any(true))
}

/// The (sample interval, interferer) pairs of one ray whose interferer's null can matter:
/// an end of the interval is a candidate (its strongest interferer is relevant) and the
/// interferer is relevant at one of its ends. Per sample only the strongest can be relevant
/// ([`NullAt`]), so an interval has at most its two ends' interferers; where rounding could
/// tie two, every interferer is looked at. `at`: per sample its [`NullAt`] (a buffer).
fn null_intervals(
    links: &LinkSet,
    i: usize,
    nc: usize,
    (dominance, tie): (&[f64; 2], f64),
    ray: &Ray,
    at: &mut Vec<NullAt>,
    pairs: &mut Vec<(usize, usize)>,
) {
    let stride = 1 + nc + links.m;
    let rec = |n: usize| &ray.rec[n * stride..(n + 1) * stride];
    pairs.clear();
    at.clear();
    // most rays of a noise-limited link have no such sample: screened first, without the
    // per-sample results
    if !ray.rec.chunks_exact(stride).any(|rec| null_open(nc, dominance, rec)) {
        return;
    }
    at.extend(ray.rec.chunks_exact(stride).map(|rec| null_interferer(links, i, nc, dominance, tie, rec)));
    if at.iter().all(|&a| a == NullAt::None) {
        return;
    }
    let candidate = |a: NullAt| matches!(a, NullAt::One(_) | NullAt::Any(true));
    for n in 0..ray.r.len() - 1 {
        match (at[n], at[n + 1]) {
            (NullAt::None, NullAt::None) => {}
            (NullAt::One(j), NullAt::One(k)) if j != k => {
                pairs.push((n, j.min(k) as usize));
                pairs.push((n, j.max(k) as usize));
            }
            (NullAt::One(j), NullAt::One(_) | NullAt::None) | (NullAt::None, NullAt::One(j)) => {
                pairs.push((n, j as usize))
            }
            (a, b) => {
                // a possible tie: every interferer by itself, as the relevance says
                if candidate(a) || candidate(b) {
                    for j in (0..links.m).filter(|&j| j != i) {
                        if null_relevant(links, nc, j, rec(n)) || null_relevant(links, nc, j, rec(n + 1)) {
                            pairs.push((n, j));
                        }
                    }
                }
            }
        }
    }
}

/// Step 2: zeros of interferer amplitudes that can open a gap in an outage stretch,
/// added to the rays' samples. Interferer j matters on a sample interval when one
/// of its ends is in outage, j carries at least [`NULL_DOMINANT`] of the threshold
/// there and, without j's interference, the signal would come within
/// [`NULL_RELEVANCE`] of it. Its zero is bracketed by a
/// sign change of its amplitude between two samples, or by a parabola through
/// three samples that predicts a near miss (then the vertex is evaluated first);
/// brackets are refined by Illinois steps on that one pattern.
fn add_interferer_nulls(plan: &Plan<'_>, i: usize, dirs: &[(f64, f64)], rays: &mut [Ray], evals: &mut [u64]) {
    let links = plan.links;
    let (m, nc) = (links.m, plan.nc);
    let stride = plan.records.stride();
    if m < 2 {
        return;
    }
    let point = |d: usize, r: f64| [r * dirs[d].0, r * dirs[d].1];
    let dominance = null_screen(plan, i);
    let tie = NULL_TIE * (0..nc).map(|c| plan.noise[c * m + i]).fold(f64::INFINITY, f64::min);
    let mut brackets: Vec<(usize, usize, Bracket)> = Vec::new();
    let mut vertices: Vec<(usize, usize, [f64; 3], [f64; 3])> = Vec::new();
    let (mut at, mut pairs) = (Vec::new(), Vec::new());
    for (d, ray) in rays.iter().enumerate() {
        let rec = |n: usize| &ray.rec[n * stride..(n + 1) * stride];
        null_intervals(links, i, nc, (&dominance, tie), ray, &mut at, &mut pairs);
        // interferer j on the sample interval n: one end in outage with j carrying half the
        // threshold there (its nulls can open a gap)
        for &(n, j) in &pairs {
            let amp = |n: usize| rec(n)[1 + nc + j];
            let (a0, a1) = (amp(n), amp(n + 1));
            if (a0 < 0.0) != (a1 < 0.0) {
                brackets.push((d, j, Bracket::new(0, ray.r[n], a0, ray.r[n + 1], a1, f64::NAN)));
            } else if n > 0 {
                let f = [amp(n - 1), a0, a1];
                let x = [ray.r[n - 1], ray.r[n], ray.r[n + 1]];
                if extremum_toward_zero(&f).is_some_and(|s| probe_wanted(&x, &f, s).is_some()) {
                    vertices.push((d, j, x, f));
                }
            }
        }
    }
    let mut found: Vec<(usize, f64)> = Vec::new();
    if !vertices.is_empty() {
        let ts: Vec<f64> = vertices
            .iter()
            .map(|(_, _, x, f)| {
                let s = if f[1] < 0.0 { -1.0 } else { 1.0 };
                let t = vertex(x, f, s).map_or(x[1], |(t, _)| t);
                t.clamp(x[0] + 1e-3 * (x[2] - x[0]), x[2] - 1e-3 * (x[2] - x[0]))
            })
            .collect();
        let pts: Vec<[f64; 2]> = vertices.iter().zip(&ts).map(|(v, &t)| point(v.0, t)).collect();
        let js: Vec<usize> = vertices.iter().map(|v| v.1).collect();
        let mut at = vec![0.0; pts.len()];
        eval_pairs(links, i, &pts, &js, &mut at);
        for ((d, j, x, f), (&t, &ft)) in vertices.into_iter().zip(ts.iter().zip(&at)) {
            evals[d] += 1;
            if (ft < 0.0) != (f[1] < 0.0) {
                let (lo, flo, hi, fhi) = if t < x[1] { (x[0], f[0], x[1], f[1]) } else { (x[1], f[1], x[2], f[2]) };
                brackets.push((d, j, Bracket::new(0, lo, flo, t, ft, f64::NAN)));
                brackets.push((d, j, Bracket::new(0, t, ft, hi, fhi, f64::NAN)));
            } else {
                found.push((d, t));
            }
        }
    }
    let mut live = brackets;
    while !live.is_empty() {
        let xs: Vec<f64> = live.iter().map(|(_, _, br)| br.proposal(0.0)).collect();
        let pts: Vec<[f64; 2]> = live.iter().zip(&xs).map(|((d, _, _), &x)| point(*d, x)).collect();
        let js: Vec<usize> = live.iter().map(|v| v.1).collect();
        let mut at = vec![0.0; pts.len()];
        eval_pairs(links, i, &pts, &js, &mut at);
        let mut next = Vec::with_capacity(live.len());
        for (n, (d, j, mut br)) in live.into_iter().enumerate() {
            evals[d] += 1;
            br.update(xs[n], at[n]);
            if br.tiny() || br.b - br.a <= 1e-12 * br.b || br.iterations >= NULL_ITERATIONS {
                found.push((d, br.root()));
            } else {
                next.push((d, j, br));
            }
        }
        live = next;
    }
    if found.is_empty() {
        return;
    }
    found.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    found.dedup();
    let pts: Vec<[f64; 2]> = found.iter().map(|&(d, r)| point(d, r)).collect();
    let mut out = vec![0.0; pts.len() * stride];
    eval_link(plan, i, &pts, &mut out);
    let mut n = 0;
    for (d, ray) in rays.iter_mut().enumerate() {
        let lo = n;
        while n < found.len() && found[n].0 == d {
            n += 1;
        }
        if lo == n {
            continue;
        }
        evals[d] += (n - lo) as u64;
        let old = std::mem::take(ray);
        let (mut p, mut q) = (0, lo);
        while p < old.r.len() || q < n {
            if q == n || (p < old.r.len() && old.r[p] <= found[q].1) {
                ray.r.push(old.r[p]);
                ray.tail.push(old.tail[p]);
                ray.rec.extend_from_slice(&old.rec[p * stride..(p + 1) * stride]);
                p += 1;
            } else {
                ray.r.push(found[q].1);
                ray.tail.push(tail(found[q].1, plan.inv_2s2));
                ray.rec.extend_from_slice(&out[q * stride..(q + 1) * stride]);
                q += 1;
            }
        }
    }
}

/// The tests of [`brackets_and_probes`] on the samples of one margin `g` (at most 64), as
/// bits: bit `j` of the first mask is set where `g` changes sign between samples `j` and
/// `j + 1`, bit `j` of the second where sample `j` (not an end) is a local minimum of
/// `|g|`, below the sample before and not above the one after. Branch-free over the
/// samples, with the comparisons of the per-sample loops.
#[inline]
fn sample_masks(g: &[f64]) -> (u64, u64) {
    #[cfg(target_arch = "x86_64")]
    {
        sample_masks_sse2(g)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        sample_masks_scalar(g)
    }
}

/// [`sample_masks`] two samples at a time: SSE2's comparisons are IEEE's (`_mm_cmplt_pd`
/// and `_mm_cmple_pd` are false with a NaN, as `<` and `<=`), `abs` clears the sign bit as
/// `f64::abs` does, and `_mm_movemask_pd` hands over the two lanes' results as bits.
#[cfg(target_arch = "x86_64")]
#[inline]
fn sample_masks_sse2(g: &[f64]) -> (u64, u64) {
    use std::arch::x86_64::{
        _mm_andnot_pd, _mm_cmple_pd, _mm_cmplt_pd, _mm_loadu_pd, _mm_movemask_pd, _mm_set1_pd, _mm_setzero_pd,
    };
    debug_assert!(!g.is_empty() && g.len() <= 64);
    let n = g.len();
    let (mut negative, mut below, mut not_above) = (0u64, 0u64, 0u64);
    let p = g.as_ptr();
    let mut k = 0;
    // SAFETY: SSE2 is part of x86_64's baseline; every load reads g[k..k + 2] or
    // g[k + 1..k + 3] with k + 3 <= n, inside the slice.
    unsafe {
        let (zero, sign) = (_mm_setzero_pd(), _mm_set1_pd(-0.0));
        while k + 3 <= n {
            let (a, b) = (_mm_loadu_pd(p.add(k)), _mm_loadu_pd(p.add(k + 1)));
            negative |= (_mm_movemask_pd(_mm_cmplt_pd(a, zero)) as u64) << k;
            let (a, b) = (_mm_andnot_pd(sign, a), _mm_andnot_pd(sign, b));
            // window k (samples k, k + 1) at bit k, window k + 1 at bit k + 1
            below |= (_mm_movemask_pd(_mm_cmplt_pd(b, a)) as u64) << k;
            not_above |= (_mm_movemask_pd(_mm_cmple_pd(a, b)) as u64) << k;
            k += 2;
        }
    }
    for j in k..n {
        negative |= u64::from(g[j] < 0.0) << j;
        if j + 1 < n {
            below |= u64::from(g[j + 1].abs() < g[j].abs()) << j;
            not_above |= u64::from(g[j].abs() <= g[j + 1].abs()) << j;
        }
    }
    let below = below << 1;
    let intervals = (1u64 << (n - 1)) - 1;
    ((negative ^ (negative >> 1)) & intervals, below & not_above)
}

/// [`sample_masks`] sample by sample.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline]
fn sample_masks_scalar(g: &[f64]) -> (u64, u64) {
    debug_assert!(!g.is_empty() && g.len() <= 64);
    // from the last sample down, shifting by one: sample (or interval) k ends at bit k
    let (mut negative, mut below, mut not_above) = (0u64, 0u64, 0u64);
    for &x in g.iter().rev() {
        negative = negative << 1 | u64::from(x < 0.0);
    }
    for w in g.windows(2).rev() {
        below = below << 1 | u64::from(w[1].abs() < w[0].abs());
        not_above = not_above << 1 | u64::from(w[0].abs() <= w[1].abs());
    }
    let below = below << 1;
    let intervals = (1u64 << (g.len() - 1)) - 1;
    ((negative ^ (negative >> 1)) & intervals, below & not_above)
}

/// Calls `f` with the index of every set bit of `bits`, lowest first.
#[inline]
fn for_each_bit(mut bits: u64, f: &mut impl FnMut(usize)) {
    while bits != 0 {
        f(bits.trailing_zeros() as usize);
        bits &= bits - 1;
    }
}

/// Step 3: a bracket at every sign change of a margin between samples and a probe
/// at every extremum of a margin toward zero that its parabola says may cross; and
/// per (ray, state) the largest radius where a margin extremum comes within `NEAR tau`
/// of zero and the Rayleigh tail is at least `min_tail` of that (ray, state) (0: none).
fn brackets_and_probes(
    rays: &[Ray],
    items: Items,
    stride: usize,
    min_tail: &[f64],
    (brackets, probes, near): (&mut Vec<Bracket>, &mut Vec<Probe>, &mut Vec<f64>),
    (lower, upper): &mut (Vec<f64>, Vec<f64>),
) {
    brackets.clear();
    probes.clear();
    near.clear();
    near.resize(rays.len() * items.nc, 0.0);
    // both margins of one state along the ray, computed in one pass over its records
    let longest = rays.iter().map(|ray| ray.r.len()).max().unwrap_or(0);
    if lower.len() < longest {
        lower.resize(longest, 0.0);
        upper.resize(longest, 0.0);
    }
    for (d, ray) in rays.iter().enumerate() {
        let r = &ray.r[..];
        let n = r.len();
        for c in 0..items.nc {
            let slot = d * items.nc + c;
            for ((lo, up), rec) in lower.iter_mut().zip(upper.iter_mut()).zip(ray.rec.chunks_exact(stride)) {
                let (phi, tau) = (rec[0], rec[1 + c]);
                *lo = phi - tau;
                *up = phi + tau;
            }
            for (s, g) in [&lower[..n], &upper[..n]].into_iter().enumerate() {
                let item = items.id(d, c, s);
                let mut bracket = |j: usize| {
                    let guess = inverse_interpolation(r, g, j);
                    brackets.push(Bracket::new(item, r[j], g[j], r[j + 1], g[j + 1], guess));
                };
                let mut minimum = |j: usize| {
                    let f = [g[j - 1], g[j], g[j + 1]];
                    if let Some(sign) = extremum_toward_zero(&f) {
                        let x = [r[j - 1], r[j], r[j + 1]];
                        if probe_wanted(&x, &f, sign).is_some() {
                            probes.push(Probe { item, x, f, s: sign, rounds: 0 });
                        }
                        let tau = ray.rec[j * stride + 1 + c];
                        if ray.tail[j] >= min_tail[slot] && f[1].abs() < NEAR * tau {
                            near[slot] = near[slot].max(r[j]);
                        }
                    }
                };
                let masked = n <= 64;
                #[cfg(test)]
                let masked = masked && tests::count_masked_margin();
                if masked {
                    // the samples' tests as bits, then only the few set ones looked at
                    let (changes, minima) = sample_masks(g);
                    // a minimum next to a sign change is no extremum toward zero (all three
                    // samples on one side): `extremum_toward_zero` would decline it
                    let minima = minima & !(changes | changes << 1);
                    for_each_bit(changes, &mut bracket);
                    for_each_bit(minima, &mut minimum);
                } else {
                    for j in 0..n - 1 {
                        if (g[j] < 0.0) != (g[j + 1] < 0.0) {
                            bracket(j);
                        }
                    }
                    for j in 1..n - 1 {
                        if g[j].abs() < g[j - 1].abs() && g[j].abs() <= g[j + 1].abs() {
                            minimum(j);
                        }
                    }
                }
            }
        }
    }
}

/// Steps 3b and 4 in one loop, so that a probe's points and the root steps share the
/// kernel blocks of each pass: successive parabolic interpolation of every probe (a
/// probe that finds a crossing turns into two brackets, refined from the next pass
/// on), and Illinois refinement of every bracket until its Rayleigh mass is below
/// the tolerance of its ray and state. Every probe and bracket follows its own
/// sequence of points, whatever else shares its pass. Returns `(slot, root, width)`
/// sorted.
#[allow(clippy::too_many_arguments)]
fn probe_and_refine(
    plan: &Plan<'_>,
    i: usize,
    dirs: &[(f64, f64)],
    items: Items,
    (active, live): (&mut Vec<Probe>, &mut Vec<Bracket>),
    tau: &[f64],
    evals: &mut [u64],
    refine: &mut Refine,
) {
    let stride = 1 + plan.nc;
    let Refine { roots, values, xs, props, next, ts, keep } = refine;
    roots.clear();
    while !live.is_empty() || !active.is_empty() {
        xs.clear();
        xs.extend(live.iter().map(|br| {
            // a fraction of the width whose Rayleigh mass is the bracket's tolerance
            let x = 0.5 * (br.a + br.b);
            let density = 2.0 * x * plan.inv_2s2 * tail(x, plan.inv_2s2);
            br.proposal(NUDGE * tau[items.slot(br.item)] / density)
        }));
        props.clear();
        props.extend(live.iter().zip(xs.iter()).map(|(br, &x)| {
            let d = items.ray(br.item);
            evals[d] += 1;
            [x * dirs[d].0, x * dirs[d].1]
        }));
        ts.clear();
        keep.clear();
        for p in active.iter() {
            if let Some(t) = probe_wanted(&p.x, &p.f, p.s) {
                if p.rounds < PROBE_ROUNDS {
                    let t = probe_point(p, t);
                    let d = items.ray(p.item);
                    ts.push(t);
                    props.push([t * dirs[d].0, t * dirs[d].1]);
                    keep.push(*p);
                    evals[d] += 1;
                }
            }
        }
        active.clear();
        if props.is_empty() {
            break;
        }
        values.resize(props.len() * stride, 0.0);
        eval_margins(plan, i, props, values);
        next.clear();
        for (n, br) in live.iter_mut().enumerate() {
            br.update(xs[n], items.margin(br.item, &values[n * stride..(n + 1) * stride]));
            let slot = items.slot(br.item);
            let width = mass(br.a, br.b, plan.inv_2s2);
            if width <= tau[slot] || br.tiny() || br.iterations >= MAX_ROOT_ITERATIONS {
                roots.push((slot, br.root(), width));
            } else {
                next.push(*br);
            }
        }
        let base = live.len();
        for (n, mut p) in keep.drain(..).enumerate() {
            let t = ts[n];
            let ft = items.margin(p.item, &values[(base + n) * stride..(base + n + 1) * stride]);
            let [x0, x1, x2] = p.x;
            if (ft < 0.0) != (p.s < 0.0) {
                let (lo, flo, hi, fhi) = if t < x1 { (x0, p.f[0], x1, p.f[1]) } else { (x1, p.f[1], x2, p.f[2]) };
                next.push(Bracket::new(p.item, lo, flo, t, ft, f64::NAN));
                next.push(Bracket::new(p.item, t, ft, hi, fhi, f64::NAN));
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
        std::mem::swap(live, next);
    }
    roots.sort_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
}

dispatched! {
    /// Outage in every (state, link) at zero fluctuation, with exactly the Monte Carlo
    /// test (dispatched like the kernels: the baseline build would call `fma` in software
    /// for every fused multiply-add of the 32-lane block, about 150 us for six links).
    fn boresight(links: &LinkSet, noise: &[f64]) -> Vec<f64> {
        let m = links.m;
        let block = FluctuationBlock::from_angles(&[0.0], &[0.0]);
        let mut q = vec![0.0; noise.len()];
        for i in 0..m {
            let (s, int) = links.link_powers(i, &block);
            for c in 0..noise.len() / m {
                q[c * m + i] = if s[0] < links.gamma_th * (int[0] + noise[c * m + i]) { 1.0 } else { 0.0 };
            }
        }
        q
    }
}

/// Noise per (state, link): LoS, then NLoS when it is not blocked.
fn state_noise(links: &LinkSet) -> Vec<f64> {
    let mut noise = links.noise_los.clone();
    if let Some(f) = links.nlos_noise_factor {
        noise.extend(links.noise_los.iter().map(|n| n * f));
    }
    noise
}

/// Integral over `[0, w]` of the quartic through `(xs[k], ys[k])` (3-point
/// Gauss-Legendre, exact for the quartic).
fn quartic_integral(xs: &[f64; 5], ys: &[f64; 5], w: f64) -> f64 {
    const NODES: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
    const WEIGHTS: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];
    let mut total = 0.0;
    for (z, wt) in NODES.iter().zip(WEIGHTS) {
        let x = 0.5 * w * (1.0 + z);
        let mut p = 0.0;
        for k in 0..5 {
            let mut l = ys[k];
            for j in 0..5 {
                if j != k {
                    l *= (x - xs[j]) / (xs[k] - xs[j]);
                }
            }
            p += l;
        }
        total += 0.5 * w * wt * p;
    }
    total
}

fn angle(key: u64) -> f64 {
    2.0 * PI * key as f64 / FULL_TURN as f64
}

/// One link's directions, their rays and its refinement state.
///
/// Uniform mode: the periodic trapezoid rule on `8 2^l` directions, level by level.
/// Adaptive mode (entered once a ray shows side-lobe structure and the uniform
/// directions resolve side lobes): leaves `[a, b]` with their midpoints, each
/// integrated by Simpson's rule with `|Simpson - trapezoid|` as its error estimate;
/// the leaves above their share of the tolerance are split until the estimates sum
/// to within it. This stays honest at the `sqrt` cusps of `M(w)` where rays become
/// tangent to an outage boundary, which make the uniform rule converge erratically.
#[derive(Debug, Clone)]
struct LinkQuad {
    nc: usize,
    /// Side-lobe width `2 / N_max`, rad.
    lobe: f64,
    /// The computed rays by key, sorted (a round's sorted keys are merged in: the look-ups,
    /// the walks in key order and the inserts of a map cost more).
    rays: Vec<(u64, RayResult)>,
    /// Adaptive mode: leaf start -> leaf end (keys; the end may pass the full turn).
    /// In key order, a sorted vector (a map's inserts and walks cost more).
    leaves: Option<Vec<(u64, u64)>>,
    /// Adaptive mode: the leaves the next round splits.
    splits: Vec<(u64, u64)>,
    q: [f64; 2],
    err: [f64; 2],
    /// Tolerance per state at the current estimate.
    tol: [f64; 2],
    diffs: Vec<[f64; 2]>,
    featured: bool,
    /// Uniform levels done (the next uniform level is this one).
    uniform_levels: u32,
    rounds: u32,
    /// Single-link evaluations of all its rays so far.
    evals: u64,
    done: bool,
    converged: bool,
}

/// Safety factor on the `|Simpson - trapezoid|` estimate of a leaf.
const LEAF_SAFETY: f64 = 2.0;
/// The same for a leaf whose rays differ in their number of significant roots.
const TANGENT_SAFETY: f64 = 8.0;

impl LinkQuad {
    fn new(nc: usize, lobe: f64) -> Self {
        LinkQuad {
            nc,
            lobe,
            rays: Vec::new(),
            leaves: None,
            splits: Vec::new(),
            q: [0.0; 2],
            err: [f64::INFINITY; 2],
            tol: [0.0; 2],
            diffs: Vec::new(),
            featured: false,
            uniform_levels: 0,
            rounds: 0,
            evals: 0,
            done: false,
            converged: false,
        }
    }

    fn ray(&self, key: u64) -> &RayResult {
        let k = key % FULL_TURN;
        let at = self.rays.binary_search_by_key(&k, |e| e.0).expect("a computed direction");
        &self.rays[at].1
    }

    /// Periodic trapezoid sums of the masses and the tails over all (uniform) directions.
    fn trapezoid(&self) -> ([f64; 2], [f64; 2]) {
        let n = self.rays.len() as f64;
        let (mut q, mut t) = ([0.0; 2], [0.0; 2]);
        for (_, r) in &self.rays {
            for c in 0..self.nc {
                q[c] += r.mass[c] / n;
                t[c] += r.tail[c] / n;
            }
        }
        (q, t)
    }

    /// Simpson value, error estimate and tail of one leaf, per state.
    fn leaf(&self, a: u64, b: u64) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let mid = a + (b - a) / 2;
        let (ra, rm, rb) = (self.ray(a), self.ray(mid), self.ray(b));
        let ((ka, pa), (kb, pb)) = (self.before(a), self.after(b));
        self.leaf_of(a, b, [pa, ra, rm, rb, pb], ka, kb)
    }

    /// [`Self::leaf`] from its rays: the one before `a`, `a`, the midpoint, `b` and the
    /// one after `b`, with the distances in keys of the outer two.
    fn leaf_of(&self, a: u64, b: u64, rays: [&RayResult; 5], ka: u64, kb: u64) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let mid = a + (b - a) / 2;
        let [pa, ra, rm, rb, pb] = rays;
        let unit = 1.0 / FULL_TURN as f64;
        // positions in turns relative to a
        let xs = [-(ka as f64) * unit, 0.0, (mid - a) as f64 * unit, (b - a) as f64 * unit, (b - a + kb) as f64 * unit];
        let w = xs[3];
        let (mut v, mut e, mut t) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for c in 0..self.nc {
            let simpson = w / 6.0 * (ra.mass[c] + 4.0 * rm.mass[c] + rb.mass[c]);
            let trapezoid = w / 4.0 * (ra.mass[c] + 2.0 * rm.mass[c] + rb.mass[c]);
            // The quartic through the neighbours too: three points can lie on a line (or
            // the midpoint on the chord) where M curves strongly, e.g. where it falls by
            // orders of magnitude across the leaf.
            let quartic = quartic_integral(&xs, &[pa.mass[c], ra.mass[c], rm.mass[c], rb.mass[c], pb.mass[c]], w);
            v[c] = simpson;
            let plain = ra.roots[c] == rm.roots[c] && rm.roots[c] == rb.roots[c];
            let smooth = LEAF_SAFETY * (simpson - trapezoid).abs().max((simpson - quartic).abs());
            e[c] = if plain {
                smooth
            } else {
                // The rays differ in their roots: a tangent ray may lie inside, where M has
                // a sqrt cusp that the sample values can miss. The error is then bounded by the width times
                // the spread of M, which the three values stand in for.
                let spread = ra.mass[c].max(rm.mass[c]).max(rb.mass[c]) - ra.mass[c].min(rm.mass[c]).min(rb.mass[c]);
                (TANGENT_SAFETY / LEAF_SAFETY * smooth).max(w * spread)
            };
            t[c] = w / 6.0 * (ra.tail[c] + 4.0 * rm.tail[c] + rb.tail[c]);
        }
        (v, e, t)
    }

    /// The computed direction before `key` (around the circle): its distance in keys and its ray.
    fn before(&self, key: u64) -> (u64, &RayResult) {
        let k = key % FULL_TURN;
        match self.rays.partition_point(|e| e.0 < k) {
            0 => {
                let (p, r) = self.rays.last().unwrap();
                (k + FULL_TURN - p, r)
            }
            at => {
                let (p, r) = &self.rays[at - 1];
                (k - p, r)
            }
        }
    }

    /// The computed direction after `key` (around the circle): its distance in keys and its ray.
    fn after(&self, key: u64) -> (u64, &RayResult) {
        let k = key % FULL_TURN;
        match self.rays.get(self.rays.partition_point(|e| e.0 <= k)) {
            Some((p, r)) => (p - k, r),
            None => {
                let (p, r) = &self.rays[0];
                (p + FULL_TURN - k, r)
            }
        }
    }

    /// The uniform directions of level `level` not computed yet.
    fn uniform_keys(&self, level: u32) -> Vec<u64> {
        let step = FULL_TURN / (FIRST_DIRECTIONS << level);
        let mut keys = Vec::with_capacity((FULL_TURN / step) as usize);
        // both in key order: one walk along the computed keys instead of a look-up per key
        let mut computed = self.rays.iter().map(|e| e.0).peekable();
        keys.extend((0..FULL_TURN / step).map(|k| k * step).filter(|&k| {
            while computed.next_if(|&p| p < k).is_some() {}
            computed.peek() != Some(&k)
        }));
        keys
    }

    /// Leaves whose error estimate exceeds an equal share of half the tolerance, and
    /// leaves around a ray that passes near a feature while their rays are more than
    /// `NEAR_SPACING` side-lobe widths apart there (an island could hide between them).
    /// `errors`: the error estimate of every leaf, in leaf order; `near`: whether it is
    /// near a feature so (see [`Self::near_feature`]).
    fn to_split(&self, errors: &[[f64; 2]], near: &[bool]) -> Vec<(u64, u64)> {
        let Some(leaves) = &self.leaves else { return Vec::new() };
        let n = leaves.len() as f64;
        leaves
            .iter()
            .zip(errors.iter().zip(near))
            .filter(|(&(a, b), (e, &near))| b - a >= 4 && (near || (0..self.nc).any(|c| e[c] > 0.5 * self.tol[c] / n)))
            .map(|(&leaf, _)| leaf)
            .collect()
    }

    /// Whether leaf `[a, b]` has a ray (`rays`: at `a`, the midpoint and `b`) near a
    /// feature while the leaf's rays are more than `NEAR_SPACING` side lobes apart there.
    fn near_feature(&self, a: u64, b: u64, rays: [&RayResult; 3]) -> bool {
        let spacing = PI * (b - a) as f64 / FULL_TURN as f64;
        rays.iter().any(|ray| ray.near_r.iter().any(|&r| spacing * r > NEAR_SPACING * self.lobe))
    }

    /// The directions the next round needs: the next uniform level, or the quarter
    /// points of the leaves to split.
    fn next_keys(&self) -> Vec<u64> {
        if self.leaves.is_none() {
            return self.uniform_keys(self.uniform_levels);
        }
        let mut keys: Vec<u64> = self
            .splits
            .iter()
            .flat_map(|&(a, b)| {
                let m = a + (b - a) / 2;
                [(a + (m - a) / 2) % FULL_TURN, (m + (b - m) / 2) % FULL_TURN]
            })
            .collect();
        keys.sort_unstable();
        keys.dedup();
        keys
    }

    /// Adds a round's rays (a ray of a key computed before replaces it, as its evaluations
    /// do): merged into the sorted rays.
    fn insert_rays(&mut self, mut new: Vec<(u64, RayResult)>) {
        if !new.is_sorted_by_key(|e| e.0) {
            // stable: of equal keys the later stays last, and wins below
            new.sort_by_key(|e| e.0);
        }
        let old = std::mem::take(&mut self.rays);
        let mut merged = Vec::with_capacity(old.len() + new.len());
        let mut old = old.into_iter().peekable();
        for (key, ray) in new {
            while let Some(e) = old.next_if(|e| e.0 < key) {
                merged.push(e);
            }
            self.evals += ray.evals;
            if let Some((_, was)) = old.next_if(|e| e.0 == key) {
                self.evals -= was.evals;
            } else if merged.last().is_some_and(|e| e.0 == key) {
                self.evals -= merged.pop().map_or(0, |(_, was)| was.evals);
            }
            merged.push((key, ray));
        }
        merged.extend(old);
        self.rays = merged;
    }

    /// Takes the computed rays of a round and closes it: splits the leaves that
    /// asked for them, updates the estimate, its error and whether the link stops.
    fn finish_round(&mut self, new: Vec<(u64, RayResult)>, plan: &Plan<'_>, resolve_level: u32, max_levels: u32) {
        let split = std::mem::take(&mut self.splits);
        self.insert_rays(new);
        self.rounds += 1;
        if let Some(leaves) = &mut self.leaves {
            if !split.is_empty() {
                // the splits are leaves, in leaf order: each becomes its two halves in place
                let mut split = split.into_iter().peekable();
                let mut halved = Vec::with_capacity(leaves.len() + split.len());
                for &(a, b) in leaves.iter() {
                    if let Some((_, b)) = split.next_if(|s| s.0 == a) {
                        let m = a + (b - a) / 2;
                        halved.extend([(a, m), (m, b)]);
                    } else {
                        halved.push((a, b));
                    }
                }
                debug_assert!(split.next().is_none(), "a split that is no leaf");
                *leaves = halved;
            }
        } else {
            self.uniform_levels += 1;
            self.featured |=
                self.rays.iter().any(|(_, r)| r.roots.iter().any(|&n| n > 1) || r.near_r.iter().any(|&n| n > 0.0));
        }
        let level = self.uniform_levels - 1;
        if self.leaves.is_none() && self.featured && level >= resolve_level.max(FEATURED_START_LEVEL) {
            // adaptive from here: leaves of two uniform steps with the middle direction inside
            let step = FULL_TURN / (FIRST_DIRECTIONS << level);
            let n = FULL_TURN / step;
            self.leaves = Some((0..n / 2).map(|k| (2 * k * step, 2 * (k + 1) * step)).collect());
        }
        let (mut leaf_errors, mut leaf_near) = (Vec::new(), Vec::new());
        let (q, err, tails) = match &self.leaves {
            Some(leaves) => {
                let (mut q, mut e, mut t) = ([0.0; 2], [0.0; 2], [0.0; 2]);
                leaf_errors.reserve(leaves.len());
                leaf_near.reserve(leaves.len());
                // the rays are the ends and midpoints of the leaves, in key order: leaf t's
                // rays at 2x - 1 ..= 2x + 3 (around the circle), found without a lookup
                let n = self.rays.len();
                let at = |x: usize| {
                    let (k, r) = &self.rays[x % n];
                    (*k, r)
                };
                for (x, &(a, b)) in leaves.iter().enumerate() {
                    let mid = a + (b - a) / 2;
                    let first = 2 * x + n;
                    let laid_out = n == 2 * leaves.len()
                        && at(first).0 == a
                        && at(first + 1).0 == mid % FULL_TURN
                        && at(first + 2).0 == b % FULL_TURN;
                    #[cfg(test)]
                    let laid_out = laid_out && tests::count_laid_out_leaf();
                    let (v, err, tl) = if laid_out {
                        let (p, q) = (at(first - 1), at(first + 3));
                        let ka = (a + FULL_TURN - p.0) % FULL_TURN;
                        let kb = (q.0 + FULL_TURN - b % FULL_TURN) % FULL_TURN;
                        let own = [at(first).1, at(first + 1).1, at(first + 2).1];
                        leaf_near.push(self.near_feature(a, b, own));
                        self.leaf_of(a, b, [p.1, own[0], own[1], own[2], q.1], ka, kb)
                    } else {
                        leaf_near.push(self.near_feature(a, b, [self.ray(a), self.ray(mid), self.ray(b)]));
                        self.leaf(a, b)
                    };
                    leaf_errors.push(err);
                    for c in 0..self.nc {
                        q[c] += v[c];
                        e[c] += err[c];
                        t[c] += tl[c];
                    }
                }
                (q, e, t)
            }
            None => {
                let (q, t) = self.trapezoid();
                let mut e = [f64::INFINITY; 2];
                if level > 0 {
                    let mut d = [0.0; 2];
                    for c in 0..self.nc {
                        d[c] = (q[c] - self.q[c]).abs();
                    }
                    self.diffs.push(d);
                    let before = if self.diffs.len() > 1 { self.diffs[self.diffs.len() - 2] } else { [0.0; 2] };
                    for c in 0..self.nc {
                        // no better than first-order convergence per doubling is assumed
                        e[c] = d[c].max(0.5 * before[c]);
                    }
                }
                (q, e, t)
            }
        };
        let adaptive_before = self.leaves.is_some() && self.rounds > 1;
        for c in 0..self.nc {
            // adaptive: the leaf estimates, but never less than what the last round moved
            let moved = if adaptive_before { (q[c] - self.q[c]).abs() } else { 0.0 };
            self.err[c] = err[c].max(moved) + tails[c];
            self.tol[c] = plan.atol.max(plan.rtol * q[c]);
        }
        self.q = q;
        self.splits = self.to_split(&leaf_errors, &leaf_near);
        let ok = (0..self.nc).all(|c| self.err[c] <= self.tol[c]);
        let adaptive = self.leaves.is_some();
        if ok && (adaptive || (level >= resolve_level.max(MIN_STOP_LEVEL) && !self.featured)) {
            self.converged = true;
            self.done = true;
        } else if !adaptive && level >= max_levels
            || adaptive && (self.splits.is_empty() || self.rounds > 3 * max_levels)
        {
            self.done = true;
        }
    }

    /// The next round of link `link`. Level 1 never ends a link (none stops before
    /// level 2, none goes adaptive before it), so its directions and those of level 2
    /// are one round, on the floor of level 0, closed level by level: one pass of
    /// scan and root steps fewer, with fuller kernel blocks.
    fn next_task(&self, link: usize) -> Task {
        let both = self.leaves.is_none() && self.uniform_levels == 1;
        let keys = if both { self.uniform_keys(2) } else { self.next_keys() };
        Task { link, keys, floor: if self.rounds == 0 { [0.0; 2] } else { self.q }, two_levels: both }
    }

    /// Levels in the sense of the uniform rule: the finest spacing is `2 pi / (8 2^levels)`.
    fn levels(&self) -> u32 {
        let finest = match &self.leaves {
            Some(leaves) => leaves.iter().map(|&(a, b)| (b - a) / 2).min().unwrap_or(FULL_TURN),
            None => FULL_TURN / (FIRST_DIRECTIONS << self.uniform_levels.saturating_sub(1)),
        };
        (FULL_TURN / FIRST_DIRECTIONS / finest.max(1)).max(1).ilog2()
    }

    fn link_evals(&self) -> u64 {
        self.evals
    }
}

/// The directions of one link that a round computes, with the link's outage per
/// state so far (0 before its first round): a ray works to the tolerance of the
/// larger of its own mass and this one, since the link's error budget is
/// `max(atol, rtol q)`, not that of each ray.
#[derive(Debug, Clone)]
struct Task {
    link: usize,
    keys: Vec<u64>,
    floor: [f64; 2],
    /// The keys are uniform levels 1 and 2 together (see [`LinkQuad::next_task`]).
    two_levels: bool,
}

/// Where the chunks of a round (or the jobs of a batch) run.
#[derive(Clone, Copy)]
enum Split<'r> {
    /// rayon's fork-join in the pool the call runs in (the pure Rust API).
    Pool,
    /// On the caller and the helpers of one call's region (the Python bindings).
    Region(&'r Region<'r>),
}

/// Computes the rays `(link, keys)` of every task, in parallel, in a fixed order (the
/// tests' look at the rays; [`run_round`] computes a round's).
#[cfg(test)]
fn run_tasks(plan: &Plan<'_>, tasks: &[Task], cancel: &Cancel) -> Vec<Vec<(u64, RayResult)>> {
    let chunks: Vec<(usize, usize, [f64; 2], &[u64])> = tasks
        .iter()
        .enumerate()
        .flat_map(|(t, task)| task.keys.chunks(CHUNK_DIRS).map(move |c| (t, task.link, task.floor, c)))
        .collect();
    let parts: Vec<(usize, Vec<(u64, RayResult)>)> = chunks
        .par_iter()
        .map(|&(t, i, floor, keys)| {
            // once cancelled, the remaining chunks are skipped (the caller discards the round)
            if cancel.is_cancelled() {
                return (t, Vec::new());
            }
            let angles: Vec<f64> = keys.iter().map(|&k| angle(k)).collect();
            (t, keys.iter().copied().zip(link_rays(plan, i, &angles, floor)).collect())
        })
        .collect();
    let mut out: Vec<Vec<(u64, RayResult)>> = vec![Vec::new(); tasks.len()];
    for (t, rays) in parts {
        out[t].extend(rays);
    }
    out
}

/// The link's task for the next round, none once it is done.
fn next_round(quad: &LinkQuad, link: usize) -> Option<Task> {
    (!quad.done).then(|| quad.next_task(link))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// One round of each refinement in `refs`: the rays of every task, cut into chunks of
/// `CHUNK_DIRS` directions, each task finished (its rays added to its link, then the
/// link's next task made) by whichever thread computes its last chunk, so that the
/// links' bookkeeping runs in parallel too and no thread waits between a link's rays and
/// its bookkeeping. Returns each refinement's next tasks in link order (none for a
/// finished link, none at all once cancelled). In a region the chunks are taken the most
/// expensive first (by the tasks' projected evaluations per ray); a task's rays reach
/// its link in key order whichever threads computed them, so the bits depend on neither
/// the order nor the thread count.
fn run_round(refs: &[&Refinement<'_>], cancel: &Cancel, split: Split<'_>) -> Vec<Vec<Task>> {
    // (refinement, task, keys) per chunk; per task its first chunk
    let mut chunks: Vec<(usize, usize, &[u64])> = Vec::new();
    let mut first_chunk: Vec<Vec<usize>> = Vec::with_capacity(refs.len());
    for (r, refinement) in refs.iter().enumerate() {
        let mut firsts = Vec::with_capacity(refinement.tasks.len() + 1);
        for (t, task) in refinement.tasks.iter().enumerate() {
            firsts.push(chunks.len());
            chunks.extend(task.keys.chunks(CHUNK_DIRS).map(|c| (r, t, c)));
        }
        firsts.push(chunks.len());
        first_chunk.push(firsts);
    }
    // per chunk its rays, until the task's last chunk takes them all
    type Rays = Vec<(u64, RayResult)>;
    let rays: Vec<Mutex<Option<Rays>>> = chunks.iter().map(|_| Mutex::new(None)).collect();
    let left: Vec<Vec<AtomicUsize>> =
        first_chunk.iter().map(|f| f.windows(2).map(|w| AtomicUsize::new(w[1] - w[0])).collect()).collect();
    let next: Vec<Vec<Mutex<Option<Task>>>> =
        refs.iter().map(|r| r.tasks.iter().map(|_| Mutex::new(None)).collect()).collect();
    let one = |c: usize| {
        let (r, t, keys) = chunks[c];
        let refinement = refs[r];
        let task = &refinement.tasks[t];
        // once cancelled, the remaining chunks are skipped (the caller discards the round)
        if !cancel.is_cancelled() {
            let angles: Vec<f64> = keys.iter().map(|&k| angle(k)).collect();
            let computed = link_rays(&refinement.plan, task.link, &angles, task.floor);
            *lock(&rays[c]) = Some(keys.iter().copied().zip(computed).collect());
        }
        if left[r][t].fetch_sub(1, Ordering::AcqRel) != 1 || cancel.is_cancelled() {
            return;
        }
        let mut all = Vec::with_capacity(task.keys.len());
        for part in &rays[first_chunk[r][t]..first_chunk[r][t + 1]] {
            match lock(part).take() {
                Some(part) => all.extend(part),
                None => return,
            }
        }
        let mut quad = lock(&refinement.quads[task.link]);
        refinement.finish_task(&mut quad, task, all);
        *lock(&next[r][t]) = next_round(&quad, task.link);
    };
    match split {
        Split::Pool => (0..chunks.len()).into_par_iter().for_each(one),
        Split::Region(region) => {
            let cost = |c: usize| -> f64 {
                let (r, t, keys) = chunks[c];
                keys.len() as f64 * refs[r].per_ray[t]
            };
            let mut order: Vec<usize> = (0..chunks.len()).collect();
            order.sort_by(|&a, &b| cost(b).total_cmp(&cost(a)));
            region.for_each(chunks.len(), &|k| one(order[k]));
        }
    }
    next.into_iter()
        .map(|tasks| tasks.into_iter().filter_map(|n| n.into_inner().unwrap_or_else(|e| e.into_inner())).collect())
        .collect()
}

/// Outage of one topology by polar quadrature (parallel over links and directions).
pub fn outage_quadrature(sc: &Scenario, job: &Job, opts: &QuadratureOptions) -> Result<QuadratureEstimate> {
    Ok(outage_quadrature_batch(sc, std::slice::from_ref(job), opts)?.remove(0))
}

/// Quadrature outage of many topologies (each refined on its own; parallel over
/// topologies, links and directions).
pub fn outage_quadrature_batch(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
) -> Result<Vec<QuadratureEstimate>> {
    outage_quadrature_batch_with_cancel(sc, jobs, opts, &Cancel::never())
}

/// [`outage_quadrature_batch`] with a [`Cancel`] token polled before every round and
/// every chunk of directions.
pub fn outage_quadrature_batch_with_cancel(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
    cancel: &Cancel,
) -> Result<Vec<QuadratureEstimate>> {
    let label = |k: usize| (jobs.len() > 1).then(|| format!("job {k}"));
    labelled_batch(sc, jobs, opts, cancel, &label, Split::Pool)
}

/// [`outage_quadrature_batch_with_cancel`] run in `region`: the calling thread works on
/// the call itself, the region's helpers beside it, the jobs one after another with each
/// round split over the region (for one job or a few: a batch of many keeps the threads
/// busier on the pool, where whole jobs run side by side without a barrier per round).
/// The same bits as the other entry points at any thread count.
pub fn outage_quadrature_batch_in(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
    cancel: &Cancel,
    region: &Region<'_>,
) -> Result<Vec<QuadratureEstimate>> {
    let label = |k: usize| (jobs.len() > 1).then(|| format!("job {k}"));
    labelled_batch(sc, jobs, opts, cancel, &label, Split::Region(region))
}

/// The batch, with `label(k)` naming job `k` in its errors (`None`: no prefix).
fn labelled_batch(
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
    cancel: &Cancel,
    label: &dyn Fn(usize) -> Option<String>,
    split: Split<'_>,
) -> Result<Vec<QuadratureEstimate>> {
    sc.validate()?;
    opts.validate()?;
    let m_max = jobs.iter().map(|j| j.topology.len()).max().unwrap_or(0);
    // per job its link set; per running job, per link, its rays (a result and its tree
    // node, about 128 bytes) for the directions of the finest uniform level (the adaptive
    // rounds add rays only where leaves split, within WORK_BUDGET)
    let level_bytes = 128.0 * (FIRST_DIRECTIONS << opts.max_levels) as f64 * m_max as f64;
    let threads = match split {
        Split::Pool => rayon::current_num_threads(),
        // one job after another
        Split::Region(_) => 1,
    };
    let running = threads.min(jobs.len()) as f64;
    memory::check("jobs", jobs.len(), jobs.len() as f64 * memory::job_bytes(m_max) + running * level_bytes)?;
    let links: Vec<LinkSet> = jobs
        .iter()
        .enumerate()
        .map(|(k, j)| {
            cancel.check()?;
            LinkSet::new(sc, &j.topology, j.antennas.as_deref(), opts.geometry).map_err(|e| match label(k) {
                Some(name) => CoreError::Invalid(format!("{name}: {e}")),
                None => e,
            })
        })
        .collect::<Result<_>>()?;
    match split {
        Split::Pool => links.par_iter().map(|l| estimate(sc, l, opts, cancel, Split::Pool)).collect(),
        Split::Region(_) => links.iter().map(|l| estimate(sc, l, opts, cancel, split)).collect(),
    }
}

/// Quadrature outage of K UAV positions over one SBS set with one antenna
/// assignment, in one parallel call (what [`crate::outage::outage_batch`] is for
/// Monte Carlo positions); each position is refined on its own.
pub fn outage_quadrature_positions(
    sc: &Scenario,
    uavs: &[[f64; 3]],
    sbs: &[[f64; 2]],
    antennas: Option<&[usize]>,
    opts: &QuadratureOptions,
) -> Result<Vec<QuadratureEstimate>> {
    outage_quadrature_positions_with_cancel(sc, uavs, sbs, antennas, opts, &Cancel::never())
}

/// [`outage_quadrature_positions`] with a [`Cancel`] token (see
/// [`outage_quadrature_batch_with_cancel`], which it runs with one job per position).
pub fn outage_quadrature_positions_with_cancel(
    sc: &Scenario,
    uavs: &[[f64; 3]],
    sbs: &[[f64; 2]],
    antennas: Option<&[usize]>,
    opts: &QuadratureOptions,
    cancel: &Cancel,
) -> Result<Vec<QuadratureEstimate>> {
    memory::check("uavs", uavs.len(), uavs.len() as f64 * memory::job_bytes(sbs.len()))?;
    let mut jobs = memory::try_with_capacity("uavs", uavs.len())?;
    for (k, &uav) in uavs.iter().enumerate() {
        let topology = Topology::new(uav, sbs.to_vec()).map_err(|e| CoreError::Invalid(format!("uavs[{k}]: {e}")))?;
        jobs.push(Job { topology, antennas: antennas.map(<[usize]>::to_vec) });
    }
    labelled_batch(sc, &jobs, opts, cancel, &|k| Some(format!("uavs[{k}]")), Split::Pool)
}

/// One job's refinement between two of its rounds: what [`estimate`] keeps from round
/// to round.
struct Refinement<'a> {
    links: &'a LinkSet,
    plan: Plan<'a>,
    quads: Vec<Mutex<LinkQuad>>,
    /// The next round's tasks (link order) and each one's projected evaluations per ray.
    tasks: Vec<Task>,
    per_ray: Vec<f64>,
    resolve_level: u32,
    max_levels: u32,
    h: f64,
    nc: usize,
}

/// A job's refinement ready for its first round, or its estimate when it needs none.
enum Start<'a> {
    Refine(Box<Refinement<'a>>),
    Done(QuadratureEstimate),
}

impl<'a> Refinement<'a> {
    fn start(sc: &Scenario, links: &'a LinkSet, opts: &QuadratureOptions) -> Start<'a> {
        let m = links.m;
        let noise = state_noise(links);
        let nc = noise.len() / m;
        let sigma = sc.sigma_theta_rad();

        if sigma == 0.0 {
            // No fluctuation: the outage indicator at boresight, exactly.
            let q = boresight(links, &noise);
            return Start::Done(finish(links, &q, &vec![0.0; nc * m], 1, 0, 1, 0.0, 0.0, true));
        }

        let r_limit = sigma * (-2.0 * (0.01 * opts.atol).ln()).sqrt();
        let n_max = links.n_tx.iter().copied().max().unwrap_or(1).max(1);
        let lobe = 2.0 / n_max as f64;
        let h = (lobe / SCAN_PER_LOBE).min(sigma / SCAN_PER_SIGMA);
        let plan = Plan::new(links, noise, sigma, h, r_limit, opts.rtol, opts.atol);
        // With side-lobe structure a link goes adaptive only once the directions resolve
        // it: at radius r a side lobe spans lobe / r radians of w, and a rule needs a few
        // points per lobe there before its estimates mean anything (coarser grids can
        // agree by chance). r_eff = 3 sigma carries all but 1e-4 of the Rayleigh mass;
        // 4 points per lobe width.
        let n_resolve = 2.0 * PI * (3.0 * sigma).min(r_limit) * DIRECTIONS_PER_LOBE / lobe;
        let mut resolve_level = 0;
        while ((FIRST_DIRECTIONS << resolve_level) as f64) < n_resolve && resolve_level < MAX_LEVELS {
            resolve_level += 1;
        }
        let quads: Vec<Mutex<LinkQuad>> = (0..m).map(|_| Mutex::new(LinkQuad::new(nc, lobe))).collect();
        let tasks: Vec<Task> = (0..m).filter_map(|i| next_round(&lock(&quads[i]), i)).collect();
        let refinement = Refinement {
            links,
            plan,
            quads,
            tasks,
            per_ray: Vec::new(),
            resolve_level,
            max_levels: opts.max_levels,
            h,
            nc,
        };
        Start::Refine(Box::new(refinement))
    }

    /// Readies the next round; false once the refinement is over (every link done, or
    /// the round would take the work past the budget).
    fn prepare(&mut self) -> bool {
        if self.tasks.is_empty() {
            return false;
        }
        let quads = &self.quads;
        // The round would take the work past the budget (its new directions at the
        // rays' mean cost so far): stop with the last estimate, unconverged. The
        // first two uniform levels always run, to have an error estimate.
        let used: u64 = quads.iter().map(|q| lock(q).link_evals()).sum();
        self.per_ray = self
            .tasks
            .iter()
            .map(|task| {
                let q = lock(&quads[task.link]);
                if q.rays.is_empty() {
                    SCAN_BLOCK as f64
                } else {
                    q.link_evals() as f64 / q.rays.len() as f64
                }
            })
            .collect();
        let projected: f64 = self.tasks.iter().zip(&self.per_ray).map(|(task, c)| task.keys.len() as f64 * c).sum();
        let started = self.tasks.iter().all(|task| lock(&quads[task.link]).uniform_levels >= 2);
        if started && used as f64 + projected > WORK_BUDGET {
            for task in &self.tasks {
                lock(&quads[task.link]).done = true;
            }
            self.tasks.clear();
            return false;
        }
        true
    }

    /// Adds a task's rays (all of them, in key order) to its link.
    fn finish_task(&self, quad: &mut LinkQuad, task: &Task, rays: Vec<(u64, RayResult)>) {
        let (plan, resolve_level, max_levels) = (&self.plan, self.resolve_level, self.max_levels);
        if task.two_levels {
            let step = FULL_TURN / (FIRST_DIRECTIONS << 1);
            // sized up front (a partition grows both vectors push by push)
            let (mut first, mut second) = (Vec::with_capacity(rays.len()), Vec::with_capacity(rays.len()));
            for ray in rays {
                if ray.0 % step == 0 {
                    first.push(ray)
                } else {
                    second.push(ray)
                }
            }
            quad.finish_round(first, plan, resolve_level, max_levels);
            debug_assert!(!quad.done, "level 1 ended a link");
            quad.finish_round(second, plan, resolve_level, max_levels);
        } else {
            quad.finish_round(rays, plan, resolve_level, max_levels);
        }
    }

    fn result(self) -> QuadratureEstimate {
        let (links, m, nc) = (self.links, self.links.m, self.nc);
        let quads: Vec<LinkQuad> =
            self.quads.into_iter().map(|q| q.into_inner().unwrap_or_else(|e| e.into_inner())).collect();
        let mut q = vec![0.0; nc * m];
        let mut err = vec![0.0; nc * m];
        for (i, lq) in quads.iter().enumerate() {
            for c in 0..nc {
                q[c * m + i] = lq.q[c];
                err[c * m + i] = lq.err[c];
            }
        }
        let evals = quads.iter().map(LinkQuad::link_evals).sum::<u64>().div_ceil(m as u64);
        let levels = quads.iter().map(LinkQuad::levels).max().unwrap_or(0);
        let directions = quads.iter().map(|l| l.rays.len()).max().unwrap_or(0);
        let r_max = quads.iter().flat_map(|l| l.rays.iter().map(|(_, r)| r.r_end)).fold(0.0, f64::max);
        let converged = quads.iter().all(|l| l.converged);
        finish(links, &q, &err, evals, levels, directions, self.h, r_max, converged)
    }
}

/// One job, its rounds one after another, each round's chunks on `split`.
fn estimate(
    sc: &Scenario,
    links: &LinkSet,
    opts: &QuadratureOptions,
    cancel: &Cancel,
    split: Split<'_>,
) -> Result<QuadratureEstimate> {
    let mut r = match Refinement::start(sc, links, opts) {
        Start::Done(e) => return Ok(e),
        Start::Refine(r) => r,
    };
    loop {
        cancel.check()?;
        if !r.prepare() {
            break;
        }
        let next = run_round(&[&r], cancel, split).remove(0);
        cancel.check()?;
        r.tasks = next;
    }
    Ok(r.result())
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

    thread_local! {
        /// Test hook of `finish_round`: whether the leaves may take their rays by their place
        /// in key order (else by look-ups), and how many did.
        static LAID_OUT: std::cell::Cell<(bool, u64)> = const { std::cell::Cell::new((true, 0)) };
    }

    /// Counts a leaf that could take its rays by their place; `false` sends it to the look-ups.
    pub(super) fn count_laid_out_leaf() -> bool {
        LAID_OUT.with(|c| {
            let (on, n) = c.get();
            c.set((on, n + u64::from(on)));
            on
        })
    }

    thread_local! {
        /// Test hook of `brackets_and_probes`: whether a margin may take its samples' tests
        /// as bit masks (else sample by sample), and how many did.
        static MASKED: std::cell::Cell<(bool, u64)> = const { std::cell::Cell::new((true, 0)) };
    }

    /// Counts a margin that could take its tests as masks; `false` sends it to the loops.
    pub(super) fn count_masked_margin() -> bool {
        MASKED.with(|c| {
            let (on, n) = c.get();
            c.set((on, n + u64::from(on)));
            on
        })
    }

    #[test]
    fn sample_masks_are_the_per_sample_tests() {
        // every length up to 64, with sign changes, ties of magnitude, zeros of both signs,
        // plateaus and NaNs, against the comparisons written out sample by sample; the
        // two-lane masks and the scalar ones
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut changes_seen, mut minima_seen) = (0, 0);
        for case in 0..4000 {
            let n = 1 + case % 64;
            let g: Vec<f64> = (0..n)
                .map(|_| match next() % 9 {
                    8 => f64::NAN,
                    0 => 0.0,
                    1 => -0.0,
                    2 => 0.5,
                    3 => -0.5,
                    _ => (next() % 2001) as f64 / 1000.0 - 1.0,
                })
                .collect();
            for (changes, minima) in [sample_masks(&g), sample_masks_scalar(&g)] {
                for j in 0..64 {
                    let change = j + 1 < n && (g[j] < 0.0) != (g[j + 1] < 0.0);
                    let minimum = j >= 1 && j + 1 < n && g[j].abs() < g[j - 1].abs() && g[j].abs() <= g[j + 1].abs();
                    assert_eq!(changes >> j & 1 == 1, change, "sign change at {j} of {g:?}");
                    assert_eq!(minima >> j & 1 == 1, minimum, "minimum at {j} of {g:?}");
                    changes_seen += usize::from(change);
                    minima_seen += usize::from(minimum);
                }
            }
        }
        assert!(changes_seen > 10_000 && minima_seen > 10_000, "{changes_seen} changes, {minima_seen} minima");
    }

    #[test]
    fn margins_by_masks_equal_margins_by_loops() {
        // every result bit for bit with the samples' tests as bit masks and sample by sample,
        // on the cases of `leaves_by_place_equal_leaves_by_look_up` and a corner of the flight
        // box where a third of the rays are interference-limited; one thread for the hook
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let high = Scenario { pt_w: vec![10.0; 6], gamma_th_db: -10.0, ..Scenario::default() };
        let six = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        let cases = [
            (high, job([75.0, 75.0, 80.0], vec![[75.0, 75.0]]), Geometry::Exact3d),
            (Scenario::default(), job([30.0, 120.0, 45.0], six.clone()), Geometry::Exact3d),
            (
                Scenario { sigma_theta_deg: 4.4, ..Scenario::default() },
                job([40.2, 44.2, 58.4], six.clone()),
                Geometry::Paper,
            ),
            (Scenario::default(), job([5.0, 5.0, 40.0], six), Geometry::Exact3d),
        ];
        let mut masked = 0;
        for (sc, j, geometry) in cases {
            for rtol in [1e-2, 1e-3] {
                let opts = QuadratureOptions { rtol, ..QuadratureOptions::new(geometry) };
                let run = |on: bool| {
                    pool.install(|| {
                        MASKED.with(|c| c.set((on, 0)));
                        let q = outage_quadrature(&sc, &j, &opts).unwrap();
                        (q, MASKED.with(|c| c.get().1))
                    })
                };
                let ((by_masks, n), (by_loops, none)) = (run(true), run(false));
                assert_eq!(none, 0);
                assert_eq!(by_masks, by_loops, "{geometry:?} {:?} rtol {rtol}", j.topology);
                masked += n;
            }
        }
        assert!(masked > 5_000, "only {masked} margins took their tests as masks: the test sees too little");
    }

    #[test]
    fn a_region_gives_the_bits_of_the_pool_whatever_its_threads() {
        // every job alone on the rayon path (one thread) against the region's rounds on one
        // to three threads; cases that go adaptive, one with an antenna subset, and a link
        // straight below with a high margin (null bands)
        let six = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        let mut jobs: Vec<Job> = [[30.0, 120.0, 45.0], [40.2, 44.2, 58.4], [75.0, 75.0, 80.0], [120.0, 20.0, 100.0]]
            .into_iter()
            .map(|uav| job(uav, six.clone()))
            .collect();
        jobs.push(Job { antennas: Some(vec![2, 0, 5]), ..job([60.0, 90.0, 70.0], six[..3].to_vec()) });
        jobs.push(job([77.0, 76.9, 80.0], vec![[77.0, 76.9]]));
        let sc = Scenario { pt_w: vec![10.0; 6], gamma_th_db: -10.0, ..Scenario::default() };
        let opts = QuadratureOptions { rtol: 1e-3, ..QuadratureOptions::new(Geometry::Exact3d) };
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let alone: Vec<String> =
            jobs.iter().map(|j| format!("{:?}", one.install(|| outage_quadrature(&sc, j, &opts)).unwrap())).collect();
        for threads in 1..=3 {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let region = Region::new(&pool);
            for (j, reference) in jobs.iter().zip(&alone) {
                let single = outage_quadrature_batch_in(&sc, std::slice::from_ref(j), &opts, &Cancel::never(), &region);
                assert_eq!(&format!("{:?}", single.unwrap()[0]), reference, "{threads} threads");
            }
            let batch = outage_quadrature_batch_in(&sc, &jobs, &opts, &Cancel::never(), &region).unwrap();
            assert_eq!(batch.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>(), alone, "{threads} threads");
        }
    }

    #[test]
    fn a_cancelled_region_call_ends_cancelled() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let region = Region::new(&pool);
        let cancel = Cancel::new();
        cancel.cancel();
        let j = job([75.0, 75.0, 60.0], vec![[20.0, 30.0], [100.0, 110.0]]);
        let opts = QuadratureOptions::new(Geometry::Exact3d);
        let r = outage_quadrature_batch_in(&Scenario::default(), &[j], &opts, &cancel, &region);
        assert_eq!(r, Err(CoreError::Cancelled));
    }

    #[test]
    fn leaves_by_place_equal_leaves_by_look_up() {
        // the adaptive rounds with each leaf's rays found by their place in key order and
        // with the tree look-ups, bit for bit, on cases that go adaptive (a cusp, an island,
        // the null bands of a high-margin link, the bench's six links); one thread, so the
        // hook (thread-local) sees every leaf
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let high = Scenario { pt_w: vec![10.0; 6], gamma_th_db: -10.0, ..Scenario::default() };
        let six = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        let cusp = Scenario {
            sigma_theta_deg: 5.0269248221432825,
            pt_w: vec![8.24423189668529; 6],
            gamma_th_db: -6.751142380568707,
            ..Scenario::default()
        };
        let cases = [
            (high, job([75.0, 75.0, 80.0], vec![[75.0, 75.0]]), Geometry::Exact3d),
            (cusp, job([104.9, 117.6, 98.7], vec![[21.8, 37.2]]), Geometry::Paper),
            (Scenario::default(), job([30.0, 120.0, 45.0], six.clone()), Geometry::Exact3d),
            (Scenario { sigma_theta_deg: 4.4, ..Scenario::default() }, job([40.2, 44.2, 58.4], six), Geometry::Exact3d),
        ];
        let mut placed = 0;
        for (sc, j, geometry) in cases {
            let opts = QuadratureOptions { rtol: 1e-3, ..QuadratureOptions::new(geometry) };
            let run = |on: bool| {
                pool.install(|| {
                    LAID_OUT.with(|c| c.set((on, 0)));
                    let q = outage_quadrature(&sc, &j, &opts).unwrap();
                    (q, LAID_OUT.with(|c| c.get().1))
                })
            };
            let ((by_place, n), (by_look_up, none)) = (run(true), run(false));
            assert_eq!(none, 0);
            assert_eq!(by_place, by_look_up, "{geometry:?} {:?}", j.topology);
            placed += n;
        }
        assert!(placed > 1000, "only {placed} leaves took their rays by place: the test sees too little");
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

    /// Points evaluated in blocks of `SMALL_LANES` (what a pass leaves after its full
    /// blocks) get the same bits as each point alone in a block of `LANES`, records and
    /// margins, for counts around both block sizes.
    #[test]
    fn null_screen_rejects_only_what_relevance_rejects() {
        // the screen of `null_candidate` against the same predicate without it, on a
        // polar grid of fluctuations at an interference-limited position near the flight
        // box's corner (an env flight's) and an open one; and the grid must hold
        // candidates with `tau^2` below 3 gamma_th N, where a screen three times too
        // coarse would reject them
        let sbs = vec![[122.0, 137.0], [91.0, 109.4], [81.5, 140.3], [122.4, 0.4], [128.6, 5.0], [109.4, 26.3]];
        let mut close_calls = 0;
        for (uav, nlos) in
            [([136.7, 142.4, 124.2], None), ([136.7, 142.4, 124.2], Some(10.0)), ([70.0, 75.0, 90.0], None)]
        {
            let sc = Scenario { nlos_loss_db: nlos, ..Scenario::default() };
            let links = LinkSet::new(&sc, &job(uav, sbs.clone()).topology, None, Geometry::Exact3d).unwrap();
            let sigma = sc.sigma_theta_rad();
            let plan = Plan::new(&links, state_noise(&links), sigma, 0.01, 0.2, 1e-2, 1e-12);
            let (stride, nc) = (plan.records.stride(), plan.nc);
            let pts: Vec<[f64; 2]> = (0..64 * 48)
                .map(|k| {
                    let (r, w) = (4.0 * sigma * (k / 64) as f64 / 48.0, 2.0 * PI * (k % 64) as f64 / 64.0);
                    [r * w.cos(), r * w.sin()]
                })
                .collect();
            let mut recs = vec![0.0; pts.len() * stride];
            for i in 0..links.m {
                eval_link(&plan, i, &pts, &mut recs);
                let dominance = null_screen(&plan, i);
                for rec in recs.chunks_exact(stride) {
                    let want = null_candidate(&links, i, nc, &[0.0; 2], rec);
                    assert_eq!(null_candidate(&links, i, nc, &dominance, rec), want, "link {i} at {uav:?}");
                    let tight =
                        (0..nc).any(|c| rec[1 + c] * rec[1 + c] < 3.0 * links.gamma_th * plan.noise[c * links.m + i]);
                    close_calls += usize::from(want && tight);
                }
            }
        }
        assert!(close_calls > 0, "no candidate near the screen's edge: the test would not see a coarser screen");
    }

    #[test]
    fn disc_bounds_hold_and_are_tight() {
        // the two pattern bounds of `certified_disc`, against the kernel's amplitude: the
        // desired amplitude's lower bound 1 - (N^2 - 1) pi^2 |c|^2 / 24 (exact to second order
        // at boresight) and the envelope of |D_N(pi c)|, which side-lobe peaks touch
        use crate::antenna::amplitude_lanes;
        for n in [2u32, 7, 20, 64] {
            let k = (n * n - 1) as f64 * PI * PI / 24.0;
            let (mut low_gap, mut env_gap) = (f64::INFINITY, f64::INFINITY);
            for a in 0..64 {
                // directions on a quarter circle, |c| up to where the bound reaches 0
                let (rho, w) = ((a % 8 + 1) as f64 / 8.0 / k.sqrt(), 0.5 * PI * (a / 8) as f64 / 7.0);
                let amp = amplitude_lanes::<1>(n, &[rho * w.cos()], &[rho * w.sin()])[0];
                let low = 1.0 - k * rho * rho;
                assert!(amp >= low - 1e-12, "N = {n}, |c| = {rho}: {amp} below {low}");
                low_gap = low_gap.min((amp - low) / (1.0 - low));
            }
            for a in 1..4000 {
                let c = a as f64 / 4000.0;
                let amp = amplitude_lanes::<1>(n, &[c], &[0.0])[0].abs();
                let env = dirichlet_envelope(n, c);
                assert!(amp <= env * (1.0 + 1e-12), "N = {n}, c = {c}: {amp} above {env}");
                env_gap = env_gap.min((env - amp) / env);
            }
            assert!(low_gap < 0.01, "N = {n}: the lower bound is never approached ({low_gap})");
            assert!(env_gap < 1e-3, "N = {n}: the envelope is never approached ({env_gap})");
        }
    }

    #[test]
    fn certified_disc_holds_on_a_fine_grid() {
        // inside the certified disc every point of a fine polar grid has phi >= (1 + NEAR) tau_c
        // in every state (what the scan skips rests on it), at the bench's positions, an env
        // flight's corner, with NLoS, N = 8 and the paper geometry; the discs are not empty,
        // and the ratio comes within 25 % of the bound somewhere (a bound that is much looser
        // would not be seen; one that is wrong would)
        let six = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        let cluster = vec![[75.0, 75.0], [100.0, 75.0], [75.0, 104.0], [52.0, 75.0], [90.0, 92.0], [60.0, 58.0]];
        let corner = vec![[122.0, 137.0], [91.0, 109.4], [81.5, 140.3], [122.4, 0.4], [128.6, 5.0], [109.4, 26.3]];
        let cases = [
            ([70.0, 75.0, 90.0], six.clone(), Scenario::default(), Geometry::Exact3d),
            ([30.0, 120.0, 45.0], six.clone(), Scenario::default(), Geometry::Exact3d),
            (
                [136.7, 142.4, 124.2],
                corner,
                Scenario { nlos_loss_db: Some(10.0), ..Scenario::default() },
                Geometry::Exact3d,
            ),
            ([60.0, 40.0, 70.0], six.clone(), Scenario { n_uav: vec![8; 6], ..Scenario::default() }, Geometry::Exact3d),
            ([100.0, 90.0, 60.0], six, Scenario::default(), Geometry::Paper),
            // a cluster seen from above: each SBS in the first side lobes of its neighbours'
            // antennas, where the interference bound decides the disc
            ([75.0, 75.0, 100.0], cluster.clone(), Scenario::default(), Geometry::Exact3d),
            (
                [75.0, 75.0, 100.0],
                cluster.clone(),
                Scenario { pt_w: vec![0.1; 6], ..Scenario::default() },
                Geometry::Exact3d,
            ),
            ([80.0, 70.0, 90.0], cluster.clone(), Scenario::default(), Geometry::Paper),
            // strong neighbours: link 0's disc is bounded by its interference
            (
                [75.0, 75.0, 100.0],
                cluster,
                Scenario { pt_w: vec![0.01, 1.0, 1.0, 1.0, 1.0, 1.0], ..Scenario::default() },
                Geometry::Exact3d,
            ),
        ];
        let (mut discs, mut tightest) = (0, f64::INFINITY);
        for (uav, sbs, sc, geometry) in cases {
            let links = LinkSet::new(&sc, &job(uav, sbs).topology, None, geometry).unwrap();
            let sigma = sc.sigma_theta_rad();
            let n_max = links.n_tx.iter().copied().max().unwrap();
            let h = (2.0 / n_max as f64 / SCAN_PER_LOBE).min(sigma / SCAN_PER_SIGMA);
            let plan = Plan::new(&links, state_noise(&links), sigma, h, 10.0 * sigma, 1e-2, 1e-12);
            let stride = plan.records.stride();
            for i in 0..links.m {
                let k = plan.scan_from[i];
                if k < 2 {
                    continue;
                }
                discs += 1;
                let radius = k as f64 * h;
                let pts: Vec<[f64; 2]> = (0..128 * 40)
                    .map(|p| {
                        let (r, w) = (radius * (p / 128 + 1) as f64 / 40.0, 2.0 * PI * (p % 128) as f64 / 128.0);
                        [r * w.cos(), r * w.sin()]
                    })
                    .collect();
                let mut recs = vec![0.0; pts.len() * stride];
                eval_link(&plan, i, &pts, &mut recs);
                for rec in recs.chunks_exact(stride) {
                    for c in 0..plan.nc {
                        let ratio = rec[0] / ((1.0 + NEAR) * rec[1 + c]);
                        assert!(ratio >= 1.0, "link {i} at {uav:?}: phi / ((1 + NEAR) tau) = {ratio} inside the disc");
                        tightest = tightest.min(ratio);
                    }
                }
            }
        }
        assert!(discs >= 10, "only {discs} certified discs: the test sees too little");
        assert!(tightest < 1.25, "no point within 25 % of the bound ({tightest})");
    }

    #[test]
    fn first_block_masses_are_the_rough_masses() {
        // the rough masses the scan keeps from its first block, bit for bit against
        // `Ray::rough_mass` of every ray that still holds that block's samples alone, on
        // noise-limited and interference-limited positions, with and without NLoS
        let corner = vec![[122.0, 137.0], [91.0, 109.4], [81.5, 140.3], [122.4, 0.4], [128.6, 5.0], [109.4, 26.3]];
        let cluster = vec![[75.0, 75.0], [100.0, 75.0], [75.0, 104.0], [52.0, 75.0], [90.0, 92.0], [60.0, 58.0]];
        let (mut kept, mut positive, mut grown) = (0, 0, 0);
        // with a step of sigma / 5 the first block ends near 3 sigma: most rays grow past it
        for (uav, sbs, nlos, per_sigma) in [
            ([136.7, 142.4, 124.2], &corner, Some(10.0), SCAN_PER_SIGMA),
            ([75.0, 75.0, 40.0], &cluster, None, SCAN_PER_SIGMA),
            ([60.0, 70.0, 80.0], &corner, None, 5.0),
            ([75.0, 75.0, 40.0], &cluster, Some(6.0), 5.0),
        ] {
            let sc = Scenario { nlos_loss_db: nlos, ..Scenario::default() };
            let links = LinkSet::new(&sc, &job(uav, sbs.clone()).topology, None, Geometry::Exact3d).unwrap();
            // the scan step and reach of a call
            let (sigma, n_max) = (sc.sigma_theta_rad(), links.n_tx.iter().copied().max().unwrap());
            let h = (2.0 / n_max as f64 / SCAN_PER_LOBE).min(sigma / per_sigma);
            let r_limit = sigma * (-2.0 * (0.01f64 * 1e-12).ln()).sqrt();
            let plan = Plan::new(&links, state_noise(&links), sigma, h, r_limit, 1e-2, 1e-12);
            let stride = plan.records.stride();
            for i in 0..links.m {
                let dirs: Vec<(f64, f64)> =
                    (0..64).map(|d| (d as f64 * PI / 32.0).sin_cos()).map(|(s, c)| (c, s)).collect();
                let mut first = Vec::new();
                let rays = scan(&plan, i, &dirs, [1e-3; 2], &mut vec![0; dirs.len()], &mut first);
                for (ray, &(n, masses)) in rays.iter().zip(&first) {
                    if n != ray.r.len() {
                        grown += 1;
                        continue;
                    }
                    for (c, mass) in masses.iter().enumerate().take(plan.nc) {
                        assert_eq!(mass.to_bits(), ray.rough_mass(c, stride).to_bits(), "link {i} at {uav:?}");
                        positive += usize::from(*mass > 0.0);
                    }
                    kept += 1;
                }
                recycle(rays);
            }
        }
        assert!(
            kept > 500 && positive > 100 && grown > 100,
            "{kept} rays kept their first block's masses, {positive} positive, {grown} grew"
        );
    }

    #[test]
    fn null_intervals_are_those_of_every_interferer() {
        // the (interval, interferer) pairs of the null search against the rule written out
        // (every interferer on every interval: an end a candidate, the interferer relevant at
        // an end), on the rays of interference-limited positions of an env flight's corner
        // and of the cluster, with and without NLoS, and with the tie path forced everywhere
        // (a tie threshold of 0); there must be many pairs, some of two interferers on one
        // interval and some where the strongest interferer changes along the ray
        let corner = vec![[122.0, 137.0], [91.0, 109.4], [81.5, 140.3], [122.4, 0.4], [128.6, 5.0], [109.4, 26.3]];
        let cluster = vec![[75.0, 75.0], [100.0, 75.0], [75.0, 104.0], [52.0, 75.0], [90.0, 92.0], [60.0, 58.0]];
        let (mut total, mut two) = (0, 0);
        for (uav, sbs, nlos) in [
            ([136.7, 142.4, 124.2], &corner, None),
            ([136.7, 142.4, 124.2], &corner, Some(10.0)),
            ([75.0, 75.0, 40.0], &cluster, None),
            ([80.0, 70.0, 60.0], &cluster, Some(6.0)),
        ] {
            let sc = Scenario { nlos_loss_db: nlos, pt_w: vec![0.1; 6], ..Scenario::default() };
            let links = LinkSet::new(&sc, &job(uav, sbs.clone()).topology, None, Geometry::Exact3d).unwrap();
            let sigma = sc.sigma_theta_rad();
            let plan = Plan::new(&links, state_noise(&links), sigma, 0.006, 0.25, 1e-2, 1e-12);
            let (stride, nc) = (plan.records.stride(), plan.nc);
            for i in 0..links.m {
                let dirs: Vec<(f64, f64)> =
                    (0..64).map(|d| (d as f64 * PI / 32.0).sin_cos()).map(|(s, c)| (c, s)).collect();
                let rays = scan(&plan, i, &dirs, [0.5; 2], &mut vec![0; dirs.len()], &mut Vec::new());
                let dominance = null_screen(&plan, i);
                let tie = NULL_TIE * plan.noise[i];
                let (mut at, mut pairs, mut forced) = (Vec::new(), Vec::new(), Vec::new());
                for ray in &rays {
                    let rec = |n: usize| &ray.rec[n * stride..(n + 1) * stride];
                    let cand: Vec<bool> =
                        (0..ray.r.len()).map(|n| null_candidate(&links, i, nc, &dominance, rec(n))).collect();
                    let mut want = Vec::new();
                    for n in 0..ray.r.len() - 1 {
                        for j in (0..links.m).filter(|&j| j != i) {
                            let rel = null_relevant(&links, nc, j, rec(n)) || null_relevant(&links, nc, j, rec(n + 1));
                            if (cand[n] || cand[n + 1]) && rel {
                                want.push((n, j));
                            }
                        }
                    }
                    null_intervals(&links, i, nc, (&dominance, tie), ray, &mut at, &mut pairs);
                    null_intervals(&links, i, nc, (&dominance, 0.0), ray, &mut at, &mut forced);
                    pairs.sort_unstable();
                    assert_eq!(pairs, want, "link {i} at {uav:?}");
                    assert_eq!(forced, want, "link {i} at {uav:?}, every interferer looked at");
                    total += want.len();
                    two += want.windows(2).filter(|w| w[0].0 == w[1].0).count();
                }
                recycle(rays);
            }
        }
        assert!(
            total > 200 && two > 0,
            "{total} pairs, {two} intervals with two interferers: the test sees too little"
        );
    }

    #[test]
    fn small_blocks_give_the_same_bits() {
        let sc = Scenario { nlos_loss_db: Some(10.0), ..Scenario::default() };
        let j = job([70.0, 75.0, 90.0], vec![[60.0, 50.0], [120.0, 90.0], [20.0, 130.0]]);
        let links = LinkSet::new(&sc, &j.topology, None, Geometry::Exact3d).unwrap();
        let plan = Plan::new(&links, state_noise(&links), sc.sigma_theta_rad(), 0.01, 0.2, 1e-2, 1e-12);
        let (stride, nc) = (plan.records.stride(), plan.nc);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for n in [1usize, 3, 4, 5, 8, 9, 12, 13, 17, 31, 32, 33, 36, 45, 64, 71] {
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|k| {
                    let (r, w) = (0.004 * k as f64, 0.7 * k as f64);
                    [r * w.cos(), r * w.sin()]
                })
                .collect();
            for i in 0..links.m {
                let mut recs = vec![f64::NAN; n * stride];
                eval_link(&plan, i, &pts, &mut recs);
                let mut margins = vec![f64::NAN; n * (1 + nc)];
                eval_margins(&plan, i, &pts, &mut margins);
                for (k, p) in pts.iter().enumerate() {
                    let mut alone = vec![f64::NAN; stride];
                    let shape = (stride, links.m, nc);
                    for_blocks::<LANES>(&plan, i, std::slice::from_ref(p), &mut RecordsOut { out: &mut alone, shape });
                    assert_eq!(
                        bits(&recs[k * stride..(k + 1) * stride]),
                        bits(&alone),
                        "{n} points, link {i}, point {k}"
                    );
                    assert_eq!(bits(&margins[k * (1 + nc)..(k + 1) * (1 + nc)]), bits(&alone[..1 + nc]));
                }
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

    /// Levels 1 and 2 computed in one round (on level 0's outage) give exactly what
    /// computing them one level at a time on that same floor gives, by hand here: the
    /// round's rays are split back into their levels and each level is closed on its own,
    /// and a ray does not depend on the other rays of its chunk.
    #[test]
    fn levels_1_and_2_in_one_round_equal_level_by_level() {
        let sc = Scenario { nlos_loss_db: Some(10.0), ..Scenario::default() };
        let j = job([70.0, 75.0, 90.0], vec![[60.0, 50.0], [120.0, 90.0], [20.0, 130.0]]);
        let opts = QuadratureOptions { rtol: 1e-3, ..QuadratureOptions::new(Geometry::Exact3d) };
        let got = outage_quadrature(&sc, &j, &opts).unwrap();
        let links = LinkSet::new(&sc, &j.topology, None, opts.geometry).unwrap();
        let noise = state_noise(&links);
        let (m, nc) = (links.m, noise.len() / links.m);
        let sigma = sc.sigma_theta_rad();
        let r_limit = sigma * (-2.0 * (0.01 * opts.atol).ln()).sqrt();
        let lobe = 2.0 / 20.0;
        let h = (lobe / SCAN_PER_LOBE).min(sigma / SCAN_PER_SIGMA);
        let plan = Plan::new(&links, noise, sigma, h, r_limit, opts.rtol, opts.atol);
        let n_resolve = 2.0 * PI * (3.0 * sigma).min(r_limit) * DIRECTIONS_PER_LOBE / lobe;
        let resolve_level = (0..MAX_LEVELS).find(|&l| (FIRST_DIRECTIONS << l) as f64 >= n_resolve).unwrap();
        let run = |lq: &mut LinkQuad, i: usize, keys: Vec<u64>, floor: [f64; 2]| {
            let task = Task { link: i, keys, floor, two_levels: false };
            let rays = run_tasks(&plan, &[task], &Cancel::never()).remove(0);
            lq.finish_round(rays, &plan, resolve_level, opts.max_levels);
        };
        let mut rounds = 0;
        for i in 0..m {
            let mut lq = LinkQuad::new(nc, lobe);
            let keys = lq.uniform_keys(0);
            run(&mut lq, i, keys, [0.0; 2]);
            let floor = lq.q;
            for level in 1..=2 {
                let keys = lq.uniform_keys(level);
                assert_eq!(keys.len(), 8 << (level - 1));
                run(&mut lq, i, keys, floor);
            }
            while !lq.done {
                let task = lq.next_task(i);
                assert!(!task.two_levels);
                run(&mut lq, i, task.keys, task.floor);
            }
            rounds += lq.rounds;
            assert_eq!(got.estimate.outage_given_los[i], lq.q[0], "link {i}");
            assert_eq!(got.error_given_los[i], lq.err[0], "link {i}");
            assert_eq!(got.outage_given_nlos[i], lq.q[1], "link {i}");
            assert_eq!(got.error_given_nlos[i], lq.err[1], "link {i}");
        }
        // some link goes past level 2, so the rounds after the merged one are covered too
        assert!(rounds > 3 * m as u32, "{rounds} rounds");
    }

    #[test]
    fn positions_equal_single_calls() {
        let sc = Scenario { nlos_loss_db: Some(8.0), ..Scenario::default() };
        let sbs = vec![[60.0, 50.0], [120.0, 90.0], [20.0, 130.0]];
        let uavs = [[70.0, 75.0, 90.0], [30.0, 140.0, 45.0]];
        let opts = QuadratureOptions { rtol: 1e-2, ..QuadratureOptions::new(Geometry::Exact3d) };
        let got = outage_quadrature_positions(&sc, &uavs, &sbs, Some(&[2, 0, 5]), &opts).unwrap();
        for (u, g) in uavs.iter().zip(&got) {
            let j = Job { topology: Topology::new(*u, sbs.clone()).unwrap(), antennas: Some(vec![2, 0, 5]) };
            assert_eq!(&outage_quadrature(&sc, &j, &opts).unwrap(), g);
        }
        let bad = outage_quadrature_positions(&sc, &[[70.0, 75.0, 90.0], [1.0, 1.0, -3.0]], &sbs, None, &opts);
        assert!(bad.unwrap_err().to_string().contains("uavs[1]"));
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

    /// A fine uniform polar grid (8192 directions at half-offsets, a scan of 1/24 side lobe and sigma / 9,
    /// roots to 1e-9 relative): the reference of the angular rule. Its radial
    /// part is checked against closed forms elsewhere; here it only needs the
    /// directions to be far too many for any cusp or island to matter.
    fn dense_grid(sc: &Scenario, links: &LinkSet) -> Vec<f64> {
        let m = links.m;
        let noise = state_noise(links);
        let nc = noise.len() / m;
        let sigma = sc.sigma_theta_rad();
        let atol = 1e-15;
        let r_limit = sigma * (-2.0 * (0.01f64 * atol).ln()).sqrt();
        let n_max = links.n_tx.iter().copied().max().unwrap();
        // fixed, not tied to the rule's own constants: 1/24 of a side lobe, sigma / 9
        let h = (2.0 / n_max as f64 / 24.0).min(sigma / 9.0);
        let mut plan = Plan::new(links, noise, sigma, h, r_limit, 1e-9, atol);
        // every ray scanned from r = h: the reference does not rest on the certified disc
        plan.scan_from = vec![1; m];
        let nd = 8192;
        let angles: Vec<f64> = (0..nd).map(|d| 2.0 * PI * (d as f64 + 0.5) / nd as f64).collect();
        let mut q = vec![0.0; nc * m];
        for i in 0..m {
            let rays: Vec<RayResult> =
                angles.par_chunks(CHUNK_DIRS).flat_map(|c| link_rays(&plan, i, c, [0.0; 2])).collect();
            for c in 0..nc {
                q[c * m + i] = rays.iter().map(|r| r.mass[c]).sum::<f64>() / nd as f64;
            }
        }
        q
    }

    /// Checks every conditional outage of one case against the dense grid: within the
    /// tolerance and within the reported error. Returns the worst actual / tolerance.
    fn check_against_dense_grid(sc: &Scenario, job: &Job, geometry: Geometry, label: &str) -> f64 {
        check_tolerances(sc, job, geometry, label, &[1e-2, 1e-3])
    }

    /// [`check_against_dense_grid`] at the given relative tolerances.
    fn check_tolerances(sc: &Scenario, job: &Job, geometry: Geometry, label: &str, rtols: &[f64]) -> f64 {
        let links = LinkSet::new(sc, &job.topology, None, geometry).unwrap();
        let reference = dense_grid(sc, &links);
        let m = links.m;
        let mut worst = 0.0f64;
        for &rtol in rtols {
            let est =
                outage_quadrature(sc, job, &QuadratureOptions { rtol, ..QuadratureOptions::new(geometry) }).unwrap();
            assert!(est.converged, "{label} rtol {rtol}");
            for (k, &r) in reference.iter().enumerate() {
                let (c, i) = (k / m, k % m);
                let (q, e) = if c == 0 {
                    (est.estimate.outage_given_los[i], est.error_given_los[i])
                } else {
                    (est.outage_given_nlos[i], est.error_given_nlos[i])
                };
                let actual = (q - r).abs();
                assert!(actual <= e, "{label} rtol {rtol} state {c} link {i}: {q} vs {r}, reported {e}");
                assert!(actual <= rtol * r + DEFAULT_ATOL, "{label} rtol {rtol} state {c} link {i}: {q} vs {r}");
                worst = worst.max(actual / (rtol * r + DEFAULT_ATOL));
            }
        }
        worst
    }

    /// Two cases where an earlier angular rule reported convergence with errors above
    /// its estimate: (a) one high-margin link whose M(w) has sqrt cusps at rays
    /// tangent to the null bands, where three points of a leaf happened to lie on a
    /// line; (b) six links, one with a small non-outage island (a side-lobe peak just
    /// above the threshold) that no ray of the 32-direction grid hit.
    #[test]
    fn error_estimate_covers_cusps_and_islands() {
        let cusp = Scenario {
            sigma_theta_deg: 5.0269248221432825,
            pt_w: vec![8.24423189668529; 6],
            gamma_th_db: -6.751142380568707,
            ..Scenario::default()
        };
        let j = job(
            [104.9177258221254, 117.57173439916095, 98.66096979252902],
            vec![[21.762279854854956, 37.23244899786437]],
        );
        check_against_dense_grid(&cusp, &j, Geometry::Paper, "cusp");
        let island = Scenario {
            sigma_theta_deg: 4.428926917489093,
            pt_w: vec![0.09283439778169379; 6],
            gamma_th_db: 7.665597780406969,
            ..Scenario::default()
        };
        let sbs = vec![
            [143.9938876667975, 113.22724380757808],
            [34.427836906534594, 93.33622353218288],
            [69.08133091180316, 36.909350760689655],
            [86.32889825099684, 71.33684070194457],
            [105.62929606369171, 133.0743609525572],
            [136.8283048458757, 59.33314200706226],
        ];
        let j = job([40.23856271908148, 44.22419472336178, 58.44781164759948], sbs);
        check_against_dense_grid(&island, &j, Geometry::Exact3d, "island");
    }

    /// Loose tolerances, where a ray's own tolerance gives way to the link's (its rays
    /// are cut off and their roots located to a share of `rtol q`, not of `rtol M`)
    /// and the root brackets are widest: the error estimate (which holds the tails and
    /// the bracket masses) must still cover the actual error against the dense grid.
    /// Cases: one link in a sector of strong interference (the rays' masses differ
    /// by orders of magnitude), the bench's six links with NLoS, one high-margin link
    /// whose outage is the narrow null bands.
    #[test]
    fn loose_tolerances_stay_honest() {
        let sector = Scenario { pt_w: vec![1.0, 3.0, 0.01, 0.01, 0.01, 0.01], gamma_th_db: 3.0, ..Scenario::default() };
        let j = job([75.0, 75.0, 70.0], vec![[30.0, 80.0], [120.0, 75.0]]);
        check_tolerances(&sector, &j, Geometry::Exact3d, "sector", &[0.05, 0.3]);
        let nlos = Scenario { nlos_loss_db: Some(10.0), ..Scenario::default() };
        let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        check_tolerances(&nlos, &job([91.3, 115.5, 66.4], sbs), Geometry::Exact3d, "six links", &[0.05, 0.3]);
        let nulls = Scenario { sigma_theta_deg: 3.0, pt_w: vec![10.0; 6], gamma_th_db: -10.0, ..Scenario::default() };
        let j = job([75.0, 75.0, 60.0], vec![[75.0, 75.0]]);
        check_tolerances(&nulls, &j, Geometry::Exact3d, "null bands", &[0.05, 0.3]);
    }

    /// On demand (`cargo test --release -- --ignored honesty_sweep`; CASES, SEED):
    /// random scenarios over jitter 0.5-6 deg, power 10 mW-10 W, threshold -10..10 dB,
    /// 1-6 links, NLoS blocked or 10 dB, both geometries, against the dense grid.
    #[test]
    #[ignore]
    fn honesty_sweep() {
        let cases: u64 = std::env::var("CASES").map_or(40, |s| s.parse().unwrap());
        let seed: u64 = std::env::var("SEED").map_or(0, |s| s.parse().unwrap());
        let mut worst = 0.0f64;
        for case in 0..cases {
            let mut st = seed.wrapping_mul(1000).wrapping_add(case * 7919 + 12345);
            let mut rnd = || {
                st = st.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (st >> 11) as f64 / (1u64 << 53) as f64
            };
            let sc = Scenario {
                sigma_theta_deg: 0.5 + 5.5 * rnd(),
                pt_w: vec![10f64.powf(-2.0 + 3.0 * rnd()); 6],
                gamma_th_db: -10.0 + 20.0 * rnd(),
                nlos_loss_db: if rnd() < 0.3 { Some(10.0) } else { None },
                ..Scenario::default()
            };
            let geometry = if rnd() < 0.5 { Geometry::Exact3d } else { Geometry::Paper };
            let m = 1 + (rnd() * 6.0) as usize;
            let uav = [30.0 + 90.0 * rnd(), 30.0 + 90.0 * rnd(), 40.0 + 80.0 * rnd()];
            let sbs: Vec<[f64; 2]> = (0..m).map(|_| [150.0 * rnd(), 150.0 * rnd()]).collect();
            let label = format!("case {case}: {sc:?} {geometry:?} uav {uav:?} sbs {sbs:?}");
            worst = worst.max(check_against_dense_grid(&sc, &job(uav, sbs), geometry, &label));
        }
        println!("worst actual / tolerance over {cases} cases: {worst:.3}");
    }
}
#[cfg(test)]
mod scratch {
    use super::*;
    #[test]
    #[ignore]
    fn scratch_links() {
        let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
        let sc = Scenario::default();
        let topo = crate::geometry::Topology::new([75.0, 75.0, 80.0], sbs).unwrap();
        let links = LinkSet::new(&sc, &topo, None, Geometry::Exact3d).unwrap();
        let rtol: f64 = std::env::var("RTOL").map_or(1e-2, |s| s.parse().unwrap());
        let m = links.m;
        let noise = state_noise(&links);
        let sigma = sc.sigma_theta_rad();
        let r_limit = sigma * (-2.0 * (0.01f64 * 1e-12).ln()).sqrt();
        let h = (0.1 / SCAN_PER_LOBE).min(sigma / SCAN_PER_SIGMA);
        let plan = Plan::new(&links, noise, sigma, h, r_limit, rtol, 1e-12);
        for i in 0..m {
            let mut lq = LinkQuad::new(1, 0.1);
            while !lq.done {
                let keys = lq.next_keys();
                let r =
                    run_tasks(&plan, &[Task { link: i, keys, floor: [0.0; 2], two_levels: false }], &Cancel::never())
                        .remove(0);
                lq.finish_round(r, &plan, 2, 10);
            }
            let nroots: Vec<u32> = lq.rays.iter().map(|(_, r)| r).map(|r| r.roots[0]).collect();
            let near = lq.rays.iter().map(|(_, r)| r).filter(|r| r.near_r[0] > 0.0).count();
            let per_ray = lq.link_evals() as f64 / lq.rays.len() as f64;
            println!("link {i}: q={:.5e} err={:.2e} dirs={} featured={} adaptive={} near={} maxroots={} evals/ray={per_ray:.1} rounds={}", lq.q[0], lq.err[0], lq.rays.len(), lq.featured, lq.leaves.is_some(), near, nroots.iter().max().unwrap(), lq.rounds);
        }
    }
}
