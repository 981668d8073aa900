//! How a call's candidates are shared between the pool's threads: one consecutive share per
//! thread, sized in proportion to each thread's speed over the last calls.
//!
//! Why not equal shares: the host is shared, and for a second or two at a time one core runs at
//! ~60% speed while the other does not (an FMA loop on each core at once: slow in 24-30% of
//! 50 ms samples, both together in 15%). With equal shares the faster thread then idles for the
//! last third of every call. Smaller pieces claimed in turn would balance too, but each weight
//! matrix then passes fewer rows: 90/36/24-candidate pieces were ~10% slower on a quiet host.
//! A plan's calls come ~40 ms apart and a slow spell lasts ~0.5-2 s, so the last calls' speeds
//! predict the next one's.

use std::ops::Range;
use std::sync::Mutex;

/// Weight of the newest call in each thread's running speed.
const NEWEST: f64 = 1.0 / 3.0;
/// Speeds within this ratio count as equal, so timing jitter alone never unbalances the shares.
const DEADBAND: f64 = 1.1;

/// Each pool thread's recent speed, in candidates per second.
#[derive(Default)]
pub struct Balance {
    rates: Mutex<Vec<f64>>,
}

impl Balance {
    /// `0..batch` as one consecutive range per thread (some possibly empty), in proportion to
    /// the threads' recorded speeds; equal while they are within DEADBAND of each other.
    pub fn shares(&self, batch: usize, threads: usize) -> Vec<Range<usize>> {
        let threads = threads.max(1);
        let mut rates = self.rates.lock().unwrap_or_else(|e| e.into_inner());
        if rates.len() != threads || rates.iter().any(|r| !r.is_finite() || *r <= 0.0) {
            *rates = vec![1.0; threads];
        }
        let (lo, hi) = rates.iter().fold((f64::MAX, 0f64), |(l, h), &r| (l.min(r), h.max(r)));
        let weight = |t: usize| if hi < DEADBAND * lo { 1.0 } else { rates[t] };
        let total: f64 = (0..threads).map(weight).sum();
        let mut start = 0;
        let mut sofar = 0.0;
        (0..threads)
            .map(|t| {
                sofar += weight(t);
                let end = if t + 1 == threads {
                    batch
                } else {
                    ((batch as f64 * sofar / total).round() as usize).clamp(start, batch)
                };
                let share = start..end;
                start = end;
                share
            })
            .collect()
    }

    /// Thread `thread` ran `candidates` in `seconds`.
    pub fn record(&self, thread: usize, candidates: usize, seconds: f64) {
        if candidates == 0 || seconds <= 0.0 {
            return;
        }
        let mut rates = self.rates.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(r) = rates.get_mut(thread) {
            *r = (1.0 - NEWEST) * *r + NEWEST * candidates as f64 / seconds;
        }
    }
}

/// Runs `f(i, item)` for item `i` on pool thread `i`; items beyond the pool's threads run on
/// the calling thread afterwards.
pub fn on_each_thread<T: Send>(items: Vec<T>, f: impl Fn(usize, T) + Sync) {
    let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
    let take = |i: usize| {
        slots
            .get(i)
            .and_then(|s| s.lock().unwrap_or_else(|e| e.into_inner()).take())
    };
    rayon::broadcast(|ctx| {
        if let Some(item) = take(ctx.index()) {
            f(ctx.index(), item);
        }
    });
    for i in 0..slots.len() {
        if let Some(item) = take(i) {
            f(i, item);
        }
    }
}

/// `buf` cut into consecutive slices of `row` floats per candidate of each range.
pub fn split_rows<'a>(mut buf: &'a mut [f32], ranges: &[Range<usize>], row: usize) -> Vec<&'a mut [f32]> {
    let mut out = Vec::with_capacity(ranges.len());
    for r in ranges {
        let (head, tail) = std::mem::take(&mut buf).split_at_mut(r.len() * row);
        out.push(head);
        buf = tail;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_cover_the_batch_in_proportion_to_speed() {
        let b = Balance::default();
        assert_eq!(b.shares(300, 2), [0..150, 150..300]);
        assert_eq!(b.shares(1, 2), [0..1, 1..1]);
        // Jitter within the dead band keeps them equal.
        b.record(0, 150, 1.0);
        b.record(1, 150, 1.05);
        assert_eq!(b.shares(300, 2), [0..150, 150..300]);
        // Thread 1 at 60% for a while: its share shrinks toward 300 * 0.6 / 1.6 = 112.
        for _ in 0..20 {
            b.record(0, 150, 1.0);
            b.record(1, 150, 1.0 / 0.6);
        }
        let s = b.shares(300, 2);
        assert_eq!(s[0].start, 0);
        assert_eq!(s[1].end, 300);
        assert_eq!(s[0].end, s[1].start);
        assert!((186..=190).contains(&s[0].end), "{s:?}");
        // A new thread count starts equal again.
        assert_eq!(b.shares(9, 3), [0..3, 3..6, 6..9]);
    }

    #[test]
    fn every_item_runs_once() {
        let hits: Vec<Mutex<usize>> = (0..5).map(|_| Mutex::new(0)).collect();
        on_each_thread((0..5).collect(), |i, item: usize| {
            assert_eq!(i, item);
            *hits[item].lock().unwrap() += 1;
        });
        assert!(hits.iter().all(|h| *h.lock().unwrap() == 1));
        let mut buf = vec![0f32; 12];
        let parts = split_rows(&mut buf, &[0..1, 1..1, 1..3], 4);
        assert_eq!(parts.iter().map(|p| p.len()).collect::<Vec<_>>(), [4, 0, 8]);
    }
}
