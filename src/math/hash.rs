//! Instant-NGP's multiresolution hash encoding (Müller et al. 2022), the scalar definitions.
//!
//! - Level resolutions: `b = exp((ln N_max - ln N_min) / (L - 1))`, `N_l = floor(N_min b^l)`;
//!   level `l` has `(N_l + 1)^3` vertices over the unit cube (`x N_l` in vertex units).
//! - A level whose vertices fit its table (`(N_l + 1)^3 <= T`) is indexed densely,
//!   `(z (N_l + 1) + y) (N_l + 1) + x`; finer levels use the spatial hash
//!   `(x π1 ⊕ y π2 ⊕ z π3) mod T` with the paper's primes `π = (1, 2654435761, 805459861)`.

/// The spatial hash's primes (the paper's).
pub const HASH_PRIMES: [u32; 3] = [1, 2_654_435_761, 805_459_861];

/// Resolution `N_l` of each of `levels` levels, geometric from `base` to `max` (both included).
pub fn level_resolutions(levels: usize, base: usize, max: usize) -> Vec<usize> {
    if levels == 1 {
        return vec![base];
    }
    let b = ((max as f64).ln() - (base as f64).ln()) / (levels - 1) as f64;
    // the last level is `max` exactly (floor would lose it to rounding)
    (0..levels).map(|l| if l + 1 == levels { max } else { (base as f64 * (b * l as f64).exp() + 1e-9).floor() as usize }).collect()
}

/// Table entries of a level of resolution `n` with a table of `table` entries: its vertices if
/// they fit, else the whole table.
pub fn level_entries(n: usize, table: usize) -> usize {
    let v = (n + 1).pow(3);
    v.min(table)
}

/// Entry of vertex `(x, y, z)` in a level of resolution `n` with `entries` entries: dense when the
/// level's vertices fit (`entries == (n + 1)^3`), else the spatial hash (`entries` a power of two).
#[inline(always)]
pub fn level_index(x: u32, y: u32, z: u32, n: u32, entries: u32, dense: bool) -> u32 {
    if dense {
        (z * (n + 1) + y) * (n + 1) + x
    } else {
        (x.wrapping_mul(HASH_PRIMES[0]) ^ y.wrapping_mul(HASH_PRIMES[1]) ^ z.wrapping_mul(HASH_PRIMES[2])) & (entries - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolutions_are_geometric_from_base_to_max() {
        let r = level_resolutions(8, 16, 512);
        assert_eq!(r[0], 16);
        assert_eq!(r[7], 512);
        // b = 32^(1/7) = 1.6407: the floors of 16 b^l
        assert_eq!(r, vec![16, 26, 43, 70, 115, 190, 312, 512]);
        assert!(r.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn dense_levels_index_every_vertex_once_and_hashes_stay_in_the_table() {
        let n = 5u32;
        let entries = level_entries(5, 1 << 10) as u32;
        assert_eq!(entries, 216);
        let mut seen = vec![false; entries as usize];
        for z in 0..=n {
            for y in 0..=n {
                for x in 0..=n {
                    let i = level_index(x, y, z, n, entries, true) as usize;
                    assert!(!seen[i]);
                    seen[i] = true;
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
        let t = 1u32 << 8;
        assert_eq!(level_entries(100, 256), 256);
        // the hash of vertex (1, 0, 0) is 1 (prime 1); (0, 1, 0) is 2654435761 mod 256 = 177
        assert_eq!(level_index(1, 0, 0, 100, t, false), 1);
        assert_eq!(level_index(0, 1, 0, 100, t, false), 2_654_435_761u32 & 255);
        assert!((0..1000u32).all(|k| level_index(k, k * 7, k * 13, 100, t, false) < t));
    }
}
