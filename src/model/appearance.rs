//! The model points' learned appearance: binary descriptors (256 bits,
//! ORB-like: [`crate::frontend::orb`]) by which a frame's keypoints are
//! matched to the model without a pose (pose from nothing,
//! relocalization). `model.json` stores them with their point as
//! `"descriptors": ["<64 hex digits>", ...]` (docs/sequence-format.md).
//! The model lines learn their edges' contrast ([`Contrasts`]), by which
//! moving edges tell a line's own edge from its neighbours' on a frame
//! with no previous frame to continue (pose from nothing, relocalization).

use crate::error::Invalid;
use std::collections::BTreeMap;

/// 256 bits, bit `i` of the descriptor in bit `i % 64` of word `i / 64`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Descriptor(pub [u64; 4]);

impl Descriptor {
    /// The Hamming distance (differing bits, 0-256).
    #[inline(always)]
    pub fn distance(&self, o: &Descriptor) -> u32 {
        (self.0[0] ^ o.0[0]).count_ones()
            + (self.0[1] ^ o.0[1]).count_ones()
            + (self.0[2] ^ o.0[2]).count_ones()
            + (self.0[3] ^ o.0[3]).count_ones()
    }

    /// 64 lower-case hex digits, word 0 first, each word's high digit first.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|w| format!("{w:016x}")).collect()
    }

    /// Reads [`Descriptor::to_hex`]'s form.
    pub fn from_hex(s: &str) -> Result<Self, Invalid> {
        if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Invalid(format!("descriptor '{s}': expected 64 hex digits (256 bits)")));
        }
        let mut d = [0u64; 4];
        for (i, w) in d.iter_mut().enumerate() {
            *w = u64::from_str_radix(&s[16 * i..16 * (i + 1)], 16).map_err(|e| Invalid(format!("descriptor: {e}")))?;
        }
        Ok(Descriptor(d))
    }
}

/// Each model point's descriptors, by point id (points without any are absent).
pub type Appearance = BTreeMap<String, Vec<Descriptor>>;

/// Each model line's learned edge contrast, by line id (lines without one
/// are absent): the grey levels of the step across the line's projection,
/// signed by the side that is brighter: positive when it is the side the
/// normal (-t.y, t.x) of the projected direction t from `a` to `b` points
/// to (the right of that direction as the image is viewed, y down).
/// `model.json` stores it with its line as `"contrast": <grey levels>`.
/// Moving edges take a site only where the response continues it, as they
/// continue the previous frame's sites ([`crate::frontend::edges::track`]).
pub type Contrasts = BTreeMap<String, f64>;

#[cfg(test)]
mod tests {
    use super::*;

    /// Hex round trip, and the distance counts differing bits in every word.
    #[test]
    fn descriptors_round_trip_and_count_bits() {
        let a = Descriptor([0x0123_4567_89ab_cdef, 0, u64::MAX, 1 << 63]);
        let s = a.to_hex();
        assert_eq!(s.len(), 64);
        assert_eq!(Descriptor::from_hex(&s).unwrap(), a);
        let b = Descriptor([0x0123_4567_89ab_cdee, 1, u64::MAX - 3, 0]);
        assert_eq!(a.distance(&b), 1 + 1 + 2 + 1);
        assert_eq!(a.distance(&a), 0);
        assert!(Descriptor::from_hex(&s[1..]).is_err());
        assert!(Descriptor::from_hex(&format!("{}g", &s[1..])).is_err());
    }
}
