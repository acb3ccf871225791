//! The pilot's decision under the learned hover value (`thzcore.hover_value.best_candidate`)
//! in one call: the candidate waypoints of a topology, the best few of them polished by a
//! shrinking 3 x 3 x 3 pattern, the best polished point.
//!
//! The Python loop it replaces made one value call per stage and built the candidates in
//! numpy, about 0.15 ms before any scoring; here every step follows the Python code
//! operation for operation (same candidate order, same clips, the stable sort of the first
//! stage, the first minimum of each pattern), so the answer is the same bits given the same
//! value.

use std::ops::Deref;

use crate::error::{CoreError, Result};
use crate::hover_value::{HoverValue, Scorer};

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
/// moves to its best point when that is strictly better). A [`Decision`] run to its end.
pub fn best_candidate(value: &HoverValue, sbs: &[[f64; 2]], extra: &[[f64; 3]], search: &Search) -> Result<[f64; 3]> {
    Decision::new(value, sbs, extra, search.clone())?.finish()
}

/// What a [`Decision`] does next.
enum Stage {
    /// Scoring the candidates: the values of the first ones.
    Candidates {
        scores: Vec<f64>,
    },
    /// Polishing at one half-width: the patterns' points (start by start, [`CUBE`] order),
    /// where each one's value comes from, the points to score (`fresh`) and the values of
    /// the first ones.
    Polish {
        trial: Vec<[f64; 3]>,
        source: Vec<Source>,
        fresh: Vec<[f64; 3]>,
        values: Vec<f64>,
    },
    Done,
}

/// [`best_candidate`] a few points at a time, for a caller with a time budget per call
/// (the pilot's `act`, once per control step): each [`Self::step`] scores at most the
/// points it is given, going on through the stages (the candidates, then one polish per
/// half-width) as far as they reach. Meanwhile [`Self::best`] is the best point of the
/// stages done (within the candidates, of those scored); once done it is
/// [`best_candidate`]'s answer to the bit: a point's value does not depend on the call or
/// the batch it is scored in, and the same code runs however the points are dealt out.
///
/// `V` is how the decision holds its value: a borrow for one call, an `Arc` for a decision
/// that lives across calls (the Python binding's).
pub struct Decision<V: Deref<Target = HoverValue>> {
    value: V,
    search: Search,
    /// The first stage's points (the caller's, clipped, then the topology's); dropped once
    /// scored.
    candidates: Vec<[f64; 3]>,
    scorer: Scorer,
    /// The polished starts and their values (empty until the candidates are scored).
    centres: Vec<[f64; 3]>,
    best: Vec<f64>,
    stage: Stage,
    /// Stages finished: the candidates, then the half-widths.
    stages_done: usize,
    /// Points scored so far.
    scored: usize,
}

impl<V: Deref<Target = HoverValue>> Decision<V> {
    /// Checks the search, the SBSs and `extra`; scores nothing yet.
    pub fn new(value: V, sbs: &[[f64; 2]], extra: &[[f64; 3]], search: Search) -> Result<Self> {
        search.check()?;
        crate::error::ensure_finite("extra", extra.as_flattened())?;
        let scorer = value.scorer(sbs)?;
        let mut candidates: Vec<[f64; 3]> = extra.iter().map(|&p| search.clip(p)).collect();
        candidates.extend(search.candidates(sbs));
        if candidates.is_empty() {
            return Err(CoreError::out_of_range("altitudes", "[]", "at least one altitude, or extra points"));
        }
        let stage = Stage::Candidates { scores: Vec::with_capacity(candidates.len()) };
        Ok(Decision {
            value,
            search,
            candidates,
            scorer,
            centres: Vec::new(),
            best: Vec::new(),
            stage,
            stages_done: 0,
            scored: 0,
        })
    }

    /// Stages in all: the candidates, then one per half-width.
    pub fn stages(&self) -> usize {
        1 + self.search.steps_m.len()
    }

    /// Stages finished so far.
    pub fn stages_done(&self) -> usize {
        self.stages_done
    }

    /// Points scored so far.
    pub fn points_scored(&self) -> usize {
        self.scored
    }

    pub fn is_done(&self) -> bool {
        matches!(self.stage, Stage::Done)
    }

    /// The best point found so far: of the stages done, or within the candidates the first
    /// lowest of those scored (None before any is).
    pub fn best(&self) -> Option<[f64; 3]> {
        match &self.stage {
            Stage::Candidates { scores } if !scores.is_empty() => Some(self.candidates[argmin(scores)]),
            Stage::Candidates { .. } => None,
            _ => Some(self.centres[argmin(&self.best)]),
        }
    }

    /// Scores at most `points` more points (nothing once done), going on through the
    /// stages; the best point so far (None if none is scored yet: `points` = 0).
    pub fn step(&mut self, points: usize) -> Result<Option<[f64; 3]>> {
        let mut left = points;
        loop {
            match &mut self.stage {
                Stage::Done => break,
                Stage::Candidates { scores } => {
                    let (from, to) = (scores.len(), scores.len().saturating_add(left).min(self.candidates.len()));
                    if to == from {
                        break;
                    }
                    scores.resize(to, 0.0);
                    self.scorer.network(&self.value, &self.candidates[from..to], &mut scores[from..to]);
                    if let Some(&bad) = scores[from..].iter().find(|v| !v.is_finite()) {
                        scores.truncate(from);
                        return Err(CoreError::out_of_range(
                            "the hover value",
                            bad,
                            "finite numbers: the weights overflow",
                        ));
                    }
                    (left, self.scored) = (left - (to - from), self.scored + (to - from));
                    if to == self.candidates.len() {
                        let scores = std::mem::take(scores);
                        self.rank(&scores);
                        self.next_stage();
                    }
                }
                Stage::Polish { fresh, values, .. } => {
                    let (from, to) = (values.len(), values.len().saturating_add(left).min(fresh.len()));
                    if to == from && to < fresh.len() {
                        break;
                    }
                    values.resize(to, 0.0);
                    self.scorer.network(&self.value, &fresh[from..to], &mut values[from..to]);
                    (left, self.scored) = (left - (to - from), self.scored + (to - from));
                    if to == fresh.len() {
                        self.move_starts();
                        self.next_stage();
                    }
                }
            }
        }
        Ok(self.best())
    }

    /// Scores the points left; the decision's answer.
    pub fn finish(&mut self) -> Result<[f64; 3]> {
        Ok(self.step(usize::MAX)?.expect("a decision has at least one candidate"))
    }

    /// The `starts` best candidates (a stable sort) from their values.
    fn rank(&mut self, scores: &[f64]) {
        let mut order: Vec<usize> = (0..scores.len()).collect();
        // + 0.0 makes -0 equal to +0, as numpy's sort has them
        order.sort_by(|&a, &b| (scores[a] + 0.0).total_cmp(&(scores[b] + 0.0)));
        order.truncate(self.search.starts.max(1));
        self.centres = order.iter().map(|&k| self.candidates[k]).collect();
        self.best = order.iter().map(|&k| scores[k]).collect();
        self.candidates = Vec::new();
    }

    /// Counts the stage just finished and sets up the next: the polish at the next
    /// half-width, or done.
    fn next_stage(&mut self) {
        self.stages_done += 1;
        self.stage = match self.search.steps_m.get(self.stages_done - 1) {
            None => Stage::Done,
            Some(&step) => self.patterns(step),
        };
    }

    /// Each start's 3 x 3 x 3 pattern of half-width `step`. The value of a point is
    /// computed once per width: a pattern's centre is known (its start's value), and
    /// clipping to the box (or two starts that meet) repeats points.
    fn patterns(&self, step: f64) -> Stage {
        let n = self.centres.len() * CUBE.len();
        let mut trial = Vec::with_capacity(n);
        for c in &self.centres {
            trial.extend(
                CUBE.iter().map(|d| self.search.clip([c[0] + step * d[0], c[1] + step * d[1], c[2] + step * d[2]])),
            );
        }
        let mut fresh = Vec::with_capacity(n);
        let source = (0..n)
            .map(|k| {
                if k % CUBE.len() == CENTRE {
                    Source::Centre
                } else if let Some(first) = (0..k).find(|&j| trial[j] == trial[k]) {
                    Source::Same(first)
                } else {
                    fresh.push(trial[k]);
                    Source::Fresh(fresh.len() - 1)
                }
            })
            .collect();
        let values = Vec::with_capacity(fresh.len());
        Stage::Polish { trial, source, fresh, values }
    }

    /// The end of a polish: each start moves to its pattern's best point when that is
    /// strictly better.
    fn move_starts(&mut self) {
        let Stage::Polish { trial, source, values, .. } = &self.stage else { return };
        let mut vals = vec![0.0; trial.len()];
        for k in 0..trial.len() {
            vals[k] = match source[k] {
                Source::Centre => self.best[k / CUBE.len()],
                Source::Same(first) => vals[first],
                Source::Fresh(f) => values[f],
            };
        }
        for (((c, b), t), v) in self
            .centres
            .iter_mut()
            .zip(&mut self.best)
            .zip(trial.chunks_exact(CUBE.len()))
            .zip(vals.chunks_exact(CUBE.len()))
        {
            let k = argmin(v);
            if v[k] < *b {
                *c = t[k];
                *b = v[k];
            }
        }
    }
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

    fn value() -> HoverValue {
        use crate::hover_value::{Dense, SnrModel};
        // a small deterministic pseudo-random network (the shape tests' kind)
        let layer = |out: usize, inputs: usize, seed: u64| {
            let w = (0..out * inputs).map(|k| ((k as u64 * 2654435761 + seed) % 1000) as f64 / 1000.0 - 0.5).collect();
            let b = (0..out).map(|k| (k as f64 + seed as f64) * 0.01).collect();
            Dense::new("layer", w, (out, inputs), b).unwrap()
        };
        let snr = SnrModel { log_c0: 30.0, k_abs: 0.002, los_a: 9.6, los_b: 0.16, n_uav: 8 };
        HoverValue::new(snr, vec![layer(16, 4, 1), layer(16, 16, 3)], vec![layer(8, 22, 2), layer(1, 8, 5)]).unwrap()
    }

    #[test]
    fn a_decision_dealt_out_in_any_number_of_points_ends_at_the_one_shot_bits() {
        let v = value();
        let sbs = [[10.0, 20.0], [40.0, 80.0], [100.0, 50.0], [130.0, 140.0]];
        let extra = [[75.0, 75.0, 200.0]];
        let whole = search();
        let one_shot = best_candidate(&v, &sbs, &extra, &whole).unwrap();
        // finish() from midway (all the points left, usize::MAX)
        let mut half = Decision::new(&v, &sbs, &extra, whole.clone()).unwrap();
        half.step(100).unwrap();
        assert_eq!(half.finish().unwrap(), one_shot);
        let mut total = None;
        for points in [1, 7, 8, 50, 113, 160, 10_000] {
            let mut d = Decision::new(&v, &sbs, &extra, whole.clone()).unwrap();
            assert_eq!((d.stages(), d.stages_done(), d.best()), (6, 0, None));
            assert_eq!(d.step(0).unwrap(), None);
            let mut calls = 0;
            while !d.is_done() {
                let (before, stages) = (d.points_scored(), d.stages_done());
                let got = d.step(points).unwrap().unwrap();
                calls += 1;
                assert!(d.points_scored() - before <= points && d.points_scored() > before || d.is_done());
                assert_eq!(d.best(), Some(got));
                if d.stages_done() > stages {
                    // a stage just ended: the one-shot search that stops there
                    let widths = d.stages_done() - 1;
                    let shorter = Search { steps_m: whole.steps_m[..widths].to_vec(), ..whole.clone() };
                    assert_eq!(got, best_candidate(&v, &sbs, &extra, &shorter).unwrap(), "{points} points");
                }
            }
            assert_eq!(d.best(), Some(one_shot), "{points} points");
            assert_eq!(d.step(points).unwrap(), Some(one_shot)); // nothing more to do
            assert_eq!(*total.get_or_insert(d.points_scored()), d.points_scored());
            assert_eq!(calls, d.points_scored().div_ceil(points), "{points} points");
        }
        // the polish moved the point: the stages are not all the same answer
        let first = best_candidate(&v, &sbs, &extra, &Search { steps_m: vec![], ..whole.clone() }).unwrap();
        assert_ne!(first, one_shot);
        // no candidate at all is refused, not a panic
        let none = Search { altitudes: vec![], ..whole };
        assert!(Decision::new(&v, &sbs, &[], none).err().unwrap().to_string().contains("altitudes"));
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
