//! Files read in place: mapped into memory and viewed as records, where a read would first copy
//! them into a buffer (for `score` that copy was the largest share of its reading). Only files
//! that are read, never written, by the run are mapped: a file truncated by another process
//! while it is mapped would end the run with SIGBUS instead of an error.

use std::marker::PhantomData;
use std::ops::Deref;
use std::path::Path;

use crate::error::{Error, Result};

/// A file's contents as `T` records, mapped read-only.
pub struct Mapped<T> {
    /// None for an empty file (a mapping cannot be empty).
    map: Option<memmap2::Mmap>,
    _records: PhantomData<T>,
}

impl<T: bytemuck::Pod> Mapped<T> {
    /// Map `path`; `Ok(Err(size))` when its size is not a whole number of records.
    pub fn open(path: &Path) -> Result<std::result::Result<Self, usize>> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let meta = file.metadata().map_err(|e| Error::io(path, e))?;
        // A directory opens on Linux and fails only at the mapping, as "No such device".
        if !meta.is_file() {
            return Err(Error::invalid(path, "not a regular file"));
        }
        let size = meta.len() as usize;
        if !size.is_multiple_of(std::mem::size_of::<T>()) {
            return Ok(Err(size));
        }
        let map = if size == 0 {
            None
        } else {
            // SAFETY: the mapping is read-only and private to this run, which never writes the
            // file; the module's comment says what another process truncating it would do.
            let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
            // The size is the one taken above: a file that changed in between is not the file
            // that was checked.
            if map.len() != size {
                return Err(Error::invalid(path, "file changed while being read"));
            }
            Some(map)
        };
        Ok(Ok(Mapped {
            map,
            _records: PhantomData,
        }))
    }
}

impl<T: bytemuck::Pod> Deref for Mapped<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // A mapping starts on a page boundary, so any record type's alignment holds.
        self.map.as_deref().map_or(&[], bytemuck::cast_slice)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_its_records_or_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole.bin");
        let values = [1.5f32, -2.0, 0.25];
        std::fs::write(&whole, bytemuck::cast_slice(&values)).unwrap();
        let m = Mapped::<f32>::open(&whole).unwrap().unwrap();
        assert_eq!(&*m, &values);

        let cut = dir.path().join("cut.bin");
        std::fs::write(&cut, [0u8; 7]).unwrap();
        assert_eq!(Mapped::<f32>::open(&cut).unwrap().err(), Some(7));

        let empty = dir.path().join("empty.bin");
        std::fs::write(&empty, []).unwrap();
        assert!(Mapped::<[f32; 4]>::open(&empty)
            .unwrap()
            .unwrap()
            .is_empty());

        let missing = dir.path().join("missing.bin");
        let e = Mapped::<u8>::open(&missing).err().unwrap().to_string();
        assert!(e.contains("missing.bin"), "{e}");

        // A folder where a file should be (a scan id reused as a folder name) is named as such.
        let folder = dir.path().join("000012.bin");
        std::fs::create_dir(&folder).unwrap();
        let e = Mapped::<f32>::open(&folder).err().unwrap().to_string();
        assert!(
            e.contains("000012.bin") && e.contains("not a regular file"),
            "{e}"
        );
    }
}
