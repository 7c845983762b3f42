//! A fast streaming 64-bit checksum for index files.
//!
//! Not cryptographic: it exists so that a truncated or bit-flipped hnsw_rs dump is caught
//! *before* hnsw_rs parses it (its loader asserts, panics or calls `process::exit` on bad
//! input). Four independent multiply-rotate lanes over little-endian u64 words keep it at
//! several GB/s, so checking a 1 GB dump costs a fraction of a second.

use std::io::Read;

const PRIME_1: u64 = 0x9E37_79B1_85EB_CA87;
const PRIME_2: u64 = 0xC2B2_AE3D_27D4_EB4F;
const BLOCK: usize = 32;

/// Streaming hasher: feed bytes in any pieces, the result only depends on the concatenation.
#[derive(Debug, Clone)]
pub(crate) struct Checksum {
    lanes: [u64; 4],
    pending: [u8; BLOCK],
    pending_len: usize,
    total: u64,
}

impl Checksum {
    pub(crate) fn new() -> Self {
        Self {
            lanes: [PRIME_1, PRIME_2, PRIME_1 ^ PRIME_2, PRIME_2.rotate_left(17)],
            pending: [0; BLOCK],
            pending_len: 0,
            total: 0,
        }
    }

    #[inline]
    fn mix(lane: u64, word: u64) -> u64 {
        (lane ^ word.wrapping_mul(PRIME_2)).rotate_left(31).wrapping_mul(PRIME_1)
    }

    #[inline]
    fn block(&mut self, block: &[u8]) {
        for (lane, word) in self.lanes.iter_mut().zip(block.chunks_exact(8)) {
            let word = u64::from_le_bytes(word.try_into().expect("chunks of eight bytes"));
            *lane = Self::mix(*lane, word);
        }
    }

    pub(crate) fn update(&mut self, mut bytes: &[u8]) {
        self.total += bytes.len() as u64;
        if self.pending_len > 0 {
            let take = (BLOCK - self.pending_len).min(bytes.len());
            self.pending[self.pending_len..self.pending_len + take].copy_from_slice(&bytes[..take]);
            self.pending_len += take;
            bytes = &bytes[take..];
            if self.pending_len < BLOCK {
                return;
            }
            let pending = self.pending;
            self.block(&pending);
            self.pending_len = 0;
        }
        let blocks = bytes.chunks_exact(BLOCK);
        let rest = blocks.remainder();
        for block in blocks {
            self.block(block);
        }
        self.pending[..rest.len()].copy_from_slice(rest);
        self.pending_len = rest.len();
    }

    pub(crate) fn finish(&self) -> u64 {
        let mut h = self.total.wrapping_mul(PRIME_1);
        for &lane in &self.lanes {
            h = Self::mix(h, lane);
        }
        for &byte in &self.pending[..self.pending_len] {
            h = Self::mix(h, u64::from(byte));
        }
        // Final avalanche (splitmix64's finaliser).
        h ^= h >> 30;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 27;
        h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
        h ^ (h >> 31)
    }

    /// Checksum and length of everything `reader` yields.
    pub(crate) fn of_reader(mut reader: impl Read) -> std::io::Result<(u64, u64)> {
        let mut hasher = Self::new();
        let mut buffer = vec![0u8; 1 << 20];
        loop {
            match reader.read(&mut buffer) {
                Ok(0) => break,
                Ok(n) => hasher.update(&buffer[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
        Ok((hasher.finish(), hasher.total))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn one_shot(bytes: &[u8]) -> u64 {
        let mut h = Checksum::new();
        h.update(bytes);
        h.finish()
    }

    #[test]
    fn detects_single_bit_flips_and_truncation() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 31 % 251) as u8).collect();
        let base = one_shot(&data);
        for position in [0, 7, 31, 32, 500, 999] {
            let mut flipped = data.clone();
            flipped[position] ^= 1;
            assert_ne!(one_shot(&flipped), base, "flip at {position}");
        }
        assert_ne!(one_shot(&data[..999]), base);
        let mut zero_extended = data.clone();
        zero_extended.push(0);
        assert_ne!(one_shot(&zero_extended), base);
    }

    proptest! {
        #[test]
        fn independent_of_how_the_stream_is_split(data in proptest::collection::vec(any::<u8>(), 0..300), cut in 0usize..300) {
            let cut = cut.min(data.len());
            let mut split = Checksum::new();
            split.update(&data[..cut]);
            split.update(&data[cut..]);
            prop_assert_eq!(split.finish(), one_shot(&data));
            let (from_reader, len) = Checksum::of_reader(&data[..]).unwrap();
            prop_assert_eq!(from_reader, one_shot(&data));
            prop_assert_eq!(len, data.len() as u64);
        }
    }
}
