//! Marching cubes (Lorensen & Cline 1987, Bourke's tables in [`super::tables`]) over a scalar field
//! on a regular grid, with vertices shared between the cells that cut the same grid edge.
//!
//! Why not a crate: of the crates that do marching cubes, `marching-cubes` 0.1.2 interpolates the
//! edges that are *not* cut (its `EDGE_TABLE[i] & bit == 0` tests are inverted) and `mcubes` 0.1.7
//! emits three fresh vertices per triangle, so no two triangles share a vertex and the mesh is
//! never watertight; both work on one cell at a time. This module keys each vertex by the grid
//! edge it lies on, `(vertex index of the edge's lower end, axis)`, so neighbouring cells reuse it
//! and a closed level set gives a closed mesh (tested: every edge of the mesh is shared by exactly
//! two triangles, in opposite directions).

use super::tables::{CORNERS, EDGES, EDGE_TABLE, TRI_TABLE};
use glam::Vec3;
use std::collections::HashMap;

/// A scalar field sampled on a regular grid of `n[0] × n[1] × n[2]` points, x fastest:
/// `values[(z n[1] + y) n[0] + x]` is the value at world point `origin + (x, y, z) ⊙ spacing`.
#[derive(Clone, Debug)]
pub struct ScalarGrid {
    pub n: [usize; 3],
    pub origin: Vec3,
    pub spacing: Vec3,
    pub values: Vec<f32>,
}

impl ScalarGrid {
    /// Linear index of grid point `(x, y, z)`.
    #[inline]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.n[1] + y) * self.n[0] + x
    }

    /// World position of grid point `(x, y, z)`.
    #[inline]
    pub fn point(&self, x: usize, y: usize, z: usize) -> Vec3 {
        self.origin + Vec3::new(x as f32, y as f32, z as f32) * self.spacing
    }

    /// Trilinear value at world point `p` (clamped to the grid; [`crate::math::trilinear`]).
    pub fn sample(&self, p: Vec3) -> f32 {
        use crate::math::trilinear::{corner_offset, trilinear_cell_axes, trilinear_weights};
        let (base, f) = trilinear_cell_axes(((p - self.origin) / self.spacing).to_array(), self.n);
        trilinear_weights(f)
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let o = corner_offset(k);
                w * self.values[self.index(base[0] + o[0], base[1] + o[1], base[2] + o[2])]
            })
            .sum()
    }
}

/// An indexed triangle mesh: triangles wind counter-clockwise seen from outside (the side where
/// the field is below the level), so `(b - a) × (c - a)` points out.
#[derive(Clone, Debug, Default)]
pub struct Surface {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
}

impl Surface {
    /// Keep the triangles `keep` accepts (called once per triangle, in order) and the vertices
    /// they use, reindexed in order of first use.
    pub fn keep_triangles(&mut self, mut keep: impl FnMut(&[u32; 3]) -> bool) {
        let mut new_index = vec![u32::MAX; self.positions.len()];
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for t in &self.triangles {
            if !keep(t) {
                continue;
            }
            triangles.push(t.map(|v| {
                if new_index[v as usize] == u32::MAX {
                    new_index[v as usize] = positions.len() as u32;
                    positions.push(self.positions[v as usize]);
                }
                new_index[v as usize]
            }));
        }
        self.positions = positions;
        self.triangles = triangles;
    }
}

/// The level set `value = level` of `grid`, the inside being `value >= level`. A vertex on a cut
/// edge from `a` to `b` sits at `a + (b - a) (level - v_a) / (v_b - v_a)`. Cells touching a
/// non-finite value are skipped.
pub fn marching_cubes(grid: &ScalarGrid, level: f32) -> Surface {
    let [nx, ny, nz] = grid.n;
    let mut out = Surface::default();
    if nx < 2 || ny < 2 || nz < 2 {
        return out;
    }
    let mut vertex_of: HashMap<(usize, u8), u32> = HashMap::new();
    for z in 0..nz - 1 {
        for y in 0..ny - 1 {
            for x in 0..nx - 1 {
                let mut v = [0.0f32; 8];
                let mut case = 0usize;
                for (k, &(dx, dy, dz)) in CORNERS.iter().enumerate() {
                    v[k] = grid.values[grid.index(x + dx, y + dy, z + dz)];
                    if v[k] < level {
                        case |= 1 << k;
                    }
                }
                let cut = EDGE_TABLE[case];
                if cut == 0 || v.iter().any(|a| !a.is_finite()) {
                    continue;
                }
                let mut edge_vertex = [u32::MAX; 12];
                for (e, &(a, b)) in EDGES.iter().enumerate() {
                    if cut & (1 << e) == 0 {
                        continue;
                    }
                    // canonical orientation: from the edge's lower end to its upper end
                    let (lo, hi) = if CORNERS[a] <= CORNERS[b] { (a, b) } else { (b, a) };
                    let (ca, cb) = (CORNERS[lo], CORNERS[hi]);
                    let axis = if ca.0 != cb.0 { 0 } else if ca.1 != cb.1 { 1 } else { 2 };
                    let key = (grid.index(x + ca.0, y + ca.1, z + ca.2), axis as u8);
                    edge_vertex[e] = *vertex_of.entry(key).or_insert_with(|| {
                        let (va, vb) = (v[lo], v[hi]);
                        let t = ((level - va) / (vb - va)).clamp(0.0, 1.0);
                        let pa = grid.point(x + ca.0, y + ca.1, z + ca.2);
                        let pb = grid.point(x + cb.0, y + cb.1, z + cb.2);
                        out.positions.push(pa + (pb - pa) * t);
                        (out.positions.len() - 1) as u32
                    });
                }
                for tri in TRI_TABLE[case].chunks(3) {
                    if tri[0] < 0 {
                        break;
                    }
                    let [a, b, c] = [tri[0], tri[1], tri[2]].map(|e| edge_vertex[e as usize]);
                    // with the inside at or above the level, Bourke's order winds counter-clockwise from outside
                    out.triangles.push([a, b, c]);
                }
            }
        }
    }
    out
}

/// Area-weighted vertex normals (unit; zero for a vertex of degenerate triangles only).
pub fn vertex_normals(s: &Surface) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; s.positions.len()];
    for t in &s.triangles {
        let [a, b, c] = t.map(|i| s.positions[i as usize]);
        let f = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += f;
        }
    }
    n.iter().map(|v| v.normalize_or_zero()).collect()
}

/// Signed volume enclosed by the mesh, `Σ a · (b × c) / 6` (positive for outward winding).
pub fn enclosed_volume(s: &Surface) -> f64 {
    s.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| s.positions[i as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Directed edges that do not have exactly one opposite partner (0 for a closed, consistently
/// wound mesh), and triangles with a repeated vertex.
pub fn open_edges(s: &Surface) -> usize {
    let mut count: HashMap<(u32, u32), i64> = HashMap::new();
    for t in &s.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a, b)).or_default() += 1;
        }
    }
    count.iter().filter(|(&(a, b), &c)| a == b || c != 1 || count.get(&(b, a)).copied() != Some(1)).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_grid(n: usize, r: f32, c: Vec3) -> ScalarGrid {
        let spacing = Vec3::splat(2.0 / (n - 1) as f32);
        let origin = Vec3::splat(-1.0);
        let mut g = ScalarGrid { n: [n; 3], origin, spacing, values: vec![0.0; n * n * n] };
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let i = g.index(x, y, z);
                    g.values[i] = r - (g.point(x, y, z) - c).length();
                }
            }
        }
        g
    }

    #[test]
    fn sphere_is_closed_outward_and_on_the_surface() {
        let (r, c) = (0.61, Vec3::new(0.05, -0.1, 0.02));
        let g = sphere_grid(41, r, c);
        let s = marching_cubes(&g, 0.0);
        assert!(s.triangles.len() > 1000);
        assert_eq!(open_edges(&s), 0);
        // linear interpolation of an exact distance field: vertices within a small fraction of a cell
        let h = g.spacing.x;
        let worst = s.positions.iter().map(|p| ((*p - c).length() - r).abs()).fold(0.0, f32::max);
        assert!(worst < 0.05 * h, "worst {worst} vs cell {h}");
        let vol = enclosed_volume(&s);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
        assert!((vol - exact).abs() < 0.01 * exact, "volume {vol} vs {exact}");
        for (p, n) in s.positions.iter().zip(vertex_normals(&s)) {
            assert!(n.dot((*p - c).normalize()) > 0.99, "normal {n} at {p}");
        }
    }

    #[test]
    fn random_fields_give_closed_meshes() {
        // every cell case appears; a field below the level on the border closes every component
        let n = 12;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        let mut cases = std::collections::BTreeSet::new();
        for _ in 0..20 {
            let mut g = ScalarGrid { n: [n; 3], origin: Vec3::ZERO, spacing: Vec3::ONE, values: vec![-1.0; n * n * n] };
            for z in 1..n - 1 {
                for y in 1..n - 1 {
                    for x in 1..n - 1 {
                        let i = g.index(x, y, z);
                        g.values[i] = rnd();
                    }
                }
            }
            for z in 0..n - 1 {
                for y in 0..n - 1 {
                    for x in 0..n - 1 {
                        let k = CORNERS.iter().enumerate().fold(0, |k, (b, &(dx, dy, dz))| k | (((g.values[g.index(x + dx, y + dy, z + dz)] < 0.0) as usize) << b));
                        cases.insert(k);
                    }
                }
            }
            let s = marching_cubes(&g, 0.0);
            assert!(!s.triangles.is_empty());
            assert_eq!(open_edges(&s), 0, "an open or inconsistently wound edge");
            assert!(enclosed_volume(&s) > 0.0);
        }
        assert!(cases.len() > 200, "only {} cases exercised", cases.len());
    }
}

/// Drop the connected pieces (triangles sharing vertices) with fewer than `min_fraction` of the
/// surface's triangles (floaters: small blobs of density away from the surfaces), and the vertices
/// only they used. Returns how many pieces were dropped. `min_fraction = 0` keeps everything.
pub fn drop_small_components(s: &mut Surface, min_fraction: f32) -> usize {
    let n = s.positions.len();
    if n == 0 || min_fraction <= 0.0 {
        return 0;
    }
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in &s.triangles {
        for k in 1..3 {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut count = vec![0usize; n];
    let roots: Vec<u32> = s.triangles.iter().map(|t| find(&mut parent, t[0])).collect();
    for &r in &roots {
        count[r as usize] += 1;
    }
    let min = (min_fraction as f64 * s.triangles.len() as f64).ceil() as usize;
    let dropped = count.iter().filter(|&&c| c > 0 && c < min).count();
    if dropped == 0 {
        return 0;
    }
    let keep: Vec<bool> = roots.iter().map(|&r| count[r as usize] >= min).collect();
    let mut i = 0;
    s.keep_triangles(|_| {
        i += 1;
        keep[i - 1]
    });
    dropped
}

#[cfg(test)]
mod component_tests {
    use super::*;

    #[test]
    fn small_pieces_are_dropped_and_the_rest_reindexed() {
        // a big piece of 4 triangles (a fan) and a lone triangle: 1/5 of the triangles
        let p = |x: f32| Vec3::new(x, 0.0, 0.0);
        let mut s = Surface { positions: (0..9).map(|i| p(i as f32)).collect(), triangles: vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [6, 7, 8]] };
        assert_eq!(drop_small_components(&mut s.clone(), 0.1), 0, "a fifth is above a tenth");
        assert_eq!(drop_small_components(&mut s, 0.25), 1);
        assert_eq!(s.triangles.len(), 4);
        assert_eq!(s.positions.len(), 6);
        assert!(s.triangles.iter().flatten().all(|&v| (v as usize) < s.positions.len()));
        assert_eq!(s.positions[5], p(5.0));
    }
}
