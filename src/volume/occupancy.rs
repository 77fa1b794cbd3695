//! Occupancy grid for skipping empty space.
//!
//! `cells^3` cells over the scene box; each keeps a decayed running maximum of the density seen at a
//! jittered point inside it: `m <- max(decay * m, sigma)`. A cell is occupied when `m > threshold`
//! (a density, per unit length). Before the first refresh every cell is occupied (warm-up).

use crate::dataset::Aabb;
use glam::Vec3;

/// Cells per world unit at a level with `n` cells per axis over `scene_box`: `n / box size`. The
/// CPU march and its WGSL mirror (which gets these values in its uniform block) both multiply by
/// it, so they classify samples alike.
#[inline(always)]
pub fn cell_scale(scene_box: Aabb, n: usize) -> Vec3 {
    Vec3::splat(n as f32) / scene_box.size()
}

#[derive(Clone, Debug)]
pub struct Occupancy {
    pub cells: usize,
    pub scene_box: Aabb,
    /// Decayed running maximum of density per cell, index `(z cells + y) cells + x`.
    pub density: Vec<f32>,
    /// `density > threshold`, one byte per cell for fast lookup.
    pub occupied: Vec<bool>,
    /// Per cell, the Chebyshev distance (in cells) to the nearest occupied cell, capped at
    /// [`FREE_MAX`]; 0 for an occupied cell. Cells outside the grid count as empty. Every cell `j`
    /// with `max_a |j_a - i_a| < free[i]` is empty: the CPU march skips that whole cube at once.
    /// Stored by blocks of [`COARSE_BLOCK`]³ cells, one 64-byte line each ([`Occupancy::free_index`];
    /// padding cells past the grid hold 0): a ray crossing an occupied block reads one line, not one
    /// per row of cells it passes.
    pub free: Vec<u8>,
    /// [`Occupancy::free`] of the coarse grid of blocks of [`COARSE_BLOCK`]³ cells
    /// (`coarse_cells = ceil(cells / COARSE_BLOCK)` per axis; a block is occupied when one of its
    /// cells is), in blocks. Small enough to stay in the first-level cache: the CPU march leaves
    /// empty space block by block and reads `free` (larger than the caches at 128³) only in
    /// occupied blocks.
    pub coarse_free: Vec<u8>,
    pub coarse_cells: usize,
    /// The world box of the occupied cells, three cells of margin on each side (`None`: no cell is
    /// occupied). No point outside it lies in an occupied cell: the CPU march clips rays to it.
    /// (With one cell of margin a render of the 25 spheres test views changed one pixel by 1/255:
    /// the march's skips round at a free cube's faces, and another starting point takes other
    /// cubes; with three, the renders were byte-identical.)
    pub occupied_box: Option<(Vec3, Vec3)>,
}

/// Cap of [`Occupancy::free`] (cells).
pub const FREE_MAX: u8 = 16;
/// Cells per axis of a block of [`Occupancy::coarse_free`].
pub const COARSE_BLOCK: usize = 4;

impl Occupancy {
    /// All cells occupied (nothing known yet).
    pub fn full(cells: usize, scene_box: Aabb) -> Self {
        let n = cells * cells * cells;
        let c = cells.div_ceil(COARSE_BLOCK);
        let free = vec![0; c * c * c * COARSE_BLOCK.pow(3)];
        let mut o = Self { cells, scene_box, density: vec![f32::INFINITY; n], occupied: vec![true; n], free, coarse_free: vec![0; c * c * c], coarse_cells: c, occupied_box: None };
        o.occupied_box = o.find_occupied_box();
        o
    }

    /// [`cell_scale`] of this grid's box.
    #[inline(always)]
    pub fn cell_scale(&self, n: usize) -> Vec3 {
        cell_scale(self.scene_box, n)
    }

    /// Integer cell coordinates of a world point at a level with `n` cells per axis (clamped):
    /// `floor((p - box min) * cell_scale(n))`.
    #[inline(always)]
    pub fn cell_coords(&self, p_in_world: Vec3, n: usize) -> [usize; 3] {
        self.cell_coords_scaled(p_in_world, self.cell_scale(n), n)
    }

    /// [`Occupancy::cell_coords`] with the scale precomputed.
    #[inline(always)]
    pub fn cell_coords_scaled(&self, p_in_world: Vec3, scale: Vec3, n: usize) -> [usize; 3] {
        let g = (p_in_world - self.scene_box.min) * scale;
        let m = (n - 1) as f32;
        [g.x.clamp(0.0, m) as usize, g.y.clamp(0.0, m) as usize, g.z.clamp(0.0, m) as usize]
    }

    /// Cell containing a world point, or `None` outside the box.
    #[inline(always)]
    pub fn cell_of(&self, p_in_world: Vec3) -> Option<usize> {
        if !self.scene_box.contains(p_in_world) {
            return None;
        }
        let [x, y, z] = self.cell_coords(p_in_world, self.cells);
        Some((z * self.cells + y) * self.cells + x)
    }

    #[inline(always)]
    pub fn is_occupied(&self, p_in_world: Vec3) -> bool {
        self.cell_of(p_in_world).is_some_and(|i| self.occupied[i])
    }

    /// World-space point `(cell + jitter) / cells` for cell `i`, `jitter in [0,1)^3`.
    pub fn cell_point(&self, i: usize, jitter: Vec3) -> Vec3 {
        let c = self.cells;
        let (x, y, z) = (i % c, (i / c) % c, i / (c * c));
        let u = (Vec3::new(x as f32, y as f32, z as f32) + jitter) / c as f32;
        self.scene_box.min + u * self.scene_box.size()
    }

    /// Fold new density estimates (one per cell) into the running maximum and re-threshold.
    pub fn update(&mut self, sigma: &[f32], decay: f32, threshold: f32) {
        assert_eq!(sigma.len(), self.density.len());
        self.update_strided(sigma, 1, 0, decay, threshold);
    }

    /// As [`Occupancy::update`] for the cells `phase, phase + stride, ...` only; `sigma[j]` belongs
    /// to cell `phase + j * stride`.
    pub fn update_strided(&mut self, sigma: &[f32], stride: usize, phase: usize, decay: f32, threshold: f32) {
        for (j, &s) in sigma.iter().enumerate() {
            let i = phase + j * stride;
            let m = &mut self.density[i];
            let prev = if m.is_finite() { *m * decay } else { 0.0 };
            *m = prev.max(s);
            self.occupied[i] = *m > threshold;
        }
        let mut linear = Vec::new();
        chebyshev_free(&self.occupied, self.cells, &mut linear);
        let n = self.cells;
        for (line, row) in linear.chunks_exact(n).enumerate() {
            let (y, z) = (line % n, line / n);
            for (x, &d) in row.iter().enumerate() {
                let i = self.free_index([x, y, z]);
                self.free[i] = d;
            }
        }
        chebyshev_free(&self.blocks_occupied(COARSE_BLOCK), self.coarse_cells, &mut self.coarse_free);
        self.occupied_box = self.find_occupied_box();
    }

    /// [`Occupancy::occupied_box`] from `occupied`.
    fn find_occupied_box(&self) -> Option<(Vec3, Vec3)> {
        let n = self.cells;
        let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
        for (line, row) in self.occupied.chunks_exact(n).enumerate() {
            let (Some(x0), Some(x1)) = (row.iter().position(|&o| o), row.iter().rposition(|&o| o)) else { continue };
            let (y, z) = (line % n, line / n);
            for (a, v) in [(0, x0), (1, y), (2, z)] {
                lo[a] = lo[a].min(v);
            }
            for (a, v) in [(0, x1), (1, y), (2, z)] {
                hi[a] = hi[a].max(v);
            }
        }
        if lo[0] == usize::MAX {
            return None;
        }
        let cell = self.scene_box.size() / n as f32;
        let corner = |c: [usize; 3], add: f32| self.scene_box.min + (Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) + Vec3::splat(add)) * cell;
        Some((corner(lo, -3.0), corner(hi, 4.0)))
    }

    /// Per block of `block`³ cells (`ceil(cells / block)` blocks per axis, x fastest): whether one
    /// of its cells is occupied. The CPU march's coarse grid and the WGSL march's blocks.
    pub fn blocks_occupied(&self, block: usize) -> Vec<bool> {
        let (n, c) = (self.cells, self.cells.div_ceil(block));
        let mut blocks = vec![false; c * c * c];
        for (line, cells) in self.occupied.chunks_exact(n).enumerate() {
            let (y, z) = (line % n, line / n);
            let row = (z / block * c + y / block) * c;
            for (x, _) in cells.iter().enumerate().filter(|(_, &o)| o) {
                blocks[row + x / block] = true;
            }
        }
        blocks
    }

    /// [`Occupancy::coarse_free`] of the block holding cell `c` (each coordinate `< cells`).
    #[inline(always)]
    pub fn coarse_free_at(&self, c: [usize; 3]) -> u8 {
        let b = c.map(|v| v / COARSE_BLOCK);
        self.coarse_free[(b[2] * self.coarse_cells + b[1]) * self.coarse_cells + b[0]]
    }

    /// Where cell `c` sits in [`Occupancy::free`]: its block's 64 bytes (blocks x fastest, as the
    /// coarse grid), then `(z % 4, y % 4, x % 4)` in it, x fastest.
    #[inline(always)]
    pub fn free_index(&self, c: [usize; 3]) -> usize {
        const B: usize = COARSE_BLOCK;
        let block = ((c[2] / B) * self.coarse_cells + c[1] / B) * self.coarse_cells + c[0] / B;
        block * B * B * B + ((c[2] % B) * B + c[1] % B) * B + c[0] % B
    }

    /// [`Occupancy::free`] of cell `c` (each coordinate `< cells`).
    #[inline(always)]
    pub fn free_at(&self, c: [usize; 3]) -> u8 {
        self.free[self.free_index(c)]
    }

    /// Number of cells `phase, phase + stride, ...`.
    pub fn strided_count(&self, stride: usize, phase: usize) -> usize {
        let n = self.density.len();
        if phase >= n { 0 } else { (n - phase).div_ceil(stride) }
    }

    /// Fraction of cells occupied.
    pub fn fraction(&self) -> f32 {
        self.occupied.iter().filter(|&&o| o).count() as f32 / self.occupied.len() as f32
    }
}

/// [`Occupancy::free`] of an `n^3` grid: `free = 0` on occupied cells, then [`FREE_MAX`] rounds of
/// `free(i) = min(free(i), 1 + min over the 3^3 neighbourhood of i)`, the neighbourhood minimum taken
/// as three separable 3-tap minima (x, then y, then z; outside the grid reads as [`FREE_MAX`]).
/// Round `r` makes every distance below `r` exact, which is the Chebyshev distance transform capped.
fn chebyshev_free(occupied: &[bool], n: usize, free: &mut Vec<u8>) {
    let len = n * n * n;
    free.clear();
    free.extend(occupied.iter().map(|&o| if o { 0 } else { FREE_MAX }));
    let (mut a, mut b) = (vec![0u8; len], vec![0u8; len]);
    for _ in 0..FREE_MAX {
        // a = min along x, b = min of a along y, a = min of b along z
        min3_axis(free, &mut a, n, 1);
        min3_axis(&a, &mut b, n, n);
        min3_axis(&b, &mut a, n, n * n);
        if !relax_free(free, &a) {
            break;
        }
    }
}

/// 3-tap minimum along the axis of stride `s` (1, `n` or `n^2`) of an `n^3` grid, outside reading as
/// [`FREE_MAX`]: [`min3_flat`] over the flat array, then the first and last cells of every line
/// along the axis redone, since their flat neighbour lies in the next line.
fn min3_axis(src: &[u8], dst: &mut [u8], n: usize, s: usize) {
    min3_flat(src, dst, s);
    let line = s * n;
    if line >= src.len() || n < 2 {
        // one line (the z axis, or a single cell): min3_flat's own ends are the grid's
        return;
    }
    // dst[cells] = min(src[cells], src[neighbours]) for `s` consecutive cells
    let redo = |dst: &mut [u8], cells: usize, neighbours: usize| {
        if s == 1 {
            // one cell: a direct write (a one-element zip measured 15 % slower over the transform)
            dst[cells] = src[cells].min(src[neighbours]);
            return;
        }
        for ((d, &a), &b) in dst[cells..cells + s].iter_mut().zip(&src[cells..cells + s]).zip(&src[neighbours..neighbours + s]) {
            *d = a.min(b);
        }
    };
    for p in (0..src.len()).step_by(line) {
        redo(dst, p, p + s);
        redo(dst, p + line - s, p + line - 2 * s);
    }
}

/// Lanes of the byte loops below (one AVX-512 register; two AVX2 ones).
const BYTE_LANES: usize = 64;

/// `dst[i] = min(src[i - s], src[i], src[i + s])` over the flat array, missing neighbours (before
/// the start, past the end) read as [`FREE_MAX`]. Runs in fixed-width chunks so it vectorises at the
/// full register width (a plain zipped loop got 8 bytes per instruction).
fn min3_flat(src: &[u8], dst: &mut [u8], s: usize) {
    let len = src.len();
    if len <= 2 * s {
        for i in 0..len {
            let l = if i >= s { src[i - s] } else { FREE_MAX };
            let r = src.get(i + s).copied().unwrap_or(FREE_MAX);
            dst[i] = src[i].min(l).min(r);
        }
        return;
    }
    let body = len - 2 * s;
    let (lo, mid, hi) = (&src[..body], &src[s..s + body], &src[2 * s..]);
    let out = &mut dst[s..s + body];
    let (oc, or) = out.as_chunks_mut::<BYTE_LANES>();
    let ((lc, lr), (mc, mr), (hc, hr)) = (lo.as_chunks::<BYTE_LANES>(), mid.as_chunks::<BYTE_LANES>(), hi.as_chunks::<BYTE_LANES>());
    for (((o, l), m), h) in oc.iter_mut().zip(lc).zip(mc).zip(hc) {
        for k in 0..BYTE_LANES {
            o[k] = l[k].min(m[k]).min(h[k]);
        }
    }
    for (((o, l), m), h) in or.iter_mut().zip(lr).zip(mr).zip(hr) {
        *o = (*l).min(*m).min(*h);
    }
    for i in 0..s {
        dst[i] = src[i].min(src[i + s]);
        dst[len - 1 - i] = src[len - 1 - i].min(src[len - 1 - i - s]);
    }
}

/// One relaxation round: `free = min(free, min(neighbourhood + 1, FREE_MAX))`; whether any value
/// changed.
fn relax_free(free: &mut [u8], neighbourhood: &[u8]) -> bool {
    let step = |f: &mut u8, m: u8| -> u8 {
        let v = (*f).min(m.saturating_add(1)).min(FREE_MAX);
        let changed = v ^ *f;
        *f = v;
        changed
    };
    let (fc, fr) = free.as_chunks_mut::<BYTE_LANES>();
    let (nc, nr) = neighbourhood.as_chunks::<BYTE_LANES>();
    let mut changed = [0u8; BYTE_LANES];
    for (f, m) in fc.iter_mut().zip(nc) {
        for k in 0..BYTE_LANES {
            changed[k] |= step(&mut f[k], m[k]);
        }
    }
    let mut rest = 0u8;
    for (f, &m) in fr.iter_mut().zip(nr) {
        rest |= step(f, m);
    }
    changed.iter().fold(rest, |a, &c| a | c) != 0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: the Chebyshev distance to the nearest occupied cell, capped.
    fn free_brute(occ: &[bool], n: usize) -> Vec<u8> {
        let idx = |x: usize, y: usize, z: usize| (z * n + y) * n + x;
        let mut out = vec![FREE_MAX; n * n * n];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    for zz in 0..n {
                        for yy in 0..n {
                            for xx in 0..n {
                                if occ[idx(xx, yy, zz)] {
                                    let d = x.abs_diff(xx).max(y.abs_diff(yy)).max(z.abs_diff(zz)).min(FREE_MAX as usize) as u8;
                                    let o = &mut out[idx(x, y, z)];
                                    *o = (*o).min(d);
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn free_distances_match_brute_force() {
        for (n, every) in [(1usize, 1usize), (1, 2), (2, 3), (3, 5), (7, 29), (12, 97), (20, 1601), (24, 100_000), (33, 4001)] {
            let occ: Vec<bool> = (0..n * n * n).map(|i| (i * 7919 + 13) % every == 0).collect();
            let mut free = vec![];
            chebyshev_free(&occ, n, &mut free);
            assert_eq!(free, free_brute(&occ, n), "n = {n}, every {every}");

        }
    }

    /// The coarse grid's free distance of a block is the capped Chebyshev distance (in blocks) to
    /// the nearest block holding an occupied cell, on grids whose size is and is not a multiple of
    /// the block.
    #[test]
    fn coarse_free_distances_are_those_of_the_blocks() {
        for (n, every) in [(8usize, 97usize), (13, 401), (30, 2003), (33, 40_000)] {
            let mut o = Occupancy::full(n, Aabb::cube(1.0));
            let sigma: Vec<f32> = (0..n * n * n).map(|i| if (i * 7919 + 13) % every == 0 { 1.0 } else { 0.0 }).collect();
            o.update(&sigma, 0.0, 0.5);
            let c = n.div_ceil(COARSE_BLOCK);
            assert_eq!(o.coarse_cells, c);
            let mut blocks = vec![false; c * c * c];
            for (i, &occ) in o.occupied.iter().enumerate() {
                let (x, y, z) = (i % n / COARSE_BLOCK, i / n % n / COARSE_BLOCK, i / (n * n) / COARSE_BLOCK);
                blocks[(z * c + y) * c + x] |= occ;
            }
            assert_eq!(o.coarse_free, free_brute(&blocks, c), "n = {n}");
            assert!(c < 8 || o.coarse_free.iter().any(|&d| d > 1), "n = {n}: some block should be well away from every occupied cell");
            // a cell's block is free only where the cell is; the blocked layout reads back the
            // distances the linear transform found
            let linear = free_brute(&o.occupied, n);
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        assert!(o.coarse_free_at([x, y, z]) == 0 || o.free_at([x, y, z]) > 0);
                        assert_eq!(o.free_at([x, y, z]), linear[(z * n + y) * n + x], "n = {n}, cell ({x}, {y}, {z})");
                    }
                }
            }
        }
    }

    #[test]
    fn cells_and_update() {
        let mut o = Occupancy::full(4, Aabb::cube(1.0));
        assert!(o.is_occupied(Vec3::ZERO));
        assert!(!o.is_occupied(Vec3::splat(1.5)));
        assert_eq!(o.cell_of(Vec3::splat(1.0)), Some(63));
        let i = o.cell_of(Vec3::new(-0.9, -0.9, -0.9)).unwrap();
        assert_eq!(i, 0);
        let mut s = vec![0.0; 64];
        s[5] = 2.0;
        o.update(&s, 0.9, 1.0);
        assert_eq!(o.fraction(), 1.0 / 64.0);
        o.update(&vec![0.0; 64], 0.4, 1.0);
        assert_eq!(o.fraction(), 0.0); // 2.0 * 0.4 = 0.8 < 1
        let p = o.cell_point(5, Vec3::splat(0.5));
        assert_eq!(o.cell_of(p), Some(5));
    }
}
