//! Property tests of the pure core (issue 13): for arbitrary scenario fields, positions,
//! angles, counts and seeds, every public entry point returns `Ok` or a `CoreError` (never
//! panics), every outage it returns is a probability with a finite, non-negative error,
//! every SINR is finite and non-negative, and no call takes more than a stated time.
//!
//! Cases are bounded (`CASES` each, small sample counts) so the file runs in seconds in
//! CI; `PROPTEST_CASES=2000 cargo test --release --test properties` explores further.

use std::time::{Duration, Instant};

use _core::antenna::{power_pattern, MAX_ELEMENTS};
use _core::memory;
use _core::outage::{fluctuation_samples_with_cancel, outage_batch, Job, McOptions};
use _core::quadrature::{outage_quadrature_batch, QuadratureOptions};
use _core::{Cancel, CoreError, Geometry, LinkSet, Scenario, Topology};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

const CASES: u32 = 48;

/// The case sequence CI runs: fixed, so that a run is reproducible (hypothesis's `ci`
/// profile is derandomized the same way); `PROPTEST_RNG_SEED` picks another.
const RNG_SEED: u64 = 13;

/// `CASES`, or `PROPTEST_CASES` from the environment for a longer run.
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(CASES)
}

/// `cases()` cases from `RNG_SEED` (or `PROPTEST_RNG_SEED`), nothing persisted.
fn config() -> ProptestConfig {
    let mut c = ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() };
    if c.rng_seed == RngSeed::Random {
        c.rng_seed = RngSeed::Fixed(RNG_SEED);
    }
    c
}
/// No single call may take longer (the quadrature's own work cap is about 3 s idle).
const TIME_BUDGET: Duration = Duration::from_secs(10);

fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let t0 = Instant::now();
    let out = f();
    let took = t0.elapsed();
    assert!(took < TIME_BUDGET, "{what} took {took:?}");
    out
}

/// Any f64, biased toward the values that break things.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1e4..1e4f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        2 => any::<f64>(),
    ]
}

/// A value near `default` (within a factor of 2 either way): in range for every field.
fn near(default: f64) -> impl Strategy<Value = f64> {
    (-0.3..0.3f64).prop_map(move |e| default * 10f64.powf(e))
}

prop_compose! {
    /// A scenario whose every field is in range (a perturbed default).
    fn valid_scenario()(
        n in 1u32..=24, n_s in 1u32..=24, pt in -3.0..0.0f64,
        fc in near(140e9), sigma in 0.0..6.0f64, k_abs in 0.0..0.01f64,
        bw in near(10e9), nf in near(10.0), temp in near(290.0), gamma in -10.0..30.0f64,
        los_a in near(9.61), los_b in near(0.16), nlos in prop::option::of(0.0..60.0f64),
        p_out_th in 0.01..0.5f64, area in near(150.0), h_min in near(30.0), h_span in near(100.0),
        v_max in near(8.0), a_max in near(4.0), dt in near(1.0), m_u in 3usize..=8,
        t_min in near(20.0), t_span in near(15.0),
    ) -> Scenario {
        Scenario {
            n_uav: vec![n; m_u], n_sbs: vec![n_s; m_u], pt_w: vec![10f64.powf(pt); m_u], fc_hz: fc,
            sigma_theta_deg: sigma, k_abs, bandwidth_hz: bw, noise_figure_db: nf, temperature_k: temp,
            gamma_th_db: gamma, los_a, los_b, nlos_loss_db: nlos, p_out_th, area_m: area, h_min,
            h_max: h_min + h_span, v_max, a_max, dt, m_u, m_s_min: 1, m_d_max: 0, t_min, t_max: t_min + t_span,
        }
    }
}

/// Sets field `k` (of the 25, in declaration order) to `v` (counts and element numbers
/// take `v` as an integer, saturating; lists get a wrong length when `v` is negative).
fn mutate(mut s: Scenario, k: usize, v: f64) -> Scenario {
    let count = v.abs().min(1e19) as usize;
    let len = if v < 0.0 { count % 70 } else { s.m_u.min(70) };
    match k {
        0 => s.n_uav = vec![v.abs().min(4e9) as u32; len],
        1 => s.n_sbs = vec![v.abs().min(4e9) as u32; len],
        2 => s.pt_w = vec![v; len],
        3 => s.fc_hz = v,
        4 => s.sigma_theta_deg = v,
        5 => s.k_abs = v,
        6 => s.bandwidth_hz = v,
        7 => s.noise_figure_db = v,
        8 => s.temperature_k = v,
        9 => s.gamma_th_db = v,
        10 => s.los_a = v,
        11 => s.los_b = v,
        12 => s.nlos_loss_db = if v.is_nan() { None } else { Some(v) },
        13 => s.p_out_th = v,
        14 => s.area_m = v,
        15 => s.h_min = v,
        16 => s.h_max = v,
        17 => s.v_max = v,
        18 => s.a_max = v,
        19 => s.dt = v,
        20 => s.m_u = count,
        21 => s.m_s_min = count,
        22 => s.m_d_max = count,
        23 => s.t_min = v,
        _ => s.t_max = v,
    }
    s
}

/// A valid scenario with up to two fields set to anything (in range or not).
fn any_scenario() -> impl Strategy<Value = Scenario> {
    (valid_scenario(), prop::collection::vec((0usize..25, any_f64()), 0..3))
        .prop_map(|(s, changes)| changes.into_iter().fold(s, |s, (k, v)| mutate(s, k, v)))
}

fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![6 => 0.0..150.0f64, 1 => any_f64()]
}

prop_compose! {
    fn any_topology_input()(
        uav in (coordinate(), coordinate(), prop_oneof![6 => 1.0..200.0f64, 1 => any_f64()]),
        sbs in prop_oneof![
            6 => prop::collection::vec([coordinate(), coordinate()], 1..=3),
            1 => prop::collection::vec([coordinate(), coordinate()], 0..10),
        ],
    ) -> ([f64; 3], Vec<[f64; 2]>) {
        ([uav.0, uav.1, uav.2], sbs)
    }
}

/// Runs `property` on `cases` inputs of `strategy`; `property` returns whether the input got
/// past validation into the computation, and at least an eighth of them must (so the
/// property cannot hold vacuously; about 27 % do, so 48 random cases fell below a quarter
/// one run in five).
fn run_counted<S: Strategy>(cases: u32, strategy: S, property: impl Fn(S::Value) -> bool) {
    use proptest::test_runner::TestRunner;
    use std::sync::atomic::{AtomicU32, Ordering};
    let computed = AtomicU32::new(0);
    let mut runner = TestRunner::new(ProptestConfig { cases, ..config() });
    runner
        .run(&strategy, |v| {
            if property(v) {
                computed.fetch_add(1, Ordering::Relaxed);
            }
            Ok(())
        })
        .unwrap();
    let n = computed.load(Ordering::Relaxed);
    assert!(n * 8 >= cases, "only {n} of {cases} cases reached the computation");
}

#[test]
fn outage_of_any_scenario_and_topology_is_a_probability_or_an_error() {
    let inputs = (
        any_scenario(),
        any_topology_input(),
        prop_oneof![4 => 1u64..3000, 1 => any::<u64>()],
        any::<u64>(),
        any::<bool>(),
    );
    run_counted(cases(), inputs, |(sc, (uav, sbs), samples, seed, paper)| {
        let geometry = if paper { Geometry::Paper } else { Geometry::Exact3d };
        let Ok(topology) = Topology::new(uav, sbs) else { return false };
        let jobs = [Job { topology, antennas: None }];
        let opts = McOptions { samples, seed, geometry };
        let mut computed = false;
        if samples > 3000 {
            // not run here (time); beyond the cap it must be refused
            let r = outage_batch(&sc, &jobs, &McOptions { samples: samples.max(1 << 37), ..opts });
            assert!(r.is_err(), "samples = {samples} accepted");
        } else if let Ok(est) = timed("Monte Carlo", || outage_batch(&sc, &jobs, &opts)) {
            check_estimate(&est[0].per_link, &est[0].stderr, &est[0].p_los);
            assert!(est[0].outage_given_los.iter().all(|q| (0.0..=1.0).contains(q)));
            computed = true;
        }
        let q = QuadratureOptions { rtol: 1e-2, ..QuadratureOptions::new(geometry) };
        if let Ok(est) = timed("quadrature", || outage_quadrature_batch(&sc, &jobs, &q)) {
            check_estimate(&est[0].estimate.per_link, &est[0].estimate.stderr, &est[0].estimate.p_los);
            computed = true;
        }
        computed
    });
}

fn check_estimate(per_link: &[f64], stderr: &[f64], p_los: &[f64]) {
    for ((&p, &e), &l) in per_link.iter().zip(stderr).zip(p_los) {
        assert!((0.0..=1.0).contains(&p), "P_out = {p}");
        assert!(e.is_finite() && e >= 0.0, "error estimate {e}");
        assert!((0.0..=1.0).contains(&l), "P_LoS = {l}");
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn sinr_of_any_angles_is_finite_and_non_negative_or_an_error(
        sc in any_scenario(),
        (uav, sbs) in any_topology_input(),
        tx in prop::collection::vec(prop_oneof![4 => -0.5..0.5f64, 1 => any_f64()], 0..70),
        ty in prop::collection::vec(prop_oneof![4 => -0.5..0.5f64, 1 => any_f64()], 0..70),
        los in any::<bool>(),
    ) {
        if sc.validate().is_err() { return Ok(()) }
        let Ok(topology) = Topology::new(uav, sbs) else { return Ok(()) };
        let Ok(links) = LinkSet::new(&sc, &topology, None, Geometry::Exact3d) else { return Ok(()) };
        if let Ok(v) = links.sinr(&tx, &ty, los) {
            prop_assert_eq!(v.len(), tx.len() * links.m);
            prop_assert!(v.iter().all(|s| s.is_finite() && *s >= 0.0), "{:?}", v);
        }
    }

    #[test]
    fn the_power_pattern_is_in_zero_one(n in 1u32..=MAX_ELEMENTS, x in -1e6..1e6f64, y in -1e6..1e6f64) {
        let g = power_pattern(n, x, y);
        prop_assert!((0.0..=1.0 + 1e-12).contains(&g), "G_a = {g}");
    }

    #[test]
    fn fluctuation_draws_are_refused_beyond_the_memory_limit_or_have_the_asked_length(
        samples in prop_oneof![3 => 1u64..50_000, 1 => any::<u64>()],
        seed in any::<u64>(),
        sigma in 0.0..1.0f64,
    ) {
        match fluctuation_samples_with_cancel(sigma, seed, samples, &Cancel::never()) {
            Ok((x, y)) => prop_assert!(x.len() as u64 == samples && y.len() as u64 == samples),
            Err(CoreError::TooLarge { .. }) => prop_assert!(16.0 * samples as f64 > memory::limit_bytes() as f64),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    #[test]
    fn memory_sizes_parse_or_are_none(text in "[0-9.eE+-]{0,6}[KMGTkmgtX]?") {
        if let Some(v) = memory::parse_size(&text) {
            prop_assert!(v >= 1);
        }
    }
}
