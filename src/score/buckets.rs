//! A pool's tagged keys kept by bucket from the moment they are pooled: a key's top 14 bits
//! pick one of 16 384 buckets, and its low 18 bits, above its 4-bit tag, go into the bucket's
//! own chunks of one arena, each chunk linked to the bucket's one before it. The curve's sort
//! then takes the buckets in order, each gathered and sorted on its 18 bits. Pooled into one
//! buffer and scattered into buckets afterwards, every point was written twice, each time
//! into memory the system zeroes first: this holds a pool in half the memory. (With 4 096
//! buckets the busiest of rand's scores held 460 k values at 100 real scans, and their sort ran
//! out of L2; with 65 536 the chunks were too small to gather quickly.)

use super::huge_pages::HugeVec;

const BUCKET_BITS: u32 = 14;
const BUCKETS: usize = 1 << BUCKET_BITS;
/// The key bits a bucket's values keep.
const LOW_BITS: u32 = 32 - BUCKET_BITS;
// The sort takes the kept bits in two passes of half of them.
const _: () = assert!(LOW_BITS.is_multiple_of(2));
/// Slots a chunk: the link to the bucket's chunk before it (its index + 1; 0 for none), then
/// values. Keys spread over every bucket leave at most a chunk a bucket part-filled (32 MiB).
const CHUNK: usize = 512;

/// Tagged keys by bucket (see the module).
#[derive(Debug, Clone, Default)]
pub struct Buckets {
    /// Every chunk, in the order they were opened (the buckets' interleaved).
    arena: HugeVec<u32>,
    /// Where each bucket's next value goes in the arena: a multiple of [`CHUNK`] when its last
    /// chunk is full, or it has none (0).
    end: Vec<u32>,
}

impl Buckets {
    /// Add `keys`, the k-th with `tags[k]`.
    pub fn extend(&mut self, keys: &[u32], tags: &[u8]) {
        assert_eq!(keys.len(), tags.len(), "a tag a key");
        if self.end.is_empty() {
            self.end = vec![0; BUCKETS];
        }
        // A new chunk takes a key; past a bucket's first, it takes CHUNK - 1 of them.
        let opened = self.arena.len();
        let most = keys.len().min(BUCKETS + keys.len() / (CHUNK - 1) + 1) * CHUNK;
        assert!(
            opened + most <= u32::MAX as usize,
            "over 4 G slots in one pool of scores (split the dataset)"
        );
        let Buckets { arena, end } = self;
        let room = arena.room_for(most);
        let mut top = opened as u32;
        for (&k, &t) in keys.iter().zip(tags) {
            let b = (k >> LOW_BITS) as usize;
            let mut at = end[b];
            if at.is_multiple_of(CHUNK as u32) {
                room[top as usize] = at / CHUNK as u32;
                at = top + 1;
                top += CHUNK as u32;
            }
            room[at as usize] = ((k << BUCKET_BITS) >> BUCKET_BITS << 4) | u32::from(t);
            end[b] = at + 1;
        }
        arena.commit(top as usize - opened);
    }

    /// Append bucket `b`'s values to `out` (its chunks from the last opened back).
    fn gather(&self, b: usize, out: &mut Vec<u32>) {
        let Some(&end) = self.end.get(b) else {
            return;
        };
        if end == 0 {
            return;
        }
        let arena = self.arena.as_slice();
        let (mut chunk, mut stop) = ((end as usize - 1) / CHUNK, end as usize);
        loop {
            let start = chunk * CHUNK;
            out.extend_from_slice(&arena[start + 1..stop]);
            match arena[start] {
                0 => return,
                link => (chunk, stop) = (link as usize - 1, link as usize * CHUNK),
            }
        }
    }
}

/// Every key of `parts`, tagged (`key << 4 | tag`), handed to `f` in ascending key order a
/// bucket at a time, as the bucket's high bits (`high`, to be or-ed in) and its values (the
/// low key bits above the tag) sorted on their key bits: equal keys always in one call.
pub fn for_each_sorted_bucket(parts: &[&Buckets], mut f: impl FnMut(u64, &[u32])) {
    let (mut values, mut tmp) = (Vec::new(), Vec::new());
    for b in 0..BUCKETS {
        values.clear();
        for p in parts {
            p.gather(b, &mut values);
        }
        if values.is_empty() {
            continue;
        }
        sort_on_key_bits(&mut values, &mut tmp);
        f((b as u64) << (LOW_BITS + 4), &values);
    }
}

/// A bucket's values (18 key bits above a 4-bit tag) sorted on their key bits: two counting
/// passes of 9 bits, through `tmp` and back (the order of the tags within a key does not
/// matter).
fn sort_on_key_bits(values: &mut [u32], tmp: &mut Vec<u32>) {
    if values.len() <= 64 {
        values.sort_unstable();
        return;
    }
    const HALF: u32 = LOW_BITS / 2;
    const MASK: u32 = (1 << HALF) - 1;
    let mut count = [[0usize; 1 << HALF]; 2];
    for &p in values.iter() {
        count[0][((p >> 4) & MASK) as usize] += 1;
        count[1][((p >> (4 + HALF)) & MASK) as usize] += 1;
    }
    for c in count.iter_mut() {
        let mut sum = 0;
        for slot in c.iter_mut() {
            let n = *slot;
            *slot = sum;
            sum += n;
        }
    }
    tmp.clear();
    tmp.resize(values.len(), 0);
    for &p in values.iter() {
        let slot = &mut count[0][((p >> 4) & MASK) as usize];
        tmp[*slot] = p;
        *slot += 1;
    }
    for &p in tmp.iter() {
        let slot = &mut count[1][((p >> (4 + HALF)) & MASK) as usize];
        values[*slot] = p;
        *slot += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted(parts: &[&Buckets]) -> (Vec<u64>, Vec<(u64, u64)>) {
        let (mut all, mut spans) = (Vec::new(), Vec::new());
        for_each_sorted_bucket(parts, |high, values| {
            let tagged: Vec<u64> = values.iter().map(|&v| high | u64::from(v)).collect();
            spans.push((tagged[0] >> 4, tagged[tagged.len() - 1] >> 4));
            all.extend(tagged);
        });
        (all, spans)
    }

    #[test]
    fn every_key_comes_once_with_its_tag_in_ascending_order_and_ties_in_one_bucket() {
        let mut next = crate::score::curve::tests::xorshift(0x9e37_79b9_7f4a_7c15);
        // Spread keys (every bucket), clustered ones (few buckets, chunks filled many times
        // over), one key alone, and none; in parts of odd sizes, two stores.
        let cases: Vec<Vec<u32>> = vec![
            (0..300_000).map(|_| next() as u32).collect(),
            (0..200_000)
                .map(|_| 0x3F00_0000 | (next() as u32 & 0x00FF_FFF0))
                .collect(),
            vec![0x1234_5678; 5_000],
            vec![7],
            vec![],
        ];
        for keys in cases {
            let tags: Vec<u8> = (0..keys.len()).map(|_| (next() % 16) as u8).collect();
            let (mut a, mut b) = (Buckets::default(), Buckets::default());
            let cut = keys.len() / 3;
            a.extend(&keys[..cut], &tags[..cut]);
            b.extend(&keys[cut..cut + cut / 2], &tags[cut..cut + cut / 2]);
            a.extend(&keys[cut + cut / 2..], &tags[cut + cut / 2..]);
            let (got, spans) = sorted(&[&a, &b]);
            assert!(got.windows(2).all(|w| w[0] >> 4 <= w[1] >> 4), "ascending");
            assert!(spans.windows(2).all(|w| w[0].1 < w[1].0), "a tie split");
            let mut got = got;
            got.sort_unstable();
            let mut want: Vec<u64> = (keys.iter().zip(&tags))
                .map(|(&k, &t)| (u64::from(k) << 4) | u64::from(t))
                .collect();
            want.sort_unstable();
            assert_eq!(got, want, "every key once, with its tag");
        }
    }
}
