//! `cnerf export mesh | points`: a volume's surface as a coloured mesh (PLY, OBJ, glTF binary) or
//! point cloud (PLY), by marching cubes on the renderer's density ([`crate::mesh`]).

use crate::dataset::Aabb;
use crate::edit::Region;
use crate::mesh::chamfer::{chamfer, Truth};
use crate::mesh::{extract_mesh, write_mesh, write_points, Level, MeshFormat, MeshOptions, DEFAULT_OPACITY, DEFAULT_SEEN_OPACITY};
use crate::render::load::load_render_set;
use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct ExportArgs {
    #[command(subcommand)]
    pub what: ExportWhat,
}

#[derive(Subcommand, Debug)]
pub enum ExportWhat {
    /// A triangle mesh of the surface (.ply, .obj or .glb), with vertex colours from the renderer.
    Mesh(SurfaceArgs),
    /// A coloured point cloud on the surface (.ply): the mesh's vertices with normals and colours.
    Points(SurfaceArgs),
}

#[derive(Args, Debug)]
pub struct SurfaceArgs {
    /// A run directory, or a volume file (then --renderer is required).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output file: .ply, .obj or .glb (points: .ply).
    #[arg(long)]
    pub out: PathBuf,
    /// Renderer file (default: the run's).
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// Which scene of a run with several (default: the first).
    #[arg(long)]
    pub scene: Option<String>,
    /// Surface level as the opacity one voxel of the volume would have (alpha = 1 - exp(-sigma voxel));
    /// default 0.05, and 0.1 with --seen (deeper in the density's fringe, closer to the surface;
    /// the culling drops the inner walls a deeper level exposes).
    #[arg(long, conflicts_with = "density")]
    pub opacity: Option<f32>,
    /// Surface level as a density per world unit instead.
    #[arg(long)]
    pub density: Option<f32>,
    /// Density samples per voxel edge (1: the volume's vertices; 2 halves the cells).
    #[arg(long, default_value_t = 1)]
    pub refine: usize,
    /// Only the part inside this edit-language region (RON), e.g. "Box(min: (-0.4, -0.4, -0.4), max: (0.4, 0.4, 0.4))".
    #[arg(long)]
    pub region: Option<String>,
    /// Keep the walls of low-density pockets inside objects, which the outside cannot reach
    /// (filled by default: a trained volume's interiors are unconstrained).
    #[arg(long)]
    pub keep_cavities: bool,
    /// Drop connected pieces of the surface with fewer than this fraction of its triangles
    /// (floaters); 0 keeps every piece.
    #[arg(long, default_value_t = crate::mesh::extract::DEFAULT_MIN_COMPONENT)]
    pub min_component: f32,
    /// Keep only the surfaces the training cameras saw (a run's dataset, or --cameras): a triangle
    /// stays when one of its vertices is at most --seen-tolerance voxels behind the depth
    /// (--seen-depth) of some camera's pixel. Drops walls inside objects, which no photo constrains.
    #[arg(long)]
    pub seen: bool,
    /// --seen: the depth a vertex is tested against: first-crossing (where the pixel's ray first
    /// reaches the mesh's level: the surface the mesh shows that camera) or rendered (the expected
    /// depth of the render, which a soft density drags inside objects).
    #[arg(long, value_enum, default_value_t = crate::mesh::SeenDepth::FirstCrossing, requires = "seen")]
    pub seen_depth: crate::mesh::SeenDepth,
    /// Dataset whose train cameras --seen uses (default: the run's).
    #[arg(long, requires = "seen")]
    pub cameras: Option<PathBuf>,
    /// --seen: how far behind the depth a vertex still counts as seen (voxels).
    #[arg(long, default_value_t = crate::mesh::DEFAULT_SEEN_TOLERANCE, requires = "seen")]
    pub seen_tolerance: f32,
    /// Move each vertex along its normal (at most 2 voxels either way) to where a ray coming in
    /// along the normal has gathered this opacity, in (0, 1): a surface placed by what the density
    /// absorbs rather than by one density level, whatever the steepness of its fringe.
    #[arg(long, default_value_t = crate::mesh::DEFAULT_RAY_OPACITY, conflicts_with = "at_level")]
    pub ray_opacity: f32,
    /// Keep the vertices on the level set, where marching cubes puts them (no --ray-opacity move).
    #[arg(long)]
    pub at_level: bool,
    /// Measure the mesh against an exact surface: a `cnerf synth` scene (.ron) or a dataset's
    /// scene_info.json listing "spheres" (centre, radius); prints the Chamfer distance in voxels.
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

/// The exact surface of a scene file or of a scene_info.json with spheres.
pub fn load_truth(path: &Path) -> anyhow::Result<Truth> {
    if path.extension().and_then(|e| e.to_str()) == Some("ron") {
        let s = crate::scene::load_scene(path).with_context(|| format!("--truth {}", path.display()))?;
        return Ok(Truth::Objects(s.objects));
    }
    #[derive(serde::Deserialize)]
    struct Sphere {
        center: [f32; 3],
        radius: f32,
    }
    #[derive(serde::Deserialize)]
    struct Info {
        spheres: Vec<Sphere>,
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("--truth: cannot read {}", path.display()))?;
    let info: Info = serde_json::from_str(&text).with_context(|| format!("--truth {}: expected a scene file (.ron) or JSON with \"spheres\": [{{\"center\": [x, y, z], \"radius\": r}}]", path.display()))?;
    Ok(Truth::Spheres(info.spheres.iter().map(|s| (Vec3::from(s.center), s.radius)).collect()))
}

pub fn run(a: &ExportArgs) -> anyhow::Result<()> {
    let (s, points) = match &a.what {
        ExportWhat::Mesh(s) => (s, false),
        ExportWhat::Points(s) => (s, true),
    };
    // resolve the job before loading anything
    let format = MeshFormat::from_path(&s.out).map_err(anyhow::Error::msg)?;
    if points && format != MeshFormat::Ply {
        bail!("{}: a point cloud is written as .ply", s.out.display());
    }
    let level = match s.density {
        Some(d) => Level::Density(d),
        None => Level::Opacity(s.opacity.unwrap_or(if s.seen { DEFAULT_SEEN_OPACITY } else { DEFAULT_OPACITY })),
    };
    if let Some(p) = level.problem() {
        bail!("--{}: {p}", if s.density.is_some() { "density" } else { "opacity" });
    }
    let surface_at = if s.at_level { crate::mesh::SurfaceAt::Level } else { crate::mesh::SurfaceAt::RayOpacity(s.ray_opacity) };
    if let Some(p) = surface_at.problem() {
        bail!("--ray-opacity {p}");
    }
    anyhow::ensure!((1..=8).contains(&s.refine), "--refine must be in 1..=8, got {}", s.refine);
    let region = match &s.region {
        None => None,
        Some(text) => {
            let r: Region = crate::edit::plan::ron_options().from_str(text).map_err(|e| anyhow::anyhow!("--region `{text}`: column {}: {}", e.position.col, e.code))?;
            let mut problems = vec![];
            r.problems("--region", &mut problems);
            if !problems.is_empty() {
                bail!("{}", problems.join("; "));
            }
            Some(r)
        }
    };
    let truth = s.truth.as_deref().map(load_truth).transpose()?;
    let t0 = Instant::now();
    let set = load_render_set(&s.inputs, s.renderer.as_deref())?;
    let scene = match &s.scene {
        Some(n) => set.scenes.iter().find(|sc| &sc.name == n).with_context(|| format!("--scene {n}: no such scene (scenes: {})", set.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")))?,
        None => &set.scenes[0],
    };
    if scene.hash.is_some() {
        bail!("{}: a hash-grid scene; bake it into a volume first (`cnerf convert {} --renderer R --to volume --resolution 256 --out V.safetensors`)", scene.volume_file.display(), scene.volume_file.display());
    }
    if !scene.is_plain() {
        bail!("{}: an instance file holds several placed volumes; bake it into one volume first (`cnerf convert`)", scene.volume_file.display());
    }
    let view = scene.volume.view();
    let seen_by = match s.seen {
        false => None,
        true => {
            anyhow::ensure!(s.seen_tolerance >= 0.0 && s.seen_tolerance.is_finite(), "--seen-tolerance must be a finite number of voxels >= 0, got {}", s.seen_tolerance);
            let ds = match (&s.cameras, &scene.dataset) {
                (Some(d), _) => d.clone(),
                (None, Some(d)) => d.clone(),
                (None, None) => bail!("--seen: scene `{}` has no dataset on record (a volume file, or a run whose dataset moved): pass --cameras DATASET", scene.name),
            };
            let cameras = crate::dataset::train_cameras(&ds).with_context(|| format!("--seen: loading the cameras of {}", ds.display()))?;
            anyhow::ensure!(!cameras.is_empty(), "--seen: {} has no train views", ds.display());
            Some(crate::mesh::SeenBy { cameras, depth: s.seen_depth, tolerance_voxels: s.seen_tolerance })
        }
    };
    let opts = MeshOptions { level, refine: s.refine, region, keep_cavities: s.keep_cavities, min_component: s.min_component, seen_by, surface_at };
    let seen_by = &opts.seen_by;
    let (mesh, rep) = extract_mesh(&view, &set.weights, &opts).map_err(anyhow::Error::msg)?;
    let voxel = view.voxel_size();
    println!(
        "{}: {}^3 volume, field {:?} points (spacing {:.4}), level {:.3} per unit -> {} vertices, {} triangles ({:.2} s)",
        scene.name,
        view.res,
        rep.field_points,
        rep.spacing,
        rep.level_density,
        mesh.surface.positions.len(),
        mesh.surface.triangles.len(),
        t0.elapsed().as_secs_f64()
    );
    if rep.dropped_components > 0 {
        println!("dropped {} small pieces (under {} of the triangles: floaters; --min-component 0 keeps them)", rep.dropped_components, s.min_component);
    }
    if s.seen {
        println!("dropped {} triangles no training camera saw (--seen, tolerance {} voxels)", rep.unseen_triangles, s.seen_tolerance);
    }
    if let crate::mesh::SurfaceAt::RayOpacity(a) = surface_at {
        println!("moved {} vertices along their normals to ray opacity {a} (mean {:+.3} voxel), kept {} (too faint within reach, or caps on the box)", rep.snap.moved, rep.snap.mean_shift / view.voxel_size(), rep.snap.kept);
    }
    if rep.dark_vertices > 0 {
        println!("note: {} vertices saw opacity below {} along their inverse normal (colour over black)", rep.dark_vertices, crate::mesh::extract::COLOUR_OPACITY_MIN);
    }
    if points {
        write_points(&s.out, &mesh).map_err(anyhow::Error::msg)?;
    } else {
        write_mesh(&s.out, &mesh).map_err(anyhow::Error::msg)?;
    }
    println!("wrote {}", s.out.display());
    if let Some(t) = &truth {
        let within: Aabb = view.space.inner_box(view.scene_box);
        let c = chamfer(&mesh.surface, t, within, 0.5 * voxel);
        println!(
            "chamfer against {}: mean {:.3} voxel (mesh->truth {:.3}, median {:.3}, signed mean {:+.3}; truth->mesh {:.3}), hausdorff {:.2} voxel; voxel {:.5}; {} vertices, {} truth points",
            s.truth.as_ref().expect("truth").display(),
            c.mean / voxel,
            c.mesh_to_truth_mean / voxel,
            c.mesh_to_truth_median / voxel,
            c.mesh_to_truth_signed_mean / voxel,
            c.truth_to_mesh_mean / voxel,
            c.hausdorff / voxel,
            voxel,
            c.vertices,
            c.truth_points
        );
        let pieces = crate::mesh::chamfer::per_piece(&mesh.surface, t);
        if pieces.len() > 1 {
            println!("mesh->truth by nearest piece of the truth (voxels): {}", pieces.iter().map(|p| format!("{} {:.3} (signed {:+.3}, {} vertices)", p.name, p.mean / voxel, p.signed_mean / voxel, p.vertices)).collect::<Vec<_>>().join("; "));
        }
        // the same, against only the part of the truth the cameras saw (a scene whose cameras
        // never see some of its surfaces, such as the outsides of a room's walls), judged by the
        // rendered depth: the first crossing of the mesh's level would let the mesh decide which
        // truth counts (a floater in front would hide the truth behind it from the score)
        if let Some(by) = seen_by {
            let tol = by.tolerance_voxels * voxel;
            let rendered: std::borrow::Cow<[crate::mesh::visibility::DepthView]> = match by.depth {
                crate::mesh::SeenDepth::Rendered => (&rep.seen_views[..]).into(),
                crate::mesh::SeenDepth::FirstCrossing => crate::mesh::visibility::render_depth_views(&by.cameras, &view, &set.weights).into(),
            };
            let c = crate::mesh::chamfer::chamfer_where(&mesh.surface, t, within, 0.5 * voxel, |p| rendered.iter().any(|v| v.sees(p, tol)));
            println!(
                "chamfer against the part of the truth the cameras saw: mean {:.3} voxel (mesh->truth {:.3}, truth->mesh {:.3}), hausdorff {:.2} voxel; {} truth points",
                c.mean / voxel,
                c.mesh_to_truth_mean / voxel,
                c.truth_to_mesh_mean / voxel,
                c.hausdorff / voxel,
                c.truth_points
            );
        }
    }
    Ok(())
}
