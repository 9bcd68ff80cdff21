//! Atomic file output: write into a temporary file beside the target, then rename over it.
//! A crash or an error part-way leaves the previous state (no file, or the old file) intact.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

/// Temporary files are named `.lidar-ood-*.tmp`, so a run can find those a killed process left.
pub const TEMP_PREFIX: &str = ".lidar-ood-";
pub const TEMP_SUFFIX: &str = ".tmp";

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
    builder.prefix(TEMP_PREFIX).suffix(TEMP_SUFFIX);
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
