//! Cooperative cancellation of long computations.
//!
//! A [`Cancel`] token is polled by the parallel loops between chunks of work (Monte
//! Carlo chunks, quadrature direction chunks and rounds); once cancelled, the remaining
//! chunks return at once and the computation ends with [`CoreError::Cancelled`]. The
//! token is plain Rust: the Python bindings cancel it when a signal (Ctrl-C) arrives.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{CoreError, Result};

/// A cancellation flag shared by a computation and whoever may stop it.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Option<Arc<AtomicBool>>);

impl Cancel {
    /// A token that is never cancelled (polling it costs one branch).
    pub fn never() -> Self {
        Cancel(None)
    }

    /// A token that [`Cancel::cancel`] can set.
    pub fn new() -> Self {
        Cancel(Some(Arc::new(AtomicBool::new(false))))
    }

    /// Asks every computation polling this token (or a clone) to stop.
    pub fn cancel(&self) {
        if let Some(flag) = &self.0 {
            flag.store(true, Ordering::Relaxed);
        }
    }

    pub fn is_cancelled(&self) -> bool {
        self.0.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// `Err(CoreError::Cancelled)` once cancelled.
    pub fn check(&self) -> Result<()> {
        if self.is_cancelled() {
            Err(CoreError::Cancelled)
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clone_sees_the_cancellation() {
        let c = Cancel::new();
        let d = c.clone();
        assert!(d.check().is_ok());
        c.cancel();
        assert_eq!(d.check(), Err(CoreError::Cancelled));
        Cancel::never().cancel();
        assert!(!Cancel::never().is_cancelled());
    }

    fn job() -> crate::outage::Job {
        let sbs = vec![[20.0, 30.0], [100.0, 110.0], [60.0, 70.0]];
        crate::outage::Job {
            topology: crate::geometry::Topology::new([75.0, 75.0, 60.0], sbs).unwrap(),
            antennas: None,
        }
    }

    /// Cancels `c` from another thread after `after`, and returns how long `work` ran.
    fn cancelled_after<T: Send>(
        after: std::time::Duration,
        work: impl FnOnce(&Cancel) -> T + Send,
    ) -> (T, std::time::Duration) {
        let c = Cancel::new();
        let remote = c.clone();
        let t0 = std::time::Instant::now();
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(after);
            remote.cancel();
        });
        // a pool of its own, so other tests' work does not queue in front of the cancelled chunks
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let out = pool.install(|| work(&c));
        let took = t0.elapsed();
        stopper.join().unwrap();
        (out, took)
    }

    #[test]
    fn monte_carlo_stops_between_chunks() {
        use crate::outage::{outage_batch_with_cancel, McOptions};
        use crate::scenario::{Geometry, Scenario};
        let sc = Scenario::default();
        let opts = McOptions { samples: 1 << 32, seed: 1, geometry: Geometry::Exact3d };
        let wait = std::time::Duration::from_millis(200);
        let (r, took) = cancelled_after(wait, |c| outage_batch_with_cancel(&sc, &[job()], &opts, c));
        assert_eq!(r.unwrap_err(), CoreError::Cancelled);
        assert!(took < wait + std::time::Duration::from_millis(300), "{took:?}");
    }

    #[test]
    fn quadrature_stops_between_direction_chunks() {
        use crate::quadrature::{outage_quadrature_batch_with_cancel, QuadratureOptions};
        use crate::scenario::{Geometry, Scenario};
        let sc = Scenario::default();
        let opts =
            QuadratureOptions { rtol: 0.0, atol: 1e-15, max_levels: 12, ..QuadratureOptions::new(Geometry::Exact3d) };
        let jobs = vec![job(); 64];
        let wait = std::time::Duration::from_millis(200);
        let (r, took) = cancelled_after(wait, |c| outage_quadrature_batch_with_cancel(&sc, &jobs, &opts, c));
        assert_eq!(r.unwrap_err(), CoreError::Cancelled);
        assert!(took < wait + std::time::Duration::from_millis(300), "{took:?}");
    }

    #[test]
    fn fluctuation_draws_stop_between_chunks() {
        let wait = std::time::Duration::from_millis(100);
        let (r, took) = cancelled_after(wait, |c| crate::outage::fluctuation_samples_with_cancel(0.03, 1, 1 << 28, c));
        assert_eq!(r.unwrap_err(), CoreError::Cancelled);
        assert!(took < wait + std::time::Duration::from_millis(300), "{took:?}");
    }

    #[test]
    fn an_allocation_stops_between_quadrature_chunks() {
        use crate::allocate::{allocate_with_cancel, AllocationOptions};
        use crate::scenario::{Geometry, Scenario};
        let sc = Scenario::default();
        // power and size at a tolerance no evaluation reaches quickly: seconds of work uncancelled
        let mut opts = AllocationOptions::new(Geometry::Exact3d);
        opts.quadrature.rtol = 0.0;
        opts.quadrature.atol = 1e-15;
        opts.quadrature.max_levels = 12;
        let wait = std::time::Duration::from_millis(200);
        let (r, took) = cancelled_after(wait, |c| allocate_with_cancel(&sc, &job(), &opts, c));
        assert_eq!(r.unwrap_err(), CoreError::Cancelled);
        assert!(took < wait + std::time::Duration::from_millis(300), "{took:?}");
    }

    #[test]
    fn an_uncancelled_token_changes_no_number() {
        use crate::outage::{outage_batch, outage_batch_with_cancel, McOptions};
        use crate::scenario::{Geometry, Scenario};
        let sc = Scenario::default();
        let opts = McOptions { samples: 20_000, seed: 4, geometry: Geometry::Paper };
        let jobs = vec![job(); 3];
        assert_eq!(outage_batch(&sc, &jobs, &opts), outage_batch_with_cancel(&sc, &jobs, &opts, &Cancel::new()));
    }
}
