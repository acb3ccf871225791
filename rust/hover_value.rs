//! The learned hover value's forward pass (`thzcore.hover_value`): the closed-form
//! features of a hover point and the pair and link networks, in f64.
//!
//! The Python module keeps the numpy version as the reference (the torch fit is tested
//! against it); this one exists because the pilot scores about 150 candidates and then
//! polishes the best few, and numpy's per-call overhead on those small (K, M, M) arrays
//! made one decision cost about 14 ms for 3.3 MFLOP. The formulas follow the numpy code
//! term by term (same sinc, same clips, same floors) so the two agree to round-off; the
//! sine is `trig::sin_medium` (libm's to 2 ulp, vectorised over a point's pairs).
//!
//! Points run in batches of `CHUNK`: their pair rows and link rows go through each layer
//! as blocks of `BLOCK` rows (one AVX2 vector per output column), with every output
//! summed in input order, so a point's values do not depend on the batch it falls in.

use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::error::{ensure_finite, CoreError, Result};
use crate::simd::dispatched;
use crate::trig::sin_medium;

/// Scale and clip of the panel-frame coordinates of another SBS (pair features 0, 1).
const PAIR_SCALE: f64 = 10.0;
const PAIR_CLIP: f64 = 4.0;
/// Floor of the array factor before its log10 (pair feature 3).
const GAIN_FLOOR: f64 = 1e-8;
/// A link's own features and a pair's features.
pub const OWN_FEATURES: usize = 6;
pub const PAIR_FEATURES: usize = 4;
/// Below this horizontal component the SBS is straight below the UAV and the panel
/// frame takes x' = e_x (as the core's geometry does).
const BELOW: f64 = 1e-9;

/// The scenario's closed forms the features need (`thzcore.hover_value.SnrModel`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnrModel {
    /// `log c0`, the boresight SNR at 1 m without absorption.
    pub log_c0: f64,
    /// Molecular absorption coefficient, 1/m.
    pub k_abs: f64,
    /// The LoS law's constants.
    pub los_a: f64,
    pub los_b: f64,
    /// UAV array size (elements per axis).
    pub n_uav: u32,
}

/// One dense layer `y = W x + b`. The weight is stored transposed, (in, out) row-major,
/// so that the inner loop runs over independent outputs (vectorised, no add chain): a
/// row-by-row dot product was latency-bound and cost most of a decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    transposed: Vec<f64>,
    bias: Vec<f64>,
    inputs: usize,
}

impl Dense {
    /// A layer from a row-major `(out, in)` weight and its bias; `field` names it in errors.
    pub fn new(field: &str, weight: Vec<f64>, shape: (usize, usize), bias: Vec<f64>) -> Result<Self> {
        let (out, inputs) = shape;
        if out == 0 || inputs == 0 || weight.len() != out * inputs {
            return Err(CoreError::shape(
                &format!("{field}.weight"),
                format!("({out}, {inputs})"),
                "(out, in) with out, in >= 1",
            ));
        }
        if bias.len() != out {
            return Err(CoreError::shape(&format!("{field}.bias"), format!("({},)", bias.len()), &format!("({out},)")));
        }
        ensure_finite(&format!("{field}.weight"), &weight)?;
        ensure_finite(&format!("{field}.bias"), &bias)?;
        let mut transposed = vec![0.0; out * inputs];
        for (o, row) in weight.chunks_exact(inputs).enumerate() {
            for (i, w) in row.iter().enumerate() {
                transposed[i * out + o] = *w;
            }
        }
        Ok(Dense { transposed, bias, inputs })
    }

    pub fn outputs(&self) -> usize {
        self.bias.len()
    }

    /// `out = x W^T + b` for the row blocks of `x`, then ReLU when `relu`. A block is
    /// `BLOCK` rows stored column by column (`[column][row]`, see [`at`]), `inputs` columns
    /// in `x`, `outputs` in `out`: the rows of a block fill the lanes of one vector, and
    /// each weight is loaded once per block. Every output sums its terms in input order
    /// from 0, then adds the bias: the same bits as one row at a time.
    #[inline(always)]
    fn apply_blocks(&self, x: &[f64], out: &mut [f64], relu: bool) {
        let n = self.outputs();
        let wide = n - n % BLOCK_OUTPUTS;
        for (xb, ob) in x.chunks_exact(self.inputs * BLOCK).zip(out.chunks_exact_mut(n * BLOCK)) {
            for o0 in (0..wide).step_by(BLOCK_OUTPUTS) {
                self.block::<BLOCK_OUTPUTS>(xb, o0, ob, relu);
            }
            for o0 in wide..n {
                self.block::<1>(xb, o0, ob, relu);
            }
        }
    }

    /// Outputs `o0..o0 + O` of one block of [`Self::apply_blocks`].
    #[inline(always)]
    fn block<const O: usize>(&self, xb: &[f64], o0: usize, ob: &mut [f64], relu: bool) {
        let mut acc = [[0.0; BLOCK]; O];
        for (column, xv) in self.transposed.chunks_exact(self.outputs()).zip(xb.chunks_exact(BLOCK)) {
            for (a, w) in acc.iter_mut().zip(&column[o0..o0 + O]) {
                for (a, x) in a.iter_mut().zip(xv) {
                    *a += w * x;
                }
            }
        }
        for ((a, b), dst) in acc.iter().zip(&self.bias[o0..o0 + O]).zip(ob[o0 * BLOCK..].chunks_exact_mut(BLOCK)) {
            for (d, a) in dst.iter_mut().zip(a) {
                let y = a + b;
                *d = if relu { y.max(0.0) } else { y };
            }
        }
    }
}

/// The value network: `pair` layers (ReLU after each) summed over the other links, then
/// `link` layers (ReLU between, one linear output: the link's predicted `log P_out`).
#[derive(Debug, Clone, PartialEq)]
pub struct HoverValue {
    pub snr: SnrModel,
    pair: Vec<Dense>,
    link: Vec<Dense>,
}

/// numpy's normalised sinc, `sin(pi x) / (pi x)`, 1 at 0 (a select, not a branch, so the
/// pair loop vectorises; `sin_medium` is libm's sine to an ulp or two).
#[inline(always)]
fn sinc(x: f64) -> f64 {
    let y = PI * x;
    let v = sin_medium(y) / y;
    if x == 0.0 {
        1.0
    } else {
        v
    }
}

/// `D_N(pi c) = sinc(N c / 2) / sinc(c / 2)`, as the numpy reference writes it, and the
/// side-lobe envelope `min(1, 1 / (N sin(pi c / 2))^2)`, which shares `sin(pi c / 2)`.
#[inline(always)]
fn dirichlet_and_envelope(n: f64, c: f64) -> (f64, f64) {
    let half = PI * (c / 2.0);
    let sin_half = sin_medium(half);
    let denominator = if c == 0.0 { 1.0 } else { sin_half / half };
    let s = n * sin_half;
    (sinc(n * c / 2.0) / denominator, 1.0 / (s * s).max(1.0))
}

/// `log(1 + exp(x))` without overflow (numpy's `logaddexp(0, x)`).
#[inline(always)]
fn softplus(x: f64) -> f64 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

/// Points whose features and layers are computed as one batch: the layers then run as
/// (rows x in) by (in x out) products whose weights stay in registers across rows, and
/// the buffers of a batch (a few tens of kB for 6 SBSs) stay in the L1/L2 cache.
const CHUNK: usize = 8;

/// Rows of a block of [`Dense::apply_blocks`] (the lanes of an AVX2 vector), and the
/// outputs computed together (eight accumulators in registers).
const BLOCK: usize = 4;
const BLOCK_OUTPUTS: usize = 8;

/// Where element (`row`, `column`) of a matrix `width` columns wide lies in the block
/// layout: blocks of `BLOCK` rows, each stored column by column.
#[inline(always)]
fn at(row: usize, column: usize, width: usize) -> usize {
    ((row / BLOCK) * width + column) * BLOCK + row % BLOCK
}

/// Row blocks holding `rows` rows.
fn blocks(rows: usize) -> usize {
    rows.div_ceil(BLOCK)
}

/// Work buffers of one batch of points (`CHUNK` at most), reused across batches.
struct Workspace {
    m: usize,
    length: Vec<f64>,
    unit: Vec<[f64; 3]>,
    frame_x: Vec<[f64; 3]>,
    frame_y: Vec<[f64; 3]>,
    /// `acos` of the angle between links i < j in units of 10 degrees (symmetric: the dot
    /// product of two unit vectors is the same bits either way round).
    angle: Vec<f64>,
    /// One point's panel-frame coordinates of the pairs (rows (i, j != i)), their array
    /// factors and side-lobe envelopes.
    cx: Vec<f64>,
    cy: Vec<f64>,
    gain: Vec<f64>,
    envelope: Vec<f64>,
    /// One point's own features (M) and pair features (rows (i, j != i)).
    own: Vec<[f64; OWN_FEATURES]>,
    pair: Vec<[f64; PAIR_FEATURES]>,
    /// Pair features of the batch, rows (point, i, j != i), in the block layout.
    pair_rows: Vec<f64>,
    /// Link inputs of the batch, rows (point, i): the own features, then the pair layers'
    /// sum over j; block layout.
    link_rows: Vec<f64>,
    hidden: [Vec<f64>; 2],
    link_out: Vec<f64>,
}

/// `layers` applied in turn to the row blocks of `input` (ReLU after each, the last one
/// too when `relu_last`), ping-ponging between the buffers `a` and `b`; the output blocks.
#[inline(always)]
fn forward_blocks<'a>(
    layers: &[Dense],
    input: &[f64],
    blocks: usize,
    a: &'a mut [f64],
    b: &'a mut [f64],
    relu_last: bool,
) -> &'a [f64] {
    let last = layers.len() - 1;
    let size = |width: usize| blocks * BLOCK * width;
    layers[0].apply_blocks(input, &mut a[..size(layers[0].outputs())], relu_last || last > 0);
    let mut in_a = true;
    for (k, layer) in layers.iter().enumerate().skip(1) {
        let relu = relu_last || k < last;
        let n = size(layer.outputs());
        if in_a {
            layer.apply_blocks(&a[..size(layer.inputs)], &mut b[..n], relu);
        } else {
            layer.apply_blocks(&b[..size(layer.inputs)], &mut a[..n], relu);
        }
        in_a = !in_a;
    }
    let n = size(layers[last].outputs());
    if in_a {
        &a[..n]
    } else {
        &b[..n]
    }
}

#[inline(always)]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl HoverValue {
    /// Checks that the layers chain: pair layers take 4 inputs, the first link layer
    /// takes 6 own features plus the last pair layer's width, the last link layer has one output.
    pub fn new(snr: SnrModel, pair: Vec<Dense>, link: Vec<Dense>) -> Result<Self> {
        for (field, v) in [("log_c0", snr.log_c0), ("k_abs", snr.k_abs), ("los_b", snr.los_b)] {
            if !v.is_finite() {
                return Err(CoreError::out_of_range(field, v, "a finite number"));
            }
        }
        if !(snr.los_a.is_finite() && snr.los_a > 0.0) {
            return Err(CoreError::out_of_range("los_a", snr.los_a, "(0, inf)"));
        }
        if snr.n_uav == 0 || snr.n_uav > crate::antenna::MAX_ELEMENTS {
            return Err(CoreError::out_of_range(
                "n_uav",
                snr.n_uav,
                &format!("an integer in [1, {}]", crate::antenna::MAX_ELEMENTS),
            ));
        }
        let mut width = PAIR_FEATURES;
        for (k, layer) in pair.iter().enumerate() {
            if layer.inputs != width {
                return Err(CoreError::shape(
                    &format!("pair[{k}].weight"),
                    format!("({}, {})", layer.outputs(), layer.inputs),
                    &format!("(out, {width}): the previous layer's width"),
                ));
            }
            width = layer.outputs();
        }
        let mut width = OWN_FEATURES + pair.last().map_or(0, Dense::outputs);
        if link.is_empty() {
            return Err(CoreError::shape("link", "(0,) layers", "at least one layer"));
        }
        for (k, layer) in link.iter().enumerate() {
            if layer.inputs != width {
                return Err(CoreError::shape(
                    &format!("link[{k}].weight"),
                    format!("({}, {})", layer.outputs(), layer.inputs),
                    &format!("(out, {width}): the own features plus the pair width, then the previous layer's"),
                ));
            }
            width = layer.outputs();
        }
        if width != 1 {
            return Err(CoreError::shape(
                &format!("link[{}].weight", link.len() - 1),
                format!("({width}, ..)"),
                "(1, in): one output",
            ));
        }
        Ok(HoverValue { snr, pair, link })
    }

    fn link_inputs(&self) -> usize {
        OWN_FEATURES + self.pair.last().map_or(0, Dense::outputs)
    }

    fn workspace(&self, m: usize) -> Workspace {
        let widest = self.pair.iter().chain(&self.link).map(Dense::outputs).max().unwrap_or(1).max(PAIR_FEATURES);
        let link_rows = blocks(CHUNK * m) * BLOCK;
        let pair_rows = m.saturating_sub(1) * link_rows;
        Workspace {
            m,
            length: vec![0.0; m],
            unit: vec![[0.0; 3]; m],
            frame_x: vec![[0.0; 3]; m],
            frame_y: vec![[0.0; 3]; m],
            angle: vec![0.0; m * m],
            cx: vec![0.0; m * m.saturating_sub(1)],
            cy: vec![0.0; m * m.saturating_sub(1)],
            gain: vec![0.0; m * m.saturating_sub(1)],
            envelope: vec![0.0; m * m.saturating_sub(1)],
            own: vec![[0.0; OWN_FEATURES]; m],
            pair: vec![[0.0; PAIR_FEATURES]; m * m.saturating_sub(1)],
            pair_rows: vec![0.0; pair_rows * PAIR_FEATURES],
            link_rows: vec![0.0; link_rows * self.link_inputs()],
            hidden: [vec![0.0; pair_rows.max(link_rows) * widest], vec![0.0; pair_rows.max(link_rows) * widest]],
            link_out: vec![0.0; link_rows],
        }
    }

    /// The own features (M rows of 6, into `s.own`) and the pair features (M (M - 1) rows
    /// of 4, into `s.pair`, rows (i, j != i): S_i in antenna j's frame) of the hover point
    /// `p` for the SBSs `sbs`.
    #[inline(always)]
    fn features(&self, p: &[f64; 3], sbs: &[[f64; 2]], s: &mut Workspace) {
        let m = sbs.len();
        let n = f64::from(self.snr.n_uav);
        let log_los_a = self.snr.los_a.ln();
        for (i, q) in sbs.iter().enumerate() {
            let d = [q[0] - p[0], q[1] - p[1], -p[2]];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let u = [d[0] / l, d[1] / l, d[2] / l];
            let horiz = (u[0] * u[0] + u[1] * u[1]).sqrt();
            // x' = normalize(e_z x u) = (-u_y, u_x, 0) / |.|, y' = u x x'
            let xp = if horiz < BELOW { [1.0, 0.0, 0.0] } else { [-u[1] / horiz, u[0] / horiz, 0.0] };
            let yp = [u[1] * xp[2] - u[2] * xp[1], u[2] * xp[0] - u[0] * xp[2], u[0] * xp[1] - u[1] * xp[0]];
            s.length[i] = l;
            s.unit[i] = u;
            s.frame_x[i] = xp;
            s.frame_y[i] = yp;
        }
        for i in 0..m {
            for j in i + 1..m {
                let cos = dot(&s.unit[i], &s.unit[j]).clamp(-1.0, 1.0);
                s.angle[i * m + j] = cos.acos() * (18.0 / PI);
            }
        }
        // the diagonal (j = i) is neither a pair nor interference; rows (i, j != i)
        let mut row = 0;
        for i in 0..m {
            for j in (0..m).filter(|&j| j != i) {
                s.cx[row] = dot(&s.unit[i], &s.frame_x[j]);
                s.cy[row] = dot(&s.unit[i], &s.frame_y[j]);
                row += 1;
            }
        }
        // the array factors of every pair in one branch-free loop (vectorised)
        for (((cx, cy), gain), env) in s.cx.iter().zip(&s.cy).zip(&mut s.gain).zip(&mut s.envelope) {
            let (dx, ex) = dirichlet_and_envelope(n, *cx);
            let (dy, ey) = dirichlet_and_envelope(n, *cy);
            let d = dx * dy;
            *gain = d * d;
            *env = ex * ey;
        }
        let mut row = 0;
        for i in 0..m {
            let (mut interference, mut side_lobes) = (0.0, 0.0);
            for j in (0..m).filter(|&j| j != i) {
                let (cx, cy, gain) = (s.cx[row], s.cy[row], s.gain[row]);
                interference += gain;
                side_lobes += s.envelope[row];
                let f = &mut s.pair[row];
                f[0] = (PAIR_SCALE * cx).clamp(-PAIR_CLIP, PAIR_CLIP);
                f[1] = (PAIR_SCALE * cy).clamp(-PAIR_CLIP, PAIR_CLIP);
                f[2] = s.angle[i.min(j) * m + i.max(j)];
                f[3] = gain.max(GAIN_FLOOR).log10() / 8.0;
                row += 1;
            }
            let l = s.length[i];
            let elevation = (p[2] / l).clamp(-1.0, 1.0).asin();
            let log_snr = self.snr.log_c0 - 2.0 * l.ln() - self.snr.k_abs * l;
            let noise = (-log_snr).exp();
            let t = log_los_a - self.snr.los_b * (elevation * (180.0 / PI) - self.snr.los_a);
            let own = &mut s.own[i];
            own[0] = (l / 100.0).ln();
            own[1] = elevation;
            own[2] = -softplus(-t) / 5.0; // log(1 - P_LoS)
            own[3] = log_snr / 10.0;
            own[4] = -(interference + noise).ln() / 10.0;
            own[5] = -(side_lobes + noise).ln() / 10.0;
        }
    }

    /// Predicted `log P_out,i` of each link at the points of one batch (at most `CHUNK`)
    /// into `s.link_out` (rows (point, i)).
    #[inline(always)]
    fn per_link_batch(&self, points: &[[f64; 3]], sbs: &[[f64; 2]], s: &mut Workspace) {
        let m = s.m;
        let width = self.link_inputs();
        // link rows (point, i); pair rows (j != i, then the link), so that one block of
        // pair rows holds the same j-th other link of four links and the sum over j adds
        // whole blocks (in the order j = 0, 1, ..., as one link at a time would)
        let links = blocks(points.len() * m) * BLOCK;
        for (c, p) in points.iter().enumerate() {
            self.features(p, sbs, s);
            for (i, own) in s.own.iter().enumerate() {
                for (f, v) in own.iter().enumerate() {
                    s.link_rows[at(c * m + i, f, width)] = *v;
                }
            }
            for (r, pair) in s.pair.iter().enumerate() {
                let (i, jj) = (r / (m - 1), r % (m - 1));
                for (f, v) in pair.iter().enumerate() {
                    s.pair_rows[at(jj * links + c * m + i, f, PAIR_FEATURES)] = *v;
                }
            }
        }
        let [a, b] = &mut s.hidden;
        if !self.pair.is_empty() {
            let n = (m - 1) * links / BLOCK;
            let h = forward_blocks(&self.pair, &s.pair_rows[..n * BLOCK * PAIR_FEATURES], n, a, b, true);
            let pw = width - OWN_FEATURES;
            for first in (0..links).step_by(BLOCK) {
                for o in 0..pw {
                    let mut acc = [0.0; BLOCK];
                    for jj in 0..m - 1 {
                        for (acc, v) in acc.iter_mut().zip(&h[at(jj * links + first, o, pw)..][..BLOCK]) {
                            *acc += v;
                        }
                    }
                    s.link_rows[at(first, OWN_FEATURES + o, width)..][..BLOCK].copy_from_slice(&acc);
                }
            }
        }
        let rows = points.len() * m;
        let n = blocks(rows);
        let out = forward_blocks(&self.link, &s.link_rows[..n * BLOCK * width], n, a, b, false);
        // one output column: the block layout is the row order
        s.link_out[..rows].copy_from_slice(&out[..rows]);
    }

    /// Predicted `log P_out,i` (K x M, row-major) at `points` for the SBSs `sbs`.
    pub fn per_link(&self, points: &[[f64; 3]], sbs: &[[f64; 2]]) -> Result<Vec<f64>> {
        check(points, sbs)?;
        let mut s = self.workspace_checked(sbs.len())?;
        let mut out = crate::memory::try_filled("points", points.len() * sbs.len(), 0.0)?;
        evaluate(self, points, sbs, &mut s, &mut out, false);
        Ok(out)
    }

    /// Predicted `log max_i P_out,i` (K): the max over the links of [`Self::per_link`].
    pub fn network(&self, points: &[[f64; 3]], sbs: &[[f64; 2]]) -> Result<Vec<f64>> {
        check(points, sbs)?;
        let mut s = self.workspace_checked(sbs.len())?;
        let mut out = crate::memory::try_filled("points", points.len(), 0.0)?;
        evaluate(self, points, sbs, &mut s, &mut out, true);
        Ok(out)
    }

    /// Buffers for many network calls of this value on one topology's SBSs (the
    /// decision's; `sbs` checked once here and kept).
    pub(crate) fn scorer(&self, sbs: &[[f64; 2]]) -> Result<Scorer> {
        check(&[], sbs)?;
        let work = self.workspace_checked(sbs.len())?;
        Ok(Scorer { sbs: sbs.to_vec(), work, spare: None, spare_out: Vec::new() })
    }

    fn workspace_checked(&self, m: usize) -> Result<Workspace> {
        let widest = self.pair.iter().chain(&self.link).map(Dense::outputs).max().unwrap_or(1);
        let bytes = 8.0 * (CHUNK * m * m * (PAIR_FEATURES + 2 * widest)) as f64;
        crate::memory::check("sbs", format!("({m}, 2)"), bytes)?;
        Ok(self.workspace(m))
    }
}

/// [`HoverValue::network`] for one topology's SBSs, reusing its buffers across calls. It
/// owns no value: every call takes the one it was made by ([`HoverValue::scorer`]).
pub(crate) struct Scorer {
    sbs: Vec<[f64; 2]>,
    work: Workspace,
    /// The second thread's buffers and values when a call is shared by two threads.
    spare: Option<Workspace>,
    spare_out: Vec<f64>,
}

/// Fewest points a [`Scorer::network`] call shares between two threads: below that
/// `rayon::join`'s hand-over costs more than it saves.
const SPLIT_POINTS: usize = 4 * CHUNK;

impl Scorer {
    /// The network values of `value` (the one that made this scorer) at `points` into
    /// `out` (K). The points must be finite and above the ground (the decision's are:
    /// clipped to a box above it). On a pool of two or more threads a long call is shared
    /// by two threads batch by batch, each taking the next batch when it is free: a thread
    /// that starts late (the machine is busy) takes fewer, and the call never waits for it
    /// beyond the batch it holds. A point's value does not depend on the batch it falls in
    /// or the thread that computes it, so the bits are the same whatever the thread count.
    pub(crate) fn network(&mut self, value: &HoverValue, points: &[[f64; 3]], out: &mut [f64]) {
        let sbs = &self.sbs[..];
        let out = &mut out[..points.len()];
        if points.len() < SPLIT_POINTS || rayon::current_num_threads() < 2 {
            evaluate(value, points, sbs, &mut self.work, out, true);
            return;
        }
        let batches = points.len().div_ceil(CHUNK);
        let next = AtomicUsize::new(0);
        // each thread takes the next batch until none is left; the batches it computed
        let take = |work: &mut Workspace, out: &mut [f64]| -> Vec<usize> {
            let mut mine = Vec::with_capacity(batches);
            loop {
                let b = next.fetch_add(1, Ordering::Relaxed);
                if b >= batches {
                    return mine;
                }
                let rows = b * CHUNK..((b + 1) * CHUNK).min(points.len());
                evaluate(value, &points[rows.clone()], sbs, work, &mut out[rows], true);
                mine.push(b);
            }
        };
        let spare = self.spare.get_or_insert_with(|| value.workspace(sbs.len()));
        self.spare_out.resize(points.len(), 0.0);
        let (work, spare_out) = (&mut self.work, &mut self.spare_out[..points.len()]);
        let (_, theirs) = rayon::join(|| take(work, out), || take(spare, spare_out));
        for b in theirs {
            let rows = b * CHUNK..((b + 1) * CHUNK).min(points.len());
            out[rows.clone()].copy_from_slice(&spare_out[rows]);
        }
    }
}

dispatched! {
    /// Every point's per-link values into `out` (K x M), or their max (K) when `max`, in
    /// batches of `CHUNK` points. The vector unit is chosen at run time (`crate::simd`);
    /// the sums are never reassociated or fused, and every row of a batch is computed as
    /// if alone, so every variant and every batch size computes the same bits.
    fn evaluate(
        value: &HoverValue,
        points: &[[f64; 3]],
        sbs: &[[f64; 2]],
        s: &mut Workspace,
        out: &mut [f64],
        max: bool,
    ) {
        let m = sbs.len();
        for (k, batch) in points.chunks(CHUNK).enumerate() {
            value.per_link_batch(batch, sbs, s);
            let links = &s.link_out[..batch.len() * m];
            if max {
                for (o, point) in out[k * CHUNK..][..batch.len()].iter_mut().zip(links.chunks_exact(m)) {
                    *o = point.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                }
            } else {
                out[k * CHUNK * m..][..batch.len() * m].copy_from_slice(links);
            }
        }
    }
}

/// Finite points strictly above the ground (the link length must not vanish) and at
/// least one finite SBS.
fn check(points: &[[f64; 3]], sbs: &[[f64; 2]]) -> Result<()> {
    if sbs.is_empty() {
        return Err(CoreError::shape("sbs", "(0, 2)", "(M, 2) with M >= 1"));
    }
    ensure_finite("points", points.as_flattened())?;
    ensure_finite("sbs", sbs.as_flattened())?;
    if let Some(p) = points.iter().find(|p| p[2] <= 0.0) {
        return Err(CoreError::out_of_range("points[:, 2] (altitude, m)", p[2], "(0, inf): above the ground"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snr() -> SnrModel {
        SnrModel { log_c0: 30.0, k_abs: 0.002, los_a: 9.6, los_b: 0.16, n_uav: 8 }
    }

    fn layer(out: usize, inputs: usize, seed: u64) -> Dense {
        // a small deterministic pseudo-random layer (no rng needed for shape tests)
        let w = (0..out * inputs).map(|k| ((k as u64 * 2654435761 + seed) % 1000) as f64 / 1000.0 - 0.5).collect();
        let b = (0..out).map(|k| (k as f64 + seed as f64) * 0.01).collect();
        Dense::new("layer", w, (out, inputs), b).unwrap()
    }

    #[test]
    fn layers_that_do_not_chain_are_refused_naming_the_layer() {
        let e = HoverValue::new(snr(), vec![layer(16, 4, 1)], vec![layer(1, 21, 2)]).unwrap_err();
        assert!(e.to_string().contains("link[0].weight"), "{e}");
        let e = HoverValue::new(snr(), vec![layer(16, 3, 1)], vec![layer(1, 22, 2)]).unwrap_err();
        assert!(e.to_string().contains("pair[0].weight"), "{e}");
        let e = HoverValue::new(snr(), vec![layer(16, 4, 1)], vec![layer(2, 22, 2)]).unwrap_err();
        assert!(e.to_string().contains("one output"), "{e}");
        assert!(HoverValue::new(snr(), vec![layer(16, 4, 1)], vec![layer(1, 22, 2)]).is_ok());
    }

    #[test]
    fn network_is_the_max_of_per_link_and_one_link_sees_no_interference() {
        let v = HoverValue::new(snr(), vec![layer(16, 4, 1), layer(16, 16, 3)], vec![layer(8, 22, 2), layer(1, 8, 5)])
            .unwrap();
        let pts = [[10.0, 20.0, 50.0], [0.0, 0.0, 30.0]];
        let sbs = [[0.0, 0.0], [40.0, 10.0], [25.0, 70.0]];
        let per = v.per_link(&pts, &sbs).unwrap();
        let net = v.network(&pts, &sbs).unwrap();
        for k in 0..2 {
            assert_eq!(net[k], per[k * 3..k * 3 + 3].iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
        // one link: SINR without fluctuation is the SNR (no other antenna)
        let mut s = v.workspace(1);
        v.features(&pts[0], &sbs[..1], &mut s);
        let own = s.own[0];
        assert!((own[4] - own[3]).abs() < 1e-15 && (own[5] - own[3]).abs() < 1e-15);
    }

    #[test]
    fn a_scorer_split_across_threads_gives_the_bits_of_one_thread() {
        let v = HoverValue::new(snr(), vec![layer(16, 4, 1), layer(16, 16, 3)], vec![layer(8, 22, 2), layer(1, 8, 5)])
            .unwrap();
        let sbs = [[0.0, 0.0], [40.0, 10.0], [25.0, 70.0], [90.0, 120.0]];
        // 77 points: ten batches, the last one partial
        let pts: Vec<[f64; 3]> =
            (0..77).map(|k| [1.9 * k as f64, (k * 37 % 150) as f64, 30.0 + (k * 11 % 90) as f64]).collect();
        let alone = v.network(&pts, &sbs).unwrap();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut out = vec![f64::NAN; pts.len()];
            pool.install(|| {
                let mut scorer = v.scorer(&sbs).unwrap();
                // which thread takes which batch varies from call to call: many calls
                for _ in 0..50 {
                    out.fill(f64::NAN);
                    scorer.network(&v, &pts, &mut out);
                    let same = out.iter().zip(&alone).all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{threads} threads differ from one");
                }
                // a second, shorter call on the same buffers
                scorer.network(&v, &pts[5..60], &mut out[5..60]);
            });
            let same = out.iter().zip(&alone).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{threads} threads differ from one");
        }
    }

    #[test]
    fn bad_points_are_refused_naming_the_field() {
        let v = HoverValue::new(snr(), vec![], vec![layer(1, 6, 2)]).unwrap();
        let sbs = [[0.0, 0.0]];
        assert!(v.network(&[[0.0, 0.0, 0.0]], &sbs).unwrap_err().to_string().contains("altitude"));
        assert!(v.network(&[[f64::NAN, 0.0, 1.0]], &sbs).unwrap_err().to_string().contains("points"));
        assert!(v.network(&[[0.0, 0.0, 1.0]], &[]).unwrap_err().to_string().contains("sbs"));
        assert!(v.network(&[[0.0, 0.0, 1.0]], &[[f64::INFINITY, 0.0]]).unwrap_err().to_string().contains("sbs"));
    }
}
