//! Path gain, LoS probability, noise and the SINR of every link for a block of
//! fluctuation samples (docs/model.md#channel). `LinkSet` precomputes everything that
//! does not depend on the fluctuation, once per call.

use std::f64::consts::{FRAC_PI_4, PI};

use crate::antenna::{amplitude_lanes, amplitude_lanes_in_parts, g0, LANES};
use crate::error::{CoreError, Result};
use crate::geometry::{panel_frame, Topology};
use crate::mc_amplitude::{amplitude_doubled, amplitude_scale};
use crate::scenario::{Geometry, Scenario};
use crate::trig::{sin_cos, sin_cos_quarter};

/// Power path gain `(lambda / (4 pi L))^2 exp(-K L)`.
pub fn path_gain(wavelength: f64, k_abs: f64, distance: f64) -> f64 {
    let f = wavelength / (4.0 * PI * distance);
    f * f * (-k_abs * distance).exp()
}

/// Al-Hourani LoS probability `1 / (1 + a exp(-b (theta_e - a)))`, elevation in degrees.
pub fn los_probability(a: f64, b: f64, elevation_deg: f64) -> f64 {
    1.0 / (1.0 + a * (-b * (elevation_deg - a)).exp())
}

/// Fluctuation samples of one block of `L` lanes (the kernels' [`LANES`] unless a caller
/// wants fewer): cosines and sines of `Theta_x`, `Theta_y`.
#[derive(Debug, Clone, Copy)]
pub struct FluctuationBlock<const L: usize = LANES> {
    pub cos_x: [f64; L],
    pub sin_x: [f64; L],
    pub cos_y: [f64; L],
    pub sin_y: [f64; L],
}

impl<const L: usize> FluctuationBlock<L> {
    /// The block of the first `min(len, L)` angles; lanes beyond hold `Theta = 0`.
    /// Same values as [`sin_cos`] lane by lane: the polynomial for every lane (the loop
    /// vectorises), libm for the rare lanes beyond pi/4.
    #[inline(always)]
    pub fn from_angles(theta_x: &[f64], theta_y: &[f64]) -> Self {
        let n = theta_x.len().min(theta_y.len()).min(L);
        let mut tx = [0.0; L];
        let mut ty = [0.0; L];
        tx[..n].copy_from_slice(&theta_x[..n]);
        ty[..n].copy_from_slice(&theta_y[..n]);
        Self::from_lanes(&tx, &ty, n)
    }

    /// [`Self::from_angles`] of the first `min(len, L)` points `(Theta_x, Theta_y)`, without
    /// the copy into separate slices first.
    #[inline(always)]
    pub fn from_points(points: &[[f64; 2]]) -> Self {
        let n = points.len().min(L);
        let mut tx = [0.0; L];
        let mut ty = [0.0; L];
        for (l, p) in points.iter().take(n).enumerate() {
            tx[l] = p[0];
            ty[l] = p[1];
        }
        Self::from_lanes(&tx, &ty, n)
    }

    /// The block of the angles `tx`, `ty`, of which lanes `n..` hold 0.
    #[inline(always)]
    fn from_lanes(tx: &[f64; L], ty: &[f64; L], n: usize) -> Self {
        let mut b = FluctuationBlock { cos_x: [1.0; L], sin_x: [0.0; L], cos_y: [1.0; L], sin_y: [0.0; L] };
        for l in 0..L {
            (b.sin_x[l], b.cos_x[l]) = sin_cos_quarter(tx[l]);
            (b.sin_y[l], b.cos_y[l]) = sin_cos_quarter(ty[l]);
        }
        // one branch-free pass says whether any lane needs libm (lanes beyond `n` hold 0):
        // the fluctuation's few degrees almost never do
        let mut wide = false;
        for l in 0..L {
            wide |= (tx[l].abs() > FRAC_PI_4) | (ty[l].abs() > FRAC_PI_4);
        }
        if !wide {
            return b;
        }
        for l in 0..n {
            if tx[l].abs() > FRAC_PI_4 {
                (b.sin_x[l], b.cos_x[l]) = sin_cos(tx[l]);
            }
            if ty[l].abs() > FRAC_PI_4 {
                (b.sin_y[l], b.cos_y[l]) = sin_cos(ty[l]);
            }
        }
        b
    }
}

/// Link budget without fluctuation, per link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkBudget {
    pub distance_m: Vec<f64>,
    pub elevation_deg: Vec<f64>,
    pub p_los: Vec<f64>,
    pub path_gain: Vec<f64>,
    /// Received power at boresight in LoS, W.
    pub rx_power_w: Vec<f64>,
    /// Signal-to-noise ratio at boresight in LoS (linear).
    pub snr: Vec<f64>,
}

/// Everything about a topology that the fluctuation does not change.
#[derive(Debug, Clone)]
pub struct LinkSet {
    pub m: usize,
    pub geometry: Geometry,
    /// Elements per side of the antenna serving link j.
    pub n_tx: Vec<u32>,
    /// `P_t,j G0(N_u,j)`: what antenna j radiates toward its pattern maximum.
    pub tx_weight: Vec<f64>,
    /// `1/(4 N_j^2)` of antenna j, the Monte Carlo's amplitude scale ([`amplitude_scale`]).
    pub amplitude_scale: Vec<f64>,
    /// `sigma_N^2 / (G0(N_s,i) g_i)`: noise referred to the transmit side of link i.
    pub noise_los: Vec<f64>,
    /// `10^(L_NLoS/10)`, the NLoS noise multiplier; `None` when NLoS is blocked.
    pub nlos_noise_factor: Option<f64>,
    pub gamma_th: f64,
    pub budget: LinkBudget,
    // exact3d: directions to the SBSs and the nominal panel axes x', y' (SoA).
    dir: Vec<[f64; 3]>,
    axis_x: Vec<[f64; 3]>,
    axis_y: Vec<[f64; 3]>,
    // paper: sin and cos of the spatial angles, row-major (i, j); diagonal is 0.
    sin_tx: Vec<f64>,
    cos_tx: Vec<f64>,
    sin_ty: Vec<f64>,
    cos_ty: Vec<f64>,
}

/// Checks an antenna assignment: one distinct antenna index `< m_u` per SBS.
pub fn check_antennas(antennas: &[usize], m_s: usize, m_u: usize) -> Result<()> {
    if m_s > m_u {
        return Err(CoreError::out_of_range(
            "sbs (number of SBSs)",
            m_s,
            &format!("at most m_u = {m_u}: one UAV antenna per SBS"),
        ));
    }
    if antennas.len() != m_s {
        return Err(CoreError::shape(
            "antennas",
            format!("({},)", antennas.len()),
            &format!("({m_s},): one antenna index per SBS"),
        ));
    }
    let mut seen = vec![false; m_u];
    for &a in antennas {
        if a >= m_u {
            return Err(CoreError::out_of_range("antennas", a, &format!("[0, {m_u})")));
        }
        if seen[a] {
            return Err(CoreError::Invalid(format!("antennas: index {a} appears twice; each antenna serves one SBS")));
        }
        seen[a] = true;
    }
    Ok(())
}

impl LinkSet {
    /// `antennas[i]` is the UAV antenna serving SBS i (default: `0..M_s`).
    pub fn new(sc: &Scenario, topo: &Topology, antennas: Option<&[usize]>, geometry: Geometry) -> Result<Self> {
        let m = topo.len();
        let default: Vec<usize> = (0..m).collect();
        let antennas = antennas.unwrap_or(&default);
        check_antennas(antennas, m, sc.m_u)?;

        let lambda = sc.wavelength();
        let noise = sc.noise_power_w();
        let distance_m = topo.distances();
        let elevation_deg = topo.elevations_deg();
        let p_los: Vec<f64> = elevation_deg.iter().map(|&e| los_probability(sc.los_a, sc.los_b, e)).collect();
        let gains: Vec<f64> = distance_m.iter().map(|&l| path_gain(lambda, sc.k_abs, l)).collect();

        let n_tx: Vec<u32> = antennas.iter().map(|&a| sc.n_uav[a]).collect();
        let tx_weight: Vec<f64> = antennas.iter().map(|&a| sc.pt_w[a] * g0(sc.n_uav[a])).collect();
        let g0_rx: Vec<f64> = antennas.iter().map(|&a| g0(sc.n_sbs[a])).collect();
        let noise_los: Vec<f64> = (0..m).map(|i| noise / (g0_rx[i] * gains[i])).collect();
        let rx_power_w: Vec<f64> = (0..m).map(|i| tx_weight[i] * g0_rx[i] * gains[i]).collect();
        let snr: Vec<f64> = rx_power_w.iter().map(|p| p / noise).collect();
        // A path gain that underflows to 0 (absorption over a long link) leaves an infinite
        // transmit-referred noise: the link cannot close, its SINR is 0 and every draw is an
        // outage (P_out = 1), which the kernels compute without a special case. Only an
        // overflowing gain (a link shorter than any physical distance) is refused.
        if let Some(i) = (0..m).find(|&i| noise_los[i].is_nan() || noise_los[i] <= 0.0) {
            return Err(CoreError::Invalid(format!(
                "link {i}: path gain {} at {} m overflows; the SBS is too close",
                gains[i], distance_m[i]
            )));
        }

        let dirs = topo.directions();
        let frames: Vec<_> = dirs.iter().map(panel_frame).collect();
        let arr = |v: &nalgebra::Vector3<f64>| [v.x, v.y, v.z];

        let (tx, ty) = topo.paper_angles();
        Ok(LinkSet {
            m,
            geometry,
            amplitude_scale: n_tx.iter().map(|&n| amplitude_scale(n)).collect(),
            n_tx,
            tx_weight,
            noise_los,
            nlos_noise_factor: sc.nlos_loss_db.map(|l| 10f64.powf(l / 10.0)),
            gamma_th: sc.gamma_th(),
            budget: LinkBudget { distance_m, elevation_deg, p_los, path_gain: gains, rx_power_w, snr },
            dir: dirs.iter().map(arr).collect(),
            axis_x: frames.iter().map(|f| arr(&f.x)).collect(),
            axis_y: frames.iter().map(|f| arr(&f.y)).collect(),
            sin_tx: tx.iter().map(|a| a.sin()).collect(),
            cos_tx: tx.iter().map(|a| a.cos()).collect(),
            sin_ty: ty.iter().map(|a| a.sin()).collect(),
            cos_ty: ty.iter().map(|a| a.cos()).collect(),
        })
    }

    /// Signal and interference of every link for one block, referred to the
    /// transmit side: `signal[i] = P_i G0_i G_a(i->i)`, `interference[i] = sum_{j!=i} P_j G0_j G_a(j->i)`.
    /// `signal`, `interference` must have `m` entries. Always inlined so that the
    /// callers compiled for wider vector units carry it along.
    #[inline(always)]
    pub fn block_powers(&self, f: &FluctuationBlock, signal: &mut [[f64; LANES]], interference: &mut [[f64; LANES]]) {
        for i in 0..self.m {
            (signal[i], interference[i]) = self.link_powers_with::<LANES, true>(i, f);
        }
    }

    /// Signal and interference of link `i` alone for one block: row `i` of
    /// [`Self::block_powers`] with the same arithmetic (so the same bits), at `1/m`
    /// of the cost, for callers that need one link at a time.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lane `l` indexes several arrays in lock-step, as the vectoriser wants
    pub fn link_powers(&self, i: usize, f: &FluctuationBlock) -> ([f64; LANES], [f64; LANES]) {
        self.link_powers_with::<LANES, false>(i, f)
    }

    /// [`Self::link_powers`] for a block of any `L` lanes, its amplitudes through
    /// [`amplitude_lanes_in_parts`] when `PARTS` (the same bits lane by lane either way).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lane `l` indexes several arrays in lock-step, as the vectoriser wants
    pub fn link_powers_with<const L: usize, const PARTS: bool>(
        &self,
        i: usize,
        f: &FluctuationBlock<L>,
    ) -> ([f64; L], [f64; L]) {
        let mut sig = [0.0; L];
        let mut int = [0.0; L];
        let target = self.target(i, f);
        for j in 0..self.m {
            let a = self.amplitude::<L, PARTS>(i, j, f, &target);
            let mut g = [0.0; L];
            for l in 0..L {
                g[l] = a[l] * a[l];
            }
            accumulate(i == j, self.tx_weight[j], &g, &mut sig, &mut int);
        }
        (sig, int)
    }

    /// The Monte Carlo's [`Self::link_powers_with`]: the same bits lane by lane, the
    /// amplitudes by [`amplitude_doubled`] (its ladder carried doubled, the scale `1/(4 N^2)`
    /// of every antenna taken from [`Self::amplitude_scale`] instead of a division a pair).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lane `l` indexes several arrays in lock-step, as the vectoriser wants
    pub fn link_powers_doubled<const L: usize>(&self, i: usize, f: &FluctuationBlock<L>) -> ([f64; L], [f64; L]) {
        let mut sig = [0.0; L];
        let mut int = [0.0; L];
        let w = self.target(i, f);
        for j in 0..self.m {
            // the direction cosines of `Self::amplitude`, the same operations
            let mut cx = [0.0; L];
            let mut cy = [0.0; L];
            match self.geometry {
                Geometry::Exact3d => {
                    let (ax, ay) = (self.axis_x[j], self.axis_y[j]);
                    for l in 0..L {
                        cx[l] = w[2][l].mul_add(ax[2], w[1][l].mul_add(ax[1], w[0][l] * ax[0]));
                        cy[l] = w[2][l].mul_add(ay[2], w[1][l].mul_add(ay[1], w[0][l] * ay[0]));
                    }
                }
                Geometry::Paper => {
                    let k = i * self.m + j;
                    let (stx, ctx, sty, cty) = (self.sin_tx[k], self.cos_tx[k], self.sin_ty[k], self.cos_ty[k]);
                    for l in 0..L {
                        cx[l] = stx.mul_add(f.cos_x[l], ctx * f.sin_x[l]);
                        cy[l] = sty.mul_add(f.cos_y[l], cty * f.sin_y[l]);
                    }
                }
            }
            let a = amplitude_doubled(self.n_tx[j], self.amplitude_scale[j], &cx, &cy);
            let mut g = [0.0; L];
            for l in 0..L {
                g[l] = a[l] * a[l];
            }
            accumulate(i == j, self.tx_weight[j], &g, &mut sig, &mut int);
        }
        (sig, int)
    }

    /// Signed amplitudes `D(psi_x) D(psi_y)` of every antenna j toward SBS i for one
    /// block (`amp[j]`, `m` entries): the square of `amp[j]` is the pattern that
    /// [`Self::link_powers`] weights, with the same arithmetic.
    #[inline(always)]
    pub fn link_amplitudes<const L: usize>(&self, i: usize, f: &FluctuationBlock<L>, amp: &mut [[f64; L]]) {
        let target = self.target(i, f);
        for (j, a) in amp.iter_mut().enumerate().take(self.m) {
            *a = self.amplitude::<L, true>(i, j, f, &target);
        }
    }

    /// Signed amplitude of antenna j toward SBS i alone for one block.
    #[inline(always)]
    pub fn pair_amplitude<const L: usize>(&self, i: usize, j: usize, f: &FluctuationBlock<L>) -> [f64; L] {
        self.amplitude::<L, true>(i, j, f, &self.target(i, f))
    }

    /// The direction cosines `(cx, cy)` of antenna j toward SBS i at zero fluctuation
    /// (the amplitude there is `D_N(pi cx) D_N(pi cy)`): along the panel axes of j
    /// (exact3d) or the sines of the paper's spatial angles. Under a fluctuation of size
    /// `|Theta| = r` each moves by at most `r` (docs/model.md#quadrature).
    pub fn nominal_cosines(&self, i: usize, j: usize) -> (f64, f64) {
        match self.geometry {
            Geometry::Exact3d => {
                let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                (dot(&self.dir[i], &self.axis_x[j]), dot(&self.dir[i], &self.axis_y[j]))
            }
            Geometry::Paper => (self.sin_tx[i * self.m + j], self.sin_ty[i * self.m + j]),
        }
    }

    /// exact3d: `w = R^T u_i`, the direction to SBS i in the rotated body frame
    /// (unused by the paper geometry).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // one loop over lanes writes three arrays: it vectorises as written
    fn target<const L: usize>(&self, i: usize, f: &FluctuationBlock<L>) -> [[f64; L]; 3] {
        let mut w = [[0.0; L]; 3];
        if self.geometry == Geometry::Exact3d {
            let [ux, uy, uz] = self.dir[i];
            for l in 0..L {
                let (ca, sa, cb, sb) = (f.cos_x[l], f.sin_x[l], f.cos_y[l], f.sin_y[l]);
                // R^T u with R = R_y(b) R_x(a), fused where a product meets a sum
                w[0][l] = cb.mul_add(ux, -(sb * uz));
                let p = sb.mul_add(ux, cb * uz);
                w[1][l] = sa.mul_add(p, ca * uy);
                w[2][l] = ca.mul_add(p, -(sa * uy));
            }
        }
        w
    }

    /// Signed amplitude of antenna j toward SBS i: the direction cosines along the
    /// rotated panel axes (exact3d) or the paper's shifted spatial angles.
    /// `PARTS`: through [`amplitude_lanes_in_parts`] (the quadrature's kernels), else
    /// [`amplitude_lanes`] (the Monte Carlo's): the same bits either way.
    #[inline(always)]
    fn amplitude<const L: usize, const PARTS: bool>(
        &self,
        i: usize,
        j: usize,
        f: &FluctuationBlock<L>,
        w: &[[f64; L]; 3],
    ) -> [f64; L] {
        let mut cx = [0.0; L];
        let mut cy = [0.0; L];
        match self.geometry {
            Geometry::Exact3d => {
                let (ax, ay) = (self.axis_x[j], self.axis_y[j]);
                for l in 0..L {
                    cx[l] = w[2][l].mul_add(ax[2], w[1][l].mul_add(ax[1], w[0][l] * ax[0]));
                    cy[l] = w[2][l].mul_add(ay[2], w[1][l].mul_add(ay[1], w[0][l] * ay[0]));
                }
            }
            Geometry::Paper => {
                let k = i * self.m + j;
                let (stx, ctx, sty, cty) = (self.sin_tx[k], self.cos_tx[k], self.sin_ty[k], self.cos_ty[k]);
                for l in 0..L {
                    // sin(theta_ij + Theta) by the addition theorem
                    cx[l] = stx.mul_add(f.cos_x[l], ctx * f.sin_x[l]);
                    cy[l] = sty.mul_add(f.cos_y[l], cty * f.sin_y[l]);
                }
            }
        }
        if PARTS {
            amplitude_lanes_in_parts(self.n_tx[j], &cx, &cy)
        } else {
            amplitude_lanes(self.n_tx[j], &cx, &cy)
        }
    }

    /// SINR of every link for given fluctuation angles, row-major `(samples, m)`.
    /// `los = true` gives the LoS SINR; `los = false` the NLoS one (0 when blocked).
    pub fn sinr(&self, theta_x: &[f64], theta_y: &[f64], los: bool) -> Result<Vec<f64>> {
        if theta_x.len() != theta_y.len() {
            return Err(CoreError::shape(
                "theta_y",
                format!("({},)", theta_y.len()),
                &format!("({},) like theta_x", theta_x.len()),
            ));
        }
        crate::error::ensure_finite("theta_x", theta_x)?;
        crate::error::ensure_finite("theta_y", theta_y)?;
        let m = self.m;
        let n = theta_x.len();
        crate::memory::check("theta_x", format!("({n},)"), 8.0 * n as f64 * m as f64)?;
        let mut out = crate::memory::try_filled("theta_x", n * m, 0.0)?;
        if !los && self.nlos_noise_factor.is_none() {
            return Ok(out);
        }
        let factor = if los { 1.0 } else { self.nlos_noise_factor.unwrap_or(1.0) };
        let mut sig = vec![[0.0; LANES]; m];
        let mut int = vec![[0.0; LANES]; m];
        for start in (0..n).step_by(LANES) {
            let end = (start + LANES).min(n);
            let block = FluctuationBlock::from_angles(&theta_x[start..end], &theta_y[start..end]);
            self.block_powers(&block, &mut sig, &mut int);
            for (l, s) in (start..end).enumerate() {
                for i in 0..m {
                    out[s * m + i] = sig[i][l] / (int[i][l] + self.noise_los[i] * factor);
                }
            }
        }
        Ok(out)
    }
}

#[inline(always)]
fn accumulate<const L: usize>(desired: bool, weight: f64, g: &[f64; L], sig: &mut [f64; L], int: &mut [f64; L]) {
    if desired {
        for l in 0..L {
            sig[l] = weight * g[l];
        }
    } else {
        for l in 0..L {
            int[l] = weight.mul_add(g[l], int[l]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::body_rotation;
    use nalgebra::Vector3;

    #[test]
    fn exact3d_block_matches_rotated_frames() {
        // The closed-form R^T u inside block_powers against nalgebra's rotation.
        let sc = Scenario::default();
        let topo = Topology::new([70.0, 60.0, 90.0], vec![[10.0, 20.0], [120.0, 80.0], [75.0, 66.0]]).unwrap();
        let links = LinkSet::new(&sc, &topo, None, Geometry::Exact3d).unwrap();
        let (tx, ty) = ([0.03, -0.05, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0], [-0.02, 0.04, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0]);
        let s = links.sinr(&tx, &ty, true).unwrap();
        let dirs = topo.directions();
        let frames: Vec<_> = dirs.iter().map(panel_frame).collect();
        for k in 0..8 {
            let r = body_rotation(tx[k], ty[k]);
            for i in 0..3 {
                let gain = |j: usize| {
                    let (x, y): (Vector3<f64>, Vector3<f64>) = (r * frames[j].x, r * frames[j].y);
                    crate::antenna::power_pattern(20, PI * dirs[i].dot(&x), PI * dirs[i].dot(&y))
                };
                let sig = links.tx_weight[i] * gain(i);
                let int: f64 = (0..3).filter(|&j| j != i).map(|j| links.tx_weight[j] * gain(j)).sum();
                let want = sig / (int + links.noise_los[i]);
                assert!(((s[k * 3 + i] - want) / want).abs() < 1e-10, "k={k} i={i}");
            }
        }
    }

    #[test]
    fn monte_carlo_powers_are_the_plain_powers_bits() {
        // link_powers_doubled (the MC's 16-lane path, its ladder doubled) against link_powers
        // (32 lanes, the plain ladder) in both geometries, for N = 20 (the unrolled ladder)
        // and other sides (the loop), on fluctuations up to 0.6 rad
        let topo =
            Topology::new([70.0, 60.0, 90.0], vec![[10.0, 20.0], [120.0, 80.0], [75.0, 66.0], [70.0, 140.0]]).unwrap();
        for (n, geometry) in
            [(20, Geometry::Exact3d), (20, Geometry::Paper), (7, Geometry::Exact3d), (33, Geometry::Paper)]
        {
            let sc = Scenario { n_uav: vec![n; 6], ..Scenario::default() };
            let links = LinkSet::new(&sc, &topo, None, geometry).unwrap();
            let tx: Vec<f64> = (0..LANES).map(|l| 0.6 * (l as f64 * 0.77).sin()).collect();
            let ty: Vec<f64> = (0..LANES).map(|l| 0.6 * (l as f64 * 1.31 + 0.2).cos()).collect();
            let wide = FluctuationBlock::<LANES>::from_angles(&tx, &ty);
            for half in 0..2 {
                let part = FluctuationBlock::<16>::from_angles(&tx[16 * half..], &ty[16 * half..]);
                for i in 0..topo.len() {
                    let (s32, i32) = links.link_powers(i, &wide);
                    let (s16, i16) = links.link_powers_doubled(i, &part);
                    for l in 0..16 {
                        let k = 16 * half + l;
                        assert_eq!(
                            (s16[l].to_bits(), i16[l].to_bits()),
                            (s32[k].to_bits(), i32[k].to_bits()),
                            "N = {n}, {geometry:?}, link {i}, lane {k}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // (i, j) index several tables in lock-step
    fn direction_cosines_move_by_at_most_the_fluctuation() {
        // What the quadrature's certified disc rests on: under Theta every direction cosine
        // of every (antenna, SBS) pair moves by at most |Theta| from nominal_cosines, and
        // the desired ones jointly (|c| <= |Theta|); computed here from nalgebra's rotation
        // of the panel frames (exact3d) and from the spatial angles (paper). The bound is
        // tight to first order: some pair comes within 2 % of it.
        let sc = Scenario::default();
        let topo =
            Topology::new([70.0, 60.0, 90.0], vec![[10.0, 20.0], [120.0, 80.0], [75.0, 66.0], [70.0, 140.0]]).unwrap();
        let dirs = topo.directions();
        let frames: Vec<_> = dirs.iter().map(panel_frame).collect();
        let (px, py) = topo.paper_angles();
        let links = LinkSet::new(&sc, &topo, None, Geometry::Exact3d).unwrap();
        let paper = LinkSet::new(&sc, &topo, None, Geometry::Paper).unwrap();
        let m = topo.len();
        let mut closest: f64 = 0.0;
        for k in 0..400 {
            let (r, w) = (0.3 * (k % 20 + 1) as f64 / 20.0, 2.0 * PI * (k / 20) as f64 / 20.0 + 0.1);
            let (tx, ty) = (r * w.cos(), r * w.sin());
            let rot = body_rotation(tx, ty);
            for i in 0..m {
                for j in 0..m {
                    let (x, y): (Vector3<f64>, Vector3<f64>) = (rot * frames[j].x, rot * frames[j].y);
                    let (n3x, n3y) = links.nominal_cosines(i, j);
                    let (dx, dy) = (dirs[i].dot(&x) - n3x, dirs[i].dot(&y) - n3y);
                    let (npx, npy) = paper.nominal_cosines(i, j);
                    let a = i * m + j;
                    let (ex, ey) = ((px[a] + tx).sin() - npx, (py[a] + ty).sin() - npy);
                    for d in [dx, dy, ex, ey] {
                        assert!(d.abs() <= r * (1.0 + 1e-12), "pair ({i}, {j}) at |Theta| = {r}: {d}");
                        closest = closest.max(d.abs() / r);
                    }
                    if i == j {
                        assert!(n3x.hypot(n3y) < 1e-12 && npx.hypot(npy) < 1e-12, "link {i} not at boresight");
                        assert!(dx.hypot(dy) <= r * (1.0 + 1e-12) && ex.hypot(ey) <= r * (1.0 + 1e-12));
                    }
                }
            }
        }
        assert!(closest > 0.98, "the bound is never approached ({closest}): the test would not see a tighter one");
    }
}
