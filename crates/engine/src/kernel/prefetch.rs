//! The prefetch of the next panel block into L2 while a pass computes, shared by the SIMD walks.
//!
//! The dynamics' weights come from L3 (a plan cycles through ~30 MiB of them): without it the
//! first tile of every block waited on them. Each row tile (or strip of one) issues its share of
//! the next block's lines through its k-loop, a few per group of k-steps: issued as a burst,
//! ~40 prefetches at a tile's start stalled it on the fill buffers.

use std::arch::x86_64::{_MM_HINT_T1, _mm_prefetch};
use std::ops::Range;

use super::Then;
use crate::packed::PackedMatrix;

/// A run of 64-byte lines (16 floats each) to prefetch.
#[derive(Clone, Copy, Debug)]
pub struct Lines {
    first: *const f32,
    count: usize,
}

impl Lines {
    pub const NONE: Lines = Lines {
        first: std::ptr::null(),
        count: 0,
    };

    fn of(block: &[f32]) -> Lines {
        Lines {
            first: block.as_ptr(),
            count: block.len() / 16,
        }
    }

    /// What the pass after panel `p` of the k-block at `k0` (depth `kc`, blocks of `kcb`) reads:
    /// the next panel of this k-block, else the first panel of the next k-block, else what the
    /// caller said follows the product.
    #[allow(clippy::too_many_arguments)]
    pub fn after(
        w: &PackedMatrix,
        panels: &Range<usize>,
        p: usize,
        k0: usize,
        kc: usize,
        kcb: usize,
        ks_end: usize,
        then: Then,
    ) -> Lines {
        if p + 1 < panels.end {
            Lines::of(w.block(p + 1, k0, kc))
        } else if k0 + kcb < ks_end {
            Lines::of(w.block(panels.start, k0 + kcb, kcb.min(ks_end - k0 - kcb)))
        } else {
            then.0
                .map_or(Lines::NONE, |(first, len)| Lines { first, count: len / 16 })
        }
    }

    /// The share of unit `unit` of `units` (the tiles of a pass), in near-equal runs.
    pub fn share(self, unit: usize, units: usize) -> Lines {
        let per = self.count.div_ceil(units.max(1));
        let from = (unit * per).min(self.count);
        let to = ((unit + 1) * per).min(self.count);
        Lines {
            // from * 16 <= the block's length.
            first: self.first.wrapping_add(from * 16),
            count: to - from,
        }
    }
}

/// Issues a tile's [`Lines`] spread over its `groups` groups of k-steps.
pub struct Issuer {
    lines: Lines,
    per_group: usize,
    issued: usize,
}

impl Issuer {
    #[inline(always)]
    pub fn new(lines: Lines, groups: usize) -> Issuer {
        Issuer {
            lines,
            per_group: lines.count.div_ceil(groups.max(1)),
            issued: 0,
        }
    }

    /// The lines of one group of k-steps.
    #[inline(always)]
    pub fn group(&mut self) {
        for _ in 0..self.per_group {
            if self.issued < self.lines.count {
                self.issue(self.issued);
                self.issued += 1;
            }
        }
    }

    /// Whatever the groups left (a loop shorter than its share).
    #[inline(always)]
    pub fn rest(&mut self) {
        for line in self.issued..self.lines.count {
            self.issue(line);
        }
        self.issued = self.lines.count;
    }

    #[inline(always)]
    fn issue(&self, line: usize) {
        // A prefetch never faults; `wrapping_add`, as a hint's block may be one a caller
        // named for a product that never came.
        // SAFETY: SSE is part of the x86-64 baseline; a prefetch reads nothing.
        unsafe { _mm_prefetch::<_MM_HINT_T1>(self.lines.first.wrapping_add(line * 16).cast()) };
    }
}
