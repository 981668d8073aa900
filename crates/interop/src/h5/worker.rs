//! The reader process: libhdf5 reads a file we did not write in a forked child, so that a crash
//! inside the C library on a corrupt file (fastlewm-fuzz found several in libhdf5 1.10's chunk
//! copy and in hdf5-metno's blosc filter) is a one-line error of the importing process instead
//! of a dead process, and the import's staging is cleaned up as for any other error.
//!
//! The child only opens the file, checks its layout (`read::open`) and answers requests for
//! blocks of rows (`read::block`) over a pair of pipes; it writes nothing to disk and prints
//! nothing. It is forked while holding hdf5-metno's library lock (so no other thread of the
//! parent is inside libhdf5 at that moment), closes every inherited descriptor but its two
//! pipes, ignores SIGINT (the parent decides what an interrupt does) and dies with its parent
//! (`PR_SET_PDEATHSIG`, which Linux ties to the thread that forked: a source outliving the
//! thread that opened it finds its reader killed, and says so).
//!
//! Wire format, little-endian: a reply is a tag byte (`K` ok, `E` error + message) and fields;
//! a vector is its length (u64) and its elements; a request is two u64 (rows a..b).

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};

use super::StateColumn;
use super::read::{self, Block, Layout};
use crate::InteropError;

/// A running reader process for one file.
pub(super) struct Worker {
    pid: libc::pid_t,
    path: PathBuf,
    requests: File,
    replies: File,
}

impl Worker {
    /// Forks the reader for `path`; returns it with the file's checked layout.
    pub fn spawn(path: &Path) -> Result<(Worker, Layout), InteropError> {
        let fail = |e: io::Error| InteropError::file(path, format!("cannot start the HDF5 reader process: {e}"));
        let (req_r, req_w) = std::io::pipe().map_err(fail)?;
        let (rep_r, rep_w) = std::io::pipe().map_err(fail)?;
        let (req_r, req_w, rep_r, rep_w) = (
            OwnedFd::from(req_r),
            OwnedFd::from(req_w),
            OwnedFd::from(rep_r),
            OwnedFd::from(rep_w),
        );
        let parent_ends = [req_w.as_raw_fd(), rep_r.as_raw_fd()];
        // SAFETY: fork under the library lock: the child has one thread, and no libhdf5 call
        // of another thread is half done in its copy of the library. The child never leaves
        // the lock's scope: it keeps the (reentrant) lock as the thread that forked, so its
        // own libhdf5 calls re-enter it. Releasing it in the child instead would hand it to a
        // parent thread that was waiting for it at the fork, which the child does not have,
        // and the child's next libhdf5 call would wait forever (seen when two tests read
        // HDF5 files at once).
        let pid = hdf5_metno::sync::sync(|| {
            let pid = unsafe { libc::fork() };
            if pid == 0 {
                child(path, req_r, rep_w, &parent_ends);
            }
            pid
        });
        if pid < 0 {
            return Err(fail(io::Error::last_os_error()));
        }
        let mut w = Worker {
            pid,
            path: path.to_path_buf(),
            requests: File::from(req_w),
            replies: File::from(rep_r),
        };
        let layout = w.reply("opening it", decode_layout)?;
        Ok((w, layout))
    }

    pub fn pid(&self) -> u32 {
        self.pid as u32
    }

    /// Rows `a..b` of every imported column.
    pub fn block(&mut self, a: usize, b: usize) -> Result<Block, InteropError> {
        let doing = format!("reading rows {a}..{b}");
        let mut req = Vec::with_capacity(16);
        put_u64(&mut req, a as u64);
        put_u64(&mut req, b as u64);
        if self.requests.write_all(&req).is_err() {
            return Err(self.died(&doing));
        }
        self.reply(&doing, decode_block)
    }

    /// Reads one reply; a closed pipe means the child died.
    fn reply<T>(&mut self, doing: &str, decode: fn(&mut File) -> io::Result<T>) -> Result<T, InteropError> {
        let mut tag = [0u8];
        if self.replies.read_exact(&mut tag).is_err() {
            return Err(self.died(doing));
        }
        let got = match tag[0] {
            b'K' => decode(&mut self.replies).map(Ok),
            b'E' => get_string(&mut self.replies).map(Err),
            t => Err(io::Error::other(format!("unknown reply tag {t}"))),
        };
        match got {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(message)) => Err(InteropError::file(&self.path, message)),
            Err(_) => Err(self.died(doing)),
        }
    }

    /// The error for a reader that stopped answering: how it ended, from its exit status.
    fn died(&mut self, doing: &str) -> InteropError {
        let mut status = 0;
        // SAFETY: waiting on our own child.
        let r = unsafe { libc::waitpid(self.pid, &mut status, 0) };
        self.pid = 0;
        let how = if r < 0 {
            "ended".to_string()
        } else if libc::WIFSIGNALED(status) {
            let sig = libc::WTERMSIG(status);
            format!("crashed (signal {sig}{})", signal_name(sig))
        } else {
            format!("exited with status {}", libc::WEXITSTATUS(status))
        };
        InteropError::file(
            &self.path,
            format!("the HDF5 library {how} {doing}: the file is corrupt or not one libhdf5 can read"),
        )
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if self.pid > 0 {
            // SAFETY: our own child, idle or stuck; reap it so no zombie stays behind.
            unsafe {
                libc::kill(self.pid, libc::SIGKILL);
                libc::waitpid(self.pid, std::ptr::null_mut(), 0);
            }
        }
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGSEGV => ": SIGSEGV",
        libc::SIGBUS => ": SIGBUS",
        libc::SIGABRT => ": SIGABRT",
        libc::SIGFPE => ": SIGFPE",
        libc::SIGILL => ": SIGILL",
        libc::SIGKILL => ": SIGKILL, out of memory?",
        _ => "",
    }
}

/// The child: serve `path` until the request pipe closes, then exit without running the
/// parent's destructors or atexit handlers.
fn child(path: &Path, requests: OwnedFd, replies: OwnedFd, parent_ends: &[i32]) -> ! {
    // SAFETY: the forked child adjusts its own signals and descriptors before any other work.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::signal(libc::SIGTERM, libc::SIG_DFL);
    }
    close_inherited(&[requests.as_raw_fd(), replies.as_raw_fd()], parent_ends);
    let code = match std::panic::catch_unwind(|| serve(path, File::from(requests), File::from(replies))) {
        Ok(_) => 0,
        Err(_) => 101,
    };
    // SAFETY: ends the child at once.
    unsafe { libc::_exit(code) }
}

/// Closes every descriptor above stderr except `keep`: the child must not hold other pipes'
/// ends open (another reader's requests would never see their end of file).
fn close_inherited(keep: &[i32], parent_ends: &[i32]) {
    let fds: Vec<i32> = match std::fs::read_dir("/proc/self/fd") {
        Ok(d) => d
            .flatten()
            .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse().ok()))
            .collect(),
        // Without /proc, at least this reader's own parent ends.
        Err(_) => parent_ends.to_vec(),
    };
    for fd in fds {
        if fd > 2 && !keep.contains(&fd) {
            // SAFETY: closing a descriptor this process inherited and will not use.
            unsafe { libc::close(fd) };
        }
    }
}

fn serve(path: &Path, mut requests: File, replies: File) -> io::Result<()> {
    super::blosc_threads();
    let mut out = io::BufWriter::new(replies);
    let (file, layout) = match read::open(path) {
        Ok(v) => v,
        Err(m) => return send_error(&mut out, &m),
    };
    let mut msg = vec![b'K'];
    encode_layout(&mut msg, &layout);
    out.write_all(&msg)?;
    out.flush()?;
    loop {
        let mut req = [0u8; 16];
        match requests.read_exact(&mut req) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e),
        }
        let a = u64::from_le_bytes(req[..8].try_into().unwrap()) as usize;
        let b = u64::from_le_bytes(req[8..].try_into().unwrap()) as usize;
        match read::block(&file, &layout, a, b) {
            Ok(block) => {
                msg.clear();
                msg.push(b'K');
                encode_block(&mut msg, &block);
                out.write_all(&msg)?;
                out.flush()?;
            }
            Err(m) => send_error(&mut out, &m)?,
        }
    }
}

fn send_error(out: &mut impl Write, message: &str) -> io::Result<()> {
    let mut msg = vec![b'E'];
    put_bytes(&mut msg, message.as_bytes());
    out.write_all(&msg)?;
    out.flush()
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(out: &mut Vec<u8>, v: &[u8]) {
    put_u64(out, v.len() as u64);
    out.extend_from_slice(v);
}

fn put_i64s(out: &mut Vec<u8>, v: &[i64]) {
    put_u64(out, v.len() as u64);
    v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    put_u64(out, v.len() as u64);
    v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
}

fn get_u64(r: &mut impl Read) -> io::Result<u64> {
    let mut b = [0u8; 8];
    r.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

/// `n` elements of `width` bytes: the length comes from our own child, but a child killed
/// mid-reply must not make us allocate what it never sent, so the bytes are read as they come.
fn get_raw(r: &mut impl Read, width: usize) -> io::Result<Vec<u8>> {
    let n = get_u64(r)? as usize;
    let len = n
        .checked_mul(width)
        .ok_or_else(|| io::Error::other("length overflow"))?;
    let mut v = Vec::new();
    r.take(len as u64).read_to_end(&mut v)?;
    if v.len() != len {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    Ok(v)
}

fn get_string(r: &mut impl Read) -> io::Result<String> {
    String::from_utf8(get_raw(r, 1)?).map_err(io::Error::other)
}

fn get_i64s(r: &mut impl Read) -> io::Result<Vec<i64>> {
    Ok(get_raw(r, 8)?
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect())
}

fn get_f32s(r: &mut impl Read) -> io::Result<Vec<f32>> {
    Ok(get_raw(r, 4)?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect())
}

fn encode_layout(out: &mut Vec<u8>, l: &Layout) {
    for v in [l.rows, l.image_size, l.action_dim, l.chunk_rows] {
        put_u64(out, v as u64);
    }
    put_bytes(out, l.episode_column.as_bytes());
    put_u64(out, l.state_columns.len() as u64);
    for c in &l.state_columns {
        put_bytes(out, c.name.as_bytes());
        put_u64(out, c.width as u64);
        put_u64(out, c.one_dim as u64);
    }
    put_u64(out, l.skipped.len() as u64);
    l.skipped.iter().for_each(|s| put_bytes(out, s.as_bytes()));
    put_u64(out, l.env.is_some() as u64);
    if let Some(env) = &l.env {
        put_bytes(out, env.as_bytes());
    }
    put_i64s(out, &l.ep_offset);
    put_i64s(out, &l.ep_len);
}

fn decode_layout(r: &mut File) -> io::Result<Layout> {
    let (rows, image_size, action_dim, chunk_rows) = (
        get_u64(r)? as usize,
        get_u64(r)? as usize,
        get_u64(r)? as usize,
        get_u64(r)? as usize,
    );
    let episode_column = get_string(r)?;
    let mut state_columns = Vec::new();
    for _ in 0..get_u64(r)? {
        state_columns.push(StateColumn {
            name: get_string(r)?,
            width: get_u64(r)? as usize,
            one_dim: get_u64(r)? != 0,
        });
    }
    let mut skipped = Vec::new();
    for _ in 0..get_u64(r)? {
        skipped.push(get_string(r)?);
    }
    let env = if get_u64(r)? != 0 { Some(get_string(r)?) } else { None };
    Ok(Layout {
        rows,
        image_size,
        action_dim,
        episode_column,
        state_columns,
        skipped,
        env,
        ep_offset: get_i64s(r)?,
        ep_len: get_i64s(r)?,
        chunk_rows,
    })
}

fn encode_block(out: &mut Vec<u8>, b: &Block) {
    put_bytes(out, &b.frames);
    put_f32s(out, &b.actions);
    put_i64s(out, &b.ep_idx);
    put_i64s(out, &b.step_idx);
    put_u64(out, b.states.len() as u64);
    b.states.iter().for_each(|s| put_f32s(out, s));
}

fn decode_block(r: &mut File) -> io::Result<Block> {
    let frames = get_raw(r, 1)?;
    let actions = get_f32s(r)?;
    let ep_idx = get_i64s(r)?;
    let step_idx = get_i64s(r)?;
    let mut states = Vec::new();
    for _ in 0..get_u64(r)? {
        states.push(get_f32s(r)?);
    }
    Ok(Block {
        frames,
        actions,
        ep_idx,
        step_idx,
        states,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_block_survive_the_wire() {
        let layout = Layout {
            rows: 7,
            image_size: 4,
            action_dim: 2,
            episode_column: "episode_idx".into(),
            state_columns: vec![
                StateColumn {
                    name: "proprio".into(),
                    width: 3,
                    one_dim: false,
                },
                StateColumn {
                    name: "angle".into(),
                    width: 1,
                    one_dim: true,
                },
            ],
            skipped: vec!["notes (not a dataset)".into()],
            env: Some("pusht".into()),
            ep_offset: vec![0, 3],
            ep_len: vec![3, 4],
            chunk_rows: 100,
        };
        let block = Block {
            frames: (0..=255).collect(),
            actions: vec![0.5, -1.25, f32::NAN],
            ep_idx: vec![i64::MIN, 0, i64::MAX],
            step_idx: vec![0, 1, 2],
            states: vec![vec![1.0; 9], vec![2.0; 3]],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("wire");
        let mut bytes = Vec::new();
        encode_layout(&mut bytes, &layout);
        encode_block(&mut bytes, &block);
        std::fs::write(&p, &bytes).unwrap();
        let mut f = File::open(&p).unwrap();
        assert_eq!(decode_layout(&mut f).unwrap(), layout);
        let got = decode_block(&mut f).unwrap();
        assert_eq!(got.frames, block.frames);
        assert_eq!(got.actions[..2], block.actions[..2]);
        assert!(got.actions[2].is_nan());
        assert_eq!(
            (got.ep_idx, got.step_idx, got.states),
            (block.ep_idx, block.step_idx, block.states)
        );
        // A reply cut short is an error, not a short vector.
        std::fs::write(&p, &bytes[..bytes.len() - 1]).unwrap();
        let mut f = File::open(&p).unwrap();
        decode_layout(&mut f).unwrap();
        assert!(decode_block(&mut f).is_err());
    }
}
