//! Per-antenna transmit power and UAV array size that minimise the worst link's
//! outage at one UAV position: the paper's `N'_u` and `P'_t` of `[opt2]` (issue 10).
//!
//! The objective is the deterministic quadrature ([`outage_quadrature`]), so the
//! search never sees Monte Carlo noise; a candidate is the scenario with other
//! `pt_w` and `n_uav` entries for the serving antennas.
//!
//! # Three properties of the model
//! Pointwise in the fluctuation and the LoS state (so for every `P_out,i`):
//! (a) raising `p_i` never raises `P_out,i`; (b) raising `p_j`, `j != i`, never
//! lowers it; (c) scaling every power by `a >= 1` never raises any `P_out,i`
//! (`p_i S / (sum p_j I_j + N)` grows with `a`). With NLoS blocked, `P_out,i` has
//! the power-independent floor `1 - P_LoS,i`.
//!
//! # Power: outage balancing
//! Let `p` be on the boundary of the feasible set (some `p_b = P_max,b`, or
//! `sum p = P_tot`) and `p'` any feasible allocation. With `a = max_i p_i / p'_i`
//! (`>= 1`: `p'_b <= p_b`, or not every `p'_i` exceeds `p_i`) and `k` its argmax,
//! `a p' >= p` with equality at `k`, so `P_out,k(p') >= P_out,k(a p') >= P_out,k(p)`
//! by (c) and (b). Hence **every boundary point certifies the lower bound
//! `min_i P_out,i(p)`** on the optimum, and a boundary point where all links have
//! the same outage `t` is optimal; its powers are then the least that hold every
//! link at `t` (Yates' minimal fixed point of the standard interference function
//! "power that link i needs for `t`"): a link that meets `t` at a lower power is
//! not given more. This is the max-min analogue of SINR balancing, with outage in
//! place of SINR.
//!
//! The search (`certify`) solves the balanced system `c(P_out,i(p)) = c(t)` on the
//! boundary, `c` the logit of the power-dependent part `(P_out,i - floor_i) / (1 - floor_i)`
//! (`coordinate`), by Newton steps in `u = ln p` with a Broyden-updated Jacobian
//! (start `-I`: outage falls about as `p^-1` on the main lobe). Each step picks the
//! least `t` whose linearised powers are feasible (a 1-D bisection on the model, no
//! evaluation), limits each `|du_i|` to a per-link trust radius (at most `ln 8`;
//! quartered for a link whose outage overshot, doubled after an accepted step), and
//! scales the point back onto the boundary ((c): that never hurts a link), so every
//! evaluated point adds to the certificate. Why this method: interference couples
//! the links (a Jacobi or per-link secant iteration mixes the coupling into the
//! slopes and oscillates where interference dominates), the balanced optimum is a
//! root of a smooth system, and the certificate turns "converged" into a checked
//! optimality gap instead of a step-size heuristic. It stops when `(U - L) / U <= tol`
//! (`U` the best max outage seen, `L` the best certificate), at the evaluation
//! budget, or after [`STALL_EVALUATIONS`] evaluations without progress. With
//! `least_power`, `trim` then lowers the spare power of every link still below the
//! level (bracketed regula falsi per link, one evaluation per sweep). Among the
//! evaluated points within `tol / 2` of `U`, the one with the least total power
//! (relative to `P_max`) is returned. With `sigma_theta = 0` the outage is an
//! indicator and the balanced powers are the exact solution of a linear system
//! (`exact_power`).
//!
//! # Size
//! Each link alone (no interference) at `P_max` has an outage `C_i(N)` for every
//! allowed `N` ("capability curve": single-link quadratures, a golden-section search
//! per link and the full curve of the links that decide the bound, in parallel).
//! By (b) and (a), `max_i min_N C_i(N)` is a lower bound on the joint (size and
//! power) and the size-only optimum. The search (`search_sizes`) starts from every
//! link's best `N`, evaluates the coupled network at `P_max`, and while the gap to
//! the bound exceeds `tol` makes first-improvement moves (`moves`) around the
//! worst link `b`: its neighbour sizes; collective steps (every array one size larger
//! or smaller: where side lobes dominate, narrower beams for all is the way out,
//! which no single-link curve shows); its next-best sizes by `C_b`; sizes of the
//! other antennas that put less side-lobe power toward SBS `b` (mean over a fixed
//! ring of fluctuation points, `interference_toward`) while their own `C_j` stays
//! below the current max; and every other link's neighbours. A move must lower the
//! max by more than `tol`; the search stops at a local optimum, at the bound or at
//! the budget. With power on, the powers are then balanced at the sizes found, one
//! pass of moves is screened at the current powers by the level the Newton model
//! predicts after re-balancing (the best is balanced), and the winner's spare power
//! is trimmed. A warm start with a size window (a trajectory step) skips the curves
//! and makes one pass of neighbour and collective moves around the start's sizes.

use std::f64::consts::PI;

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::antenna::{g0, LANES, MAX_ELEMENTS};
use crate::cancel::Cancel;
use crate::channel::{check_antennas, FluctuationBlock, LinkSet};
use crate::error::{ensure_finite, CoreError, Result};
use crate::geometry::Topology;
use crate::outage::Job;
#[cfg(test)]
use crate::quadrature::outage_quadrature;
use crate::quadrature::{outage_quadrature_batch_with_cancel, QuadratureEstimate, QuadratureOptions};
use crate::scenario::{Geometry, Scenario};

/// Smallest and largest default array size (elements per side).
pub const DEFAULT_SIZE_MIN: u32 = 8;
pub const DEFAULT_SIZE_MAX: u32 = 32;
/// Default relative optimality gap at which the search stops.
pub const DEFAULT_TOL: f64 = 1e-3;
/// Default relative tolerance of the search's quadrature (the environments' reward uses the same).
pub const DEFAULT_RTOL: f64 = 1e-2;
/// Default budget of coupled (all-link) quadrature evaluations.
pub const DEFAULT_MAX_EVALUATIONS: u32 = 40;
/// Largest accepted evaluation budget.
pub const MAX_EVALUATIONS: u32 = 100_000;
/// Evaluations without progress (neither bound moves by `tol / 10`) after which balancing stops.
pub const STALL_EVALUATIONS: u32 = 8;

/// Largest Newton step in `ln p` per evaluation (a factor of 8 in power).
const MAX_LOG_STEP: f64 = 2.079_441_541_679_835_7;
/// Powers stay within 12 decades below `P_max`.
const LOG_POWER_RANGE: f64 = 27.631_021_115_928_547;
/// The power-dependent part of an outage is clamped here (the quadrature's default atol is 1e-12).
const Z_MIN: f64 = 1e-15;
/// The Jacobian keeps `d ln z_i / d ln p_i <= -BETA_MIN` (own power always helps a little).
const BETA_MIN: f64 = 0.02;
/// A max outage this close to 1 is a link in certain outage (no power closes it).
const CERTAIN_OUTAGE_TOL: f64 = 1e-9;
/// With `least_power`, links below `P_max` must be within this many `tol` of the level.
const BALANCE_TOL_FACTOR: f64 = 10.0;
/// Balancing evaluations per candidate size configuration in the local search.
const CANDIDATE_BALANCE_EVALUATIONS: u32 = 10;
/// Next-best own sizes of the worst link tried per local-search pass.
const OWN_MOVES: usize = 2;
/// Sizes per other antenna tried per pass, and interferer moves per pass.
const INTERFERER_SIZES: usize = 1;
const INTERFERER_MOVES: usize = 4;
/// Evaluations allowed for the power phase of the joint search, beyond the size search's budget.
const POWER_EVALUATIONS: u32 = 16;
/// Evaluations allowed for trimming the joint search's winner, beyond the budget.
const TRIM_EVALUATIONS: u32 = 20;
/// Passes of the local search with re-balancing (each screens every move once).
const BALANCED_PASSES: usize = 1;
/// Screened moves that are balanced per pass (joint search).
const SCREENED_BALANCES: usize = 1;

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The gap to the certified lower bound is within `tol`.
    Certified,
    /// No local move lowered the max outage (size search).
    LocalOptimum,
    /// The evaluation budget ran out.
    Budget,
    /// Balancing made no progress for [`STALL_EVALUATIONS`] evaluations.
    Stalled,
    /// The size search made its allowed passes (one with re-balancing, one from a warm start)
    /// and the last still improved.
    PassLimit,
    /// Nothing to optimise (`power` and `size` both off).
    Fixed,
}

impl StopReason {
    pub fn name(self) -> &'static str {
        match self {
            StopReason::Certified => "certified",
            StopReason::LocalOptimum => "local_optimum",
            StopReason::Budget => "budget",
            StopReason::Stalled => "stalled",
            StopReason::PassLimit => "pass_limit",
            StopReason::Fixed => "fixed",
        }
    }
}

/// A previous allocation to start from (e.g. the last step of a trajectory).
#[derive(Debug, Clone, Default)]
pub struct WarmStart {
    /// Per-link powers, W, each in `(0, P_max,i]` (used when `power` is on).
    pub pt_w: Option<Vec<f64>>,
    /// Per-link sizes, each in the allowed set (used when `size` is on).
    pub n_uav: Option<Vec<u32>>,
    /// Row-major `m x m` Jacobian `d ln(P_out,i - floor_i) / d ln p_j` of the previous balancing.
    pub jacobian: Option<Vec<f64>>,
}

/// What to optimise and how.
#[derive(Debug, Clone)]
pub struct AllocationOptions {
    /// Choose the powers `p_i` in `(0, P_max,i]`, `P_max,i` the scenario's `pt_w` of the serving antenna.
    pub power: bool,
    /// Choose the sizes `N_u,i` from `sizes`.
    pub size: bool,
    /// Allowed sizes (elements per side, square arrays), each in `[1, 512]`.
    pub sizes: Vec<u32>,
    /// Optional total budget `sum_i p_i <= P_tot`, W.
    pub total_power_w: Option<f64>,
    /// The objective's quadrature (geometry and tolerances).
    pub quadrature: QuadratureOptions,
    /// Relative optimality gap at which the search stops, in `[1e-6, 0.5]`.
    pub tol: f64,
    /// Budget of coupled quadrature evaluations, in `[1, 100000]`.
    pub max_evaluations: u32,
    pub start: Option<WarmStart>,
    /// Balance until every link below `P_max` sits at the optimum level (the least powers that
    /// reach it), not only until the max outage is certified.
    pub least_power: bool,
    /// With a warm start of the sizes: search only sizes within this many places of the start's in `sizes`.
    pub size_window: Option<usize>,
}

impl AllocationOptions {
    /// Power and size on, the default sizes, and the quadrature at [`DEFAULT_RTOL`].
    pub fn new(geometry: Geometry) -> Self {
        AllocationOptions {
            power: true,
            size: true,
            sizes: (DEFAULT_SIZE_MIN..=DEFAULT_SIZE_MAX).collect(),
            total_power_w: None,
            quadrature: QuadratureOptions { rtol: DEFAULT_RTOL, ..QuadratureOptions::new(geometry) },
            tol: DEFAULT_TOL,
            max_evaluations: DEFAULT_MAX_EVALUATIONS,
            start: None,
            least_power: true,
            size_window: None,
        }
    }

    /// Checks the options that do not depend on the topology.
    pub fn validate(&self) -> Result<()> {
        self.quadrature.validate()?;
        if self.sizes.is_empty() {
            return Err(CoreError::shape("sizes", "(0,)", "a non-empty set of array sizes"));
        }
        if let Some(&n) = self.sizes.iter().find(|&&n| !(1..=MAX_ELEMENTS).contains(&n)) {
            return Err(CoreError::out_of_range("sizes", n, &format!("integers in [1, {MAX_ELEMENTS}]")));
        }
        if let Some(p) = self.total_power_w {
            if !(p.is_finite() && p > 0.0 && p <= 1e5) {
                return Err(CoreError::out_of_range("total_power_w", p, "None or (0, 1e5] W"));
            }
        }
        if !(self.tol.is_finite() && (1e-6..=0.5).contains(&self.tol)) {
            return Err(CoreError::out_of_range("tol", self.tol, "[1e-6, 0.5]"));
        }
        if !(1..=MAX_EVALUATIONS).contains(&self.max_evaluations) {
            return Err(CoreError::out_of_range(
                "max_evaluations",
                self.max_evaluations,
                &format!("an integer in [1, {MAX_EVALUATIONS}]"),
            ));
        }
        if let Some(w) = self.size_window {
            if w > MAX_ELEMENTS as usize {
                return Err(CoreError::out_of_range("size_window", w, &format!("None or [0, {MAX_ELEMENTS}]")));
            }
        }
        Ok(())
    }

    /// The allowed sizes, sorted and without repeats.
    fn size_set(&self) -> Vec<u32> {
        let mut s = self.sizes.clone();
        s.sort_unstable();
        s.dedup();
        s
    }
}

/// The chosen allocation and everything needed to check it.
#[derive(Debug, Clone)]
pub struct Allocation {
    /// Serving antenna of each link.
    pub antennas: Vec<usize>,
    /// Per-link transmit power, W.
    pub pt_w: Vec<f64>,
    /// Per-link UAV array size (elements per side).
    pub n_uav: Vec<u32>,
    /// Per-antenna power limit of each link (the scenario's `pt_w`), W.
    pub p_max_w: Vec<f64>,
    /// Outage at the scenario's own powers and sizes.
    pub before: QuadratureEstimate,
    /// Outage at the allocation.
    pub after: QuadratureEstimate,
    /// Certified lower bound on the optimum of the problem solved (None if not available).
    pub lower_bound: Option<f64>,
    /// Certified lower bound of the power problem at the final sizes (power on).
    pub power_lower_bound: Option<f64>,
    /// Whether `(max after - lower_bound) / max after <= tol`.
    pub certified: bool,
    pub stop: StopReason,
    /// Coupled quadrature evaluations (all links), including `before`.
    pub evaluations: u32,
    /// Single-link quadrature evaluations (capability curves).
    pub link_evaluations: u32,
    /// Quadrature evaluations that did not reach their tolerance.
    pub unconverged_evaluations: u32,
    /// Max outage of every coupled evaluation, in order.
    pub history: Vec<f64>,
    /// Row-major `m x m` Broyden estimate of `d ln(P_out,i - floor_i) / d ln p_j` at the end
    /// (identity times -1 when no balancing ran): a warm start for a nearby position.
    pub jacobian: Vec<f64>,
    /// The allowed sizes searched (sorted).
    pub sizes: Vec<u32>,
    /// Row-major `m x |sizes|` capability curves `C_i(N)` (link alone at `P_max`); NaN where
    /// not computed (outside a size window). Empty when `size` is off.
    pub isolated: Vec<f64>,
    /// The power-independent outage floor of each link (`1 - P_LoS` when NLoS is blocked, else 0).
    pub floor: Vec<f64>,
}

impl Allocation {
    /// Relative gap `(max after - lower_bound) / max after`, if a bound is known.
    pub fn gap(&self) -> Option<f64> {
        let u = self.after.estimate.max().0;
        self.lower_bound.map(|l| if u > 0.0 { ((u - l) / u).max(0.0) } else { 0.0 })
    }
}

/// One evaluated power vector of a balancing run.
#[derive(Debug, Clone)]
struct Point {
    p: Vec<f64>,
    n: Vec<u32>,
    est: QuadratureEstimate,
    max: f64,
}

/// Result of balancing the powers at fixed sizes.
#[derive(Debug, Clone)]
struct Balanced {
    point: Point,
    lower: f64,
    jacobian: Vec<f64>,
    stop: StopReason,
}

/// The problem at one position and its evaluation counters.
struct Ctx<'a> {
    sc: &'a Scenario,
    job: &'a Job,
    antennas: Vec<usize>,
    m: usize,
    qopts: QuadratureOptions,
    p_max: Vec<f64>,
    total: Option<f64>,
    floor: Vec<f64>,
    tol: f64,
    least_power: bool,
    budget: u32,
    evaluations: u32,
    link_evaluations: u32,
    unconverged: u32,
    history: Vec<f64>,
    /// The last evaluations, so that revisiting a point (e.g. the size search's point as
    /// the balancing's start) costs nothing.
    recent: Vec<Point>,
    /// Polled by every quadrature the search runs (Ctrl-C from Python).
    cancel: &'a Cancel,
}

/// Evaluations kept in [`Ctx`]'s cache.
const RECENT: usize = 8;

impl<'a> Ctx<'a> {
    /// The scenario with link i's antenna at power `p[i]` and size `n[i]`.
    fn scenario_with(&self, p: &[f64], n: &[u32]) -> Scenario {
        let mut s = self.sc.clone();
        for (i, &a) in self.antennas.iter().enumerate() {
            s.pt_w[a] = p[i];
            s.n_uav[a] = n[i];
        }
        s
    }

    /// `exp(u)` within the limits despite rounding: at most `P_max` each and `P_tot` in sum.
    fn powers(&self, u: &[f64]) -> Vec<f64> {
        let mut p: Vec<f64> = u.iter().zip(&self.p_max).map(|(v, &l)| v.exp().min(l)).collect();
        if let Some(t) = self.total {
            let sum: f64 = p.iter().sum();
            if sum > t {
                p.iter_mut().for_each(|v| *v *= t / sum * (1.0 - 4.0 * f64::EPSILON));
            }
        }
        p
    }

    fn exhausted(&self) -> bool {
        self.evaluations >= self.budget
    }

    fn evaluate(&mut self, p: &[f64], n: &[u32]) -> Result<Point> {
        if let Some(hit) = self.recent.iter().find(|q| q.p == p && q.n == n) {
            return Ok(hit.clone());
        }
        let est = self.quadrature(&self.scenario_with(p, n), self.job)?;
        self.evaluations += 1;
        self.unconverged += u32::from(!est.converged);
        let max = est.estimate.max().0;
        self.history.push(max);
        let point = Point { p: p.to_vec(), n: n.to_vec(), est, max };
        if self.recent.len() == RECENT {
            self.recent.remove(0);
        }
        self.recent.push(point.clone());
        Ok(point)
    }

    /// Every link's outage in balancing coordinates ([`coordinate`]).
    fn coordinates(&self, est: &QuadratureEstimate) -> Vec<f64> {
        est.estimate.per_link.iter().zip(&self.floor).map(|(&v, &f)| coordinate(v, f)).collect()
    }

    /// Link i alone (no interference) at `P_max,i` and size `n`.
    fn alone(&self, i: usize, n: u32) -> Result<QuadratureEstimate> {
        let topo = &self.job.topology;
        let job = Job {
            topology: Topology::new([topo.uav.x, topo.uav.y, topo.uav.z], vec![topo.sbs[i]])?,
            antennas: Some(vec![self.antennas[i]]),
        };
        let mut s = self.sc.clone();
        s.pt_w[self.antennas[i]] = self.p_max[i];
        s.n_uav[self.antennas[i]] = n;
        self.quadrature(&s, &job)
    }

    /// The objective's quadrature of one topology, stopped by [`Ctx::cancel`].
    fn quadrature(&self, sc: &Scenario, job: &Job) -> Result<QuadratureEstimate> {
        Ok(outage_quadrature_batch_with_cancel(sc, std::slice::from_ref(job), &self.qopts, self.cancel)?.remove(0))
    }

    fn count_alone(&mut self, results: &[QuadratureEstimate]) {
        self.link_evaluations += results.len() as u32;
        self.unconverged += results.iter().filter(|r| !r.converged).count() as u32;
    }

    /// Capability curves `C_i(N)` over each link's window of `sizes` (row-major, NaN where
    /// not evaluated) and, for full windows, the bound `max_i min_N C_i(N)`.
    ///
    /// A golden-section search over each window finds every link's best size (the curves
    /// are unimodal in practice: gain grows as N^2, the beam narrows as 1/N); the bound
    /// needs the exact minimum only of links whose best found value can still raise it,
    /// so those windows are evaluated in full, from the highest best value down, until
    /// the next link's best is below the bound. Windows of at most 7 sizes are evaluated in full.
    fn capability(&mut self, sizes: &[u32], windows: &[Vec<usize>], full: bool) -> Result<(Vec<f64>, Option<f64>)> {
        let (m, ns) = (self.m, sizes.len());
        let mut curves = vec![f64::NAN; m * ns];
        let this = &*self;
        let searched: Vec<Result<Vec<(usize, QuadratureEstimate)>>> = (0..m)
            .into_par_iter()
            .map(|i| {
                let w = &windows[i];
                if w.len() <= 7 {
                    return w.par_iter().map(|&k| this.alone(i, sizes[k]).map(|r| (k, r))).collect();
                }
                golden_section(w, |k| this.alone(i, sizes[k]), |e| e.estimate.per_link[0])
            })
            .collect();
        for (i, r) in searched.into_iter().enumerate() {
            let r = r?;
            self.count_alone(&r.iter().map(|(_, e)| e.clone()).collect::<Vec<_>>());
            for (k, e) in r {
                curves[i * ns + k] = e.estimate.per_link[0];
            }
        }
        if !full {
            return Ok((curves, None));
        }
        let best_found = |curves: &[f64], i: usize| {
            windows[i].iter().map(|&k| curves[i * ns + k]).filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min)
        };
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| best_found(&curves, b).total_cmp(&best_found(&curves, a)).then(a.cmp(&b)));
        let mut lower = 0.0f64;
        for i in order {
            if best_found(&curves, i) <= lower {
                break;
            }
            let missing: Vec<usize> = windows[i].iter().copied().filter(|&k| curves[i * ns + k].is_nan()).collect();
            let this = &*self;
            let rest: Vec<(usize, QuadratureEstimate)> =
                missing.par_iter().map(|&k| this.alone(i, sizes[k]).map(|r| (k, r))).collect::<Result<_>>()?;
            self.count_alone(&rest.iter().map(|(_, e)| e.clone()).collect::<Vec<_>>());
            for (k, e) in rest {
                curves[i * ns + k] = e.estimate.per_link[0];
            }
            lower = lower.max(best_found(&curves, i));
        }
        Ok((curves, Some(lower)))
    }
}

/// Golden-section search for the minimum of `f` over the index list `w` (unimodal in
/// practice); returns every evaluation `(index, result)`, `value` reading a result's
/// objective. On a tie at outage 1 (arrays too small to close the link) it moves toward
/// larger arrays.
fn golden_section<T, F, V>(w: &[usize], f: F, value: V) -> Result<Vec<(usize, T)>>
where
    F: Fn(usize) -> Result<T>,
    V: Fn(&T) -> f64,
{
    let mut seen: Vec<(usize, T)> = Vec::new();
    let at = |pos: usize, seen: &mut Vec<(usize, T)>| -> Result<f64> {
        let k = w[pos];
        if let Some((_, e)) = seen.iter().find(|(kk, _)| *kk == k) {
            return Ok(value(e));
        }
        let e = f(k)?;
        let v = value(&e);
        seen.push((k, e));
        Ok(v)
    };
    let (mut lo, mut hi) = (0usize, w.len() - 1);
    const INV_PHI2: f64 = 0.381_966_011_250_105_1;
    while hi - lo > 2 {
        let c = lo + ((hi - lo) as f64 * INV_PHI2).round().max(1.0) as usize;
        let d = (hi - (c - lo)).max(c + 1);
        let (fc, fd) = (at(c, &mut seen)?, at(d, &mut seen)?);
        if fc < fd || (fc == fd && fc < 1.0) {
            hi = d;
        } else {
            lo = c;
        }
    }
    for pos in lo..=hi {
        at(pos, &mut seen)?;
    }
    Ok(seen)
}

/// `ln sum exp(u)`.
fn log_sum_exp(u: &[f64]) -> f64 {
    let hi = u.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    hi + u.iter().map(|v| (v - hi).exp()).sum::<f64>().ln()
}

/// Shifts `u = ln p` by a common constant so that the tightest limit is met with
/// equality: scaling every power up never hurts a link (property (c)).
fn to_boundary(u: &mut [f64], log_p_max: &[f64], log_total: Option<f64>) {
    for (v, &l) in u.iter_mut().zip(log_p_max) {
        *v = v.clamp(l - LOG_POWER_RANGE, l);
    }
    let mut shift = u.iter().zip(log_p_max).map(|(v, l)| l - v).fold(f64::INFINITY, f64::min);
    if let Some(lt) = log_total {
        shift = shift.min(lt - log_sum_exp(u));
    }
    for v in u.iter_mut() {
        *v += shift;
    }
}

/// Balancing coordinate of an outage `v` with floor `f`: `logit((v - f) / (1 - f))`,
/// the fraction clamped to `[Z_MIN, 1 - Z_MIN]`. A logit rather than a log: near the
/// boresight threshold the outage saturates at 1 within a small power change, and the
/// logit's steepness there keeps Newton steps short; at small outage it is `ln`.
fn coordinate(v: f64, f: f64) -> f64 {
    let q = ((v - f) / (1.0 - f).max(f64::MIN_POSITIVE)).clamp(Z_MIN, 1.0 - Z_MIN);
    (q / (1.0 - q)).ln()
}

/// The Newton step of the balanced system: the least level `t` whose linearised
/// powers `u + J^-1 (coordinate(t) - y)` are feasible, and that step.
fn newton_step(
    u: &[f64],
    y: &[f64],
    jac: &[f64],
    floor: &[f64],
    log_p_max: &[f64],
    log_total: Option<f64>,
) -> (f64, Vec<f64>) {
    let m = u.len();
    let inverse = DMatrix::from_row_slice(m, m, jac).try_inverse().filter(|inv| inv.iter().all(|v| v.is_finite()));
    // A singular estimate falls back to its diagonal (clamped below -BETA_MIN).
    let inverse = inverse.unwrap_or_else(|| {
        DMatrix::from_fn(m, m, |i, j| if i == j { 1.0 / jac[i * m + i].min(-BETA_MIN) } else { 0.0 })
    });
    let f_max = floor.iter().copied().fold(0.0, f64::max);
    // t = f_max + (1 - f_max) v, searched over logit(v)
    let level = |s: f64| f_max + (1.0 - f_max) / (1.0 + (-s).exp());
    let step = |t: f64| -> Vec<f64> {
        let rhs: Vec<f64> = (0..m).map(|i| coordinate(t, floor[i]) - y[i]).collect();
        (0..m).map(|i| (0..m).map(|j| inverse[(i, j)] * rhs[j]).sum()).collect()
    };
    let feasible = |du: &[f64]| {
        let un: Vec<f64> = u.iter().zip(du).map(|(a, b)| a + b).collect();
        un.iter().zip(log_p_max).all(|(v, l)| *v <= l + 1e-12)
            && log_total.is_none_or(|lt| log_sum_exp(&un) <= lt + 1e-12)
    };
    let bound = ((1.0 - Z_MIN) / Z_MIN).ln();
    let (mut lo, mut hi) = (-bound, bound);
    if feasible(&step(level(lo))) {
        return (level(lo), step(level(lo)));
    }
    if !feasible(&step(level(hi))) {
        return (level(hi), step(level(hi)));
    }
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if feasible(&step(level(mid))) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    (level(hi), step(level(hi)))
}

/// Broyden's rank-one update of the Jacobian, with the physical signs kept:
/// own power helps (`J_ii <= -BETA_MIN`), other powers never help (`J_ij >= 0`).
fn broyden(jac: &mut [f64], du: &[f64], dy: &[f64]) {
    let m = du.len();
    let norm2: f64 = du.iter().map(|v| v * v).sum();
    if norm2 < 1e-18 {
        return;
    }
    for i in 0..m {
        let predicted: f64 = (0..m).map(|j| jac[i * m + j] * du[j]).sum();
        let r = (dy[i] - predicted) / norm2;
        for j in 0..m {
            let v = jac[i * m + j] + r * du[j];
            jac[i * m + j] = if i == j { v.min(-BETA_MIN) } else { v.max(0.0) };
        }
    }
}

fn minus_identity(m: usize) -> Vec<f64> {
    (0..m * m).map(|k| if k % (m + 1) == 0 { -1.0 } else { 0.0 }).collect()
}

/// Balances the powers at sizes `n`, starting from `start` (moved onto the boundary):
/// [`certify`], then with `least_power` and `trim_below` [`trim`].
fn balance(
    ctx: &mut Ctx<'_>,
    n: &[u32],
    start: &[f64],
    jacobian: Option<&[f64]>,
    max_evals: u32,
    trim_below: bool,
) -> Result<Balanced> {
    if ctx.sc.sigma_theta_deg == 0.0 {
        return exact_power(ctx, n, start);
    }
    let limit = ctx.evaluations.saturating_add(max_evals).min(ctx.budget);
    let mut run = certify(ctx, n, start, jacobian, limit)?;
    if trim_below && ctx.least_power && run.stop == StopReason::Certified {
        trim(ctx, n, &mut run, limit)?;
    }
    Ok(finish_run(ctx, run))
}

/// The point to return from a run: the least relative total power among the points
/// within `tol / 2` of the best max.
fn finish_run(ctx: &Ctx<'_>, run: Run) -> Balanced {
    // Least relative total power among the points within tol / 2 of the best.
    let upper = run.points.iter().map(|p| p.max).fold(f64::INFINITY, f64::min);
    let rel = |p: &Point| p.p.iter().zip(&ctx.p_max).map(|(a, b)| a / b).sum::<f64>();
    let ties = run.points.iter().filter(|p| p.max <= upper * (1.0 + 0.5 * ctx.tol));
    // A link that cannot close at any power makes every point's max 1: the least power
    // among those ties would switch the other links off too, so keep them alive instead.
    let chosen = if upper >= 1.0 - CERTAIN_OUTAGE_TOL {
        let total = |p: &Point| p.est.estimate.per_link.iter().sum::<f64>();
        ties.min_by(|a, b| total(a).total_cmp(&total(b)))
    } else {
        ties.min_by(|a, b| rel(a).total_cmp(&rel(b)))
    }
    .cloned()
    .unwrap_or_else(|| run.points[0].clone());
    Balanced { point: chosen, lower: run.lower, jacobian: run.jacobian, stop: run.stop }
}

/// The evaluated points of one balancing run and its bounds.
struct Run {
    points: Vec<Point>,
    lower: f64,
    jacobian: Vec<f64>,
    stop: StopReason,
}

fn min_outage(p: &Point) -> f64 {
    p.est.estimate.per_link.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Newton-Broyden on the balanced system until the max outage is certified.
///
/// Trust region per link: component i of a step is limited to `radius_i` (at most
/// [`MAX_LOG_STEP`]); a step whose max outage exceeds the base point's by more than
/// `tol` is rejected (its evaluation still updates the Jacobian and the bounds)
/// and the radius of every link that overshot is quartered; an accepted step doubles them.
fn certify(ctx: &mut Ctx<'_>, n: &[u32], start: &[f64], jacobian: Option<&[f64]>, limit: u32) -> Result<Run> {
    let m = ctx.m;
    let tol = ctx.tol;
    let log_p_max: Vec<f64> = ctx.p_max.iter().map(|p| p.ln()).collect();
    let log_total = ctx.total.map(f64::ln);
    let mut u: Vec<f64> = start.iter().map(|p| p.ln()).collect();
    to_boundary(&mut u, &log_p_max, log_total);
    let first = ctx.evaluate(&ctx.powers(&u), n)?;
    let mut y = ctx.coordinates(&first.est);
    let mut lower = min_outage(&first);
    let mut upper = first.max;
    let mut base_max = first.max;
    let mut points = vec![first];
    let mut jac = jacobian.filter(|j| j.len() == m * m).map(<[f64]>::to_vec).unwrap_or_else(|| minus_identity(m));
    let mut radius = vec![MAX_LOG_STEP; m];
    let mut stall = 0;
    let stop = loop {
        if upper - lower <= tol * upper {
            break StopReason::Certified;
        }
        if ctx.evaluations >= limit {
            break StopReason::Budget;
        }
        if stall >= STALL_EVALUATIONS {
            break StopReason::Stalled;
        }
        let (_, du) = newton_step(&u, &y, &jac, &ctx.floor, &log_p_max, log_total);
        if !du.iter().all(|v| v.is_finite()) {
            break StopReason::Stalled;
        }
        let mut un: Vec<f64> = (0..m).map(|i| u[i] + du[i].clamp(-radius[i], radius[i])).collect();
        to_boundary(&mut un, &log_p_max, log_total);
        let point = ctx.evaluate(&ctx.powers(&un), n)?;
        let yn = ctx.coordinates(&point.est);
        let step: Vec<f64> = un.iter().zip(&u).map(|(a, b)| a - b).collect();
        let dy: Vec<f64> = yn.iter().zip(&y).map(|(a, b)| a - b).collect();
        broyden(&mut jac, &step, &dy);
        let (old_upper, old_lower) = (upper, lower);
        lower = lower.max(min_outage(&point));
        upper = upper.min(point.max);
        let progress = old_upper - upper > 0.1 * tol * old_upper || lower - old_lower > 0.1 * tol * old_upper;
        stall = if progress { 0 } else { stall + 1 };
        if point.max <= base_max * (1.0 + tol) {
            (u, y, base_max) = (un, yn, point.max);
            radius.iter_mut().for_each(|r| *r = (2.0 * *r).min(MAX_LOG_STEP));
        } else {
            // the links that overshot (most likely by their own cut) get a shorter leash
            for (r, &v) in radius.iter_mut().zip(&point.est.estimate.per_link) {
                if v > base_max * (1.0 + tol) {
                    *r *= 0.25;
                }
            }
        }
        points.push(point);
    };
    Ok(Run { points, lower, jacobian: jac, stop })
}

/// Lowers the power of every link that sits below the certified level `t` (the
/// best max) until it reaches `t`, the rest fixed: a Jacobi sweep of per-link
/// bracketed root finding on `ln(P_out,i - floor_i)` against `ln p_i` (regula
/// falsi, Illinois variant; steps of at most [`MAX_LOG_STEP`] until a bracket
/// exists), one evaluation per sweep. The links are coupled only through the
/// interference, which falls as powers fall, so the brackets stay valid up to
/// that (small) shift. Points whose max exceeds `t (1 + tol / 2)` inform the
/// brackets but are never returned.
fn trim(ctx: &mut Ctx<'_>, n: &[u32], run: &mut Run, limit: u32) -> Result<()> {
    let m = ctx.m;
    let tol = ctx.tol;
    let best =
        run.points.iter().min_by(|a, b| a.max.total_cmp(&b.max)).cloned().unwrap_or_else(|| run.points[0].clone());
    let level = best.max;
    if level >= 1.0 - CERTAIN_OUTAGE_TOL {
        return Ok(()); // a link in certain outage: trimming to its level would switch the others off
    }
    let log_z = |v: f64, f: f64| (v - f).max(Z_MIN).ln();
    // aim a quarter of the accepted excess above the level, so that a secant from below can cross it
    let target: Vec<f64> = ctx.floor.iter().map(|&f| log_z(level * (1.0 + 0.25 * tol), f)).collect();
    // per link: (ln p, ln z) of the last point at or below the level and of the one before it,
    // the last point above it, and the outage measured at the feasible end
    let mut high: Vec<(f64, f64)> =
        (0..m).map(|i| (best.p[i].ln(), log_z(best.est.estimate.per_link[i], ctx.floor[i]))).collect();
    let mut previous: Vec<Option<(f64, f64)>> = vec![None; m];
    let mut low: Vec<Option<(f64, f64)>> = vec![None; m];
    let mut side = vec![0i8; m];
    let mut value: Vec<f64> = best.est.estimate.per_link.clone();
    let log_floor: Vec<f64> = ctx.p_max.iter().map(|p| p.ln() - LOG_POWER_RANGE).collect();
    while ctx.evaluations < limit {
        let open: Vec<usize> = (0..m)
            .filter(|&i| value[i] < level * (1.0 - BALANCE_TOL_FACTOR * tol) && high[i].0 > log_floor[i])
            .collect();
        if open.is_empty() {
            break;
        }
        let mut u: Vec<f64> = high.iter().map(|h| h.0).collect();
        for &i in &open {
            let (uh, zh) = high[i];
            u[i] = match low[i] {
                Some((ul, zl)) => {
                    let x = uh + (target[i] - zh) * (ul - uh) / (zl - zh);
                    if x > ul && x < uh {
                        x
                    } else {
                        0.5 * (ul + uh)
                    }
                }
                None => {
                    // secant through the last two feasible points, else the Jacobian's slope
                    let slope = previous[i]
                        .filter(|(up, _)| (up - uh).abs() > 1e-12)
                        .map_or(jac_slope(&run.jacobian, m, i), |(up, zp)| ((zh - zp) / (uh - up)).min(-BETA_MIN));
                    uh + ((target[i] - zh) / slope).clamp(-MAX_LOG_STEP, 0.0)
                }
            }
            .max(log_floor[i]);
        }
        let point = ctx.evaluate(&ctx.powers(&u), n)?;
        for &i in &open {
            let v = point.est.estimate.per_link[i];
            let z = log_z(v, ctx.floor[i]);
            if v > level * (1.0 + 0.5 * tol) {
                low[i] = Some((u[i], z));
                // Illinois: halve the retained end's residual when the same side repeats
                if side[i] == -1 {
                    high[i].1 = target[i] + 0.5 * (high[i].1 - target[i]);
                }
                side[i] = -1;
            } else {
                previous[i] = Some(high[i]);
                high[i] = (u[i], z);
                value[i] = v;
                if side[i] == 1 {
                    if let Some(l) = low[i].as_mut() {
                        l.1 = target[i] + 0.5 * (l.1 - target[i]);
                    }
                }
                side[i] = 1;
            }
        }
        run.lower = run.lower.max(min_outage(&point).min(level));
        run.points.push(point);
    }
    Ok(())
}

/// `d ln z_i / d ln p_i` of the Jacobian, as the slope of a first step.
fn jac_slope(jac: &[f64], m: usize, i: usize) -> f64 {
    jac[i * m + i].min(-BETA_MIN)
}

/// Transmit-referred gains at boresight for sizes `n`: `g[i * m + j] = G0(N_j) G_a(j -> i)`.
fn boresight_gains(ctx: &Ctx<'_>, n: &[u32]) -> Result<(Vec<f64>, LinkSet)> {
    let m = ctx.m;
    let s = ctx.scenario_with(&ctx.p_max, n);
    let mut links = LinkSet::new(&s, &ctx.job.topology, Some(&ctx.antennas), ctx.qopts.geometry)?;
    let block = FluctuationBlock::from_angles(&[0.0], &[0.0]);
    let mut g = vec![0.0; m * m];
    for j in 0..m {
        links.tx_weight = (0..m).map(|k| if k == j { g0(n[j]) } else { 0.0 }).collect();
        for i in 0..m {
            let (sig, int) = links.link_powers(i, &block);
            g[i * m + j] = if i == j { sig[0] } else { int[0] };
        }
    }
    Ok((g, links))
}

/// Without fluctuation every link is either served or not in each LoS state, so
/// `P_out,i` takes the values 0 (served in LoS and NLoS), `1 - P_LoS,i` (LoS only)
/// or 1. For each candidate level, from the lowest, the least powers that serve
/// every link as the level requires solve `(D - gamma F) p = gamma nu sigma`
/// (`D` the desired gains, `F` the cross gains); a positive solution exists
/// exactly when `D - gamma F` is a nonsingular M-matrix, and is then the least
/// one. The first feasible level is the optimum.
fn exact_power(ctx: &mut Ctx<'_>, n: &[u32], start: &[f64]) -> Result<Balanced> {
    let m = ctx.m;
    let (g, links) = boresight_gains(ctx, n)?;
    // A hair above the threshold so that rounding cannot turn SINR = gamma into an outage.
    let gamma = links.gamma_th * (1.0 + 1e-9);
    let p_los = &links.budget.p_los;
    let mut levels: Vec<f64> = p_los.iter().map(|p| 1.0 - p).collect();
    if links.nlos_noise_factor.is_some() {
        levels.push(0.0);
    }
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    let mut found: Option<(f64, Vec<f64>)> = None;
    for &level in &levels {
        // served in LoS only where the floor 1 - P_LoS is within the level, else in NLoS too
        let noise: Option<Vec<f64>> = p_los
            .iter()
            .zip(&links.noise_los)
            .map(|(&p, &n)| if 1.0 - p <= level { Some(n) } else { links.nlos_noise_factor.map(|f| n * f) })
            .collect();
        let Some(noise) = noise else { continue };
        let a = DMatrix::from_fn(m, m, |i, j| if i == j { g[i * m + i] } else { -gamma * g[i * m + j] });
        let b = nalgebra::DVector::from_fn(m, |i, _| gamma * noise[i]);
        let Some(p) = a.lu().solve(&b) else { continue };
        let p: Vec<f64> = p.iter().copied().collect();
        let ok = p.iter().zip(&ctx.p_max).all(|(&v, &l)| v.is_finite() && v > 0.0 && v <= l)
            && ctx.total.is_none_or(|t| p.iter().sum::<f64>() <= t);
        if ok {
            found = Some((level, p));
            break;
        }
    }
    let start_point = {
        let log_p_max: Vec<f64> = ctx.p_max.iter().map(|p| p.ln()).collect();
        let mut u: Vec<f64> = start.iter().map(|p| p.ln()).collect();
        to_boundary(&mut u, &log_p_max, ctx.total.map(f64::ln));
        ctx.powers(&u)
    };
    let (lower, p) = match found {
        Some((level, p)) => (level, p),
        // No level below 1 can be met: every allocation leaves some link always in outage.
        None => (1.0, start_point),
    };
    let point = ctx.evaluate(&p, n)?;
    Ok(Balanced { point, lower, jacobian: minus_identity(m), stop: StopReason::Certified })
}

/// Mean side-lobe power of antenna `j` at size `size` and power `p_j` toward SBS
/// `b`, over a fixed ring set of fluctuation points (a ranking heuristic only:
/// candidates are judged by the quadrature).
fn interference_toward(links: &LinkSet, sigma: f64, b: usize, j: usize, size: u32, p_j: f64) -> f64 {
    let m = links.m;
    let mut l = links.clone();
    l.n_tx[j] = size;
    l.tx_weight = (0..m).map(|k| if k == j { p_j * g0(size) } else { 0.0 }).collect();
    // 4 rings at the Rayleigh quantiles 1/8, 3/8, 5/8, 7/8, 8 directions each (LANES = 32 points).
    let mut tx = [0.0; LANES];
    let mut ty = [0.0; LANES];
    for (k, (x, y)) in tx.iter_mut().zip(ty.iter_mut()).enumerate() {
        let ring = (k / 8) as f64;
        let r = sigma * (-2.0 * (1.0 - (ring + 0.5) / 4.0).ln()).sqrt();
        let w = 2.0 * PI * ((k % 8) as f64 + 0.5 * ring) / 8.0;
        (*x, *y) = (r * w.cos(), r * w.sin());
    }
    let block = FluctuationBlock::from_angles(&tx, &ty);
    let (_, int) = l.link_powers(b, &block);
    int.iter().sum::<f64>() / LANES as f64
}

fn check_options_for(opts: &AllocationOptions, sizes: &[u32], m: usize, p_max: &[f64]) -> Result<()> {
    let Some(start) = &opts.start else { return Ok(()) };
    if let Some(p) = &start.pt_w {
        if p.len() != m {
            return Err(CoreError::shape("start.pt_w", format!("({},)", p.len()), &format!("({m},): one per SBS")));
        }
        ensure_finite("start.pt_w", p)?;
        for (i, (&v, &l)) in p.iter().zip(p_max).enumerate() {
            if !(v > 0.0 && v <= l) {
                return Err(CoreError::out_of_range(&format!("start.pt_w[{i}]"), v, &format!("(0, P_max = {l}] W")));
            }
        }
    }
    if let Some(n) = &start.n_uav {
        if n.len() != m {
            return Err(CoreError::shape("start.n_uav", format!("({},)", n.len()), &format!("({m},): one per SBS")));
        }
        if opts.size {
            if let Some((i, v)) = n.iter().enumerate().find(|(_, v)| !sizes.contains(v)) {
                return Err(CoreError::out_of_range(&format!("start.n_uav[{i}]"), v, "a size of the allowed set"));
            }
        }
    }
    if let Some(j) = &start.jacobian {
        if j.len() != m * m {
            return Err(CoreError::shape(
                "start.jacobian",
                format!("({},)", j.len()),
                &format!("({}): m x m row-major", m * m),
            ));
        }
        ensure_finite("start.jacobian", j)?;
    }
    Ok(())
}

/// The link that limits the max: with balanced powers every link sits at the max, and the
/// limiting ones are those at `P_max` (the worst of them); otherwise the worst link.
fn bottleneck(point: &Point, p_max: &[f64], balanced: bool) -> usize {
    let per_link = &point.est.estimate.per_link;
    let worst = point.est.estimate.max().1;
    if !balanced {
        return worst;
    }
    (0..per_link.len())
        .filter(|&i| point.p[i] >= p_max[i] * (1.0 - 1e-9))
        .max_by(|&a, &b| per_link[a].total_cmp(&per_link[b]))
        .unwrap_or(worst)
}

/// Outcome of the size search.
struct Searched {
    point: Point,
    lower: Option<f64>,
    power_lower: Option<f64>,
    jacobian: Vec<f64>,
    stop: StopReason,
    isolated: Vec<f64>,
}

/// The candidate indices into `sizes` of each link: all of them, or a window around the warm start's.
fn size_windows(opts: &AllocationOptions, sizes: &[u32], m: usize) -> (Vec<Vec<usize>>, bool) {
    let all: Vec<usize> = (0..sizes.len()).collect();
    let start = opts.start.as_ref().and_then(|s| s.n_uav.as_ref());
    match (opts.size_window, start) {
        (Some(w), Some(n)) => {
            let win = n
                .iter()
                .map(|v| {
                    let k = sizes.iter().position(|s| s == v).unwrap_or(0);
                    (k.saturating_sub(w)..=(k + w).min(sizes.len() - 1)).collect()
                })
                .collect();
            (win, false)
        }
        _ => (vec![all; m], true),
    }
}

/// The state of the size search: the best configuration and what balancing learned there.
struct SizeState {
    best: Point,
    power_lower: Option<f64>,
    jacobian: Vec<f64>,
    tried: std::collections::HashSet<Vec<u32>>,
}

/// What the local search knows about the sizes.
struct SizeSpace<'s> {
    sizes: &'s [u32],
    windows: &'s [Vec<usize>],
    curves: &'s [f64],
    lower: Option<f64>,
}

impl SizeSpace<'_> {
    /// `C_i(sizes[k])`, +inf where not evaluated (never a useful move).
    fn c(&self, i: usize, k: usize) -> f64 {
        let v = self.curves[i * self.sizes.len() + k];
        if v.is_nan() {
            f64::INFINITY
        } else {
            v
        }
    }

    /// Index of link i's best evaluated size (ties: the smaller array, cheaper and wider).
    fn best_k(&self, i: usize) -> usize {
        self.windows[i]
            .iter()
            .copied()
            .min_by(|&a, &b| self.c(i, a).total_cmp(&self.c(i, b)).then(a.cmp(&b)))
            .unwrap_or(0)
    }
}

/// The candidate moves of one pass around `best`: the next-best own sizes of the
/// bottleneck `b`, then sizes of the other antennas that send less side-lobe power
/// toward SBS `b`, all among sizes whose capability is below the current max.
fn moves(ctx: &Ctx<'_>, space: &SizeSpace<'_>, best: &Point, b: usize, every_neighbour: bool) -> Result<Vec<Vec<u32>>> {
    let (m, tol, upper, sizes) = (ctx.m, ctx.tol, best.max, space.sizes);
    let current = |i: usize| sizes.iter().position(|&s| s == best.n[i]).unwrap_or(0);
    let useful = |i: usize, k: usize| k != current(i) && space.c(i, k) < upper * (1.0 - tol);
    let with = |i: usize, k: usize| {
        let mut n = best.n.clone();
        n[i] = sizes[k];
        n
    };
    // one place up or down in link i's window
    let step = |i: usize, up: bool| -> usize {
        let w = &space.windows[i];
        let pos = w.iter().position(|&k| k == current(i)).unwrap_or(0);
        w[if up { (pos + 1).min(w.len() - 1) } else { pos.saturating_sub(1) }]
    };
    let mut out: Vec<Vec<u32>> = [true, false].iter().map(|&up| with(b, step(b, up))).collect();
    // Collective steps: every array one place larger (narrower beams, lower side lobes: the
    // way out where interference dominates, which no single-link capability shows) or smaller.
    for up in [true, false] {
        out.push((0..m).map(|i| sizes[step(i, up)]).collect());
    }
    let mut own: Vec<usize> = space.windows[b].iter().copied().filter(|&k| useful(b, k)).collect();
    own.sort_by(|&x, &y| space.c(b, x).total_cmp(&space.c(b, y)).then(x.cmp(&y)));
    out.extend(own.into_iter().take(OWN_MOVES).map(|k| with(b, k)));
    let links =
        LinkSet::new(&ctx.scenario_with(&best.p, &best.n), &ctx.job.topology, Some(&ctx.antennas), ctx.qopts.geometry)?;
    let sigma = ctx.sc.sigma_theta_rad();
    let mut others: Vec<(f64, usize, usize)> = Vec::new();
    for j in (0..m).filter(|&j| j != b) {
        let now = interference_toward(&links, sigma, b, j, best.n[j], best.p[j]).max(f64::MIN_POSITIVE);
        let mut options: Vec<(f64, usize, usize)> = space.windows[j]
            .iter()
            .copied()
            .filter(|&k| useful(j, k))
            .map(|k| (interference_toward(&links, sigma, b, j, sizes[k], best.p[j]) / now, j, k))
            .filter(|(r, _, _)| *r < 0.9)
            .collect();
        options.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.2.cmp(&y.2)));
        others.extend(options.into_iter().take(INTERFERER_SIZES));
    }
    others.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    out.extend(others.into_iter().take(INTERFERER_MOVES).map(|(_, j, k)| with(j, k)));
    // last, the neighbours of every other link (checked only when nothing above helps)
    if every_neighbour {
        for j in (0..m).filter(|&j| j != b) {
            out.extend([true, false].iter().map(|&up| with(j, step(j, up))));
        }
    }
    out.retain(|n| n != &best.n);
    Ok(out)
}

/// First-improvement local search over sizes from `state.best`, at fixed powers (`balanced`
/// off) or with the powers re-balanced per candidate. A candidate must lower the max by more
/// than `tol`. With balancing, every move is first screened at the current powers (one
/// evaluation) by the level the Newton model predicts after re-balancing, and only the most
/// promising ones are balanced.
fn local_search(
    ctx: &mut Ctx<'_>,
    space: &SizeSpace<'_>,
    state: &mut SizeState,
    balanced: bool,
    max_passes: usize,
) -> Result<StopReason> {
    let tol = ctx.tol;
    for _ in 0..max_passes {
        let best = &state.best;
        if space.lower.is_some_and(|l| best.max - l <= tol * best.max) {
            return Ok(StopReason::Certified);
        }
        if ctx.exhausted() {
            return Ok(StopReason::Budget);
        }
        let upper = best.max;
        let b = bottleneck(best, &ctx.p_max, balanced);
        let candidates = moves(ctx, space, best, b, !balanced)?;
        let mut improved = false;
        if balanced {
            let log_p_max: Vec<f64> = ctx.p_max.iter().map(|p| p.ln()).collect();
            let u: Vec<f64> = state.best.p.iter().map(|p| p.ln()).collect();
            let mut screened: Vec<(f64, Vec<u32>)> = Vec::new();
            for n in candidates {
                if ctx.exhausted() {
                    break;
                }
                if !state.tried.insert(n.clone()) {
                    continue;
                }
                let point = ctx.evaluate(&state.best.p, &n)?;
                let y = ctx.coordinates(&point.est);
                let (t, _) = newton_step(&u, &y, &state.jacobian, &ctx.floor, &log_p_max, ctx.total.map(f64::ln));
                let predicted = t.min(point.max);
                if predicted < upper * (1.0 - tol) {
                    screened.push((predicted, n));
                }
            }
            screened.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (_, n) in screened.into_iter().take(SCREENED_BALANCES) {
                if ctx.exhausted() {
                    break;
                }
                let r = balance(
                    ctx,
                    &n,
                    &state.best.p.clone(),
                    Some(&state.jacobian.clone()),
                    CANDIDATE_BALANCE_EVALUATIONS,
                    false,
                )?;
                if r.point.max < upper * (1.0 - tol) {
                    (state.best, state.power_lower, state.jacobian) = (r.point, Some(r.lower), r.jacobian);
                    improved = true;
                    break;
                }
            }
        } else {
            for n in candidates {
                if ctx.exhausted() {
                    break;
                }
                if !state.tried.insert(n.clone()) {
                    continue;
                }
                let point = ctx.evaluate(&state.best.p.clone(), &n)?;
                if point.max < upper * (1.0 - tol) {
                    state.best = point;
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            return Ok(if ctx.exhausted() { StopReason::Budget } else { StopReason::LocalOptimum });
        }
    }
    Ok(StopReason::PassLimit)
}

/// Size selection, alone (`power` off: powers fixed at `P_max`) or jointly with power:
/// capability curves and their bound; every link at its best size; local search at
/// `P_max`; then, with power, the powers balanced at those sizes (never worse than
/// `P_max`, the balancing's start), a local search with re-balancing, and the winner's
/// spare power trimmed.
fn search_sizes(ctx: &mut Ctx<'_>, opts: &AllocationOptions, sizes: &[u32], p_start: &[f64]) -> Result<Searched> {
    let m = ctx.m;
    let (windows, full) = size_windows(opts, sizes, m);
    let start = opts.start.clone().unwrap_or_default();
    // A warm start with a size window (a trajectory step): no capability curves, the start's
    // sizes, one pass of neighbour moves.
    let warm = start.n_uav.clone().filter(|_| !full);
    let (curves, lower) = match warm {
        Some(_) => (vec![f64::NAN; m * sizes.len()], None),
        None => ctx.capability(sizes, &windows, full)?,
    };
    let space = SizeSpace { sizes, windows: &windows, curves: &curves, lower };
    let n0: Vec<u32> = warm.clone().unwrap_or_else(|| (0..m).map(|i| sizes[space.best_k(i)]).collect());
    let passes = if warm.is_some() { 1 } else { usize::MAX };
    let p_max = ctx.p_max.clone();
    let mut state = SizeState {
        best: ctx.evaluate(&p_max, &n0)?,
        power_lower: None,
        jacobian: minus_identity(m),
        tried: [n0.clone()].into_iter().collect(),
    };
    let mut stop = StopReason::LocalOptimum;
    if !(opts.power && warm.is_some()) {
        stop = local_search(ctx, &space, &mut state, false, passes)?;
    }
    // The scenario's own sizes, where allowed, are a second start (already evaluated as
    // `before`): where interference dominates, every link at its own best size can lead to a
    // worse local optimum than the sizes the scenario came with. The better end wins, so the
    // result is never worse than the scenario's own sizes.
    let own: Vec<u32> = ctx.antennas.iter().map(|&a| ctx.sc.n_uav[a]).collect();
    if warm.is_none() && own != n0 && own.iter().all(|n| sizes.contains(n)) && stop != StopReason::Certified {
        let mut alt = SizeState {
            best: ctx.evaluate(&p_max, &own)?,
            power_lower: None,
            jacobian: minus_identity(m),
            tried: state.tried.clone(),
        };
        alt.tried.insert(own);
        let alt_stop =
            if ctx.exhausted() { StopReason::Budget } else { local_search(ctx, &space, &mut alt, false, passes)? };
        if alt.best.max < state.best.max {
            (state, stop) = (alt, alt_stop);
        }
    }
    if opts.power {
        // the powers get an allowance of their own beyond the size search's budget, so that
        // joint is never starved into "size only"
        ctx.budget = ctx.budget.max(ctx.evaluations).saturating_add(POWER_EVALUATIONS);
        let n = state.best.n.clone();
        // from the warm start's powers if given, else from P_max (the size search's point)
        let r = balance(ctx, &n, p_start, start.jacobian.as_deref(), u32::MAX, false)?;
        if r.point.max <= state.best.max {
            (state.best, state.power_lower, state.jacobian) = (r.point, Some(r.lower), r.jacobian);
        }
        if stop != StopReason::Certified || !space.lower.is_some_and(|l| state.best.max - l <= ctx.tol * state.best.max)
        {
            state.tried.clear();
            state.tried.insert(state.best.n.clone());
            stop = local_search(ctx, &space, &mut state, true, BALANCED_PASSES)?;
        } else {
            stop = StopReason::Certified;
        }
        if ctx.least_power
            && ctx.sc.sigma_theta_deg > 0.0
            && state.power_lower.is_some_and(|l| state.best.max - l <= ctx.tol * state.best.max)
        {
            // the search balanced each candidate only until certified: trim the winner's spare
            // power, on an allowance of its own beyond the search budget
            let limit = ctx.budget.max(ctx.evaluations).saturating_add(TRIM_EVALUATIONS);
            let mut run = Run {
                points: vec![state.best.clone()],
                lower: state.power_lower.unwrap_or(0.0),
                jacobian: state.jacobian.clone(),
                stop: StopReason::Certified,
            };
            let n = state.best.n.clone();
            trim(ctx, &n, &mut run, limit)?;
            let r = finish_run(ctx, run);
            (state.best, state.power_lower) = (r.point, Some(r.lower));
        }
    }
    Ok(Searched {
        point: state.best,
        lower,
        power_lower: state.power_lower,
        jacobian: state.jacobian,
        stop,
        isolated: curves,
    })
}

/// Power and/or size allocation of one topology (see the module documentation).
pub fn allocate(sc: &Scenario, job: &Job, opts: &AllocationOptions) -> Result<Allocation> {
    allocate_with_cancel(sc, job, opts, &Cancel::never())
}

/// [`allocate`] with a [`Cancel`] token polled by every quadrature of the search: once it is
/// cancelled the allocation ends with [`CoreError::Cancelled`] within one quadrature chunk.
pub fn allocate_with_cancel(sc: &Scenario, job: &Job, opts: &AllocationOptions, cancel: &Cancel) -> Result<Allocation> {
    sc.validate()?;
    opts.validate()?;
    let m = job.topology.len();
    let antennas = job.antennas.clone().unwrap_or_else(|| (0..m).collect());
    check_antennas(&antennas, m, sc.m_u)?;
    let sizes = opts.size_set();
    let p_max: Vec<f64> = antennas.iter().map(|&a| sc.pt_w[a]).collect();
    check_options_for(opts, &sizes, m, &p_max)?;
    let links = LinkSet::new(sc, &job.topology, Some(&antennas), opts.quadrature.geometry)?;
    let floor: Vec<f64> = match links.nlos_noise_factor {
        None => links.budget.p_los.iter().map(|p| 1.0 - p).collect(),
        Some(_) => vec![0.0; m],
    };
    let mut ctx = Ctx {
        sc,
        job,
        antennas: antennas.clone(),
        m,
        qopts: opts.quadrature,
        p_max: p_max.clone(),
        total: opts.total_power_w,
        floor: floor.clone(),
        tol: opts.tol,
        least_power: opts.least_power,
        // `before` is one evaluation on top of the search's budget
        budget: opts.max_evaluations.saturating_add(1),
        evaluations: 0,
        link_evaluations: 0,
        unconverged: 0,
        history: Vec::new(),
        recent: Vec::new(),
        cancel,
    };
    let n_scenario: Vec<u32> = antennas.iter().map(|&a| sc.n_uav[a]).collect();
    let before = ctx.evaluate(&p_max, &n_scenario)?;
    let start = opts.start.clone().unwrap_or_default();
    let p_start = start.pt_w.clone().filter(|_| opts.power).unwrap_or_else(|| p_max.clone());

    let s = match (opts.power, opts.size) {
        (false, false) => Searched {
            point: before.clone(),
            lower: None,
            power_lower: None,
            jacobian: minus_identity(m),
            stop: StopReason::Fixed,
            isolated: Vec::new(),
        },
        (true, false) => {
            let b = balance(&mut ctx, &n_scenario, &p_start, start.jacobian.as_deref(), u32::MAX, true)?;
            let stop = if b.point.max - b.lower <= opts.tol * b.point.max { StopReason::Certified } else { b.stop };
            Searched {
                point: b.point,
                lower: Some(b.lower),
                power_lower: Some(b.lower),
                jacobian: b.jacobian,
                stop,
                isolated: Vec::new(),
            }
        }
        (_, true) => search_sizes(&mut ctx, opts, &sizes, &p_start)?,
    };
    // Without `least_power` only the max counts: should the tie-break (least power within tol / 2
    // of the best) pick a point a hair above the scenario's own, feasible point, the scenario's
    // own is the answer, so that such an allocation never reports a worse max than none.
    let mut s = s;
    let own_feasible = opts.total_power_w.is_none_or(|t| p_max.iter().sum::<f64>() <= t)
        && (!opts.size || before.n.iter().all(|n| sizes.contains(n)));
    if !opts.least_power && own_feasible && s.point.max > before.max {
        s.point = before.clone();
    }
    let certified = s.lower.is_some_and(|l| s.point.max - l <= opts.tol * s.point.max);
    Ok(Allocation {
        antennas,
        pt_w: s.point.p,
        n_uav: s.point.n,
        p_max_w: p_max,
        before: before.est,
        after: s.point.est,
        lower_bound: s.lower,
        power_lower_bound: s.power_lower,
        certified,
        stop: s.stop,
        evaluations: ctx.evaluations,
        link_evaluations: ctx.link_evaluations,
        unconverged_evaluations: ctx.unconverged,
        history: ctx.history,
        jacobian: s.jacobian,
        sizes,
        isolated: s.isolated,
        floor,
    })
}

/// Allocations of independent topologies, in parallel (each one deterministic, so the
/// results do not depend on the thread count).
pub fn allocate_batch(sc: &Scenario, jobs: &[Job], opts: &AllocationOptions) -> Result<Vec<Allocation>> {
    allocate_batch_with_cancel(sc, jobs, opts, &Cancel::never())
}

/// [`allocate_batch`] with a [`Cancel`] token (see [`allocate_with_cancel`]).
pub fn allocate_batch_with_cancel(
    sc: &Scenario,
    jobs: &[Job],
    opts: &AllocationOptions,
    cancel: &Cancel,
) -> Result<Vec<Allocation>> {
    let many = jobs.len() > 1;
    jobs.par_iter()
        .enumerate()
        .map(|(k, j)| allocate_with_cancel(sc, j, opts, cancel).map_err(|e| in_job(many, k, e)))
        .collect()
}

/// Like [`allocate_batch`], with options per job (e.g. each its own warm start).
pub fn allocate_each(sc: &Scenario, jobs: &[(Job, AllocationOptions)]) -> Result<Vec<Allocation>> {
    allocate_each_with_cancel(sc, jobs, &Cancel::never())
}

/// [`allocate_each`] with a [`Cancel`] token (see [`allocate_with_cancel`]).
pub fn allocate_each_with_cancel(
    sc: &Scenario,
    jobs: &[(Job, AllocationOptions)],
    cancel: &Cancel,
) -> Result<Vec<Allocation>> {
    let many = jobs.len() > 1;
    jobs.par_iter()
        .enumerate()
        .map(|(k, (j, o))| allocate_with_cancel(sc, j, o, cancel).map_err(|e| in_job(many, k, e)))
        .collect()
}

fn in_job(many: bool, k: usize, e: CoreError) -> CoreError {
    // a cancellation is not a job's failure: it stays `Cancelled` (Python: KeyboardInterrupt)
    if e == CoreError::Cancelled {
        return e;
    }
    if many {
        CoreError::Invalid(format!("job {k}: {e}"))
    } else {
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_antennas() -> Scenario {
        Scenario {
            m_u: 2,
            m_s_min: 1,
            m_d_max: 0,
            n_uav: vec![20; 2],
            n_sbs: vec![20; 2],
            pt_w: vec![0.01; 2],
            ..Scenario::default()
        }
    }

    fn job(uav: [f64; 3], sbs: Vec<[f64; 2]>) -> Job {
        Job { topology: Topology::new(uav, sbs).unwrap(), antennas: None }
    }

    fn power_only() -> AllocationOptions {
        AllocationOptions { size: false, ..AllocationOptions::new(Geometry::Exact3d) }
    }

    fn max_outage(sc: &Scenario, j: &Job, p: &[f64], n: &[u32], opts: &AllocationOptions) -> f64 {
        let s = Scenario { pt_w: p.to_vec(), n_uav: n.to_vec(), ..sc.clone() };
        outage_quadrature(&s, j, &opts.quadrature).unwrap().estimate.max().0
    }

    #[test]
    fn boundary_projection_meets_the_tightest_limit() {
        let log_p_max = [0.01f64.ln(), 0.02f64.ln()];
        let mut u = vec![0.001f64.ln(), 0.004f64.ln()];
        to_boundary(&mut u, &log_p_max, None);
        // ratios 0.1 and 0.2: scaled by 5, the second hits its limit
        assert!((u[1].exp() - 0.02).abs() < 1e-15 && (u[0].exp() - 0.005).abs() < 1e-15);
        let mut u = vec![0.001f64.ln(), 0.004f64.ln()];
        to_boundary(&mut u, &log_p_max, Some(0.01f64.ln()));
        assert!((u.iter().map(|v| v.exp()).sum::<f64>() - 0.01).abs() < 1e-15);
    }

    #[test]
    fn newton_step_solves_a_linear_balanced_system_exactly() {
        // with y = y0 + J du exactly, the step lands on the least common level whose powers
        // are feasible, one link at its limit
        let jac = vec![-1.3, 0.2, 0.1, -0.9];
        let (u, y) = (vec![0.0, 0.0], vec![-3.0, -2.0]);
        let (t, du) = newton_step(&u, &y, &jac, &[0.0, 0.0], &[0.0, 0.0], None);
        for i in 0..2 {
            let reached = y[i] + jac[i * 2] * du[0] + jac[i * 2 + 1] * du[1];
            assert!((reached - coordinate(t, 0.0)).abs() < 1e-9, "link {i}: {reached} vs {}", coordinate(t, 0.0));
        }
        assert!(du.iter().all(|d| *d <= 1e-9) && du.iter().any(|d| d.abs() < 1e-6), "{du:?}");
    }

    #[test]
    fn broyden_keeps_the_physical_signs() {
        let mut jac = minus_identity(2);
        broyden(&mut jac, &[0.1, 0.0], &[0.5, -0.3]);
        assert!(jac[0] <= -BETA_MIN && jac[3] <= -BETA_MIN && jac[1] >= 0.0 && jac[2] >= 0.0, "{jac:?}");
    }

    #[test]
    fn golden_section_finds_the_minimum_of_a_unimodal_curve() {
        let w: Vec<usize> = (0..25).collect();
        let argmin = |seen: &[(usize, f64)]| seen.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
        for best in [0usize, 3, 12, 24] {
            let seen = golden_section(&w, |k| Ok((k as f64 - best as f64).powi(2)), |v| *v).unwrap();
            assert_eq!(argmin(&seen), best);
            assert!(seen.len() <= 11, "{} evaluations", seen.len());
        }
        // a plateau of certain outage at small sizes: the search walks out of it
        let plateau = |k: usize| if k < 15 { 1.0 } else { 0.1 + 0.01 * (k as f64 - 18.0).abs() };
        let seen = golden_section(&w, |k| Ok(plateau(k)), |v| *v).unwrap();
        assert_eq!(argmin(&seen), 18);
    }

    #[test]
    fn one_link_alone_gets_full_power() {
        let sc = Scenario {
            m_u: 1,
            m_s_min: 1,
            m_d_max: 0,
            n_uav: vec![20],
            n_sbs: vec![20],
            pt_w: vec![0.01],
            ..Scenario::default()
        };
        let a = allocate(&sc, &job([75.0, 75.0, 60.0], vec![[95.0, 80.0]]), &power_only()).unwrap();
        assert_eq!(a.pt_w, vec![0.01]);
        assert!(a.certified && a.stop == StopReason::Certified);
    }

    #[test]
    fn power_beats_a_grid_and_its_bound_holds() {
        // the near SBS's side lobes hurt the far one: full power is 4 % off the optimum
        let sc = two_antennas();
        let j = job([75.0, 75.0, 80.0], vec![[75.0, 75.0], [85.0, 90.0]]);
        let opts = power_only();
        let a = allocate(&sc, &j, &opts).unwrap();
        let levels: Vec<f64> = (1..=16).map(|k| 0.01 * k as f64 / 16.0).collect();
        let mut grid = f64::INFINITY;
        for &p0 in &levels {
            for &p1 in &levels {
                grid = grid.min(max_outage(&sc, &j, &[p0, p1], &[20, 20], &opts));
            }
        }
        let got = a.after.estimate.max().0;
        assert!(a.before.estimate.max().0 > grid * 1.02, "the case must need power control");
        assert!(got <= grid * 1.01, "allocation {got} grid {grid}");
        assert!(a.lower_bound.unwrap() <= grid * (1.0 + 1e-3), "bound {:?} grid {grid}", a.lower_bound);
        assert_eq!(a.history.len() as u32, a.evaluations);
    }

    #[test]
    fn without_fluctuation_the_powers_meet_the_threshold_exactly() {
        let sc = Scenario { sigma_theta_deg: 0.0, ..two_antennas() };
        let j = job([75.0, 75.0, 60.0], vec![[70.0, 75.0], [82.0, 75.0]]);
        let a = allocate(&sc, &j, &power_only()).unwrap();
        let s = Scenario { pt_w: a.pt_w.clone(), ..sc.clone() };
        let links = LinkSet::new(&s, &j.topology, None, Geometry::Exact3d).unwrap();
        for v in links.sinr(&[0.0], &[0.0], true).unwrap() {
            assert!((v / sc.gamma_th() - 1.0).abs() < 1e-6, "SINR {v} threshold {}", sc.gamma_th());
        }
        let floor: f64 = links.budget.p_los.iter().map(|p| 1.0 - p).fold(0.0, f64::max);
        assert!((a.after.estimate.max().0 - floor).abs() < 1e-12);
    }

    #[test]
    fn options_are_validated_with_the_field_named() {
        let sc = two_antennas();
        let j = job([75.0, 75.0, 60.0], vec![[70.0, 75.0], [82.0, 75.0]]);
        let base = AllocationOptions::new(Geometry::Exact3d);
        let warm = |p: Vec<f64>| Some(WarmStart { pt_w: Some(p), ..WarmStart::default() });
        let cases: Vec<(AllocationOptions, &str)> = vec![
            (AllocationOptions { sizes: vec![], ..base.clone() }, "sizes"),
            (AllocationOptions { sizes: vec![8, 600], ..base.clone() }, "sizes"),
            (AllocationOptions { sizes: vec![0], ..base.clone() }, "sizes"),
            (AllocationOptions { total_power_w: Some(-1.0), ..base.clone() }, "total_power_w"),
            (AllocationOptions { tol: 0.0, ..base.clone() }, "tol"),
            (AllocationOptions { max_evaluations: 0, ..base.clone() }, "max_evaluations"),
            (AllocationOptions { start: warm(vec![0.02, 0.01]), ..base.clone() }, "start.pt_w[0]"),
        ];
        for (o, field) in cases {
            let msg = allocate(&sc, &j, &o).unwrap_err().to_string();
            assert!(msg.contains(field), "{msg}");
        }
    }
}
