//! Reusable activation buffers. Each worker thread takes one `Scratch` from the pool for a
//! chunk of candidates and gives it back, so after the first plan no call allocates.

use std::sync::Mutex;

use crate::pages::PageBuf;

/// A growable buffer of floats; from HUGE_FROM on it lives on 2 MiB pages ([`PageBuf`]).
/// LeWM's key/value cache (22 MiB per 150 candidates) and modulations (20 MiB) are read and
/// written a row at a time across their whole span every rollout step: on 4 KiB pages nearly
/// every such row was a TLB miss.
#[derive(Default)]
pub struct Buf(Option<PageBuf>);

/// Smaller buffers stay on the heap: a hidden-layer tile (~1.5 MiB) on a 2 MiB-aligned start
/// shares its cache sets with the start of every weight matrix.
const HUGE_FROM: usize = 4 << 20;

impl Buf {
    pub fn len(&self) -> usize {
        self.0.as_ref().map_or(0, |b| b.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Named growable buffers; `grow` hands out a slice of the asked length, reallocating only
/// when a larger call than any before comes in.
#[derive(Default)]
pub struct Scratch {
    pub a: Buf,
    pub b: Buf,
    pub c: Buf,
    pub d: Buf,
    pub e: Buf,
    pub f: Buf,
    pub g: Buf,
    pub h: Buf,
    pub kv: Buf,
    /// One head group's keys/values of a sliding LeWM window, for one layer's attention.
    pub window_kv: Buf,
    /// Every latent of a LeWM chunk when the caller wants only some of them.
    pub full: Buf,
}

/// `buf[..len]`, grown if shorter (what it held is kept; the new part is zero).
pub fn grow(buf: &mut Buf, len: usize) -> &mut [f32] {
    if buf.len() < len {
        let mut bigger = PageBuf::zeroed_from(len, HUGE_FROM);
        if let Some(old) = &buf.0 {
            bigger[..old.len()].copy_from_slice(old);
        }
        buf.0 = Some(bigger);
    }
    match &mut buf.0 {
        Some(b) => &mut b[..len],
        None => &mut [],
    }
}

/// A stack of scratch sets shared by the workers.
#[derive(Default)]
pub struct ScratchPool {
    free: Mutex<Vec<Scratch>>,
}

impl ScratchPool {
    pub fn take(&self) -> Scratch {
        self.free.lock().map(|mut v| v.pop()).ok().flatten().unwrap_or_default()
    }

    pub fn put(&self, s: Scratch) {
        if let Ok(mut v) = self.free.lock() {
            v.push(s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grow_keeps_contents_and_zeroes_the_new_part() {
        let mut b = Buf::default();
        assert!(grow(&mut b, 0).is_empty());
        grow(&mut b, 3).copy_from_slice(&[1.0, 2.0, 3.0]);
        // Past HUGE_FROM: a new mapping on huge pages, the old values copied over.
        let big = grow(&mut b, 1_200_000);
        assert_eq!(&big[..4], &[1.0, 2.0, 3.0, 0.0]);
        assert!(big[3..].iter().all(|&v| v == 0.0));
        // Shorter asks reuse the buffer.
        assert_eq!(grow(&mut b, 2), &[1.0, 2.0]);
        assert_eq!(b.len(), 1_200_000);
    }
}
