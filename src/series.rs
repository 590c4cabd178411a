//! Bounded time series for charts of runs of any length.
//!
//! A chart of a run's volume or energy needs one point per frame for a run of a few
//! thousand frames, but a run of 10^7 frames would hold gigabytes of points and draw an
//! SVG of as many. [`M4Series`] keeps, for each bucket of consecutive frames, its first,
//! lowest, highest and last point — the M4 aggregation of Jugel et al., "M4: a
//! visualization-oriented time series data aggregation" (VLDB 2014) — so a line drawn
//! through the kept points has the same extremes (every spike of a single frame
//! included) and the same ends as the full series, in at most `4 × capacity` points.
//! Buckets start one frame wide (every point is kept) and double in width, pairs merged,
//! each time `capacity` buckets are full.

/// One bucket's first, lowest, highest and last `(x, y)` point.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bucket {
    first: (f64, f64),
    low: (f64, f64),
    high: (f64, f64),
    last: (f64, f64),
    /// Points folded in.
    n: u64,
}

impl Bucket {
    fn of(p: (f64, f64)) -> Bucket {
        Bucket {
            first: p,
            low: p,
            high: p,
            last: p,
            n: 1,
        }
    }

    /// Folds in the next point; a non-finite `y` is never an extreme over a finite one.
    fn push(&mut self, p: (f64, f64)) {
        let finite = p.1.is_finite();
        if finite && (p.1 < self.low.1 || !self.low.1.is_finite()) {
            self.low = p;
        }
        if finite && (p.1 > self.high.1 || !self.high.1.is_finite()) {
            self.high = p;
        }
        self.last = p;
        self.n += 1;
    }

    /// This bucket followed by `next`.
    fn merged(self, next: Bucket) -> Bucket {
        let mut b = self;
        b.push(next.low);
        b.push(next.high);
        b.last = next.last;
        b.n = self.n + next.n;
        b
    }

    /// The distinct kept points in the order they came.
    fn points(&self, out: &mut Vec<(f64, f64)>) {
        let mut mid = [self.low, self.high];
        mid.sort_by(|a, b| a.0.total_cmp(&b.0));
        for p in [self.first, mid[0], mid[1], self.last] {
            if out
                .last()
                .is_none_or(|q: &(f64, f64)| q.0 != p.0 || q.1.to_bits() != p.1.to_bits())
            {
                out.push(p);
            }
        }
    }
}

/// A time series of `(x, y)` points with `x` non-decreasing, held in bounded memory (see
/// the module docs): exact up to `capacity` points, an M4 reduction beyond.
#[derive(Clone, Debug)]
pub struct M4Series {
    capacity: usize,
    /// Points per closed bucket (a power of two).
    width: u64,
    closed: Vec<Bucket>,
    open: Option<Bucket>,
    seen: u64,
}

/// Buckets kept by [`M4Series::default`]: every frame of a run of up to 4 096 frames, at
/// most 16 384 points for a longer one.
pub const DEFAULT_CAPACITY: usize = 4096;

impl Default for M4Series {
    fn default() -> Self {
        M4Series::new(DEFAULT_CAPACITY)
    }
}

impl M4Series {
    /// An empty series of at most `capacity` buckets (rounded up to an even number ≥ 2).
    pub fn new(capacity: usize) -> M4Series {
        let capacity = capacity.max(2).next_multiple_of(2);
        M4Series {
            capacity,
            width: 1,
            closed: Vec::with_capacity(capacity),
            open: None,
            seen: 0,
        }
    }

    /// Appends a point.
    pub fn push(&mut self, x: f64, y: f64) {
        self.seen += 1;
        match &mut self.open {
            Some(b) => b.push((x, y)),
            None => self.open = Some(Bucket::of((x, y))),
        }
        if self.open.is_some_and(|b| b.n == self.width) {
            self.closed.extend(self.open.take());
            if self.closed.len() == self.capacity {
                self.closed = self
                    .closed
                    .chunks_exact(2)
                    .map(|p| p[0].merged(p[1]))
                    .collect();
                self.width *= 2;
            }
        }
    }

    /// Points pushed so far.
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// The kept points in order: every point while no more than the capacity were pushed.
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(4 * (self.closed.len() + 1));
        for b in self.closed.iter().chain(&self.open) {
            b.points(&mut out);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_series_is_kept_whole() {
        let mut s = M4Series::new(8);
        let pts: Vec<(f64, f64)> = (0..8).map(|k| (k as f64, (k * k % 5) as f64)).collect();
        for &(x, y) in &pts {
            s.push(x, y);
        }
        assert_eq!(s.points(), pts);
        assert_eq!(s.seen(), 8);
    }

    /// A long series keeps its ends, every extreme (a single-point spike too) and its
    /// bucket-wise envelope, in bounded memory.
    #[test]
    fn a_long_series_keeps_its_ends_and_extremes_in_bounded_points() {
        let cap = 64;
        let mut s = M4Series::new(cap);
        let n = 100_003u64;
        let y = |k: u64| {
            if k == 77_777 {
                9.0
            } else if k == 1_234 {
                -9.0
            } else {
                (k as f64 * 0.001).sin()
            }
        };
        for k in 0..n {
            s.push(k as f64, y(k));
        }
        let p = s.points();
        assert!(p.len() <= 4 * (cap + 1), "{} points", p.len());
        assert_eq!(p.first(), Some(&(0.0, 0.0)));
        assert_eq!(p.last(), Some(&((n - 1) as f64, y(n - 1))));
        assert!(p.contains(&(77_777.0, 9.0)) && p.contains(&(1_234.0, -9.0)));
        assert!(p.windows(2).all(|w| w[0].0 <= w[1].0), "x in order");
        // the sine's own extremes survive: highest and lowest of the rest within 1e-6
        let rest = p.iter().filter(|q| q.1.abs() < 2.0);
        let hi = rest.clone().map(|q| q.1).fold(f64::MIN, f64::max);
        let lo = rest.map(|q| q.1).fold(f64::MAX, f64::min);
        assert!(
            (hi - 1.0).abs() < 1e-6 && (lo + 1.0).abs() < 1e-6,
            "{lo} {hi}"
        );
        assert_eq!(s.seen(), n);
    }

    #[test]
    fn a_non_finite_point_never_hides_an_extreme() {
        let mut s = M4Series::new(2);
        for (k, y) in [1.0, f64::NAN, 3.0, 2.0, 0.5, 1.5, 1.0, 1.0]
            .into_iter()
            .enumerate()
        {
            s.push(k as f64, y);
        }
        let p = s.points();
        assert!(p.contains(&(2.0, 3.0)) && p.contains(&(4.0, 0.5)), "{p:?}");
    }
}
