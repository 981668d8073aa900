//! Reusable activation buffers. Each worker thread takes one `Scratch` from the pool for a
//! chunk of candidates and gives it back, so after the first plan no call allocates.

use std::sync::Mutex;

/// Named growable buffers; `grow` hands out a slice of the asked length, reallocating only
/// when a larger call than any before comes in.
#[derive(Default)]
pub struct Scratch {
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    pub c: Vec<f32>,
    pub d: Vec<f32>,
    pub e: Vec<f32>,
    pub f: Vec<f32>,
    pub g: Vec<f32>,
    pub h: Vec<f32>,
    pub kv: Vec<f32>,
    /// Every latent of a LeWM chunk when the caller wants only some of them.
    pub full: Vec<f32>,
}

/// `buf[..len]`, grown (zero-filled) if shorter.
pub fn grow(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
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
