//! A multiresolution hash grid ([`crate::math::hash`]) as a scene encoding: `L` levels of
//! `features_per_level` features each, concatenated level after level into the renderer's `F`
//! features (`L × features_per_level = F`). Level `l` reads its own table (dense where its vertices
//! fit, hashed otherwise) trilinearly at `x N_l`, `x` the point in the grid box's unit cube.
//!
//! Coarse to fine: only the first `active` levels are read; the others give zero features (and take
//! no gradient), and a schedule unmasks them as the stages go finer.
//!
//! Layout: `data[(offset_l + entry) × features_per_level + c]`, levels one after another.

use super::VolumeSpace;
use crate::dataset::Aabb;
use crate::math::hash::{level_entries, level_index, level_resolutions};
use crate::math::trilinear::{trilinear_cell, trilinear_weights};
use crate::math::Real;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The encoding's shape, as the training config names it:
/// `Hash(levels: 8, table_size_log2: 16, features_per_level: 2, base_resolution: 16, max_resolution: 128)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HashSpec {
    pub levels: usize,
    /// `T = 2^table_size_log2` entries per level at most.
    pub table_size_log2: u32,
    pub features_per_level: usize,
    /// `N_0`: vertices per axis of the coarsest level, minus one.
    pub base_resolution: usize,
    /// `N_{L-1}`. Best at the finest stage's resolution: the march samples a ray once per voxel of
    /// that stage, so a finer level varies between the samples that read it (session 29: 128
    /// against 512 on spheres and cornell, +0.66 and +0.85 dB at a fixed step count).
    pub max_resolution: usize,
}

impl Default for HashSpec {
    fn default() -> Self {
        Self { levels: 8, table_size_log2: 16, features_per_level: 2, base_resolution: 16, max_resolution: 128 }
    }
}

impl HashSpec {
    /// Checks against the renderer's feature width `features`.
    pub fn validate(&self, features: usize) -> Result<(), String> {
        if self.levels == 0 || self.features_per_level == 0 || self.levels * self.features_per_level != features {
            return Err(format!("encoding Hash: levels × features_per_level must equal the renderer's {features} features (got {} × {})", self.levels, self.features_per_level));
        }
        if !(4..=24).contains(&self.table_size_log2) {
            return Err(format!("encoding Hash: table_size_log2 must be in 4..=24 (got {})", self.table_size_log2));
        }
        if self.base_resolution < 2 || self.max_resolution < self.base_resolution || self.max_resolution > 1 << 16 {
            return Err(format!("encoding Hash: expected 2 <= base_resolution <= max_resolution <= 65536 (got {} and {})", self.base_resolution, self.max_resolution));
        }
        Ok(())
    }
}

/// One level: resolution `N_l`, where its entries start, how many, and whether indexed densely.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Level {
    pub res: usize,
    pub offset: usize,
    pub entries: usize,
    pub dense: bool,
}

/// The levels of a spec, laid out one after another.
pub fn levels_of(spec: &HashSpec) -> Vec<Level> {
    let table = 1usize << spec.table_size_log2;
    let mut offset = 0;
    level_resolutions(spec.levels, spec.base_resolution, spec.max_resolution)
        .into_iter()
        .map(|res| {
            let entries = level_entries(res, table);
            let l = Level { res, offset, entries, dense: entries == (res + 1).pow(3) };
            offset += entries;
            l
        })
        .collect()
}

#[derive(Clone, Debug, PartialEq)]
pub struct HashGrid {
    pub spec: HashSpec,
    pub levels: Vec<Level>,
    /// The world box the grid spans (for a contracted space: the outer box).
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    /// Levels read (the first `active`).
    pub active: usize,
    pub data: Vec<f32>,
}

impl HashGrid {
    /// Entries uniform in `[-scale, scale]` (seeded), every level active.
    pub fn random(spec: HashSpec, scene_box: Aabb, space: VolumeSpace, scale: f32, seed: u64) -> Self {
        let levels = levels_of(&spec);
        let n = levels.last().map(|l| l.offset + l.entries).unwrap_or(0) * spec.features_per_level;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let data = (0..n).map(|_| rng.random_range(-scale..=scale)).collect();
        Self { spec, active: levels.len(), levels, scene_box, space, data }
    }

    /// Levels a march at `res` vertices per axis should read: those no finer than its voxels
    /// (`N_l <= res - 1`), at least one.
    pub fn levels_for_resolution(&self, res: usize) -> usize {
        self.levels.iter().filter(|l| l.res < res).count().max(1)
    }

    /// Bytes of the table.
    pub fn bytes(&self) -> usize {
        4 * self.data.len()
    }

    /// A view for marching at `res` vertices per axis (grid units `[0, res-1]`).
    pub fn view(&self, res: usize) -> HashView<'_, f32> {
        HashView { grid: self, data: &self.data, res }
    }
}

/// A hash grid read at grid-unit points of a march at `res` vertices per axis.
#[derive(Clone, Copy, Debug)]
pub struct HashView<'a, T> {
    pub grid: &'a HashGrid,
    /// The table values (the grid's, or another array of the same layout, e.g. for f64 checks).
    pub data: &'a [T],
    pub res: usize,
}

/// A sample's point in the grid box's unit cube (the hash grid recomputes its corners from it in
/// the backward, which is cheaper to keep than `L × 8` entries).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HashLookup<T> {
    pub x: [T; 3],
}

impl<T: Real> HashView<'_, T> {
    /// [`super::FeatureField::gather`] for `p` features per level. Inlined, so a call with a
    /// literal `p` unrolls the loops over a level's features.
    #[inline(always)]
    fn gather_width<const F: usize>(&self, l: &HashLookup<T>, p: usize) -> [T; F] {
        let mut out = [T::zero(); F];
        for lv in 0..self.grid.active {
            let (idx, w) = self.level_corners(lv, &l.x);
            for k in 0..8 {
                let o = idx[k] as usize * p;
                for c in 0..p {
                    out[lv * p + c] = w[k].mul_add(self.data[o + c], out[lv * p + c]);
                }
            }
        }
        out
    }

    /// Level `l`'s 8 corner entries (absolute, in entries) and trilinear weights at unit point `x`.
    #[inline(always)]
    pub fn level_corners(&self, l: usize, x: &[T; 3]) -> ([u32; 8], [T; 8]) {
        let lv = self.grid.levels[l];
        let n = T::c(lv.res as f64);
        let (b, f) = trilinear_cell([x[0] * n, x[1] * n, x[2] * n], lv.res + 1);
        let mut idx = [0u32; 8];
        for (k, i) in idx.iter_mut().enumerate() {
            let (cx, cy, cz) = ((b[0] + (k & 1)) as u32, (b[1] + ((k >> 1) & 1)) as u32, (b[2] + ((k >> 2) & 1)) as u32);
            *i = lv.offset as u32 + level_index(cx, cy, cz, lv.res as u32, lv.entries as u32, lv.dense);
        }
        (idx, trilinear_weights(f))
    }

    /// `dL/d data` of one sample: `w_k dfeat[l P + c]` added into level `l`'s corner entries, for
    /// the active levels (`grad` has the layout of `data`).
    pub fn scatter(&self, l: &HashLookup<T>, dfeat: &[T], grad: &mut [T]) {
        let p = self.grid.spec.features_per_level;
        for lv in 0..self.grid.active {
            let (idx, w) = self.level_corners(lv, &l.x);
            for k in 0..8 {
                let o = idx[k] as usize * p;
                for c in 0..p {
                    grad[o + c] = w[k].mul_add(dfeat[lv * p + c], grad[o + c]);
                }
            }
        }
    }
}

/// Levels of at least this many entries have their corners prefetched before a gather (smaller
/// ones stay in the caches).
const PREFETCH_MIN_ENTRIES: usize = 1 << 13;

impl<T: Real> super::FeatureField<T> for HashView<'_, T> {
    type Lookup = HashLookup<T>;

    #[inline(always)]
    fn lookup(&self, g: [T; 3]) -> HashLookup<T> {
        let s = T::c(1.0 / (self.res - 1) as f64);
        HashLookup { x: g.map(|v| (v * s).max(T::zero()).min(T::one())) }
    }

    #[inline(always)]
    fn gather<const F: usize>(&self, l: &HashLookup<T>) -> [T; F] {
        let p = self.grid.spec.features_per_level;
        debug_assert_eq!(self.grid.levels.len() * p, F);
        // the default width as a constant, so the loops over a level's features unroll
        if p == 2 {
            self.gather_width(l, 2)
        } else {
            self.gather_width(l, p)
        }
    }

    /// The corner entries of the levels whose tables outgrow the caches ([`PREFETCH_MIN_ENTRIES`]):
    /// their corners are hashed apart, and the gather otherwise waits on each.
    #[inline(always)]
    fn prefetch(&self, l: &HashLookup<T>) {
        let p = self.grid.spec.features_per_level;
        for lv in 0..self.grid.active {
            if self.grid.levels[lv].entries < PREFETCH_MIN_ENTRIES {
                continue;
            }
            let (idx, _) = self.level_corners(lv, &l.x);
            for &i in &idx {
                crate::prefetch::prefetch(self.data.as_ptr().wrapping_add(i as usize * p));
            }
        }
    }

    #[inline(always)]
    fn all_empty(&self, _: &HashLookup<T>) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::FeatureField;

    fn grid() -> HashGrid {
        // 3 levels: 4 (dense: 125 vertices), 8 (729 > 256: hashed), 16 (hashed)
        let spec = HashSpec { levels: 3, table_size_log2: 8, features_per_level: 2, base_resolution: 4, max_resolution: 16 };
        HashGrid::random(spec, Aabb::cube(1.0), VolumeSpace::Box, 0.5, 3)
    }

    #[test]
    fn levels_lay_out_dense_then_hashed() {
        let g = grid();
        assert_eq!(g.levels.iter().map(|l| (l.res, l.entries, l.dense)).collect::<Vec<_>>(), vec![(4, 125, true), (8, 256, false), (16, 256, false)]);
        assert_eq!(g.levels[2].offset, 381);
        assert_eq!(g.data.len(), 637 * 2);
    }

    #[test]
    fn a_vertex_reads_its_entry_and_masked_levels_read_zero() {
        let mut g = grid();
        let v = g.view(17);
        // grid point 8 of 17 vertices = unit 0.5 = vertex 2 of level 0 (res 4)
        let l = v.lookup([8.0, 8.0, 8.0]);
        let f: [f32; 6] = v.gather(&l);
        let e = g.levels[0].offset + (2 * 5 + 2) * 5 + 2;
        assert!((f[0] - g.data[2 * e]).abs() < 1e-6 && (f[1] - g.data[2 * e + 1]).abs() < 1e-6);
        g.active = 1;
        let f: [f32; 6] = g.view(17).gather(&l);
        assert_eq!(&f[2..], &[0.0; 4]);
    }

    /// The scatter is the gather's exact transpose: `<gather(data), d> = <data, scatter(d)>`, and
    /// matches finite differences of the features in f64.
    #[test]
    fn scatter_is_the_transpose_of_gather() {
        let g = grid();
        let data: Vec<f64> = g.data.iter().map(|&v| v as f64).collect();
        let v = HashView { grid: &g, data: &data, res: 17 };
        let l = v.lookup([3.3, 11.7, 0.4]);
        let d = [0.3, -1.2, 0.7, 2.0, -0.5, 0.9];
        let mut grad = vec![0.0; data.len()];
        v.scatter(&l, &d, &mut grad);
        let f: [f64; 6] = v.gather(&l);
        let lhs: f64 = f.iter().zip(&d).map(|(a, b)| a * b).sum();
        let rhs: f64 = data.iter().zip(&grad).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
        // finite differences on a few touched entries
        for (i, _) in grad.iter().enumerate().filter(|(_, g)| **g != 0.0).take(12) {
            let h = 1e-6;
            let mut p = data.clone();
            p[i] += h;
            let fp: [f64; 6] = HashView { grid: &g, data: &p, res: 17 }.gather(&l);
            let fd = (fp.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>() - lhs) / h;
            assert!((fd - grad[i]).abs() < 1e-6, "entry {i}: fd {fd} vs {}", grad[i]);
        }
    }

    #[test]
    fn spec_must_fill_the_renderer_features() {
        assert!(HashSpec::default().validate(16).is_ok());
        let e = HashSpec { levels: 6, ..Default::default() }.validate(16).unwrap_err();
        assert!(e.contains("6 × 2"), "{e}");
    }
}
