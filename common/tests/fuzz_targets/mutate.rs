//! The seeded mutator: stacks one to four byte- and token-level edits on a corpus entry
//! (bit flips, interesting bytes and numbers, insertions, deletions, copies, dictionary tokens,
//! splices with another entry), so a run is the same for the same seed.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Bytes that sit on boundaries of the formats: varint tags of bincode (251..=254), sign bits,
/// NUL, newline, tab, quote, brackets.
const BYTES: &[u8] =
    &[0, 1, 0x7f, 0x80, 0xfa, 0xfb, 0xfc, 0xfd, 0xfe, 0xff, b'\n', b'\t', b'"', b'[', b']', b'=', b','];

/// Numbers at the edges of the integer types the decoders read, and some that are no number.
const NUMBERS: &[&str] = &[
    "0",
    "1",
    "-1",
    "2",
    "255",
    "65535",
    "2147483647",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551615",
    "18446744073709551616",
    "100000000000000000000000000000",
    "1000000",
    "67108864",
    "-0",
    "0.5",
    "1e308",
    "NaN",
    "inf",
];

/// The mutator and its random stream.
pub struct Mutator {
    rng: Xoshiro256PlusPlus,
    /// Inputs are cut to this length.
    pub max_len: usize,
}

impl Mutator {
    pub fn new(seed: u64, max_len: usize) -> Self {
        Mutator { rng: Xoshiro256PlusPlus::seed_from_u64(seed), max_len }
    }

    /// The random stream, for generators and corpus choices.
    pub fn rng(&mut self) -> &mut Xoshiro256PlusPlus {
        &mut self.rng
    }

    /// A mutant of `input`; `dict` holds the target's tokens, `other` an entry to splice with.
    pub fn mutate(&mut self, input: &[u8], dict: &[&[u8]], other: &[u8]) -> Vec<u8> {
        let mut out = input.to_vec();
        let edits = self.rng.random_range(1..=4);
        for _ in 0..edits {
            self.edit(&mut out, dict, other);
        }
        out.truncate(self.max_len);
        out
    }

    fn pos(&mut self, len: usize) -> usize {
        if len == 0 { 0 } else { self.rng.random_range(0..=len) }
    }

    fn edit(&mut self, out: &mut Vec<u8>, dict: &[&[u8]], other: &[u8]) {
        let len = out.len();
        match self.rng.random_range(0..11) {
            0 if len > 0 => {
                let i = self.rng.random_range(0..len);
                out[i] ^= 1 << self.rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = self.rng.random_range(0..len);
                out[i] = if self.rng.random_bool(0.5) {
                    BYTES[self.rng.random_range(0..BYTES.len())]
                } else {
                    self.rng.random()
                };
            }
            2 => {
                let at = self.pos(len);
                let n = self.rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                out.splice(at..at, bytes);
            }
            3 if len > 0 => {
                let at = self.rng.random_range(0..len);
                let n = self.rng.random_range(1..=(len - at).min(64));
                out.drain(at..at + n);
            }
            4 if len > 0 => {
                // Copy a chunk elsewhere (repeats a row, a field, a table).
                let from = self.rng.random_range(0..len);
                let n = self.rng.random_range(1..=(len - from).min(128));
                let chunk = out[from..from + n].to_vec();
                let at = self.pos(len);
                out.splice(at..at, chunk);
            }
            5 | 6 if !dict.is_empty() => {
                let token = dict[self.rng.random_range(0..dict.len())];
                let at = self.pos(len);
                if self.rng.random_bool(0.5) || len == 0 {
                    out.splice(at..at, token.iter().copied());
                } else {
                    let end = (at + token.len()).min(len);
                    out.splice(at..end, token.iter().copied());
                }
            }
            7 => self.replace_number(out),
            8 if !other.is_empty() => {
                // Splice: our head with the other entry's tail.
                let cut = self.pos(len);
                let from = self.rng.random_range(0..other.len());
                out.truncate(cut);
                out.extend_from_slice(&other[from..]);
            }
            9 if len > 0 => {
                let cut = self.rng.random_range(0..len);
                out.truncate(cut);
            }
            10 if len >= 2 => {
                let i = self.rng.random_range(0..len - 1);
                out.swap(i, i + 1);
            }
            _ => {
                let at = self.pos(len);
                out.insert(at, BYTES[self.rng.random_range(0..BYTES.len())]);
            }
        }
    }

    /// Swap one run of ASCII digits (or, if there is none, a random spot) for an edge number.
    fn replace_number(&mut self, out: &mut Vec<u8>) {
        let number = NUMBERS[self.rng.random_range(0..NUMBERS.len())].as_bytes();
        let runs: Vec<(usize, usize)> = digit_runs(out);
        if runs.is_empty() {
            let at = self.pos(out.len());
            out.splice(at..at, number.iter().copied());
        } else {
            let (start, end) = runs[self.rng.random_range(0..runs.len())];
            out.splice(start..end, number.iter().copied());
        }
    }
}

fn digit_runs(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = None;
    for (i, b) in bytes.iter().enumerate() {
        match (b.is_ascii_digit(), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                runs.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        runs.push((s, bytes.len()));
    }
    runs
}
