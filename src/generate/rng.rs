//! Per-scan portable random streams (§7).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// The stream of one scan: ChaCha8 keyed by sha256(seed, dataset, split, sequence, scan id).
/// Independent of thread count, shard and processing order.
pub fn scan_stream(seed: u64, dataset: &str, split: &str, sequence: &str, id: &str) -> ChaCha8Rng {
    let mut h = Sha256::new();
    h.update(b"lidar-ood/scan/v1");
    h.update(seed.to_le_bytes());
    for part in [dataset, split, sequence, id] {
        h.update((part.len() as u64).to_le_bytes());
        h.update(part.as_bytes());
    }
    ChaCha8Rng::from_seed(h.finalize().into())
}

/// The stream of a caller's draw key (`Inserter::insert` with `DrawKey::Key`): ChaCha8 keyed by
/// sha256(seed, dataset, split, key), in its own domain, so no key gives a scan's stream.
pub fn key_stream(seed: u64, dataset: &str, split: &str, key: u64) -> ChaCha8Rng {
    let mut h = Sha256::new();
    h.update(b"lidar-ood/key/v1");
    h.update(seed.to_le_bytes());
    for part in [dataset, split] {
        h.update((part.len() as u64).to_le_bytes());
        h.update(part.as_bytes());
    }
    h.update(key.to_le_bytes());
    ChaCha8Rng::from_seed(h.finalize().into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_by_every_key_part_and_repeat_exactly() {
        let a = scan_stream(1, "k", "single", "08", "000001").random::<u64>();
        assert_eq!(
            a,
            scan_stream(1, "k", "single", "08", "000001").random::<u64>()
        );
        for b in [
            scan_stream(2, "k", "single", "08", "000001"),
            scan_stream(1, "p", "single", "08", "000001"),
            scan_stream(1, "k", "multi", "08", "000001"),
            scan_stream(1, "k", "single", "09", "000001"),
            scan_stream(1, "k", "single", "08", "000002"),
        ] {
            let mut b = b;
            assert_ne!(a, b.random::<u64>());
        }
        let k = |seed, split, key| key_stream(seed, "k", split, key).random::<u64>();
        assert_eq!(k(1, "single", 7), k(1, "single", 7));
        assert_ne!(k(1, "single", 7), k(1, "single", 8));
        assert_ne!(k(1, "single", 7), k(2, "single", 7));
        assert_ne!(k(1, "single", 7), k(1, "multi", 7));
    }
}
