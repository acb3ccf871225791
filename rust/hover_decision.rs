//! The pilot's decision under the learned hover value (`thzcore.hover_value.best_candidate`)
//! in one call: the candidate waypoints of a topology, the best few of them polished by a
//! shrinking 3 x 3 x 3 pattern, the best polished point.
//!
//! The Python loop it replaces made one value call per stage and built the candidates in
//! numpy, about 0.15 ms before any scoring; here every step follows the Python code
//! operation for operation (same candidate order, same clips, the stable sort of the first
//! stage, the first minimum of each pattern), so the answer is the same bits given the same
//! value.

use crate::error::{CoreError, Result};
use crate::hover_value::HoverValue;

/// The decision's search: the box, the candidate grid and altitudes, the polish.
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    /// Side of the square area (m); the box is `[0, area]^2 x [h_min, h_max]`.
    pub area_m: f64,
    pub h_min: f64,
    pub h_max: f64,
    /// Grid points per horizontal axis of the box's candidate grid.
    pub grid_xy: usize,
    /// Candidate altitudes (m), clipped to the box.
    pub altitudes: Vec<f64>,
    /// Best candidates polished (at least one is).
    pub starts: usize,
    /// Half-widths of the pattern (m), one pattern step each, in order.
    pub steps_m: Vec<f64>,
}

impl Search {
    fn check(&self) -> Result<()> {
        if !(self.area_m.is_finite() && self.area_m > 0.0) {
            return Err(CoreError::out_of_range("area_m", self.area_m, "(0, inf)"));
        }
        if !(self.h_min.is_finite() && self.h_min > 0.0) {
            return Err(CoreError::out_of_range("h_min", self.h_min, "(0, inf): above the ground"));
        }
        if !(self.h_max.is_finite() && self.h_max >= self.h_min) {
            return Err(CoreError::out_of_range("h_max", self.h_max, &format!("[h_min = {}, inf)", self.h_min)));
        }
        if self.grid_xy > 1000 {
            return Err(CoreError::out_of_range("grid_xy", self.grid_xy, "an integer in [0, 1000]"));
        }
        if let Some(z) = self.altitudes.iter().find(|z| !z.is_finite()) {
            return Err(CoreError::out_of_range("altitudes", z, "finite numbers (m)"));
        }
        if let Some(s) = self.steps_m.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
            return Err(CoreError::out_of_range("steps_m", s, "finite numbers >= 0 (m)"));
        }
        Ok(())
    }

    fn clip(&self, p: [f64; 3]) -> [f64; 3] {
        // numpy's clip: min(max(x, lo), hi)
        [p[0].max(0.0).min(self.area_m), p[1].max(0.0).min(self.area_m), p[2].max(self.h_min).min(self.h_max)]
    }

    /// [`Self::candidates`] after checking the search and the SBSs.
    pub fn candidates_checked(&self, sbs: &[[f64; 2]]) -> Result<Vec<[f64; 3]>> {
        self.check()?;
        crate::error::ensure_finite("sbs", sbs.as_flattened())?;
        Ok(self.candidates(sbs))
    }

    /// The topology's candidates without the caller's (`fixed_candidates` in Python): the
    /// grid of the box, the SBS centroid, every SBS and every pair midpoint (i < j), each at
    /// every altitude in turn.
    pub fn candidates(&self, sbs: &[[f64; 2]]) -> Vec<[f64; 3]> {
        let xs: Vec<f64> = (0..self.grid_xy).map(|k| (k as f64 + 0.5) * (self.area_m / self.grid_xy as f64)).collect();
        let mut ground: Vec<[f64; 2]> = Vec::new();
        for &x in &xs {
            ground.extend(xs.iter().map(|&y| [x, y]));
        }
        if !sbs.is_empty() {
            // numpy's mean over the rows: summed row after row, then divided
            let mut sum = sbs[0];
            for s in &sbs[1..] {
                sum = [sum[0] + s[0], sum[1] + s[1]];
            }
            let m = sbs.len() as f64;
            ground.push([sum[0] / m, sum[1] / m]);
        }
        ground.extend_from_slice(sbs);
        for (i, a) in sbs.iter().enumerate() {
            ground.extend(sbs[i + 1..].iter().map(|b| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])]));
        }
        let z: Vec<f64> = self.altitudes.iter().map(|z| z.max(self.h_min).min(self.h_max)).collect();
        ground.iter().flat_map(|g| z.iter().map(move |&z| [g[0], g[1], z])).collect()
    }
}

/// The 3 x 3 x 3 pattern's offsets in units of the half-width, x slowest, z fastest
/// (numpy's `meshgrid(..., indexing="ij")`).
const CUBE: [[f64; 3]; 27] = {
    let mut c = [[0.0; 3]; 27];
    let mut k = 0;
    while k < 27 {
        c[k] = [(k / 9) as f64 - 1.0, ((k / 3) % 3) as f64 - 1.0, (k % 3) as f64 - 1.0];
        k += 1;
    }
    c
};

/// The pattern's centre (offset 0, 0, 0) in [`CUBE`].
const CENTRE: usize = 13;

/// Where a pattern point's value comes from: its start's value (the centre), an earlier
/// equal point of the same width, or this width's batch of new points.
#[derive(Clone, Copy)]
enum Source {
    Centre,
    Same(usize),
    Fresh(usize),
}

/// The first index of the smallest value (numpy's `argmin` on finite values).
fn argmin(values: &[f64]) -> usize {
    let mut best = 0;
    for (k, v) in values.iter().enumerate() {
        if *v < values[best] {
            best = k;
        }
    }
    best
}

/// The candidate with the lowest value (`best_candidate` in Python): the caller's `extra`
/// points (clipped to the box) and the topology's candidates, then the `starts` best (a
/// stable sort) each polished by the pattern at each half-width of `steps_m` (the pattern
/// moves to its best point when that is strictly better).
pub fn best_candidate(value: &HoverValue, sbs: &[[f64; 2]], extra: &[[f64; 3]], search: &Search) -> Result<[f64; 3]> {
    search.check()?;
    crate::error::ensure_finite("extra", extra.as_flattened())?;
    let mut cands: Vec<[f64; 3]> = extra.iter().map(|&p| search.clip(p)).collect();
    cands.extend(search.candidates(sbs));
    let mut scorer = value.scorer(sbs)?;
    let mut scores = vec![0.0; cands.len()];
    scorer.network(&cands, &mut scores);
    if let Some(k) = scores.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::out_of_range("the hover value", scores[k], "finite numbers: the weights overflow"));
    }
    let mut order: Vec<usize> = (0..cands.len()).collect();
    // + 0.0 makes -0 equal to +0, as numpy's sort has them
    order.sort_by(|&a, &b| (scores[a] + 0.0).total_cmp(&(scores[b] + 0.0)));
    order.truncate(search.starts.max(1));
    let mut centres: Vec<[f64; 3]> = order.iter().map(|&k| cands[k]).collect();
    let mut best: Vec<f64> = order.iter().map(|&k| scores[k]).collect();
    let mut trial = vec![[0.0; 3]; centres.len() * CUBE.len()];
    let mut vals = vec![0.0; trial.len()];
    // the value of a point is computed once per width: a pattern's centre is known (its
    // start's value), and clipping to the box (or two starts that meet) repeats points
    let mut source = vec![Source::Centre; trial.len()];
    let (mut fresh, mut fresh_vals) = (Vec::with_capacity(trial.len()), vec![0.0; trial.len()]);
    for &step in &search.steps_m {
        for (c, t) in centres.iter().zip(trial.chunks_exact_mut(CUBE.len())) {
            for (t, d) in t.iter_mut().zip(&CUBE) {
                *t = search.clip([c[0] + step * d[0], c[1] + step * d[1], c[2] + step * d[2]]);
            }
        }
        fresh.clear();
        for k in 0..trial.len() {
            source[k] = if k % CUBE.len() == CENTRE {
                Source::Centre
            } else if let Some(first) = (0..k).find(|&j| trial[j] == trial[k]) {
                Source::Same(first)
            } else {
                fresh.push(trial[k]);
                Source::Fresh(fresh.len() - 1)
            };
        }
        scorer.network(&fresh, &mut fresh_vals[..fresh.len()]);
        for k in 0..trial.len() {
            vals[k] = match source[k] {
                Source::Centre => best[k / CUBE.len()],
                Source::Same(first) => vals[first],
                Source::Fresh(f) => fresh_vals[f],
            };
        }
        for (((c, b), t), v) in
            centres.iter_mut().zip(&mut best).zip(trial.chunks_exact(CUBE.len())).zip(vals.chunks_exact(CUBE.len()))
        {
            let k = argmin(v);
            if v[k] < *b {
                *c = t[k];
                *b = v[k];
            }
        }
    }
    Ok(centres[argmin(&best)])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn search() -> Search {
        Search {
            area_m: 150.0,
            h_min: 30.0,
            h_max: 130.0,
            grid_xy: 4,
            altitudes: vec![35.0, 50.0, 65.0, 80.0],
            starts: 3,
            steps_m: vec![8.0, 4.0, 2.0, 1.0, 0.5],
        }
    }

    #[test]
    fn the_candidates_are_the_grid_the_centroid_the_sbss_and_the_midpoints_at_each_altitude() {
        let sbs = [[10.0, 20.0], [40.0, 80.0], [100.0, 50.0]];
        let c = search().candidates(&sbs);
        // 16 grid points, the centroid, 3 SBSs, 3 midpoints; 4 altitudes each
        assert_eq!(c.len(), (16 + 1 + 3 + 3) * 4);
        assert_eq!(c[0], [18.75, 18.75, 35.0]);
        assert_eq!(c[3 * 4 + 3], [18.75, 131.25, 80.0]);
        assert_eq!(c[16 * 4 + 1], [50.0, 50.0, 50.0]);
        assert_eq!(c[17 * 4 + 2], [10.0, 20.0, 65.0]);
        assert_eq!(c[20 * 4], [25.0, 50.0, 35.0]);
        assert_eq!(c[22 * 4 + 3], [70.0, 65.0, 80.0]);
        // altitudes outside the box are clipped to it
        let low = Search { altitudes: vec![10.0, 200.0], ..search() };
        assert!(low.candidates(&sbs).iter().all(|p| p[2] == 30.0 || p[2] == 130.0));
    }

    #[test]
    fn the_pattern_is_every_offset_once_centre_in_the_middle() {
        assert_eq!(CUBE[CENTRE], [0.0, 0.0, 0.0]);
        assert_eq!(CUBE[0], [-1.0, -1.0, -1.0]);
        assert_eq!(CUBE[1], [-1.0, -1.0, 0.0]);
        assert_eq!(CUBE[3], [-1.0, 0.0, -1.0]);
        for (a, p) in CUBE.iter().enumerate() {
            assert!(CUBE[a + 1..].iter().all(|q| q != p));
        }
    }

    #[test]
    fn argmin_takes_the_first_of_equal_minima() {
        assert_eq!(argmin(&[3.0, 1.0, 2.0, 1.0]), 1);
        assert_eq!(argmin(&[0.5]), 0);
    }

    #[test]
    fn a_bad_search_is_refused_naming_the_field() {
        for (bad, field) in [
            (Search { h_min: 0.0, ..search() }, "h_min"),
            (Search { h_max: 20.0, ..search() }, "h_max"),
            (Search { area_m: f64::NAN, ..search() }, "area_m"),
            (Search { steps_m: vec![-1.0], ..search() }, "steps_m"),
            (Search { altitudes: vec![f64::INFINITY], ..search() }, "altitudes"),
        ] {
            let e = bad.check().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
        assert!(search().check().is_ok());
    }
}
