//! The simulation's worker threads: a rayon pool, run so that a frame's parallel loops do
//! not wait for a sleeping thread to wake.
//!
//! A CPU frame runs a few dozen parallel loops between serial stretches (the pressure solve
//! is one thread for milliseconds), and it used to enter the pool from the caller's thread
//! once per stage. Left alone, rayon's idle workers go to sleep after a few dozen rounds of
//! looking for work, and each loop (and each entry into the pool and return from it) then
//! wakes a thread with a futex call. On a virtual machine that wake-up is the hypervisor
//! restarting a halted vCPU: on this project's 2-core KVM VM (session 18) a `rayon::join`
//! of two 25 µs halves took 50–66 µs right after the other worker's last job and 350 µs
//! (p90 470 µs) after 2 ms of idling, against 26 µs when the other thread spins and 52 µs
//! serially; two threads ran `tilted` pic (128², one step per frame) at 21 ms/frame
//! against one thread's 18.5 in one such hour.
//!
//! So [`FramePool::run_frame`] runs a whole frame as one job on a pool thread (the stages'
//! own [`FramePool::install`] calls then run in place), and for the frame's duration every
//! other worker runs a keeper job that looks for work with [`rayon::yield_now`] instead of
//! sleeping, so a loop's jobs are taken within a spin, not after a wake-up. Every 32 idle
//! polls a keeper yields its core to the OS ([`std::thread::yield_now`]), which costs
//! nothing on an idle machine and lets other runnable threads (other simulations, the test
//! harness) in on a busy one. The loops keep their fixed job split, so no result changes.
//!
//! Keepers only help a frame that has the machine's cores to itself. When another frame
//! runs in the same process at the same time (the test harness runs simulations side by
//! side; a program may step several), a keeper would spin on a core that the other
//! frame's threads need. So every frame counts itself in `FRAMES_RUNNING` while it
//! runs, a frame starts keepers only while it is the only one, and running keepers return
//! as soon as a second frame starts; the workers then sleep between loops as rayon's do.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// Logical cores this process may run on (1 if that cannot be read): the default thread
/// count, and the most keepers a frame runs beside its own thread.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A rayon pool with [`Self::run_frame`] (see the module docs).
pub struct FramePool {
    pool: rayon::ThreadPool,
    keep: Arc<Keep>,
    /// Keepers a frame alone in the process starts: one per worker but the frame's own,
    /// at most one per core beside it (see [`Self::start_keepers`]).
    keepers: usize,
}

/// What a [`FramePool`]'s keepers share.
struct Keep {
    /// A frame is running: the keepers look for work.
    active: AtomicBool,
    /// Keepers running now.
    live: AtomicUsize,
    /// The pool thread running the frame (it must not spin in a keeper: the frame could
    /// not go on to stop it).
    caller: AtomicUsize,
}

/// Frames running in this process now, in every [`FramePool`], with keepers or without (a
/// GPU frame on lavapipe needs the cores too): keepers run only while it is 1 (see the
/// module docs).
static FRAMES_RUNNING: AtomicUsize = AtomicUsize::new(0);

/// Idle polls between two [`std::thread::yield_now`] of a keeper.
const POLLS_PER_YIELD: u32 = 32;

impl FramePool {
    /// A pool of `threads` workers (at least 1).
    pub fn new(threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()?;
        let keep = Arc::new(Keep {
            active: AtomicBool::new(false),
            live: AtomicUsize::new(0),
            caller: AtomicUsize::new(usize::MAX),
        });
        let keepers = pool.current_num_threads().min(cores()) - 1;
        Ok(Self {
            pool,
            keep,
            keepers,
        })
    }

    /// Runs `op` on one of the pool's threads (in place when called from one).
    pub fn install<R: Send>(&self, op: impl FnOnce() -> R + Send) -> R {
        self.pool.install(op)
    }

    /// Runs `op` (one frame) as one job on a pool thread; with `keep_awake`, every other
    /// worker runs a keeper until `op` returns, if no other frame runs in the process then
    /// (see the module docs).
    pub fn run_frame<R: Send>(&self, keep_awake: bool, op: impl FnOnce() -> R + Send) -> R {
        self.pool.install(|| {
            /// Stops the keepers and ends the frame's count when the frame ends, by a
            /// return or a panic.
            struct Stop<'a>(&'a Keep);
            impl Drop for Stop<'_> {
                fn drop(&mut self) {
                    self.0.active.store(false, Ordering::Release);
                    FRAMES_RUNNING.fetch_sub(1, Ordering::AcqRel);
                }
            }
            let alone = FRAMES_RUNNING.fetch_add(1, Ordering::AcqRel) == 0;
            let _stop = Stop(&self.keep);
            if keep_awake && alone && self.keepers > 0 {
                let me = rayon::current_thread_index().unwrap_or(usize::MAX);
                self.keep.caller.store(me, Ordering::Relaxed);
                self.keep.active.store(true, Ordering::Release);
                self.start_keepers();
            }
            op()
        })
    }

    /// Keepers running now (they return shortly after their frame ends, or after a second
    /// frame starts in the process).
    pub fn keepers_running(&self) -> usize {
        self.keep.live.load(Ordering::Acquire)
    }

    /// Starts keepers until `self.keepers` run: every worker but the caller can have one,
    /// at most one per core beside the caller's (keepers of an earlier frame that have not
    /// yet seen it end count). With more workers than cores a keeper for each would spin on a core the
    /// frame's own jobs need: 1 000 workers on 2 cores ran 160× slower (session 26), so
    /// the workers beyond the cores sleep between loops as rayon's do.
    fn start_keepers(&self) {
        while self.keep.live.load(Ordering::Acquire) < self.keepers {
            self.keep.live.fetch_add(1, Ordering::AcqRel);
            let keep = self.keep.clone();
            self.pool.spawn(move || {
                if rayon::current_thread_index() != Some(keep.caller.load(Ordering::Relaxed)) {
                    let mut idle = 0u32;
                    // until the frame ends or another frame starts in the process
                    while keep.active.load(Ordering::Acquire)
                        && FRAMES_RUNNING.load(Ordering::Relaxed) == 1
                    {
                        if rayon::yield_now() == Some(rayon::Yield::Executed) {
                            idle = 0;
                            continue;
                        }
                        idle += 1;
                        if idle.is_multiple_of(POLLS_PER_YIELD) {
                            std::thread::yield_now();
                        } else {
                            std::hint::spin_loop();
                        }
                    }
                }
                keep.live.fetch_sub(1, Ordering::AcqRel);
            });
        }
    }
}
