//! Criterion benches of the pure core: G0, one gain evaluation, Monte Carlo outage.
//! Run with `cargo bench` (release profile, LTO).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};

use _core::antenna::{self, power_pattern};
use _core::outage::{fluctuation_samples, outage, Job, McOptions};
use _core::quadrature::{outage_quadrature, QuadratureOptions};
use _core::{Geometry, Scenario, Topology};

/// Six SBSs of a fixed topology under a UAV at 80 m (the README's example).
fn six_links() -> Job {
    let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
    Job { topology: Topology::new([75.0, 75.0, 80.0], sbs).unwrap(), antennas: None }
}

fn bench_antenna(c: &mut Criterion) {
    c.bench_function("g0_lattice_sum_n20", |b| b.iter(|| antenna::inverse_g0_lattice(black_box(20))));
    c.bench_function("g0_quadrature_n20", |b| b.iter(|| antenna::g0_quadrature(black_box(20), 1e-12)));
    c.bench_function("power_pattern_n20", |b| {
        b.iter(|| power_pattern(black_box(20), black_box(0.123), black_box(-0.456)))
    });
    let cx: [f64; antenna::LANES] = std::array::from_fn(|l| (l as f64 * 0.37).sin());
    let cy: [f64; antenna::LANES] = std::array::from_fn(|l| (l as f64 * 0.91).cos());
    c.bench_function("pattern_lanes_n20", |b| {
        b.iter(|| antenna::pattern_lanes(black_box(20), black_box(&cx), black_box(&cy)))
    });
}

fn bench_outage(c: &mut Criterion) {
    let sc = Scenario::default();
    let job = six_links();
    let mut g = c.benchmark_group("outage");
    g.sample_size(20);
    for geometry in [Geometry::Exact3d, Geometry::Paper] {
        let opts = McOptions { samples: 100_000, seed: 1, geometry };
        g.bench_function(format!("mc_6_links_1e5_{}", geometry.name()), |b| {
            b.iter(|| outage(&sc, black_box(&job), &opts).unwrap())
        });
    }
    g.bench_function("fluctuation_draws_1e5", |b| b.iter(|| fluctuation_samples(black_box(0.035), 1, 100_000)));
    g.finish();
}

/// Quadrature outage of the six links: the default tolerances and a 1% target,
/// at the default jitter (worst link ~8e-2) and at 0.963 deg (worst link ~1e-4,
/// where Monte Carlo needs ~1e8 draws for 1%).
fn bench_quadrature(c: &mut Criterion) {
    let job = six_links();
    let mut g = c.benchmark_group("quadrature");
    g.sample_size(20);
    for geometry in [Geometry::Exact3d, Geometry::Paper] {
        for (label, sigma) in [("default", 2.0), ("p1e-4", 0.963)] {
            let sc = Scenario { sigma_theta_deg: sigma, ..Scenario::default() };
            for rtol in [1e-2, 1e-3] {
                let opts = QuadratureOptions { rtol, ..QuadratureOptions::new(geometry) };
                g.bench_function(format!("quad_6_links_{label}_rtol{rtol:e}_{}", geometry.name()), |b| {
                    b.iter(|| outage_quadrature(&sc, black_box(&job), &opts).unwrap())
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench_antenna, bench_outage, bench_quadrature);
criterion_main!(benches);
