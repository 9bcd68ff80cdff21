//! Atomic file output: write into a temporary file beside the target, then rename over it.
//! A crash or an error part-way leaves the previous state (no file, or the old file) intact.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

/// Temporary files are named `.lidar-ood-<host>.<pid>.<random>.tmp`, so a run can find those a
/// killed process left, and tell them from those a live one is writing (`temporary_writer`).
pub const TEMP_PREFIX: &str = ".lidar-ood-";
pub const TEMP_SUFFIX: &str = ".tmp";

/// This machine's name as temporaries carry it: letters, digits, `-` and `_` only.
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it or
    // truncates, and the name is read up to the first NUL.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name: String = String::from_utf8_lossy(if ok { &buf[..end] } else { b"unknown" })
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() {
        "unknown".into()
    } else {
        name
    }
}

/// `<host>.<pid>`: who writes a temporary, a claim or a lock.
pub fn writer_tag() -> String {
    format!("{}.{}", host_name(), std::process::id())
}

/// The (host, pid) a temporary's name says wrote it; None for a name of another form (an
/// earlier version's).
pub fn temporary_writer(name: &str) -> Option<(String, u32)> {
    let inner = name.strip_prefix(TEMP_PREFIX)?.strip_suffix(TEMP_SUFFIX)?;
    let mut parts = inner.rsplitn(3, '.');
    let (_random, pid, host) = (parts.next()?, parts.next()?, parts.next()?);
    Some((host.to_string(), pid.parse().ok()?))
}

/// Write a file atomically. `fill` streams the content; if it fails, nothing appears at `path`.
pub fn write_atomic<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    write_atomic_inner(path, fill, None)
}

/// Write a file atomically and return the SHA-256 of what was written. Each buffered chunk is
/// hashed as it goes out, while it is still in cache (one pass over the bytes, not two).
pub fn write_atomic_hashed<F>(path: &Path, fill: F) -> Result<[u8; 32]>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    let mut hasher = Sha256::new();
    write_atomic_inner(path, fill, Some(&mut hasher))?;
    Ok(hasher.finalize().into())
}

/// A writer that hashes exactly the bytes its inner writer accepted.
struct Hashing<'h, W> {
    inner: W,
    hasher: &'h mut Sha256,
}

impl<W: Write> Write for Hashing<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

fn write_atomic_inner<F>(path: &Path, fill: F, hasher: Option<&mut Sha256>) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut builder = tempfile::Builder::new();
    let prefix = format!("{TEMP_PREFIX}{}.", writer_tag());
    builder.prefix(&prefix).suffix(TEMP_SUFFIX);
    // tempfile creates 0600 files; a dataset is meant to be shared (the umask still applies).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
    let tmp = builder.tempfile_in(dir).map_err(|e| Error::io(dir, e))?;
    {
        let file: &File = tmp.as_file();
        let mut w: BufWriter<Box<dyn Write + '_>> = BufWriter::with_capacity(
            1 << 16,
            match hasher {
                Some(hasher) => Box::new(Hashing {
                    inner: file,
                    hasher,
                }),
                None => Box::new(file),
            },
        );
        fill(&mut w).map_err(|e| Error::io(path, e))?;
        w.flush().map_err(|e| Error::io(path, e))?;
    }
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temporary_names_its_writer() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a.bin");
        let _ = write_atomic(&target, |w| {
            let names: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            assert_eq!(names.len(), 1);
            let (host, pid) = temporary_writer(&names[0]).unwrap();
            assert_eq!((host, pid), (host_name(), std::process::id()));
            w.write_all(b"x")
        });
        assert_eq!(temporary_writer(".lidar-ood-abc123.tmp"), None);
        assert_eq!(
            temporary_writer(".lidar-ood-node-7.4242.Xy12ab.tmp"),
            Some(("node-7".into(), 4242))
        );
    }

    #[test]
    fn failed_fill_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("scan.bin");
        let err = write_atomic(&target, |w| {
            w.write_all(&[0u8; 1000])?;
            Err(std::io::Error::other("disk on fire"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("scan.bin"), "{err}");
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn failed_overwrite_keeps_old_content() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a.label");
        write_atomic_bytes(&target, b"old").unwrap();
        let _ = write_atomic(&target, |w| {
            w.write_all(b"new-but-partial")?;
            Err(std::io::Error::other("interrupted"))
        });
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
    }
}
