//! Keeping rayon's threads awake through a TD3 update.
//!
//! A rayon worker that finds no work yields for a few dozen rounds and then
//! sleeps on a futex. A TD3 update alternates passes that run side by side
//! (`rayon::join`) with short stretches on one thread (candle's loss ops,
//! the small actor), long enough for the other worker to fall asleep, and
//! waking it again costs more than the stretch: on the project's 2-vCPU
//! KVM machine a joined pass started 40 µs after its `join`, about 100 µs
//! of a 1.3 ms compact update (timed inside the join). [`keep_hot`] gives
//! the pool's other threads a job that polls for work instead of sleeping,
//! as OpenMP's active wait policy does, but bounded: a poller that has
//! found nothing for [`IDLE_LIMIT`] returns, so nothing spins between
//! training runs, and a poller can never hold up work queued beneath it
//! for longer than that (rayon runs a stolen job on top of whatever the
//! thread was waiting in).
//!
//! Which thread runs a pass does not change its sums: a pass's thread
//! count comes from [`side_by_side`](crate::engine::side_by_side) and
//! candle's setting, never from where it runs.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// How long a poller finds no work before it returns: longer than an
/// update's one-thread stretches and a training step's simulation between
/// two updates (tens of µs), far shorter than anything a person would see
/// a core spin for (rayon's own idle rounds last some 30–60 µs).
pub const IDLE_LIMIT: Duration = Duration::from_millis(1);

/// Idle polls between two reads of the clock and two yields to the OS
/// (which lets another process's thread have the core on a loaded machine).
const POLLS_PER_CHECK: u32 = 64;

/// Pollers running or queued, over every pool.
static POLLERS: AtomicUsize = AtomicUsize::new(0);

std::thread_local! {
    /// Set while this thread runs a poller.
    static POLLING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Keeps all but one of the current pool's threads polling for work until
/// each has found none for [`IDLE_LIMIT`]; a no-op in a pool of one thread
/// and while enough pollers are running.
pub fn keep_hot() {
    let wanted = rayon::current_num_threads().saturating_sub(1);
    let origin = rayon::current_thread_index();
    let mut n = POLLERS.load(Ordering::Relaxed);
    while n < wanted {
        match POLLERS.compare_exchange_weak(n, n + 1, Ordering::Relaxed, Ordering::Relaxed) {
            Ok(_) => {
                rayon::spawn(move || poll(origin));
                n += 1;
            }
            Err(now) => n = now,
        }
    }
}

/// A poller's body: run whatever work the pool has until none has come for
/// [`IDLE_LIMIT`]. It returns at once on the thread that queued it (that
/// thread is the one whose work it should pick up) and inside another
/// poller or a side-by-side pass (work queued beneath them would wait).
fn poll(origin: Option<usize>) {
    let nested = POLLING.with(std::cell::Cell::get) || crate::engine::in_side_by_side();
    if !nested && rayon::current_thread_index() != origin {
        POLLING.with(|p| p.set(true));
        let mut idle_since = Instant::now();
        let mut polls = 0u32;
        loop {
            if rayon::yield_now() == Some(rayon::Yield::Executed) {
                polls = 0;
                idle_since = Instant::now();
                continue;
            }
            polls += 1;
            if polls.is_multiple_of(POLLS_PER_CHECK) {
                if idle_since.elapsed() >= IDLE_LIMIT {
                    break;
                }
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        POLLING.with(|p| p.set(false));
    }
    POLLERS.fetch_sub(1, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wait_for_no_poller() {
        let t = Instant::now();
        while POLLERS.load(Ordering::Relaxed) > 0 {
            assert!(t.elapsed() < Duration::from_secs(5), "a poller did not return");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn pollers_start_in_pools_of_two_and_return_when_idle() {
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        one.install(keep_hot);
        assert_eq!(POLLERS.load(Ordering::Relaxed), 0, "a pool of one thread got a poller");

        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (a, b) = two.install(|| {
            keep_hot();
            assert_eq!(POLLERS.load(Ordering::Relaxed), 1);
            keep_hot();
            assert_eq!(POLLERS.load(Ordering::Relaxed), 1, "a second poller for one spare thread");
            // Work joined while the poller runs, and a join whose waiting
            // side could pick the poller up, both complete.
            rayon::join(
                || {
                    std::thread::sleep(Duration::from_millis(5));
                    rayon::current_thread_index()
                },
                rayon::current_thread_index,
            )
        });
        assert!(a.is_some() && b.is_some());
        wait_for_no_poller();
        // A poller queued from outside any pool runs too, and returns.
        two.spawn(|| ());
        keep_hot();
        wait_for_no_poller();
    }
}
