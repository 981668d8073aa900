//! How fastlewm writes its outputs: whole or not at all.
//!
//! Every output (a dataset, a run, an export, a report, a JSON or PNG file) is built under a
//! hidden name beside its target, `.NAME.tmp-PID`, flushed to disk (`fsync` of every file and
//! of the directory) and then renamed to `NAME`, so a crash, a full disk or an interrupt never
//! leaves a half-written output under the real name. The hidden staging is removed when the
//! writer fails or is dropped, when the process gets SIGINT or SIGTERM (a handler installed on
//! first use removes every live staging path and exits with 130), and, for staging that a
//! killed process left behind (SIGKILL, power loss), at the next start that stages the same
//! name: a `.NAME.tmp-PID` whose PID no longer runs is deleted.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, Once};

/// Staging paths alive in this process, removed by the signal handler.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static HANDLER: Once = Once::new();

fn install_handler() {
    HANDLER.call_once(|| {
        // Another handler (a caller's own) wins: then cleanup is that caller's job.
        let _ = ctrlc::set_handler(|| {
            let paths = LIVE.lock().map(|l| l.clone()).unwrap_or_default();
            for p in paths {
                remove(&p);
            }
            eprintln!("interrupted: partial outputs removed");
            std::process::exit(130);
        });
    });
}

fn remove(p: &Path) {
    if p.is_dir() {
        let _ = std::fs::remove_dir_all(p);
    } else {
        let _ = std::fs::remove_file(p);
    }
}

fn register(p: &Path) {
    install_handler();
    if let Ok(mut l) = LIVE.lock() {
        l.push(p.to_path_buf());
    }
}

fn unregister(p: &Path) {
    if let Ok(mut l) = LIVE.lock() {
        l.retain(|q| q != p);
    }
}

/// `target`'s parent (`.` for a bare name) and file name.
fn split(target: &Path) -> io::Result<(PathBuf, String)> {
    let name = target
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file or directory name"))?;
    let parent = target
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    Ok((parent.to_path_buf(), name.to_string_lossy().into_owned()))
}

/// The hidden staging name of `target` for process `pid`.
pub fn staging_name(target: &Path, pid: u32) -> io::Result<PathBuf> {
    let (parent, name) = split(target)?;
    Ok(parent.join(format!(".{name}.tmp-{pid}")))
}

/// Swaps two paths atomically (both must exist).
fn exchange(a: &Path, b: &Path) -> io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(io::Error::other);
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: two NUL-terminated paths relative to the working directory.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Whether process `pid` runs (signal 0: exists, whoever owns it).
fn alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill with signal 0 sends nothing; it only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Removes `.NAME.tmp-PID` entries beside `target` whose process is gone; returns them.
pub fn sweep_stale(target: &Path) -> Vec<PathBuf> {
    let Ok((parent, name)) = split(target) else {
        return Vec::new();
    };
    let prefix = format!(".{name}.tmp-");
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return removed;
    };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        // `.NAME.tmp-PID`, or `.NAME.tmp-PID.old` (an old output moved aside by a commit).
        let pid = file.strip_prefix(&prefix).map(|p| p.strip_suffix(".old").unwrap_or(p));
        let Some(pid) = pid.and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !alive(pid) {
            remove(&e.path());
            removed.push(e.path());
        }
    }
    removed
}

/// Flushes `path` to disk: a file's data, or every file under a directory and the directories.
pub fn sync_tree(path: &Path) -> io::Result<()> {
    if path.is_dir() {
        for e in std::fs::read_dir(path)? {
            sync_tree(&e?.path())?;
        }
    }
    File::open(path)?.sync_all()
}

/// A hidden output beside `target` that becomes `target` on [`Staging::commit`] and is removed
/// otherwise (error, drop, SIGINT/SIGTERM).
#[derive(Debug)]
pub struct Staging {
    path: PathBuf,
    target: PathBuf,
    done: bool,
}

impl Staging {
    fn new(target: &Path, dir: bool) -> io::Result<Staging> {
        let (parent, _) = split(target)?;
        std::fs::create_dir_all(&parent)?;
        sweep_stale(target);
        let path = staging_name(target, std::process::id())?;
        remove(&path);
        register(&path);
        let s = Staging {
            path,
            target: target.to_path_buf(),
            done: false,
        };
        if dir {
            std::fs::create_dir(&s.path)?;
        }
        Ok(s)
    }

    /// A staging directory for `target` (created, empty).
    pub fn dir(target: &Path) -> io::Result<Staging> {
        Staging::new(target, true)
    }

    /// A staging file name for `target` (not created: the caller writes it).
    pub fn file(target: &Path) -> io::Result<Staging> {
        Staging::new(target, false)
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The final name.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Syncs the staged output, puts it in place of what `target` held (the caller decided it
    /// may go: fastlewm's own output, checked beforehand), and syncs the parent directory.
    /// A directory replaces a directory by an atomic exchange where the file system has one
    /// (Linux `renameat2`), else by moving the old one aside first: at no moment is the old
    /// output deleted before the new one has its name.
    pub fn commit(mut self) -> io::Result<()> {
        sync_tree(&self.path)?;
        let (parent, _) = split(&self.target)?;
        if self.target.is_dir() && self.path.is_dir() {
            if exchange(&self.path, &self.target).is_ok() {
                // The staging name now holds the old output (still registered: an interrupt
                // from here on removes it, as intended).
                remove(&self.path);
            } else {
                replace_moving_aside(&self.path, &self.target)?;
            }
        } else {
            std::fs::rename(&self.path, &self.target)?;
        }
        self.done = true;
        unregister(&self.path);
        File::open(&parent)?.sync_all()
    }
}

/// Replaces directory `target` by `staged`: the old one is renamed to `STAGED.old` first (swept
/// as stale if the process dies here), then removed once `staged` has the name.
fn replace_moving_aside(staged: &Path, target: &Path) -> io::Result<()> {
    let mut aside = staged.as_os_str().to_os_string();
    aside.push(".old");
    let aside = PathBuf::from(aside);
    std::fs::rename(target, &aside)?;
    register(&aside);
    let moved = std::fs::rename(staged, target);
    if moved.is_err() {
        // Put the old output back rather than leave the target missing.
        let _ = std::fs::rename(&aside, target);
    } else {
        remove(&aside);
    }
    unregister(&aside);
    moved
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.done {
            remove(&self.path);
            unregister(&self.path);
        }
    }
}

/// Writes `bytes` to `path` whole or not at all (a staged file, fsynced, renamed).
pub fn write_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |f| f.write_all(bytes))
}

/// [`write_file`] with the contents written by `fill` into the staged file.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut io::BufWriter<File>) -> io::Result<()>) -> io::Result<()> {
    let staging = Staging::file(path)?;
    let mut w = io::BufWriter::new(File::create(staging.path())?);
    fill(&mut w)?;
    w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    staging.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_committed_file_replaces_the_target_and_leaves_nothing_else() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("a.json");
        std::fs::write(&p, b"old").unwrap();
        write_file(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.json")]);
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_staging() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("a.json");
        std::fs::write(&p, b"old").unwrap();
        let e = write_with(&p, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        });
        assert!(e.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_dropped_staging_dir_vanishes_and_a_committed_one_replaces_the_target() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let s = Staging::dir(&out).unwrap();
        std::fs::write(s.path().join("x"), b"1").unwrap();
        let staged = s.path().to_path_buf();
        drop(s);
        assert!(!staged.exists() && !out.exists());
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("old"), b"0").unwrap();
        let s = Staging::dir(&out).unwrap();
        std::fs::write(s.path().join("x"), b"1").unwrap();
        s.commit().unwrap();
        assert!(out.join("x").is_file() && !out.join("old").exists());
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_directory_moved_aside_is_replaced_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let (staged, out) = (tmp.path().join(".run.tmp-1"), tmp.path().join("run"));
        std::fs::create_dir(&staged).unwrap();
        std::fs::write(staged.join("new"), b"1").unwrap();
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("old"), b"0").unwrap();
        replace_moving_aside(&staged, &out).unwrap();
        assert!(out.join("new").is_file() && !out.join("old").exists());
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
        // A staged output that cannot take the name leaves the old one where it was.
        let e = replace_moving_aside(&tmp.path().join(".run.tmp-2"), &out);
        assert!(e.is_err() && out.join("new").is_file());
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    }

    #[test]
    fn stale_staging_of_dead_processes_is_swept_and_live_ones_are_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("data");
        // A child that has exited: its PID is free (reuse within the test is not expected).
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stale = staging_name(&out, dead).unwrap();
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join("pixels.npy"), b"partial").unwrap();
        // An old output a killed commit had moved aside.
        let mut aside = stale.clone().into_os_string();
        aside.push(".old");
        let aside = PathBuf::from(aside);
        std::fs::create_dir(&aside).unwrap();
        // PID 1 runs; a name that only looks similar is not ours to touch.
        let live = staging_name(&out, 1).unwrap();
        std::fs::create_dir(&live).unwrap();
        let other = tmp.path().join(".data.tmp-notapid");
        std::fs::create_dir(&other).unwrap();
        let s = Staging::dir(&out).unwrap();
        assert!(!stale.exists() && !aside.exists(), "stale staging kept");
        assert!(live.exists() && other.exists());
        drop(s);
    }
}
