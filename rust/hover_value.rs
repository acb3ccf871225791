//! The learned hover value's forward pass (`thzcore.hover_value`): the closed-form
//! features of a hover point and the pair and link networks, in f64.
//!
//! The Python module keeps the numpy version as the reference (the torch fit is tested
//! against it); this one exists because the pilot scores about 150 candidates and then
//! polishes the best few, and numpy's per-call overhead on those small (K, M, M) arrays
//! made one decision cost about 14 ms for 3.3 MFLOP. The formulas follow the numpy code
//! term by term (same sinc, same clips, same floors) so the two agree to round-off.

use std::f64::consts::PI;

use crate::error::{ensure_finite, CoreError, Result};
use crate::simd::dispatched;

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

    /// `out = W x + b`, then ReLU when `relu` (each output sums its terms in input order,
    /// then adds the bias). The usual widths get a fixed-size accumulator that stays in
    /// registers; through memory, each input's update waited on the previous store.
    #[inline(always)]
    fn apply(&self, x: &[f64], out: &mut [f64], relu: bool) {
        match self.bias.len() {
            16 => self.apply_fixed::<16>(x, out, relu),
            32 => self.apply_fixed::<32>(x, out, relu),
            n => {
                out.iter_mut().for_each(|o| *o = 0.0);
                for (column, v) in self.transposed.chunks_exact(n).zip(x) {
                    for (o, w) in out.iter_mut().zip(column) {
                        *o += w * v;
                    }
                }
                for (o, b) in out.iter_mut().zip(&self.bias) {
                    let y = *o + b;
                    *o = if relu { y.max(0.0) } else { y };
                }
            }
        }
    }

    #[inline(always)]
    fn apply_fixed<const N: usize>(&self, x: &[f64], out: &mut [f64], relu: bool) {
        let mut acc = [0.0; N];
        for (column, v) in self.transposed.chunks_exact(N).zip(x) {
            for (a, w) in acc.iter_mut().zip(column) {
                *a += w * v;
            }
        }
        for ((o, a), b) in out.iter_mut().zip(&acc).zip(&self.bias) {
            let y = a + b;
            *o = if relu { y.max(0.0) } else { y };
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

/// numpy's normalised sinc, `sin(pi x) / (pi x)`, 1 at 0.
#[inline(always)]
fn sinc(x: f64) -> f64 {
    if x == 0.0 {
        return 1.0;
    }
    let y = PI * x;
    y.sin() / y
}

/// `D_N(pi c) = sinc(N c / 2) / sinc(c / 2)`, as the numpy reference writes it, and the
/// side-lobe envelope `min(1, 1 / (N sin(pi c / 2))^2)`, which shares `sin(pi c / 2)`.
#[inline(always)]
fn dirichlet_and_envelope(n: f64, c: f64) -> (f64, f64) {
    let half = PI * (c / 2.0);
    let sin_half = half.sin();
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

/// Per-link and per-pair features of one hover point (`features` in the Python module).
struct Scratch {
    length: Vec<f64>,
    unit: Vec<[f64; 3]>,
    frame_x: Vec<[f64; 3]>,
    frame_y: Vec<[f64; 3]>,
    own: Vec<f64>,
    pair: Vec<f64>,
    hidden: [Vec<f64>; 2],
    summed: Vec<f64>,
    link_in: Vec<f64>,
}

/// `layers` applied in turn to `input` (ReLU after each, the last one too when
/// `relu_last`), ping-ponging between the buffers `a` and `b`; the output slice.
#[inline(always)]
fn forward<'a>(layers: &[Dense], input: &[f64], a: &'a mut [f64], b: &'a mut [f64], relu_last: bool) -> &'a [f64] {
    let last = layers.len() - 1;
    layers[0].apply(input, &mut a[..layers[0].outputs()], relu_last || last > 0);
    let mut in_a = true;
    for (k, layer) in layers.iter().enumerate().skip(1) {
        let relu = relu_last || k < last;
        if in_a {
            layer.apply(&a[..layer.inputs], &mut b[..layer.outputs()], relu);
        } else {
            layer.apply(&b[..layer.inputs], &mut a[..layer.outputs()], relu);
        }
        in_a = !in_a;
    }
    let width = layers[last].outputs();
    if in_a {
        &a[..width]
    } else {
        &b[..width]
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

    fn scratch(&self, m: usize) -> Scratch {
        let widest = self.pair.iter().chain(&self.link).map(Dense::outputs).max().unwrap_or(1).max(PAIR_FEATURES);
        let pair_out = self.pair.last().map_or(0, Dense::outputs);
        Scratch {
            length: vec![0.0; m],
            unit: vec![[0.0; 3]; m],
            frame_x: vec![[0.0; 3]; m],
            frame_y: vec![[0.0; 3]; m],
            own: vec![0.0; m * OWN_FEATURES],
            pair: vec![0.0; m * m * PAIR_FEATURES],
            hidden: [vec![0.0; widest], vec![0.0; widest]],
            summed: vec![0.0; pair_out],
            link_in: vec![0.0; OWN_FEATURES + pair_out],
        }
    }

    /// The own features (M x 6) and pair features (M x M x 4, `[i][j]`: S_i in antenna
    /// j's frame; the diagonal unused) of the hover point `p` for the SBSs `sbs`.
    #[inline(always)]
    fn features(&self, p: &[f64; 3], sbs: &[[f64; 2]], s: &mut Scratch) {
        let m = sbs.len();
        let n = f64::from(self.snr.n_uav);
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
            let (mut interference, mut side_lobes) = (0.0, 0.0);
            for j in 0..m {
                let cx = dot(&s.unit[i], &s.frame_x[j]);
                let cy = dot(&s.unit[i], &s.frame_y[j]);
                let cos = dot(&s.unit[i], &s.unit[j]).clamp(-1.0, 1.0);
                let (dx, ex) = dirichlet_and_envelope(n, cx);
                let (dy, ey) = dirichlet_and_envelope(n, cy);
                let d = dx * dy;
                let gain = d * d;
                if j != i {
                    interference += gain;
                    side_lobes += ex * ey;
                }
                let f = &mut s.pair[(i * m + j) * PAIR_FEATURES..][..PAIR_FEATURES];
                f[0] = (PAIR_SCALE * cx).clamp(-PAIR_CLIP, PAIR_CLIP);
                f[1] = (PAIR_SCALE * cy).clamp(-PAIR_CLIP, PAIR_CLIP);
                f[2] = cos.acos() * (18.0 / PI);
                f[3] = gain.max(GAIN_FLOOR).log10() / 8.0;
            }
            let l = s.length[i];
            let elevation = (p[2] / l).clamp(-1.0, 1.0).asin();
            let log_snr = self.snr.log_c0 - 2.0 * l.ln() - self.snr.k_abs * l;
            let noise = (-log_snr).exp();
            let t = self.snr.los_a.ln() - self.snr.los_b * (elevation * (180.0 / PI) - self.snr.los_a);
            let own = &mut s.own[i * OWN_FEATURES..][..OWN_FEATURES];
            own[0] = (l / 100.0).ln();
            own[1] = elevation;
            own[2] = -softplus(-t) / 5.0; // log(1 - P_LoS)
            own[3] = log_snr / 10.0;
            own[4] = -(interference + noise).ln() / 10.0;
            own[5] = -(side_lobes + noise).ln() / 10.0;
        }
    }

    /// Predicted `log P_out,i` of each link at `p` into `out` (M).
    #[inline(always)]
    fn per_link_at(&self, p: &[f64; 3], sbs: &[[f64; 2]], s: &mut Scratch, out: &mut [f64]) {
        self.features(p, sbs, s);
        let m = sbs.len();
        let [a, b] = &mut s.hidden;
        for (i, o) in out.iter_mut().enumerate() {
            s.summed.iter_mut().for_each(|v| *v = 0.0);
            if !self.pair.is_empty() {
                for j in (0..m).filter(|&j| j != i) {
                    let x = &s.pair[(i * m + j) * PAIR_FEATURES..][..PAIR_FEATURES];
                    let h = forward(&self.pair, x, a, b, true);
                    for (acc, v) in s.summed.iter_mut().zip(h) {
                        *acc += v;
                    }
                }
            }
            s.link_in[..OWN_FEATURES].copy_from_slice(&s.own[i * OWN_FEATURES..][..OWN_FEATURES]);
            s.link_in[OWN_FEATURES..].copy_from_slice(&s.summed);
            *o = forward(&self.link, &s.link_in, a, b, false)[0];
        }
    }

    /// Predicted `log P_out,i` (K x M, row-major) at `points` for the SBSs `sbs`.
    pub fn per_link(&self, points: &[[f64; 3]], sbs: &[[f64; 2]]) -> Result<Vec<f64>> {
        check(points, sbs)?;
        let m = sbs.len();
        let mut s = self.scratch_checked(m)?;
        let mut out = crate::memory::try_filled("points", points.len() * m, 0.0)?;
        let mut links = vec![0.0; m];
        evaluate(self, points, sbs, &mut s, &mut links, &mut out, false);
        Ok(out)
    }

    /// Predicted `log max_i P_out,i` (K): the max over the links of [`Self::per_link`].
    pub fn network(&self, points: &[[f64; 3]], sbs: &[[f64; 2]]) -> Result<Vec<f64>> {
        check(points, sbs)?;
        let m = sbs.len();
        let mut s = self.scratch_checked(m)?;
        let mut out = crate::memory::try_filled("points", points.len(), 0.0)?;
        let mut links = vec![0.0; m];
        evaluate(self, points, sbs, &mut s, &mut links, &mut out, true);
        Ok(out)
    }

    fn scratch_checked(&self, m: usize) -> Result<Scratch> {
        crate::memory::check("sbs", format!("({m}, 2)"), 8.0 * (m * m * PAIR_FEATURES) as f64)?;
        Ok(self.scratch(m))
    }
}

dispatched! {
    /// Every point's per-link values into `out` (K x M), or their max (K) when `max`. The
    /// vector unit is chosen at run time (`crate::simd`); the sums are never reassociated
    /// or fused, so every variant computes the same bits.
    fn evaluate(
        value: &HoverValue,
        points: &[[f64; 3]],
        sbs: &[[f64; 2]],
        s: &mut Scratch,
        links: &mut [f64],
        out: &mut [f64],
        max: bool,
    ) {
        let m = sbs.len();
        for (k, p) in points.iter().enumerate() {
            if max {
                value.per_link_at(p, sbs, s, links);
                out[k] = links.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            } else {
                value.per_link_at(p, sbs, s, &mut out[k * m..(k + 1) * m]);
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
        let mut s = v.scratch(1);
        v.features(&pts[0], &sbs[..1], &mut s);
        assert!((s.own[4] - s.own[3]).abs() < 1e-15 && (s.own[5] - s.own[3]).abs() < 1e-15);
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
