//! A volume's surface as a coloured mesh: the renderer's density sampled on a grid over the volume,
//! marching cubes at a level, vertex colours rendered by the volume itself.
//!
//! - **Field.** `sigma(p) = R_density(V(p))` at the points `min + i h` of the volume's edit box
//!   (its box, or the inner box of a contracted volume), `h = voxel / refine`: with `refine = 1`
//!   exactly the volume's vertices. One layer of zero density is added around the grid, so a
//!   surface cut by the box (or by a region) is closed there and the mesh is watertight; the
//!   vertices of such a cap are moved onto the box.
//! - **Level.** [`Level::Density`] in density per world unit, or [`Level::Opacity`]: the opacity
//!   one voxel of the volume would have, `alpha = 1 - exp(-sigma · voxel)`, i.e.
//!   `sigma = -ln(1 - alpha) / voxel`. The default is [`DEFAULT_OPACITY`] per voxel, and
//!   [`DEFAULT_SEEN_OPACITY`] when the mesh is culled to what the cameras saw.
//! - **Cavities.** Nothing constrains the density inside an opaque object (no photograph sees
//!   it), so trained volumes hold low-density pockets inside their objects, and marching cubes
//!   would mesh their walls too. By default every sample below the level that the outside (the
//!   zero layer) cannot reach through 6-connected below-level samples is filled (set to the level's
//!   double), so only surfaces visible from outside the box remain. `keep_cavities` turns it off.
//! - **Region.** Optional: the density is zero outside an edit-language region (world space of
//!   the volume), so only the region's part is meshed, closed along the region's boundary.
//! - **Vertices.** With [`SurfaceAt::RayOpacity`] (`cnerf export`'s default, 0.1) each vertex then
//!   moves along its normal to where a ray coming in along it has gathered that opacity
//!   ([`super::snap`]); the caps on the box stay on it.
//! - **Colours.** Each vertex looks along its inverse normal: a ray from `p + 2 voxel · n` in
//!   direction `-n` is rendered through the volume (the same marcher and compositing as
//!   `cnerf render`) and the vertex takes its straight colour, premultiplied colour / opacity,
//!   linear RGB. A vertex whose ray gathers opacity below [`COLOUR_OPACITY_MIN`] is counted in
//!   [`MeshReport::dark_vertices`] and keeps that ray's colour over black.

use super::marching::{marching_cubes, vertex_normals, ScalarGrid, Surface};
use crate::edit::Region;
use crate::render::load::render_occupancy;
use crate::render::pipeline::ChunkWork;
use crate::render::RenderOptions;
use crate::renderer::mlp::{MlpBatch, Weights};
use crate::renderer::FEATURES;
use crate::camera::Ray;
use crate::volume::GridView;
use glam::Vec3;
use rayon::prelude::*;

/// Default level: a voxel of the volume would stop 5% of the light (`alpha = 0.05` per voxel; on
/// the trained spheres it gives the smallest Chamfer distance of 0.02, 0.05, 0.1, 0.2, 0.5, 0.9).
pub const DEFAULT_OPACITY: f32 = 0.05;
/// Default level when the mesh is culled to what the cameras saw ([`MeshOptions::seen_by`]): 0.1
/// per voxel. A trained density's fringe reaches a voxel or so outside the surface; a level
/// deeper in it meshes closer to the surface, and the culling drops the walls inside objects that
/// a deeper level exposes without it. Measured with `--seen` (Chamfer, voxels, 0.05 -> 0.1):
/// spheres 0.34 -> 0.27, toy 0.70 -> 0.51, tabletop 0.76 -> 0.56, room 2.68 -> 2.03; without
/// `--seen` 0.1 raises the spheres' to 1.77 (inner walls), so 0.05 stays the plain default.
pub const DEFAULT_SEEN_OPACITY: f32 = 0.1;
/// Below this opacity a vertex's colour ray counts as having seen nothing.
pub const COLOUR_OPACITY_MIN: f32 = 0.05;
/// Largest grid (points per axis) the field may be sampled on.
pub const FIELD_POINTS_MAX: usize = 1024;

/// The iso-level of the density, in one of two units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Level {
    /// Density per world unit.
    Density(f32),
    /// Opacity of one voxel of the volume, in (0, 1).
    Opacity(f32),
}

impl Level {
    /// Density per world unit for a volume of voxel edge `voxel`.
    pub fn density(self, voxel: f32) -> f32 {
        match self {
            Level::Density(d) => d,
            Level::Opacity(a) => crate::math::composite::tau_from_alpha(a) / voxel,
        }
    }

    /// Why the level is refused.
    pub fn problem(self) -> Option<String> {
        match self {
            Level::Density(d) if !(d.is_finite() && d > 0.0) => Some(format!("density level must be a positive finite density per world unit, got {d}")),
            Level::Opacity(a) if !(a > 0.0 && a < 1.0) => Some(format!("opacity level must be strictly between 0 and 1 (per voxel), got {a}")),
            _ => None,
        }
    }
}

/// Pieces of the surface with fewer than this fraction of its triangles are floaters, dropped.
pub const DEFAULT_MIN_COMPONENT: f32 = 0.01;

#[derive(Clone, Debug)]
pub struct MeshOptions {
    pub level: Level,
    /// Field samples per voxel edge (1: the volume's vertices).
    pub refine: usize,
    pub region: Option<Region>,
    /// Keep the surfaces of pockets the outside cannot reach (module docs).
    pub keep_cavities: bool,
    /// Drop connected pieces with fewer than this fraction of the triangles (floaters); 0 keeps all.
    pub min_component: f32,
    /// Keep only what these cameras see ([`super::visibility`]); `None` keeps every surface.
    pub seen_by: Option<SeenBy>,
    /// Where the vertices sit: on the level set, or moved along their normals.
    pub surface_at: SurfaceAt,
}

/// Where a mesh's vertices are placed ([`MeshOptions::surface_at`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum SurfaceAt {
    /// On the density's level set, as marching cubes finds it.
    #[default]
    Level,
    /// Moved along the normal to where a ray coming in along it has gathered this opacity, in
    /// (0, 1) ([`super::snap`]), looking [`SNAP_REACH_VOXELS`] either side of the level.
    RayOpacity(f32),
}

impl SurfaceAt {
    /// Why the placement is refused (a ray opacity outside (0, 1)).
    pub fn problem(self) -> Option<String> {
        match self {
            SurfaceAt::RayOpacity(a) if !(a > 0.0 && a < 1.0) => Some(format!("must be strictly between 0 and 1, got {a}")),
            _ => None,
        }
    }
}

/// `cnerf export`'s [`SurfaceAt::RayOpacity`]: a vertex goes where a ray coming in along its
/// normal has gathered opacity 0.1. Measured (Chamfer mean, voxels, level set -> 0.1; `--seen` at
/// its level 0.1 / without it at 0.05): spheres 0.27 -> 0.42 / 0.34 -> 0.31, toy 0.51 -> 0.40 /
/// 0.91 -> 0.61, tabletop 0.52 -> 0.34 / 0.77 -> 0.39, room 1.12 -> 1.02 / 2.30 -> 2.00 (docs/measurements.md, Mesh export).
/// 0.5, the median depth, put the objects' vertices 0.6 voxel inside them.
pub const DEFAULT_RAY_OPACITY: f32 = 0.1;

/// How far (voxels) [`SurfaceAt::RayOpacity`] looks either side of the level.
pub const SNAP_REACH_VOXELS: f32 = 2.0;

/// The cameras a mesh is culled to ([`MeshOptions::seen_by`]), usually the training cameras.
#[derive(Clone, Debug)]
pub struct SeenBy {
    pub cameras: Vec<crate::camera::Camera>,
    /// Which depth a vertex is tested against.
    pub depth: SeenDepth,
    /// How far behind that depth a vertex still counts as seen, in voxels of the volume.
    pub tolerance_voxels: f32,
}

/// The depth per camera pixel that [`SeenBy`] tests vertices against.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SeenDepth {
    /// Where the pixel's ray first reaches the mesh's level in the (cavity-filled) density field:
    /// the surface the mesh shows that camera ([`super::visibility::first_crossing_views`]).
    #[default]
    FirstCrossing,
    /// The rendered (expected) depth, which a soft density drags inside the object
    /// ([`super::visibility::render_depth_views`]).
    Rendered,
}

/// Default [`SeenBy::tolerance_voxels`].
pub const DEFAULT_SEEN_TOLERANCE: f32 = 1.0;


impl Default for MeshOptions {
    fn default() -> Self {
        Self { level: Level::Opacity(DEFAULT_OPACITY), refine: 1, region: None, keep_cavities: false, min_component: DEFAULT_MIN_COMPONENT, seen_by: None, surface_at: SurfaceAt::Level }
    }
}

/// Fill every sample below `level` that the grid's border cannot reach through 6-connected
/// samples below `level` (set to `2 level`); returns how many were filled.
pub fn fill_cavities(g: &mut ScalarGrid, level: f32) -> usize {
    let [nx, ny, nz] = g.n;
    let mut outside = vec![false; g.values.len()];
    let mut stack = vec![];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1 {
                    let i = g.index(x, y, z);
                    if g.values[i] < level {
                        outside[i] = true;
                        stack.push((x, y, z));
                    }
                }
            }
        }
    }
    while let Some((x, y, z)) = stack.pop() {
        let mut visit = |x: usize, y: usize, z: usize| {
            let i = g.index(x, y, z);
            if !outside[i] && g.values[i] < level {
                outside[i] = true;
                stack.push((x, y, z));
            }
        };
        if x > 0 { visit(x - 1, y, z) }
        if y > 0 { visit(x, y - 1, z) }
        if z > 0 { visit(x, y, z - 1) }
        if x + 1 < nx { visit(x + 1, y, z) }
        if y + 1 < ny { visit(x, y + 1, z) }
        if z + 1 < nz { visit(x, y, z + 1) }
    }
    let mut filled = 0;
    for (v, o) in g.values.iter_mut().zip(&outside) {
        if !o && *v < level {
            *v = 2.0 * level;
            filled += 1;
        }
    }
    filled
}

/// A surface with per-vertex unit normals (area-weighted) and linear RGB colours.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub surface: Surface,
    pub normals: Vec<Vec3>,
    pub colours: Vec<[f32; 3]>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MeshReport {
    /// Points per axis of the sampled field (without the zero layer).
    pub field_points: [usize; 3],
    /// The level in density per world unit.
    pub level_density: f32,
    /// Field spacing in world units.
    pub spacing: f32,
    /// Vertices whose colour ray gathered opacity below [`COLOUR_OPACITY_MIN`].
    pub dark_vertices: usize,
    /// Field samples filled as cavities.
    pub filled: usize,
    /// Pieces dropped as floaters ([`MeshOptions::min_component`]).
    pub dropped_components: usize,
    /// Triangles dropped as unseen ([`MeshOptions::seen_by`]).
    pub unseen_triangles: usize,
    /// The depth views the culling tested against (empty without [`MeshOptions::seen_by`]).
    pub seen_views: Vec<super::visibility::DepthView>,
    /// What [`SurfaceAt::RayOpacity`] moved (default without it).
    pub snap: super::snap::SnapReport,
}

/// The renderer's density on the field grid of `opts` (with its zero layer) over `box_` of `volume`.
pub fn density_field(volume: &GridView<'_, f32>, weights: &Weights<f32>, opts: &MeshOptions) -> Result<ScalarGrid, String> {
    let b = volume.space.inner_box(volume.scene_box);
    let voxel = volume.voxel_size();
    let h = voxel / opts.refine.max(1) as f32;
    let inner: [usize; 3] = (b.size() / h).round().to_array().map(|v| v as usize + 1);
    if inner.iter().any(|&n| n > FIELD_POINTS_MAX) {
        return Err(format!("the field would take {inner:?} points per axis (at most {FIELD_POINTS_MAX}): lower --refine"));
    }
    let spacing = b.size() / Vec3::new((inner[0] - 1) as f32, (inner[1] - 1) as f32, (inner[2] - 1) as f32);
    let n = inner.map(|v| v + 2);
    let origin = b.min - spacing;
    let mut g = ScalarGrid { n, origin, spacing, values: vec![0.0; n[0] * n[1] * n[2]] };
    let slab = n[0] * n[1];
    let region = opts.region.as_ref();
    g.values.par_chunks_mut(slab).enumerate().for_each(|(z, out)| {
        if z == 0 || z == n[2] - 1 {
            return;
        }
        let mut m = MlpBatch::<f32>::default();
        let mut pts = Vec::with_capacity(slab);
        for y in 1..n[1] - 1 {
            for x in 1..n[0] - 1 {
                let p = origin + Vec3::new(x as f32, y as f32, z as f32) * spacing;
                let gp = volume.grid_from_world(p).to_array();
                m.feat.push(volume.gather_fixed::<FEATURES>(gp));
                pts.push((y * n[0] + x, p));
            }
        }
        m.density_forward(weights);
        for ((i, p), &s) in pts.iter().zip(&m.sigma) {
            out[*i] = match region {
                Some(r) if !r.contains(*p, s) => 0.0,
                _ => s,
            };
        }
    });
    Ok(g)
}

/// Extract the coloured mesh of `volume` ([module docs](self)).
pub fn extract_mesh(volume: &GridView<'_, f32>, weights: &Weights<f32>, opts: &MeshOptions) -> Result<(Mesh, MeshReport), String> {
    if let Some(p) = opts.level.problem() {
        return Err(p);
    }
    if opts.refine == 0 {
        return Err("refine must be at least 1".into());
    }
    if let Some(p) = opts.surface_at.problem() {
        return Err(format!("ray opacity {p}"));
    }
    let mut field = density_field(volume, weights, opts)?;
    let level = opts.level.density(volume.voxel_size());
    let filled = if opts.keep_cavities { 0 } else { fill_cavities(&mut field, level) };
    let mut surface = marching_cubes(&field, level);
    let dropped_components = super::marching::drop_small_components(&mut surface, opts.min_component);
    let (unseen_triangles, seen_views) = match &opts.seen_by {
        None => (0, vec![]),
        Some(by) => {
            let views = match by.depth {
                SeenDepth::FirstCrossing => super::visibility::first_crossing_views(&by.cameras, &field, level),
                SeenDepth::Rendered => super::visibility::render_depth_views(&by.cameras, volume, weights),
            };
            let seen = super::visibility::seen_vertices(&surface.positions, &views, by.tolerance_voxels * volume.voxel_size());
            (super::visibility::keep_seen(&mut surface, &seen), views)
        }
    };
    // the caps the zero layer closes lie between the box's last samples and the layer: onto the box
    let b = volume.space.inner_box(volume.scene_box);
    surface.positions.iter_mut().for_each(|p| *p = p.clamp(b.min, b.max));
    let mut normals = vertex_normals(&surface);
    let snap = match opts.surface_at {
        SurfaceAt::Level => Default::default(),
        SurfaceAt::RayOpacity(a) => {
            // the caps on the box are no surface of the scene: they stay on it
            let margin = 1e-3 * field.spacing.min_element();
            let inside = |p: Vec3| p.cmpgt(b.min + margin).all() && p.cmplt(b.max - margin).all();
            let rep = super::snap::snap_to_ray_opacity(&field, level, &mut surface.positions, &normals, SNAP_REACH_VOXELS * volume.voxel_size(), a, inside);
            normals = vertex_normals(&surface);
            rep
        }
    };
    let (colours, dark_vertices) = vertex_colours(volume, weights, &surface.positions, &normals);
    let report = MeshReport { field_points: field.n.map(|v| v - 2), level_density: level, spacing: field.spacing.min_element(), dark_vertices, filled, dropped_components, unseen_triangles, seen_views, snap };
    Ok((Mesh { surface, normals, colours }, report))
}

/// Colours of surface points seen along their inverse normals (module docs): linear straight RGB,
/// and how many rays gathered opacity below [`COLOUR_OPACITY_MIN`].
pub fn vertex_colours(volume: &GridView<'_, f32>, weights: &Weights<f32>, points: &[Vec3], normals: &[Vec3]) -> (Vec<[f32; 3]>, usize) {
    let occ = render_occupancy(volume, weights);
    let opts = RenderOptions::default();
    let marcher = opts.marcher(volume, &occ, 1.0);
    let back = 2.0 * volume.voxel_size();
    let parts: Vec<(Vec<[f32; 3]>, usize)> = points
        .par_chunks(256)
        .zip(normals.par_chunks(256))
        .map(|(ps, ns)| {
            let mut work = ChunkWork::<f32>::default();
            for (p, n) in ps.iter().zip(ns) {
                let dir = if n.length_squared() > 0.5 { -*n } else { -Vec3::Z };
                work.push_ray(Ray { origin: *p - back * dir, dir, z_per_t: 1.0 }, 0.5, [0.0; 3]);
            }
            work.forward(weights, volume, &marcher);
            let mut dark = 0;
            let c = work
                .outputs
                .iter()
                .map(|o| {
                    if o.opacity < COLOUR_OPACITY_MIN {
                        dark += 1;
                    }
                    if o.opacity > 1e-6 {
                        o.rgb.map(|v| (v / o.opacity).clamp(0.0, 1.0))
                    } else {
                        [0.0; 3]
                    }
                })
                .collect();
            (c, dark)
        })
        .collect();
    let dark = parts.iter().map(|p| p.1).sum();
    (parts.into_iter().flat_map(|p| p.0).collect(), dark)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Aabb;
    use crate::mesh::marching::{enclosed_volume, open_edges};
    use crate::render::analytic::passthrough_renderer;
    use crate::volume::DenseVolume;

    /// A passthrough-renderer volume (density `exp(f0)`, colour `sigmoid(f1..f3)`) holding a ball:
    /// `f0 = ln(level) + k (r - |p - c|)`, so the level set `sigma = level` is the sphere `|p - c| = r`
    /// at every vertex, and trilinear between them.
    fn ball(res: usize, c: Vec3, r: f32, level: f32) -> DenseVolume {
        let mut v = DenseVolume::filled(res, FEATURES, Aabb::cube(1.0), 0.0);
        for z in 0..res {
            for y in 0..res {
                for x in 0..res {
                    let p = v.view().vertex_point([x, y, z]);
                    let i = crate::volume::vertex_index(res, FEATURES, x, y, z, 0);
                    v.data[i] = level.ln() + 8.0 * (r - (p - c).length());
                    v.data[i + 1] = 1.0; // sigmoid(1) = 0.731
                    v.data[i + 2] = -1.0;
                    v.data[i + 3] = 0.0;
                }
            }
        }
        v
    }

    #[test]
    fn a_hollow_ball_keeps_only_its_outer_wall() {
        let r: crate::renderer::Renderer<f32> = passthrough_renderer();
        let w = Weights::new(&r);
        let mut vol = ball(33, Vec3::ZERO, 0.6, 20.0);
        // hollow it: density far below the level inside radius 0.3
        for z in 0..33 {
            for y in 0..33 {
                for x in 0..33 {
                    if vol.view().vertex_point([x, y, z]).length() < 0.3 {
                        vol.data[crate::volume::vertex_index(33, FEATURES, x, y, z, 0)] = -5.0;
                    }
                }
            }
        }
        let (m, rep) = extract_mesh(&vol.view(), &w, &MeshOptions { level: Level::Density(20.0), ..Default::default() }).unwrap();
        assert!(rep.filled > 100);
        assert!(m.surface.positions.iter().all(|p| (p.length() - 0.6).abs() < 0.1 * vol.voxel_size()));
        let (kept, _) = extract_mesh(&vol.view(), &w, &MeshOptions { level: Level::Density(20.0), keep_cavities: true, ..Default::default() }).unwrap();
        assert!(kept.surface.positions.iter().any(|p| p.length() < 0.35), "the cavity's wall");
        assert_eq!(open_edges(&kept.surface), 0);
    }

    #[test]
    fn level_units() {
        assert!((Level::Opacity(0.5).density(0.1) - std::f32::consts::LN_2 / 0.1).abs() < 1e-4);
        assert_eq!(Level::Density(3.0).density(0.1), 3.0);
        assert!(Level::Opacity(1.0).problem().is_some() && Level::Density(-1.0).problem().is_some() && Level::Opacity(0.2).problem().is_none());
    }

    #[test]
    fn ball_mesh_is_closed_on_the_sphere_and_coloured_by_the_renderer() {
        let r: crate::renderer::Renderer<f32> = passthrough_renderer();
        let w = Weights::new(&r);
        let (c, rad) = (Vec3::new(0.1, -0.05, 0.0), 0.5);
        let vol = ball(33, c, rad, 20.0);
        let voxel = vol.voxel_size();
        for refine in [1, 2] {
            let opts = MeshOptions { level: Level::Density(20.0), refine, ..Default::default() };
            let (m, rep) = extract_mesh(&vol.view(), &w, &opts).unwrap();
            assert_eq!(rep.field_points, [33 * refine - refine + 1; 3]);
            assert_eq!(open_edges(&m.surface), 0);
            let worst = m.surface.positions.iter().map(|p| ((*p - c).length() - rad).abs()).fold(0.0, f32::max);
            assert!(worst < 0.1 * voxel, "refine {refine}: worst distance {worst} (voxel {voxel})");
            let exact = 4.0 / 3.0 * std::f64::consts::PI * (rad as f64).powi(3);
            assert!((enclosed_volume(&m.surface) - exact).abs() < 0.02 * exact);
            assert_eq!(rep.dark_vertices, 0);
            let s = crate::math::activation::sigmoid(1.0f32);
            for col in &m.colours {
                assert!((col[0] - s).abs() < 1e-3 && (col[1] - (1.0 - s)).abs() < 1e-3 && (col[2] - 0.5).abs() < 1e-3, "{col:?}");
            }
        }
    }

    #[test]
    fn a_ball_cut_by_the_box_or_a_region_is_still_closed() {
        let r: crate::renderer::Renderer<f32> = passthrough_renderer();
        let w = Weights::new(&r);
        // the ball pokes out of the +x face of the box
        let vol = ball(25, Vec3::new(0.8, 0.0, 0.0), 0.5, 20.0);
        let (m, _) = extract_mesh(&vol.view(), &w, &MeshOptions { level: Level::Density(20.0), ..Default::default() }).unwrap();
        assert_eq!(open_edges(&m.surface), 0);
        assert!(m.surface.positions.iter().all(|p| p.x <= 1.0 + 1e-5));
        // a box region keeps only y < 0: the mesh stays closed along the cut
        let half = Region::Box { min: [-1.0; 3], max: [1.0, 0.0, 1.0] };
        let (m2, _) = extract_mesh(&vol.view(), &w, &MeshOptions { level: Level::Density(20.0), region: Some(half), ..Default::default() }).unwrap();
        assert_eq!(open_edges(&m2.surface), 0);
        assert!(m2.surface.positions.iter().all(|p| p.y <= vol.voxel_size()));
        assert!(enclosed_volume(&m2.surface) < 0.75 * enclosed_volume(&m.surface));
    }
}
