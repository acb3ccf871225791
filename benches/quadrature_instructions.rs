//! One quadrature (or 4096-draw Monte Carlo) call per UAV position, on one thread, for
//! instruction counts that machine load does not change: the 200 positions of
//! `benches/bench_quadrature_cost.py` over its six SBSs (default scenario, exact3d).
//!
//! ```text
//! .venv/bin/python -c "import numpy as np; r = np.random.default_rng(7); \
//!   np.savetxt('runs/positions.txt', np.column_stack([r.uniform(10, 140, 200), \
//!   r.uniform(10, 140, 200), r.uniform(40, 120, 200)]), fmt='%.17g')"
//! cargo bench --no-run --bench quadrature_instructions
//! valgrind --tool=callgrind target/release/deps/quadrature_instructions-<hash> runs/positions.txt q2
//! ```
//!
//! Methods: `q2` (rtol 1e-2), `q3` (rtol 1e-3), `mc` (4096 draws, seed 1). It prints the
//! time per call, the single-link evaluations per call, a hash of the results, one of the
//! outages alone and one of every field of every result (evaluations, levels, directions,
//! radii and the convergence flag too; to check that a change leaves them bit-identical; the hashes are those of
//! one build and libm: under valgrind glibc picks other `exp` variants, so they differ from
//! a native run's).
//!
//! A line may also carry its own SBSs and antennas after the position, `ux uy uz sx sy a
//! sx sy a ...`: the jobs of an env flight (`benches/env_jobs.py` writes those of
//! `benches/bench_env.py`'s steps), whose positions differ from the 200 above.

use std::time::Instant;

use _core::outage::{outage, Job, McOptions};
use _core::quadrature::{outage_quadrature, QuadratureOptions};
use _core::{Geometry, Scenario, Topology};

/// A position, its SBSs and their antennas (`None`: `0..M`).
type Line = ([f64; 3], Vec<[f64; 2]>, Option<Vec<usize>>);

fn main() {
    // `cargo bench` passes `--bench`
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let Some(path) = args.first() else {
        eprintln!("usage: quadrature_instructions POSITIONS_FILE [q2|q3|mc] [repeats]");
        return;
    };
    let method = args.get(1).map_or("q2", String::as_str);
    let repeats: usize = args.get(2).map_or(1, |s| s.parse().expect("repeats: a positive integer"));
    let text = std::fs::read_to_string(path).expect("positions file: three numbers a line");
    let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
    // per line the position, its SBSs and their antennas (the six above when the line has none)
    let jobs: Vec<Line> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().expect("a number")).collect();
            assert!(v.len() >= 3 && (v.len() - 3) % 3 == 0, "a line: ux uy uz, then sx sy antenna per SBS");
            if v.len() == 3 {
                return ([v[0], v[1], v[2]], sbs.clone(), None);
            }
            let own: Vec<[f64; 2]> = v[3..].chunks(3).map(|c| [c[0], c[1]]).collect();
            let antennas: Vec<usize> = v[3..].chunks(3).map(|c| c[2] as usize).collect();
            ([v[0], v[1], v[2]], own, Some(antennas))
        })
        .collect();
    let sc = Scenario::default();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a thread pool");
    pool.install(|| {
        // FNV-1a over the bits of every result, and of the outages alone (the error
        // estimates left out)
        let fnv = |hash: &mut u64, x: f64| {
            *hash ^= x.to_bits();
            *hash = hash.wrapping_mul(0x100_0000_01b3);
        };
        let (mut hash, mut values): (u64, u64) = (0xcbf2_9ce4_8422_2325, 0xcbf2_9ce4_8422_2325);
        // every field of every result: evaluations, levels, directions, radii, flags too
        let mut fields: u64 = 0xcbf2_9ce4_8422_2325;
        let mut evals = 0u64;
        let start = Instant::now();
        for _ in 0..repeats {
            for (uav, sbs, antennas) in &jobs {
                let topology = Topology::new(*uav, sbs.clone()).expect("a valid position");
                let job = Job { topology, antennas: antennas.clone() };
                if method == "mc" {
                    let opts = McOptions { samples: 4096, seed: 1, geometry: Geometry::Exact3d };
                    outage(&sc, &job, &opts).expect("an outage").per_link.iter().for_each(|&x| fnv(&mut hash, x));
                } else {
                    let rtol = if method == "q3" { 1e-3 } else { 1e-2 };
                    let opts = QuadratureOptions { rtol, ..QuadratureOptions::new(Geometry::Exact3d) };
                    let r = outage_quadrature(&sc, &job, &opts).expect("an outage");
                    evals += r.estimate.samples * sbs.len() as u64;
                    r.estimate.outage_given_los.iter().chain(&r.error_given_los).for_each(|&x| fnv(&mut hash, x));
                    r.estimate.outage_given_los.iter().for_each(|&x| fnv(&mut values, x));
                    let e = &r.estimate;
                    [&e.per_link, &e.stderr, &e.outage_given_los, &e.p_los, &r.error_given_los]
                        .into_iter()
                        .chain([&r.outage_given_nlos, &r.error_given_nlos])
                        .flatten()
                        .for_each(|&x| fnv(&mut fields, x));
                    let counts = [e.samples, r.levels.into(), r.directions as u64, r.converged.into()];
                    counts.iter().for_each(|&n| fnv(&mut fields, f64::from_bits(n)));
                    [r.scan_step_rad, r.r_max_rad].iter().for_each(|&x| fnv(&mut fields, x));
                }
            }
        }
        let calls = (repeats * jobs.len()) as f64;
        println!(
            "{method}: {:.4} ms/call, {:.1} single-link evaluations/call, result hash {hash:016x} (outages alone {values:016x}, every field {fields:016x})",
            start.elapsed().as_secs_f64() / calls * 1e3,
            evals as f64 / calls
        );
    });
}
