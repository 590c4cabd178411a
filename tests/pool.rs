//! The frame pool's keepers (`wavetank::pool`): they start for a frame that runs alone in
//! the process, end with it (by return or panic), and step aside when a second frame
//! starts. The tests take a lock so that they run one at a time: each needs to know how
//! many frames the process is running.

use rayon::prelude::*;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};
use wavetank::pool::FramePool;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn alone() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The keepers a frame alone in the process gets on a pool of `threads` workers: one on
/// every other worker, but never more than the cores beside its own (more would spin where
/// its jobs must run).
fn keepers_for(threads: usize) -> usize {
    threads.min(wavetank::pool::cores()) - 1
}

/// Waits up to 5 s for `pool` to have `n` keepers; false if it does not.
fn keepers_become(pool: &FramePool, n: usize) -> bool {
    let t0 = Instant::now();
    while pool.keepers_running() != n {
        if t0.elapsed() > Duration::from_secs(5) {
            return false;
        }
        std::thread::yield_now();
    }
    true
}

#[test]
fn loops_give_the_same_sums_with_keepers_and_the_keepers_end() {
    let _one = alone();
    for threads in [1, 2, 3, 4 * wavetank::pool::cores()] {
        let pool = FramePool::new(threads).unwrap();
        let keepers = keepers_for(threads);
        for round in 0..20u64 {
            let (sum, kept) = pool.run_frame(true, || {
                let kept = keepers_become(&pool, keepers);
                // nested installs run in place, parallel loops complete
                let a: u64 = pool.install(|| (0..10_000u64).into_par_iter().sum());
                let b: u64 = (0..1000u32)
                    .into_par_iter()
                    .with_max_len(1)
                    .map(|k| k as u64 * round)
                    .sum();
                (a + b, kept)
            });
            assert_eq!(sum, 49_995_000 + 499_500 * round);
            assert!(
                kept,
                "{threads} threads: the frame did not get {keepers} keepers"
            );
            // every keeper returns once its frame is over
            assert!(keepers_become(&pool, 0), "a keeper still spins");
        }
    }
}

#[test]
fn a_frame_that_panics_stops_its_keepers() {
    let _one = alone();
    let pool = FramePool::new(2).unwrap();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        pool.run_frame(true, || -> u64 {
            assert!(keepers_become(&pool, keepers_for(2)));
            let s: u64 = (0..1000u64).into_par_iter().sum();
            assert_eq!(s, 0, "a deliberate panic");
            s
        })
    }));
    assert!(r.is_err());
    assert!(
        keepers_become(&pool, 0),
        "a keeper still spins after the panic"
    );
    // and the pool still runs frames, with keepers
    let (s, kept) = pool.run_frame(true, || {
        let kept = keepers_become(&pool, keepers_for(2));
        ((0..10u64).into_par_iter().sum::<u64>(), kept)
    });
    assert_eq!(s, 45);
    assert!(kept);
}

#[test]
fn keepers_step_aside_while_a_second_frame_runs() {
    let _one = alone();
    let (a, b) = (FramePool::new(2).unwrap(), FramePool::new(2).unwrap());
    let (started_tx, started_rx) = std::sync::mpsc::channel();
    let (end_tx, end_rx) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|s| {
        // frame A runs alone first and gets its keeper
        let a = &a;
        let first = s.spawn(move || {
            a.run_frame(true, move || {
                let kept = keepers_become(a, keepers_for(2));
                started_tx.send(()).unwrap();
                // until frame B has looked at A's keeper
                end_rx.recv().unwrap();
                let sum: u64 = (0..1000u64).into_par_iter().sum();
                (kept, sum)
            })
        });
        started_rx.recv().unwrap();
        // frame B starts while A runs: B starts no keeper, and A's returns
        let (a_left, b_kept) = b.run_frame(true, || {
            let a_left = keepers_become(a, 0);
            std::thread::sleep(Duration::from_millis(20));
            (a_left, b.keepers_running())
        });
        end_tx.send(()).unwrap();
        let (a_kept, sum) = first.join().unwrap();
        assert!(a_kept, "frame A, alone, got no keeper");
        assert!(a_left, "frame A's keeper kept spinning beside frame B");
        assert_eq!(b_kept, 0, "frame B started a keeper beside frame A");
        assert_eq!(sum, 499_500);
    });
    // alone again: keepers again
    let kept = b.run_frame(true, || keepers_become(&b, keepers_for(2)));
    assert!(
        kept,
        "keepers did not come back once the process ran one frame again"
    );
}
