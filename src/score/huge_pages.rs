//! Large buffers of the point pools in anonymous memory asked for in 2 MiB pages (Linux's
//! transparent huge pages, given on request in its `madvise` mode, the common default). The
//! pools of a real multi split hold 30 MB of keys: in 4 KiB pages that is 7 000 page faults,
//! each with its zeroing (about 2.5 µs a page here), and the scatter of the keys into their
//! buckets missed the TLB on nearly every write. Advice only: the memory and its contents are
//! the same either way, and where the system gives no huge pages nothing changes.

use bytemuck::Pod;
use memmap2::{Advice, MmapMut};

/// A growable buffer of plain values, `len` of them in use: in an ordinary allocation while it
/// is small (a pool of a few points, as a test or a Python caller may keep), then in an
/// anonymous mapping of its own, asked for in huge pages before it is touched.
pub struct HugeVec<T: Pod> {
    /// The values while they fit in [`HugeVec::SMALL_BYTES`], initialised up to its own length
    /// (the room after the values included).
    small: Vec<T>,
    /// The values once they outgrow it (zero-filled by the system, so the room after them is
    /// valid values too).
    map: Option<MmapMut>,
    len: usize,
}

impl<T: Pod> HugeVec<T> {
    /// The most an ordinary allocation holds (the first mapping takes twice this).
    const SMALL_BYTES: usize = 2 << 20;

    pub fn new() -> Self {
        HugeVec {
            small: Vec::new(),
            map: None,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    /// How many values fit without growing.
    pub fn capacity(&self) -> usize {
        match &self.map {
            Some(m) => m.len() / std::mem::size_of::<T>(),
            None => self.small.len(),
        }
    }

    pub fn as_slice(&self) -> &[T] {
        &self.room()[..self.len]
    }

    /// The room for at least `n` more values after the ones in use (grown first if need be):
    /// what is written there is kept by [`HugeVec::commit`].
    pub fn spare(&mut self, n: usize) -> &mut [T] {
        let len = self.len;
        &mut self.room_for(n)[len..]
    }

    /// Every value there is room for once there is room for `n` more: those in use, then the
    /// room after them (kept by [`HugeVec::commit`]).
    pub fn room_for(&mut self, n: usize) -> &mut [T] {
        self.reserve(n);
        self.room_mut()
    }

    /// Take the first `n` values of the room into use.
    pub fn commit(&mut self, n: usize) {
        assert!(self.len + n <= self.capacity(), "commit beyond the room");
        self.len += n;
    }

    pub fn extend_from_slice(&mut self, values: &[T]) {
        self.spare(values.len())[..values.len()].copy_from_slice(values);
        self.len += values.len();
    }

    /// Every value that fits, in use or not.
    fn room(&self) -> &[T] {
        match &self.map {
            Some(m) => bytemuck::cast_slice(&m[..]),
            None => &self.small,
        }
    }

    fn room_mut(&mut self) -> &mut [T] {
        match &mut self.map {
            Some(m) => bytemuck::cast_slice_mut(&mut m[..]),
            None => &mut self.small,
        }
    }

    /// Room for `n` more: the ordinary allocation grown while it stays small, else the mapping
    /// to twice the capacity (or more), its new pages advised before they are touched: moved by
    /// the kernel on Linux (no copy, and no new pages for the values: every page the system
    /// hands out it zeroes, which dominated once the values were copied into fresh huge pages
    /// at each growth), copied into a new mapping elsewhere.
    fn reserve(&mut self, n: usize) {
        let need = self.len.checked_add(n).expect("capacity overflow");
        if need <= self.capacity() {
            return;
        }
        let size = std::mem::size_of::<T>();
        if self.map.is_none() && need * size <= Self::SMALL_BYTES {
            self.small.resize(need, T::zeroed());
            return;
        }
        let bytes = (need * size)
            .max(2 * self.capacity() * size)
            .max(2 * Self::SMALL_BYTES)
            .next_multiple_of(2 << 20);
        if let Some(map) = &mut self.map {
            if grow_in_place(map, bytes) {
                return;
            }
        }
        let mut map = MmapMut::map_anon(bytes)
            .unwrap_or_else(|e| panic!("no memory for {bytes} bytes of score pools: {e}"));
        // Advice only (see the module): ignored where it cannot be taken.
        let _ = map.advise(Advice::HugePage);
        let old = self.as_slice();
        bytemuck::cast_slice_mut(&mut map[..])[..old.len()].copy_from_slice(old);
        self.map = Some(map);
        self.small = Vec::new();
    }
}

/// Grow an anonymous mapping to `bytes` by `mremap` (the kernel may move it: its pages go
/// along, the new ones are zero-filled and inherit the advice); false where that fails.
#[cfg(target_os = "linux")]
fn grow_in_place(map: &mut MmapMut, bytes: usize) -> bool {
    // SAFETY: the mapping is anonymous and private to this buffer (no file whose end it could
    // pass, no other view of it), and it is borrowed mutably here, so nothing points into it
    // while it moves.
    let moved = unsafe { map.remap(bytes, memmap2::RemapOptions::new().may_move(true)) };
    moved.is_ok()
}

#[cfg(not(target_os = "linux"))]
fn grow_in_place(_: &mut MmapMut, _: usize) -> bool {
    false
}

impl<T: Pod> Default for HugeVec<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Pod> Clone for HugeVec<T> {
    fn clone(&self) -> Self {
        let mut v = Self::new();
        v.extend_from_slice(self.as_slice());
        v
    }
}

impl<T: Pod + std::fmt::Debug> std::fmt::Debug for HugeVec<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HugeVec")
            .field("len", &self.len)
            .field("capacity", &self.capacity())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_survive_growth_and_the_room_is_kept_by_commit_only() {
        let mut v = HugeVec::<u32>::new();
        assert!(v.len() == 0 && v.as_slice().is_empty());
        let mut want = Vec::new();
        // Past the ordinary allocation (512 Ki u32) and the first mapping (1 Mi), in pieces
        // of odd sizes.
        for (i, piece) in [1usize, 1000, 700_000, 3, 900_000, 1_500_001]
            .iter()
            .enumerate()
        {
            let vals: Vec<u32> = (0..*piece).map(|k| (k as u32) ^ (i as u32) << 24).collect();
            if i % 2 == 0 {
                v.extend_from_slice(&vals);
            } else {
                let room = v.spare(vals.len() + 5);
                room[..vals.len()].copy_from_slice(&vals);
                room[vals.len()] = 7; // written but not committed: not kept
                v.commit(vals.len());
            }
            want.extend_from_slice(&vals);
            assert_eq!(v.as_slice(), &want[..], "after piece {i}");
            assert!(v.capacity() >= v.len());
        }
        let c = v.clone();
        assert_eq!(c.as_slice(), v.as_slice());
        v.room_for(0)[5] = 99;
        assert_eq!((c.as_slice()[5], v.as_slice()[5]), (want[5], 99));
        // The whole room: the values in use, then at least the room asked for.
        let len = v.len();
        assert!(v.room_for(10).len() >= len + 10);
        assert_eq!(&v.room_for(0)[6..len], &want[6..]);
    }

    #[test]
    #[should_panic(expected = "commit beyond the room")]
    fn a_commit_beyond_the_room_is_refused() {
        let mut v = HugeVec::<u8>::new();
        let room = v.spare(3).len();
        v.commit(room + 1);
    }
}
