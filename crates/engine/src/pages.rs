//! Zeroed f32 buffers on 2 MiB pages for the packed weights. A plan streams ~30 MiB of weight
//! panels from L3 per CEM iteration; on 4 KiB pages every new panel block is also a TLB miss
//! (the second-level TLB covers 8 MiB), on 2 MiB pages the whole model fits the TLB. Linux
//! gives an anonymous region huge pages when it is 2 MiB aligned and `madvise(MADV_HUGEPAGE)`d
//! (transparent huge pages in `madvise` mode, the common default); elsewhere, or when the
//! kernel refuses, the buffer is an ordinary one and only the TLB benefit is lost.

use std::ops::{Deref, DerefMut};
use std::ptr::NonNull;

/// Huge page size and alignment.
const HUGE: usize = 2 << 20;
/// Buffers smaller than this stay on ordinary pages (rounding them up would waste memory).
const MIN_HUGE_BYTES: usize = 1 << 20;

pub struct PageBuf {
    ptr: NonNull<f32>,
    len: usize,
    /// The whole mapping (base, bytes) when the buffer is its own 2 MiB-aligned `mmap`.
    mapping: Option<(NonNull<libc::c_void>, usize)>,
}

// SAFETY: PageBuf owns its memory exclusively, like a Vec<f32>.
unsafe impl Send for PageBuf {}
// SAFETY: shared access is read-only through `Deref`.
unsafe impl Sync for PageBuf {}

impl PageBuf {
    /// `len` zeros; on huge pages when `len` floats are at least 1 MiB (Linux).
    pub fn zeroed(len: usize) -> Self {
        Self::zeroed_from(len, MIN_HUGE_BYTES)
    }

    /// `len` zeros; on huge pages when they take at least `min_bytes` (Linux).
    pub fn zeroed_from(len: usize, min_bytes: usize) -> Self {
        let bytes = len * size_of::<f32>();
        if bytes >= min_bytes.max(MIN_HUGE_BYTES)
            && let Some(b) = Self::mapped(len)
        {
            return b;
        }
        let mut v = std::mem::ManuallyDrop::new(vec![0f32; len].into_boxed_slice());
        let ptr = NonNull::new(v.as_mut_ptr()).expect("boxed slice pointer");
        Self {
            ptr,
            len,
            mapping: None,
        }
    }

    /// An anonymous mapping (zero-filled by the kernel) with a 2 MiB-aligned start inside it,
    /// advised for huge pages before anything touches it.
    #[cfg(target_os = "linux")]
    fn mapped(len: usize) -> Option<Self> {
        let bytes = (len * size_of::<f32>()).next_multiple_of(HUGE);
        let total = bytes + HUGE;
        // SAFETY: a fresh private anonymous mapping; no existing memory is affected.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                total,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if base == libc::MAP_FAILED {
            return None;
        }
        let aligned = (base as usize).next_multiple_of(HUGE);
        // SAFETY: [aligned, aligned + bytes) lies inside the mapping (HUGE bytes of slack); the
        // advice only changes how the kernel backs it, and failing (no THP) is harmless.
        unsafe { libc::madvise(aligned as *mut libc::c_void, bytes, libc::MADV_HUGEPAGE) };
        Some(Self {
            ptr: NonNull::new(aligned as *mut f32)?,
            len,
            mapping: Some((NonNull::new(base)?, total)),
        })
    }

    #[cfg(not(target_os = "linux"))]
    fn mapped(_len: usize) -> Option<Self> {
        None
    }
}

impl Deref for PageBuf {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        // SAFETY: ptr holds len initialised floats for the life of self.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl DerefMut for PageBuf {
    fn deref_mut(&mut self) -> &mut [f32] {
        // SAFETY: as above, and &mut self is exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl Clone for PageBuf {
    fn clone(&self) -> Self {
        let mut copy = Self::zeroed(self.len);
        copy.copy_from_slice(self);
        copy
    }
}

impl std::fmt::Debug for PageBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PageBuf({} floats, mapped: {})", self.len, self.mapping.is_some())
    }
}

impl Drop for PageBuf {
    fn drop(&mut self) {
        match self.mapping {
            // SAFETY: the mapping made in `mapped`, unmapped once.
            Some((base, total)) => unsafe {
                libc::munmap(base.as_ptr(), total);
            },
            // SAFETY: made from a boxed slice of len floats in `zeroed`.
            None => unsafe {
                drop(Box::from_raw(std::ptr::slice_from_raw_parts_mut(
                    self.ptr.as_ptr(),
                    self.len,
                )));
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_and_large_buffers_are_zeroed_writable_and_clone() {
        for len in [0, 5, 300_000, 700_000] {
            let mut b = PageBuf::zeroed(len);
            assert_eq!(b.len(), len);
            assert!(b.iter().all(|&v| v == 0.0));
            b.iter_mut().enumerate().for_each(|(i, v)| *v = i as f32);
            let c = b.clone();
            assert_eq!(&c[..], &b[..]);
            if cfg!(target_os = "linux") {
                assert_eq!(b.mapping.is_some(), len * 4 >= MIN_HUGE_BYTES);
            }
            if let Some((_, total)) = b.mapping {
                assert_eq!(b.ptr.as_ptr() as usize % HUGE, 0);
                assert!(total >= len * 4 + HUGE);
            }
        }
    }
}
