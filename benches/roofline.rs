//! Roofline of the Monte Carlo outage kernel: its floating-point operations per draw
//! (counted from the code), this CPU's peak (a fused multiply-add throughput loop), and the
//! fraction of that peak the kernel reaches, on one thread and on every core.
//!
//! Run: `cargo bench --bench roofline` (release profile, fat LTO). It prints plain text;
//! the numbers on the development machine are in the README's Performance section.
//!
//! Counting convention: a fused multiply-add is 2 flops, a multiply, add or subtract 1;
//! compares, sign flips, floor, integer work (ChaCha8) and the libm `ln`/`sqrt` of Box-Muller
//! are not counted (they are reported apart as per-draw work that is not arithmetic on the
//! FMA ports). Peak: 2 flops x 8 doubles per 512-bit FMA, times the FMAs per cycle the loop
//! sustains, measured, not taken from a data sheet.

use std::hint::black_box;
use std::time::Instant;

use _core::mc_amplitude::UNROLLED_N;
use _core::outage::{fluctuation_samples, outage, Job, McOptions};
use _core::{Geometry, Scenario, Topology};

/// The six links of `benches/core.rs` and `benches/bench_outage.py`.
fn six_links() -> Job {
    let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
    Job { topology: Topology::new([75.0, 75.0, 80.0], sbs).unwrap(), antennas: None }
}

/// Flops of the Monte Carlo's ladder for `n` per lane (rust/mc_amplitude.rs, carried doubled):
/// `s = 1 - x^2` (one FMA) and `TT = x + x` (an add), then per bit below the leading one a
/// doubling (`UU * TT` or, the first, `TT + TT`, and one FMA: 3 flops) and, where the bit is
/// set, a step (a multiply and two FMAs: 5 flops). For `UNROLLED_N` the ladder is unrolled and
/// the last doubling's FMA, dead when the last bit is 0, is dropped.
fn chebyshev_flops(n: u32) -> u64 {
    let mut f = 3;
    for bit in (0..31 - n.leading_zeros()).rev() {
        f += 3;
        if (n >> bit) & 1 == 1 {
            f += 5;
        }
    }
    if n == UNROLLED_N && n & 1 == 0 {
        f -= 2;
    }
    f
}

/// Flops per draw of `count_chunk` with exact3d geometry, `m` links, every antenna `n x n`
/// (NLoS blocked, the default scenario), from the code:
/// - the draw (rust/outage.rs `box_muller`, rust/trig.rs, rust/channel.rs `from_angles`):
///   radius 3 multiplies; phase `sin_cos_turn` 42 (reduction 4, `sin_cos_quarter` 34 with
///   its 16 Horner steps unfused, quadrant signs 2, `r cos`, `r sin` 2); `u2` scaling 1; the
///   block's two `sin_cos_quarter` 68: 114.
/// - per link (`target`, the rotated direction): 4 FMAs and 4 multiplies, 12; the test
///   `S < th (I + N)`: 2.
/// - per pair (`link_powers_doubled`): direction cosines 2 x (1 multiply + 2 FMAs) = 10;
///   `cos_half_pi_fused` 2 x (1 + 10 FMAs) = 42; the ladder twice; the product and the scale
///   1/(4 N^2) 2; the square 1; `accumulate` an FMA (2) for interference, a multiply (1) for
///   the signal. (The plain ladder of rust/antenna.rs, which the Monte Carlo took before,
///   costs 4 flops a doubling and 2 at the start: 3900 flops a draw for six links, N = 20.)
struct Flops {
    draw: u64,
    per_link: u64,
    per_interferer: u64,
    per_signal: u64,
}

impl Flops {
    fn new(n: u32) -> Self {
        let amplitude = 10 + 42 + 2 * chebyshev_flops(n) + 2;
        Flops { draw: 114, per_link: 12 + 2, per_interferer: amplitude + 1 + 2, per_signal: amplitude + 1 + 1 }
    }

    fn per_draw(&self, m: u64) -> u64 {
        self.draw + m * self.per_link + m * (m - 1) * self.per_interferer + m * self.per_signal
    }
}

// The AVX-512 intrinsics are stable from Rust 1.89: the pinned toolchain (rust-toolchain.toml)
// builds the benches; the library's MSRV is unaffected (benches are not built by `cargo
// build` or a plain `cargo test`). A plain `mul_add` loop does not stay in registers.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::incompatible_msrv)]
mod peak {
    use std::arch::x86_64::*;

    /// Independent accumulator chains: more than FMA latency x ports (4 x 2), so the loop is
    /// bound by throughput. AVX-512 has 32 vector registers.
    const CHAINS: usize = 16;
    /// AVX2 has 16: 16 chains and the two operands spill (a load and a store every few
    /// FMAs, which halved the measured peak); 12 chains and the two fit.
    const CHAINS256: usize = 12;

    /// `iters x CHAINS` 512-bit FMAs (8 doubles each); returns a sum so nothing is elided.
    #[target_feature(enable = "avx512f,fma")]
    pub unsafe fn fma512(iters: u64, a: f64, b: f64) -> f64 {
        let (va, vb) = (_mm512_set1_pd(a), _mm512_set1_pd(b));
        let mut acc = [_mm512_set1_pd(1.0); CHAINS];
        for _ in 0..iters {
            for x in acc.iter_mut() {
                *x = _mm512_fmadd_pd(*x, va, vb);
            }
        }
        let mut s = _mm512_setzero_pd();
        for x in acc {
            s = _mm512_add_pd(s, x);
        }
        _mm512_reduce_add_pd(s)
    }

    /// `iters x CHAINS256` 256-bit FMAs (4 doubles each).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fma256(iters: u64, a: f64, b: f64) -> f64 {
        let (va, vb) = (_mm256_set1_pd(a), _mm256_set1_pd(b));
        let mut acc = [_mm256_set1_pd(1.0); CHAINS256];
        for _ in 0..iters {
            for x in acc.iter_mut() {
                *x = _mm256_fmadd_pd(*x, va, vb);
            }
        }
        let mut s = _mm256_setzero_pd();
        for x in acc {
            s = _mm256_add_pd(s, x);
        }
        let mut out = [0.0; 4];
        _mm256_storeu_pd(out.as_mut_ptr(), s);
        out.iter().sum()
    }

    pub const LANES512: u64 = 8;
    pub const LANES256: u64 = 4;
    pub const FMAS_PER_ITER512: u64 = CHAINS as u64;
    pub const FMAS_PER_ITER256: u64 = CHAINS256 as u64;
}

/// Best of `repeats` wall times of `f`, s.
fn best_of(repeats: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().next().unwrap_or("?").to_string())
        .unwrap_or_else(|_| "?".into())
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return; // `cargo bench -- --list`: nothing to list
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("roofline of the Monte Carlo kernel; {cores} cores; load average at start {}", load_average());

    #[cfg(target_arch = "x86_64")]
    let peak_core = {
        let iters = 20_000_000u64;
        let mut peaks = Vec::new();
        for (name, lanes, fmas_per_iter, feature) in [
            ("AVX-512 (8 doubles)", peak::LANES512, peak::FMAS_PER_ITER512, is_x86_feature_detected!("avx512f")),
            ("AVX2 (4 doubles)", peak::LANES256, peak::FMAS_PER_ITER256, is_x86_feature_detected!("avx2")),
        ] {
            if !feature || !is_x86_feature_detected!("fma") {
                continue;
            }
            let run = |n: u64| unsafe {
                if lanes == peak::LANES512 {
                    peak::fma512(n, black_box(0.999_999), black_box(1e-9))
                } else {
                    peak::fma256(n, black_box(0.999_999), black_box(1e-9))
                }
            };
            let t = best_of(5, || {
                black_box(run(iters));
            });
            let flops = (iters * fmas_per_iter * lanes * 2) as f64;
            let gflops = flops / t / 1e9;
            // both cores at once: one thread each
            let t2 = best_of(3, || {
                std::thread::scope(|s| {
                    for _ in 0..cores {
                        s.spawn(|| black_box(run(iters)));
                    }
                });
            });
            let gflops_all = cores as f64 * flops / t2 / 1e9;
            println!(
                "peak {name}: {gflops:7.1} GFLOP/s on one core ({:.2} FMAs a ns), {gflops_all:7.1} GFLOP/s on {cores}",
                (iters * fmas_per_iter) as f64 / t / 1e9
            );
            peaks.push((gflops, gflops_all));
        }
        peaks.first().copied().unwrap_or((f64::NAN, f64::NAN))
    };
    #[cfg(not(target_arch = "x86_64"))]
    let peak_core = (f64::NAN, f64::NAN);

    let sc = Scenario::default();
    let job = six_links();
    let m = job.topology.len() as u64;
    let n = sc.n_uav[0];
    let flops = Flops::new(n);
    let per_draw = flops.per_draw(m);
    let samples = 200_000u64;
    let opts = McOptions { samples, seed: 1, geometry: Geometry::Exact3d };
    println!(
        "flops per draw ({m} links, N = {n}, exact3d): {per_draw} = draw {} + {m} links x {} + {} interferer pairs x {} + {m} signal pairs x {}",
        flops.draw,
        flops.per_link,
        m * (m - 1),
        flops.per_interferer,
        flops.per_signal
    );
    println!(
        "  per link and draw: {:.0}; plus per draw one ln, one sqrt and 16 bytes of ChaCha8",
        per_draw as f64 / m as f64
    );
    for threads in [1, cores] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let t = pool.install(|| best_of(15, || drop(black_box(outage(&sc, &job, &opts).unwrap()))));
        let t_draws =
            pool.install(|| best_of(15, || drop(black_box(fluctuation_samples(sc.sigma_theta_rad(), 1, samples)))));
        let gflops = (per_draw * samples) as f64 / t / 1e9;
        let peak = if threads == 1 { peak_core.0 } else { peak_core.1 };
        println!(
            "kernel, {threads} thread(s): {:.2} ms for {samples} draws ({:.1} ns a draw, of which the draws alone {:.1} ns): {gflops:.1} GFLOP/s = {:.0} % of peak",
            t * 1e3,
            t / samples as f64 * 1e9,
            t_draws / samples as f64 * 1e9,
            100.0 * gflops / peak
        );
    }
    println!("load average at end {}", load_average());
}
