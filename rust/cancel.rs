//! Cooperative cancellation of long computations.
//!
//! A [`Cancel`] token is polled by the parallel loops between chunks of work (Monte
//! Carlo chunks, quadrature direction chunks, levels); once cancelled, the remaining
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
}
