//! Per-stage device times from timestamp queries (`wgpu::Features::TIMESTAMP_QUERY`).
//!
//! Every compute pass recorded while a stage is set ([`crate::backend::Backend::set_stage`])
//! writes a timestamp at its beginning and its end (`ComputePassTimestampWrites`). The
//! queries of a frame are resolved into one buffer in the same command buffer as the
//! frame's measures and copied back with them (no readback of its own); a stage's time is
//! the sum over its passes of `(end − begin) · queue.get_timestamp_period()` — device time
//! only, the gaps between passes (host recording, waits) are not counted.
//!
//! Query sets hold [`wgpu::QUERY_SET_MAX_QUERIES`] (4096) queries, one pair per pass; a
//! frame with more passes gets further sets, resolved side by side.

use crate::sim::{StageTimes, STAGES};
use std::cell::{Cell, RefCell};

/// Queries per set (the wgpu maximum; even, so a pass's pair never straddles two sets).
const SET: u32 = wgpu::QUERY_SET_MAX_QUERIES;
/// Bytes of one set's results in the resolve buffer (a multiple of
/// `QUERY_RESOLVE_BUFFER_ALIGNMENT`).
const SET_BYTES: u64 = SET as u64 * wgpu::QUERY_SIZE as u64;

/// The timestamp queries of the passes recorded since the last resolve.
pub struct Timer {
    sets: RefCell<Vec<wgpu::QuerySet>>,
    /// Queries written since the last resolve (2 per timed pass).
    used: Cell<u32>,
    /// The stage ([`STAGES`] index) of each timed pass, in recording order.
    stages: RefCell<Vec<u8>>,
    /// `QUERY_RESOLVE | COPY_SRC`, `SET_BYTES` per set.
    resolve: RefCell<Option<wgpu::Buffer>>,
    /// Nanoseconds per timestamp tick (`Queue::get_timestamp_period`).
    period_ns: f64,
    /// Device milliseconds per stage since the last [`Timer::take`].
    acc: RefCell<StageTimes>,
}

/// What a resolve recorded: the stage of each pass, and the bytes to copy back from
/// [`Timer::resolve_buffer`].
pub struct Resolved {
    stages: Vec<u8>,
    /// Bytes of the resolve buffer holding the results (from offset 0).
    pub bytes: u64,
}

impl Timer {
    /// A timer for `queue`'s timestamps.
    pub fn new(queue: &wgpu::Queue) -> Timer {
        Timer {
            sets: RefCell::new(vec![]),
            used: Cell::new(0),
            stages: RefCell::new(vec![]),
            resolve: RefCell::new(None),
            period_ns: queue.get_timestamp_period() as f64,
            acc: RefCell::new(StageTimes::default()),
        }
    }

    /// The query set and the index of the beginning query for the next pass, which is
    /// timed under `stage` (allocating a further query set when the current one is full).
    pub fn next_pass(&self, device: &wgpu::Device, stage: usize) -> (wgpu::QuerySet, u32) {
        let q = self.used.get();
        let set = (q / SET) as usize;
        let mut sets = self.sets.borrow_mut();
        if set == sets.len() {
            sets.push(device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: SET,
            }));
        }
        self.used.set(q + 2);
        self.stages.borrow_mut().push(stage as u8);
        (sets[set].clone(), q % SET)
    }

    /// Records the resolve of every query written since the last resolve into the resolve
    /// buffer; `None` when no pass was timed.
    pub fn resolve(
        &self,
        device: &wgpu::Device,
        enc: &mut wgpu::CommandEncoder,
    ) -> Option<Resolved> {
        let used = self.used.replace(0);
        if used == 0 {
            return None;
        }
        let sets = self.sets.borrow();
        let nsets = used.div_ceil(SET) as u64;
        let need = nsets * SET_BYTES;
        let mut rb = self.resolve.borrow_mut();
        if rb.as_ref().is_none_or(|b| b.size() < need) {
            *rb = Some(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamp resolve"),
                size: need,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }));
        }
        let buf = rb.as_ref().expect("resolve buffer");
        for s in 0..nsets as u32 {
            let n = (used - s * SET).min(SET);
            enc.resolve_query_set(&sets[s as usize], 0..n, buf, s as u64 * SET_BYTES);
        }
        let bytes = (nsets - 1) * SET_BYTES + (used - (nsets as u32 - 1) * SET) as u64 * 8;
        Some(Resolved {
            stages: std::mem::take(&mut *self.stages.borrow_mut()),
            bytes,
        })
    }

    /// The buffer [`Timer::resolve`] wrote (after a resolve).
    pub fn resolve_buffer(&self) -> wgpu::Buffer {
        self.resolve.borrow().clone().expect("resolved")
    }

    /// Adds the times of a resolve's passes from the copied-back results `data`.
    pub fn accumulate(&self, r: &Resolved, data: &[u8]) {
        let mut acc = self.acc.borrow_mut();
        for (p, &stage) in r.stages.iter().enumerate() {
            let q = p as u64 * 2;
            let off = ((q / SET as u64) * SET_BYTES + (q % SET as u64) * 8) as usize;
            let (Some(b), Some(e)) = (data.get(off..off + 8), data.get(off + 8..off + 16)) else {
                continue;
            };
            let t0 = u64::from_le_bytes(b.try_into().expect("8 bytes"));
            let t1 = u64::from_le_bytes(e.try_into().expect("8 bytes"));
            if (stage as usize) < STAGES.len() {
                acc.0[stage as usize] += t1.saturating_sub(t0) as f64 * self.period_ns * 1e-6;
            }
        }
    }

    /// Whether passes were timed since the last resolve.
    pub fn has_unresolved(&self) -> bool {
        self.used.get() > 0
    }

    /// The device milliseconds per stage accumulated since the last call, and a reset.
    pub fn take(&self) -> StageTimes {
        std::mem::take(&mut *self.acc.borrow_mut())
    }
}
