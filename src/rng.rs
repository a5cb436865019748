//! Deterministic randomness: every random stream is derived from a seed, a purpose and an index,
//! so changing one stream (a live toggle in the panel) never shifts another.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 step: a well-mixed 64-bit hash of `x`.
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The FNV-1a 64 offset basis (the hash of nothing).
pub const FNV1A_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a 64 of `bytes`, continuing from `hash` (start from [`FNV1A_OFFSET`]): the short,
/// stable hash behind seeds, model hashes and encoder fingerprints.
pub fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(hash, |h, b| (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// FNV-1a hash of a purpose label.
fn hash_label(label: &str) -> u64 {
    fnv1a(FNV1A_OFFSET, label.as_bytes())
}

/// A seed for `(seed, purpose, index)`.
pub fn derive_seed(seed: u64, purpose: &str, index: u64) -> u64 {
    splitmix64(splitmix64(seed ^ hash_label(purpose)).wrapping_add(index))
}

/// A ChaCha8 generator for `(seed, purpose, index)`.
pub fn rng_for(seed: u64, purpose: &str, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, purpose, index))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_independent() {
        let a: u64 = rng_for(7, "imu", 3).random();
        let b: u64 = rng_for(7, "imu", 3).random();
        let c: u64 = rng_for(7, "imu", 4).random();
        let d: u64 = rng_for(7, "blur", 3).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
