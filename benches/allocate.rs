//! Criterion benches of the allocation (issue 10): power, size and both for six links at
//! one position, cold and warm-started, against one quadrature outage evaluation of the
//! same links as the baseline measured in the same run. Run with `cargo bench --bench allocate`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};

use _core::allocate::{allocate, AllocationOptions, WarmStart};
use _core::outage::Job;
use _core::quadrature::outage_quadrature;
use _core::{Geometry, Scenario, Topology};

/// The six SBSs of `benches/core.rs` under a UAV at 80 m.
fn six_links(uav: [f64; 3]) -> Job {
    let sbs = vec![[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]];
    Job { topology: Topology::new(uav, sbs).unwrap(), antennas: None }
}

fn bench_allocate(c: &mut Criterion) {
    let sc = Scenario::default();
    let job = six_links([75.0, 75.0, 80.0]);
    // one step of a trajectory away, for the warm starts
    let moved = six_links([76.5, 74.0, 80.5]);
    let base = AllocationOptions::new(Geometry::Exact3d);
    let mut g = c.benchmark_group("allocate");
    g.sample_size(20);
    g.bench_function("baseline_quadrature_outage_6_links", |b| {
        b.iter(|| outage_quadrature(&sc, black_box(&job), &base.quadrature).unwrap())
    });
    for (name, power, size) in [("power", true, false), ("size", false, true), ("power_size", true, true)] {
        let opts = AllocationOptions { power, size, ..base.clone() };
        g.bench_function(format!("{name}_6_links"), |b| b.iter(|| allocate(&sc, black_box(&job), &opts).unwrap()));
        let prev = allocate(&sc, &job, &opts).unwrap();
        let warm = AllocationOptions {
            start: Some(WarmStart {
                pt_w: Some(prev.pt_w.clone()),
                n_uav: Some(prev.n_uav.clone()),
                jacobian: Some(prev.jacobian.clone()),
            }),
            size_window: size.then_some(2),
            least_power: false,
            ..opts.clone()
        };
        g.bench_function(format!("{name}_6_links_warm_step"), |b| {
            b.iter(|| allocate(&sc, black_box(&moved), &warm).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench_allocate);
criterion_main!(benches);
