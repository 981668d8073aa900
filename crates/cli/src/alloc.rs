//! glibc malloc settings for burn's allocation pattern. burn's CPU backend allocates a fresh
//! buffer for every tensor op; with glibc's defaults, buffers above the (adaptive) mmap
//! threshold come from `mmap` and go back with `munmap`, so each training step pays page
//! faults and TLB shootdowns to zero-fill the same memory again. Keeping blocks up to 32 MiB
//! (glibc's ceiling for the threshold) on the heap and never trimming it back measured 8-13%
//! off a Fast-LeWM `small` training step (`fastlewm bench train`); see docs/bench-torch.md.

/// Applies the settings; call once, first thing in `main`.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator tunables; called before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
