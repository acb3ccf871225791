//! Monte Carlo outage over the shared UAV fluctuation, with LoS mixed
//! analytically (docs/model.md#outage-and-reward).
//!
//! Reproducibility: samples are cut into fixed chunks of `CHUNK` draws; chunk c
//! draws from ChaCha8 seeded with `seed` on stream `c`. Each chunk yields integer
//! counts, which add up the same in any order, so the result is bit-identical
//! whatever the number of threads. The same seed at two positions uses the same
//! fluctuation draws (common random numbers).

use std::sync::Mutex;

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::cancel::Cancel;
use crate::channel::{FluctuationBlock, LinkSet};
use crate::error::{CoreError, Result};
use crate::geometry::Topology;
use crate::memory;
use crate::region::Region;
use crate::scenario::{Geometry, Scenario};
use crate::simd::dispatched;
use crate::trig::sin_cos_turn;

/// Draws per reproducible chunk (a multiple of `LANES` and of [`MC_LANES`]).
pub const CHUNK: usize = 4096;
/// Lanes of the Monte Carlo's kernel blocks: the amplitude chain's arrays of 16 lanes fit
/// AVX2's 16 registers, where those of 32 spill. Every lane is computed alone and the
/// counts are integers, so the block size does not change a bit of the result.
const MC_LANES: usize = 16;
/// Largest sample count accepted in one call.
pub const MAX_SAMPLES: u64 = 1 << 36;

/// Outage of every link of one topology.
#[derive(Debug, Clone, PartialEq)]
pub struct OutageEstimate {
    /// `P_out,i`, LoS mixed in.
    pub per_link: Vec<f64>,
    /// Standard error of `per_link`.
    pub stderr: Vec<f64>,
    /// `Pr[gamma_i < gamma_th | LoS]`.
    pub outage_given_los: Vec<f64>,
    pub p_los: Vec<f64>,
    pub samples: u64,
}

impl OutageEstimate {
    /// Network outage `max_i P_out,i` and the link attaining it.
    pub fn max(&self) -> (f64, usize) {
        self.per_link
            .iter()
            .enumerate()
            .fold((f64::NEG_INFINITY, 0), |(bv, bi), (i, &v)| if v > bv { (v, i) } else { (bv, bi) })
    }
}

/// One outage job: a topology and its antenna assignment.
#[derive(Debug, Clone)]
pub struct Job {
    pub topology: Topology,
    pub antennas: Option<Vec<usize>>,
}

/// Monte Carlo settings.
#[derive(Debug, Clone, Copy)]
pub struct McOptions {
    pub samples: u64,
    pub seed: u64,
    pub geometry: Geometry,
}

/// The fluctuation draws of chunk `chunk`: `count` pairs `(Theta_x, Theta_y)`,
/// i.i.d. N(0, sigma^2), by Box-Muller (one pair per draw, two 64-bit words).
pub fn chunk_angles(sigma: f64, seed: u64, chunk: u64, count: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(chunk);
    // the raw words first, in the order the draws use them: the little-endian bytes of
    // the stream are the words next_u64 would return one by one (filled in place, as
    // bytes, then read as words in the machine's order)
    let mut words = vec![0u64; 2 * count];
    for w in words.chunks_mut(64) {
        let mut buf = [0u8; 512];
        let buf = &mut buf[..8 * w.len()];
        rng.fill_bytes(buf);
        for (word, b) in w.iter_mut().zip(buf.chunks_exact(8)) {
            *word = u64::from_le_bytes(b.try_into().unwrap());
        }
    }
    let mut tx = vec![0.0; count];
    let mut ty = vec![0.0; count];
    box_muller(sigma, &words, &mut tx, &mut ty);
    (tx, ty)
}

dispatched! {
    /// Box-Muller on pairs of words: radius `sigma sqrt(-2 ln u1)` with `u1` in (0, 1]
    /// (53 random bits, shifted so that ln never sees 0) and phase `2 pi u2`, `u2` in
    /// [0, 1). The logarithm is libm's (one loop); the rest vectorises (another).
    fn box_muller(sigma: f64, words: &[u64], tx: &mut [f64], ty: &mut [f64]) {
        const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
        for (k, x) in tx.iter_mut().enumerate() {
            let u1 = ((words[2 * k] >> 11) + 1) as f64 * SCALE;
            *x = sigma * (-2.0 * u1.ln()).sqrt();
        }
        for (k, (x, y)) in tx.iter_mut().zip(ty.iter_mut()).enumerate() {
            let (s, c) = sin_cos_turn((words[2 * k + 1] >> 11) as f64 * SCALE);
            let r = *x;
            *x = r * c;
            *y = r * s;
        }
    }
}

dispatched! {
    /// The draws as blocks of lanes, ready for the SINR kernel.
    fn angle_blocks(tx: &[f64], ty: &[f64]) -> Vec<FluctuationBlock<MC_LANES>> {
        // a plain loop: an iterator's collect would be a function of its own, built
        // without the variant's vector unit
        let mut blocks = Vec::with_capacity(tx.len().div_ceil(MC_LANES));
        for s in (0..tx.len()).step_by(MC_LANES) {
            let e = (s + MC_LANES).min(tx.len());
            blocks.push(FluctuationBlock::from_angles(&tx[s..e], &ty[s..e]));
        }
        blocks
    }
}

/// All `samples` fluctuation draws of a seed, in order (the stream `outage` uses).
///
/// Panics if the `2 * 8 * samples` bytes cannot be allocated; callers that must not
/// abort use [`fluctuation_samples_with_cancel`].
pub fn fluctuation_samples(sigma: f64, seed: u64, samples: u64) -> (Vec<f64>, Vec<f64>) {
    fluctuation_samples_with_cancel(sigma, seed, samples, &Cancel::never()).expect("fluctuation draws")
}

/// [`fluctuation_samples`] with the memory bound of `crate::memory` checked first, fallible
/// allocation and a [`Cancel`] token polled between chunks.
pub fn fluctuation_samples_with_cancel(
    sigma: f64,
    seed: u64,
    samples: u64,
    cancel: &Cancel,
) -> Result<(Vec<f64>, Vec<f64>)> {
    memory::check("samples", samples, 16.0 * samples as f64)?;
    let n = usize::try_from(samples)
        .map_err(|_| CoreError::out_of_range("samples", samples, "a size this machine can address"))?;
    let mut tx: Vec<f64> = memory::try_with_capacity("samples", n)?;
    let mut ty: Vec<f64> = memory::try_with_capacity("samples", n)?;
    // Filled in place, chunk by chunk in parallel: no pass that zeroes the buffers first.
    let (xs, ys) = (&mut tx.spare_capacity_mut()[..n], &mut ty.spare_capacity_mut()[..n]);
    xs.par_chunks_mut(CHUNK).zip(ys.par_chunks_mut(CHUNK)).enumerate().for_each(|(c, (a, b))| {
        if !cancel.is_cancelled() {
            let (x, y) = chunk_angles(sigma, seed, c as u64, a.len());
            for (slot, v) in a.iter_mut().zip(x).chain(b.iter_mut().zip(y)) {
                slot.write(v);
            }
        }
    });
    cancel.check()?;
    // SAFETY: not cancelled, so every chunk wrote every one of its slots; together the
    // chunks cover the first n slots of both buffers.
    unsafe {
        tx.set_len(n);
        ty.set_len(n);
    }
    Ok((tx, ty))
}

fn chunk_len(samples: u64, chunk: u64) -> usize {
    (samples - chunk * CHUNK as u64).min(CHUNK as u64) as usize
}

/// A chunk's draws as blocks of lanes, ready for the SINR kernel.
struct ChunkBlocks {
    blocks: Vec<FluctuationBlock<MC_LANES>>,
    len: usize,
}

impl ChunkBlocks {
    fn draw(sigma: f64, seed: u64, chunk: u64, len: usize) -> Self {
        let (tx, ty) = chunk_angles(sigma, seed, chunk, len);
        ChunkBlocks { blocks: angle_blocks(&tx, &ty), len }
    }
}

/// Integer outage counts of one chunk for one link set.
#[derive(Debug, Clone, Default)]
struct Counts {
    los: Vec<u64>,
    nlos: Vec<u64>,
    both: Vec<u64>,
}

impl Counts {
    fn zero(m: usize) -> Self {
        Counts { los: vec![0; m], nlos: vec![0; m], both: vec![0; m] }
    }

    fn add(&mut self, o: &Counts) {
        for i in 0..self.los.len() {
            self.los[i] += o.los[i];
            self.nlos[i] += o.nlos[i];
            self.both[i] += o.both[i];
        }
    }
}

dispatched! {
    /// Integer outage counts of one chunk, in the widest compiled variant (bit-identical in all).
    fn count_chunk(links: &LinkSet, chunk: &ChunkBlocks) -> Counts {
        let m = links.m;
        let mut c = Counts::zero(m);
        let nlos_factor = links.nlos_noise_factor;
        let th = links.gamma_th;
        for (b, block) in chunk.blocks.iter().enumerate() {
            let valid = (chunk.len - b * MC_LANES).min(MC_LANES);
            for i in 0..m {
                let (sig, int) = links.link_powers_doubled::<MC_LANES>(i, block);
                let noise = links.noise_los[i];
                // gamma < th  <=>  S < th (I + N): no division on the hot path. Lanes past
                // `valid` (the chunk's last block only) count nothing; the masks keep the
                // loops the same length for every block, so they vectorise.
                let (mut los, mut nlos, mut both) = (0u64, 0u64, 0u64);
                for l in 0..MC_LANES {
                    let inside = l < valid;
                    let out_los = inside & (sig[l] < th * (int[l] + noise));
                    los += out_los as u64;
                    if let Some(f) = nlos_factor {
                        let out_nlos = inside & (sig[l] < th * (int[l] + noise * f));
                        nlos += out_nlos as u64;
                        both += (out_los & out_nlos) as u64;
                    }
                }
                c.los[i] += los;
                c.nlos[i] += nlos;
                c.both[i] += both;
            }
        }
        c
    }
}

fn finish(links: &LinkSet, counts: &Counts, samples: u64) -> OutageEstimate {
    let m = links.m;
    let n = samples as f64;
    let p_los = links.budget.p_los.clone();
    let mut per_link = vec![0.0; m];
    let mut stderr = vec![0.0; m];
    let mut given_los = vec![0.0; m];
    for i in 0..m {
        let p = p_los[i];
        let x = counts.los[i] as f64 / n;
        given_los[i] = x;
        // Per draw the estimator is Z = p X + (1 - p) Y, Y = NLoS outage (1 when blocked).
        let (mean, second) = match links.nlos_noise_factor {
            // Z = p X + (1 - p), X^2 = X: E[Z^2] = (p^2 + 2 p (1 - p)) E[X] + (1 - p)^2
            None => (p * x + (1.0 - p), (p * p + 2.0 * p * (1.0 - p)) * x + (1.0 - p) * (1.0 - p)),
            Some(_) => {
                let y = counts.nlos[i] as f64 / n;
                let xy = counts.both[i] as f64 / n;
                (p * x + (1.0 - p) * y, p * p * x + (1.0 - p) * (1.0 - p) * y + 2.0 * p * (1.0 - p) * xy)
            }
        };
        per_link[i] = mean;
        let var = if samples > 1 { ((second - mean * mean) * n / (n - 1.0)).max(0.0) } else { 0.0 };
        stderr[i] = (var / n).sqrt();
    }
    OutageEstimate { per_link, stderr, outage_given_los: given_los, p_los, samples }
}

fn check_options(sc: &Scenario, opts: &McOptions) -> Result<()> {
    sc.validate()?;
    if opts.samples < 1 || opts.samples > MAX_SAMPLES {
        return Err(CoreError::out_of_range("samples", opts.samples, &format!("[1, {MAX_SAMPLES}]")));
    }
    Ok(())
}

/// Monte Carlo outage of one topology (parallel over chunks).
pub fn outage(sc: &Scenario, job: &Job, opts: &McOptions) -> Result<OutageEstimate> {
    Ok(outage_batch(sc, std::slice::from_ref(job), opts)?.remove(0))
}

/// Monte Carlo outage of many topologies with the same draws (common random
/// numbers), parallel over (topology, chunk).
pub fn outage_batch(sc: &Scenario, jobs: &[Job], opts: &McOptions) -> Result<Vec<OutageEstimate>> {
    outage_batch_with_cancel(sc, jobs, opts, &Cancel::never())
}

/// [`outage_batch`] with a [`Cancel`] token polled before every chunk of draws.
pub fn outage_batch_with_cancel(
    sc: &Scenario,
    jobs: &[Job],
    opts: &McOptions,
    cancel: &Cancel,
) -> Result<Vec<OutageEstimate>> {
    let links = link_sets(sc, jobs, opts, cancel)?;
    let sigma = sc.sigma_theta_rad();
    let n_chunks = opts.samples.div_ceil(CHUNK as u64);
    // Draw each chunk once and share it across jobs when that fits in memory
    // (32 bytes a draw); otherwise each (job, chunk) task draws its own.
    const SHARE_LIMIT: u64 = 1 << 22;
    let shared: Option<Vec<ChunkBlocks>> = (jobs.len() > 1 && opts.samples <= SHARE_LIMIT).then(|| {
        (0..n_chunks)
            .into_par_iter()
            .map(|c| ChunkBlocks::draw(sigma, opts.seed, c, chunk_len(opts.samples, c)))
            .collect()
    });
    // Integer counts add up the same in any order: each job's chunks are reduced as
    // they finish, so the memory does not grow with the number of chunks.
    let totals: Vec<Counts> = links
        .par_iter()
        .map(|l| {
            (0..n_chunks)
                .into_par_iter()
                .map(|c| {
                    cancel.check()?;
                    Ok(match &shared {
                        Some(chunks) => count_chunk(l, &chunks[c as usize]),
                        None => count_chunk(l, &ChunkBlocks::draw(sigma, opts.seed, c, chunk_len(opts.samples, c))),
                    })
                })
                .try_reduce(
                    || Counts::zero(l.m),
                    |mut a, b| {
                        a.add(&b);
                        Ok(a)
                    },
                )
        })
        .collect::<Result<_>>()?;
    Ok(links.iter().zip(&totals).map(|(l, total)| finish(l, total, opts.samples)).collect())
}

/// The options checked and every job's link set (errors name the job in a batch).
fn link_sets(sc: &Scenario, jobs: &[Job], opts: &McOptions, cancel: &Cancel) -> Result<Vec<LinkSet>> {
    check_options(sc, opts)?;
    let m_max = jobs.iter().map(|j| j.topology.len()).max().unwrap_or(0);
    memory::check("jobs", jobs.len(), jobs.len() as f64 * memory::job_bytes(m_max))?;
    jobs.iter()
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
        .collect()
}

/// [`outage`] computed by the calling thread in `region`, whose helpers take chunks too:
/// the caller starts at once instead of waking a worker and sleeping until the pool is
/// done, and a call of one chunk (4096 draws) needs no other thread at all. The counts
/// are integers, added in whatever order the chunks finish: the same bits as [`outage`].
pub fn outage_in(
    sc: &Scenario,
    job: &Job,
    opts: &McOptions,
    cancel: &Cancel,
    region: &Region<'_>,
) -> Result<OutageEstimate> {
    let links = link_sets(sc, std::slice::from_ref(job), opts, cancel)?.remove(0);
    let sigma = sc.sigma_theta_rad();
    let total = Mutex::new(Counts::zero(links.m));
    let n_chunks = opts.samples.div_ceil(CHUNK as u64) as usize;
    region.for_each(n_chunks, &|c| {
        if cancel.is_cancelled() {
            return;
        }
        let counts =
            count_chunk(&links, &ChunkBlocks::draw(sigma, opts.seed, c as u64, chunk_len(opts.samples, c as u64)));
        total.lock().unwrap_or_else(|e| e.into_inner()).add(&counts);
    });
    cancel.check()?;
    Ok(finish(&links, &total.into_inner().unwrap_or_else(|e| e.into_inner()), opts.samples))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_muller_draws_have_the_requested_moments() {
        let (tx, ty) = fluctuation_samples(0.5, 7, 200_000);
        let n = tx.len() as f64;
        let var_x = tx.iter().map(|v| v * v).sum::<f64>() / n;
        let var_y = ty.iter().map(|v| v * v).sum::<f64>() / n;
        let cov = tx.iter().zip(&ty).map(|(a, b)| a * b).sum::<f64>() / n;
        // 0.25 +- 5 sigma of the variance estimator (sqrt(2/n) * 0.25)
        let tol = 5.0 * 0.25 * (2.0 / n).sqrt();
        assert!((var_x - 0.25).abs() < tol && (var_y - 0.25).abs() < tol, "{var_x} {var_y}");
        assert!(cov.abs() < 5.0 * 0.25 / n.sqrt(), "{cov}");
    }

    #[test]
    fn box_muller_loops_equal_the_draw_by_draw_formula() {
        // the dispatched two-loop Box-Muller against the plain formula, draw by draw
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        rng.set_stream(4);
        let (tx, ty) = chunk_angles(0.03, 9, 4, 1000);
        for k in 0..1000 {
            let u1 = ((rng.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64;
            let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            let r = 0.03 * (-2.0 * u1.ln()).sqrt();
            let (s, c) = sin_cos_turn(u2);
            assert_eq!((tx[k].to_bits(), ty[k].to_bits()), ((r * c).to_bits(), (r * s).to_bits()), "draw {k}");
        }
    }

    #[test]
    fn chunks_are_independent_of_how_they_are_requested() {
        let (a, _) = fluctuation_samples(1.0, 3, 10_000);
        let (b, _) = chunk_angles(1.0, 3, 1, CHUNK);
        assert_eq!(&a[CHUNK..2 * CHUNK], &b[..]);
    }

    #[test]
    fn batch_equals_single_calls() {
        let sc = Scenario::default();
        let sbs = vec![[20.0, 30.0], [100.0, 110.0], [60.0, 70.0]];
        let jobs: Vec<Job> = [[75.0, 75.0, 60.0], [50.0, 40.0, 100.0]]
            .iter()
            .map(|&u| Job { topology: Topology::new(u, sbs.clone()).unwrap(), antennas: None })
            .collect();
        let opts = McOptions { samples: 10_000, seed: 11, geometry: Geometry::Exact3d };
        let batch = outage_batch(&sc, &jobs, &opts).unwrap();
        for (j, b) in jobs.iter().zip(&batch) {
            assert_eq!(&outage(&sc, j, &opts).unwrap(), b);
        }
    }

    #[test]
    fn a_call_in_a_region_equals_the_pool_at_every_thread_count() {
        // the caller and 0, 1 or 2 helpers split the chunks as they come: the counts, and so
        // every bit of the estimate, must be those of the pool's fork-join over chunks
        let sc = Scenario::default();
        let sbs = vec![[20.0, 30.0], [100.0, 110.0], [60.0, 70.0], [90.0, 20.0]];
        let job = Job { topology: Topology::new([70.0, 60.0, 80.0], sbs).unwrap(), antennas: None };
        for samples in [1, CHUNK as u64, 3 * CHUNK as u64 + 17] {
            let opts = McOptions { samples, seed: 5, geometry: Geometry::Exact3d };
            let want = outage(&sc, &job, &opts).unwrap();
            for threads in 1..=3 {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let region = Region::new(&pool);
                let got = outage_in(&sc, &job, &opts, &Cancel::never(), &region).unwrap();
                assert_eq!(got, want, "{samples} draws, {threads} threads");
            }
        }
    }

    #[test]
    fn a_call_cancelled_between_chunks_is_an_error() {
        // the region's poll (the bindings' signal check) cancels after the first chunk:
        // the chunks left are skipped, and their missing counts must not come back as a result
        let sc = Scenario::default();
        let job = Job { topology: Topology::new([70.0, 60.0, 80.0], vec![[20.0, 30.0]]).unwrap(), antennas: None };
        let opts = McOptions { samples: 8 * CHUNK as u64, seed: 5, geometry: Geometry::Exact3d };
        for threads in 1..=2 {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let cancel = Cancel::new();
            let poll = || cancel.cancel();
            let region = Region::new(&pool).with_poll(&poll, std::time::Duration::ZERO);
            let err = outage_in(&sc, &job, &opts, &cancel, &region).unwrap_err();
            assert!(matches!(err, CoreError::Cancelled), "{threads} threads: {err:?}");
        }
    }
}
