//! A parallel region held for one call: the calling thread does the work of the call
//! itself, and the pool's workers join it as helpers, round after round.
//!
//! The quadrature refines in rounds, and a fork-join per round costs twice on a small
//! machine: the thread that made the call sleeps until the pool is done (and runs its
//! own code slowly after waking), and a worker that finds no work between two rounds
//! may fall asleep and be woken again for the next. Here the caller takes chunks of a
//! round like any helper, and a helper that runs out of chunks waits `LINGER` for the
//! next round (spinning: a round's bookkeeping is shorter than a wake-up) before it
//! goes back to the pool; the caller calls it back when it publishes a round and finds
//! it gone. Waiting for the round's last chunk, the caller spins as long, then sleeps
//! until the helper that runs that chunk wakes it.
//!
//! Nothing here decides what a chunk computes or in which order results are combined:
//! [`Region::map`] returns the results in input order, so a caller that combines them
//! in that order gets the same bits whatever the number of helpers (none with one
//! pool thread: the caller then does all of the work).

use std::any::Any;
use std::cell::Cell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::Thread;
use std::time::{Duration, Instant};

use rayon::ThreadPool;

/// How long a thread spins for the next round (a helper) or for the round's last chunk
/// (the caller) before it sleeps: longer than a round's bookkeeping between two rounds
/// (a few to a few tens of microseconds), shorter than the round itself.
const LINGER: Duration = Duration::from_micros(50);
/// Spin iterations between two looks at the clock.
const SPINS_PER_LOOK: u32 = 64;

type Work = dyn Fn(usize) + Sync;

/// A round's work with its lifetime erased: valid while the round is open, that is while
/// [`Region::for_each`] that published it has not returned (it waits for every chunk, and
/// no chunk can be claimed once all are).
#[derive(Clone, Copy)]
struct WorkPtr(*const Work);

// SAFETY: the pointee is `Sync`; the pointer is only dereferenced for a claimed chunk of an
// open round (see `WorkPtr`).
unsafe impl Send for WorkPtr {}

struct Round {
    next: usize,
    n: usize,
    work: Option<WorkPtr>,
}

struct Shared {
    round: Mutex<Round>,
    /// Bumped when a round is published: what a lingering helper watches.
    generation: AtomicU64,
    /// Chunks of the open round computed (or skipped after a panic).
    finished: AtomicUsize,
    /// Per helper slot: whether a helper is in the region (running or lingering).
    joined: Vec<AtomicBool>,
    closed: AtomicBool,
    /// Whether the caller sleeps waiting for the last chunk (then the helper that finishes it wakes it).
    caller_waits: AtomicBool,
    caller: Thread,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    failed: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    /// The next chunk of the open round: its index, the round's size and work.
    fn claim(&self) -> Option<(usize, usize, WorkPtr)> {
        let mut r = lock(&self.round);
        if r.next < r.n {
            let i = r.next;
            r.next += 1;
            r.work.map(|w| (i, r.n, w))
        } else {
            None
        }
    }

    /// Runs chunk `i` (unless a chunk has panicked: the round is then only drained) and counts it.
    fn run(&self, work: &(dyn Fn(usize) + Sync), i: usize, n: usize) {
        if !self.failed.load(Ordering::Relaxed) {
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| work(i))) {
                self.failed.store(true, Ordering::Relaxed);
                lock(&self.panic).get_or_insert(p);
            }
        }
        if self.finished.fetch_add(1, Ordering::SeqCst) + 1 == n && self.caller_waits.load(Ordering::SeqCst) {
            self.caller.unpark();
        }
    }
}

/// Spins while `busy()` for up to [`LINGER`]; true if it is still busy after that.
fn linger(busy: impl Fn() -> bool) -> bool {
    let start = Instant::now();

    loop {
        for _ in 0..SPINS_PER_LOOK {
            if !busy() {
                return false;
            }
            std::hint::spin_loop();
        }
        if start.elapsed() >= LINGER {
            return busy();
        }
    }
}

/// What a helper does in the pool: chunks of every round it finds, until the region
/// closes or no round comes within [`LINGER`].
fn help(s: Arc<Shared>, slot: usize) {
    loop {
        let seen = s.generation.load(Ordering::SeqCst);
        while let Some((i, n, w)) = s.claim() {
            // SAFETY: chunk `i` of an open round is claimed (see `WorkPtr`)
            s.run(unsafe { &*w.0 }, i, n);
        }
        let idle = || s.generation.load(Ordering::SeqCst) == seen && !s.closed.load(Ordering::Relaxed);
        if linger(idle) {
            s.joined[slot].store(false, Ordering::SeqCst);
            // a round published between the last look and leaving: stay if the caller has
            // not already called another helper into this slot
            if idle() || s.joined[slot].swap(true, Ordering::SeqCst) {
                return;
            }
        }
        if s.closed.load(Ordering::Relaxed) {
            s.joined[slot].store(false, Ordering::SeqCst);
            return;
        }
    }
}

/// One call's parallel region on `pool` (see the module doc). Not `Sync`: only the thread
/// that made it publishes rounds.
pub struct Region<'a> {
    pool: &'a ThreadPool,
    shared: Arc<Shared>,
    poll: Option<(&'a dyn Fn(), Duration)>,
    polled: Cell<Instant>,
}

impl<'a> Region<'a> {
    /// A region with the calling thread and `pool`'s threads but one as helpers.
    pub fn new(pool: &'a ThreadPool) -> Self {
        let helpers = pool.current_num_threads().saturating_sub(1);
        let shared = Shared {
            round: Mutex::new(Round { next: 0, n: 0, work: None }),
            generation: AtomicU64::new(0),
            finished: AtomicUsize::new(0),
            joined: (0..helpers).map(|_| AtomicBool::new(false)).collect(),
            closed: AtomicBool::new(false),
            caller_waits: AtomicBool::new(false),
            caller: std::thread::current(),
            panic: Mutex::new(None),
            failed: AtomicBool::new(false),
        };
        Region { pool, shared: Arc::new(shared), poll: None, polled: Cell::new(Instant::now()) }
    }

    /// Calls `poll` on the calling thread at most every `every` while the region works (the
    /// Python bindings check for signals there, since the caller is busy with the work).
    pub fn with_poll(mut self, poll: &'a dyn Fn(), every: Duration) -> Self {
        self.poll = Some((poll, every));
        self
    }

    /// Threads that work in the region (the caller and the helpers).
    pub fn threads(&self) -> usize {
        self.shared.joined.len() + 1
    }

    fn poll(&self) {
        if let Some((poll, every)) = self.poll {
            if self.polled.get().elapsed() >= every {
                // a panic must not unwind out of `for_each` while helpers still run chunks
                // of the round (they borrow its closure): kept, and raised after the round
                if let Err(p) = catch_unwind(AssertUnwindSafe(poll)) {
                    self.shared.failed.store(true, Ordering::Relaxed);
                    lock(&self.shared.panic).get_or_insert(p);
                }
                self.polled.set(Instant::now());
            }
        }
    }

    /// `f(0), ..., f(n - 1)` on the caller and the helpers; returns when all are done.
    /// A panic in any of them is raised here once the round is over.
    pub fn for_each(&self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        let s = &*self.shared;
        if n <= 1 || s.joined.is_empty() {
            for i in 0..n {
                f(i);
                self.poll();
                self.raise_panic();
            }
            return;
        }
        // SAFETY (lifetime erased): this function returns only after every chunk has run
        // and none can be claimed any more; the pointer is cleared before that.
        let work = WorkPtr(unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const Work>(f) });
        {
            let mut r = lock(&s.round);
            s.finished.store(0, Ordering::Relaxed);
            *r = Round { next: 0, n, work: Some(work) };
        }
        s.generation.fetch_add(1, Ordering::SeqCst);
        for (slot, joined) in s.joined.iter().enumerate() {
            if !joined.swap(true, Ordering::SeqCst) {
                let shared = Arc::clone(&self.shared);
                self.pool.spawn(move || help(shared, slot));
            }
        }
        while let Some((i, _, _)) = s.claim() {
            s.run(f, i, n);
            self.poll();
        }
        let busy = || s.finished.load(Ordering::SeqCst) < n;
        if linger(busy) {
            s.caller_waits.store(true, Ordering::SeqCst);
            while busy() {
                std::thread::park_timeout(self.poll.map_or(Duration::from_millis(10), |(_, every)| every));
                self.poll();
            }
            s.caller_waits.store(false, Ordering::SeqCst);
        }
        lock(&s.round).work = None;
        self.raise_panic();
    }

    /// Raises the panic of a chunk or of `poll` kept during the round, if any.
    fn raise_panic(&self) {
        let s = &*self.shared;
        if s.failed.load(Ordering::Relaxed) {
            s.failed.store(false, Ordering::Relaxed);
            if let Some(p) = lock(&s.panic).take() {
                resume_unwind(p);
            }
        }
    }

    /// `f` of every item, in input order (computed as [`Region::for_each`] does).
    pub fn map<T: Sync, R: Send>(&self, items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
        let slots: Vec<Mutex<Option<R>>> = items.iter().map(|_| Mutex::new(None)).collect();
        self.for_each(items.len(), &|i| *lock(&slots[i]) = Some(f(&items[i])));
        slots.into_iter().map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()).expect("every chunk ran")).collect()
    }
}

impl Drop for Region<'_> {
    fn drop(&mut self) {
        // lingering helpers leave at once (none holds a chunk: every round is over)
        self.shared.closed.store(true, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pool(threads: usize) -> ThreadPool {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
    }

    #[test]
    fn map_keeps_input_order_and_every_item_over_many_rounds() {
        for threads in [1, 2, 3] {
            let p = pool(threads);
            let region = Region::new(&p);
            assert_eq!(region.threads(), threads);
            for n in [0, 1, 2, 7, 64] {
                let items: Vec<u64> = (0..n).collect();
                // some rounds slow enough that a helper leaves (past LINGER) and is called back
                let sleepy = n == 7;
                let out = region.map(&items, |&k| {
                    if sleepy {
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    k * k + 1
                });
                assert_eq!(out, items.iter().map(|k| k * k + 1).collect::<Vec<_>>());
                std::thread::sleep(Duration::from_micros(if sleepy { 300 } else { 0 }));
            }
        }
    }

    #[test]
    fn the_helpers_take_part() {
        // with two threads and chunks that each take a while, some run off the caller
        let p = pool(2);
        let region = Region::new(&p);
        let caller = std::thread::current().id();
        let items: Vec<usize> = (0..16).collect();
        let elsewhere = region.map(&items, |_| {
            std::thread::sleep(Duration::from_millis(2));
            std::thread::current().id() != caller
        });
        assert!(elsewhere.iter().any(|&e| e), "every chunk ran on the caller");
        assert!(elsewhere.iter().any(|&e| !e), "the caller took no chunk");
    }

    #[test]
    fn a_panic_in_a_chunk_is_raised_by_the_caller_after_the_round() {
        let p = pool(2);
        let region = Region::new(&p);
        let done = AtomicUsize::new(0);
        let items: Vec<usize> = (0..32).collect();
        let r = catch_unwind(AssertUnwindSafe(|| {
            region.map(&items, |&k| {
                if k == 5 {
                    panic!("chunk 5");
                }
                done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        let msg = r.unwrap_err();
        assert_eq!(msg.downcast_ref::<&str>(), Some(&"chunk 5"));
        assert!(done.load(Ordering::Relaxed) < 32);
        // the region works on afterwards
        assert_eq!(region.map(&items, |&k| k), items);
    }

    #[test]
    fn a_panic_in_poll_is_raised_only_once_no_chunk_runs() {
        // the helper's chunks borrow the round's closure: the poll's panic must wait for them
        for threads in [1, 2] {
            let p = pool(threads);
            let poll = || panic!("poll");
            let region = Region::new(&p).with_poll(&poll, Duration::ZERO);
            let running = AtomicUsize::new(0);
            let started = AtomicUsize::new(0);
            let items: Vec<usize> = (0..16).collect();
            let r = catch_unwind(AssertUnwindSafe(|| {
                region.for_each(items.len(), &|_| {
                    running.fetch_add(1, Ordering::SeqCst);
                    started.fetch_add(1, Ordering::SeqCst);
                    std::thread::sleep(Duration::from_millis(2));
                    running.fetch_sub(1, Ordering::SeqCst);
                })
            }));
            let running_then = running.load(Ordering::SeqCst);
            assert_eq!(r.unwrap_err().downcast_ref::<&str>(), Some(&"poll"), "{threads} threads");
            assert_eq!(running_then, 0, "{threads} threads: a chunk still ran when the panic came out");
            assert!(started.load(Ordering::SeqCst) >= 1);
        }
    }

    #[test]
    fn poll_runs_on_the_caller_while_it_waits() {
        // a helper's chunk ends only once the caller has polled five times, which it can
        // only do while it waits for that chunk (it has none of its own left by then)
        let p = pool(2);
        let polls = AtomicUsize::new(0);
        let poll = || {
            polls.fetch_add(1, Ordering::SeqCst);
        };
        let region = Region::new(&p).with_poll(&poll, Duration::from_millis(1));
        let caller = std::thread::current().id();
        let items: Vec<usize> = (0..50).collect();
        let seen = region.map(&items, |_| {
            if std::thread::current().id() == caller {
                std::thread::sleep(Duration::from_millis(1));
                return None;
            }
            let start = Instant::now();
            let before = polls.load(Ordering::SeqCst);
            while polls.load(Ordering::SeqCst) < before + 5 && start.elapsed() < Duration::from_secs(2) {
                std::thread::sleep(Duration::from_micros(100));
            }
            Some(polls.load(Ordering::SeqCst) - before)
        });
        let helped: Vec<usize> = seen.into_iter().flatten().collect();
        assert!(!helped.is_empty(), "the helper took no chunk");
        assert!(helped.iter().all(|&n| n >= 5), "polls during the helper's chunks: {helped:?}");
    }
}
