//! The thread pool the Python bindings run the core on, safe across `fork`.
//!
//! rayon's global pool does not survive `fork`: a forked child inherits the pool's
//! bookkeeping but none of its threads, so its first parallel call would wait forever
//! for workers that do not exist (`multiprocessing` with the fork start method, and so
//! Gymnasium's async vector env, do exactly that). The bindings therefore use a pool of
//! their own that remembers the process it was built in; a call from any other process
//! (a forked child) builds a fresh pool for that process first. The parent's pool object
//! is leaked in the child, never dropped: dropping it would signal threads that do not
//! exist there. The pure Rust API is unaffected (it runs on whatever pool it is called in).
//! A one-job quadrature call runs on the calling thread with this pool's workers as
//! helpers ([`crate::region::Region`], made per call, so a fresh pool is picked up too).

use std::sync::Mutex;

use rayon::{ThreadPool, ThreadPoolBuilder};

use crate::error::{CoreError, Result};

static POOL: Mutex<Option<(u32, &'static ThreadPool)>> = Mutex::new(None);

/// This process's pool (`RAYON_NUM_THREADS` threads, else one per core), built on
/// first use in every process.
pub fn current() -> Result<&'static ThreadPool> {
    let pid = std::process::id();
    let mut slot = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((owner, pool)) = *slot {
        if owner == pid {
            return Ok(pool);
        }
    }
    let pool = ThreadPoolBuilder::new()
        .thread_name(|i| format!("thzcore-{i}"))
        .build()
        .map_err(|e| CoreError::Invalid(format!("cannot start the core's worker threads: {e}")))?;
    let pool: &'static ThreadPool = Box::leak(Box::new(pool));
    *slot = Some((pid, pool));
    Ok(pool)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_pool_per_process() {
        let a = current().unwrap() as *const ThreadPool;
        let b = current().unwrap() as *const ThreadPool;
        assert_eq!(a, b);
        assert!(current().unwrap().current_num_threads() >= 1);
    }
}
