//! `cnerf floaters RUN --geometry FILE`: do the trained scene's empty regions stay empty when seen
//! from farther away than any photograph was taken?
//!
//! Each of `--views` test cameras is moved out along the line from the box centre through it, to
//! `--farther` times the largest training-camera distance, keeping its orientation. Every pixel's
//! footprint is traced against the exact geometry (a cnerf scene file, or the `objects` spheres
//! and `ground` plane of a Mitsuba-style `scene_info.json`) with [`FOOTPRINT`]² rays over the pixel
//! square, its edges included; a pixel whose rays all miss sees only the environment in the exact
//! (box-filtered) render. A pixel whose centre ray misses but whose footprint touches geometry is
//! a silhouette's edge: the volume rightly holds part of the object's coverage there (its training
//! pixels were box-filtered too), so it is reported apart (`edge_rays`; `near_centre_misses` over
//! every centre-ray miss), not as a floater. The surface transparency (`1 - opacity` without the
//! sky sample, on the pixels whose centre ray hits geometry) shows what a surface leaves to the sky
//! sample behind it. On the environment-only rays two opacities are measured:
//! - **near**: what the volume holds within the moved camera's distance `R` of the box centre
//!   (normalised L-inf radius `R / h`, `h` the inner box's half-size): floaters, things in the
//!   region the photographs surround that should be empty;
//! - **finite**: everything but the sky sample, out to the far shell (a contracted scene may keep
//!   its sky at a large finite distance in the shell rather than on the sky sample; that is not a
//!   floater, and this figure shows how much it does).
//!
//! The report gives mean, 99th percentile, maximum and the share of rays above `--threshold`
//! (0.02), and writes one picture per view of the near opacity (grey; blue tint on the
//! environment-only rays).

use super::render::{load_split, scene_dataset};
use super::train::DataArgs;
use crate::camera::Ray;
use crate::dataset::Split;
use crate::io::RgbaImage;
use crate::render::load::load_render_set;
use crate::render::RenderOptions;
use anyhow::{bail, Context};
use clap::Args;
use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct FloatersArgs {
    /// A run directory, or volume / instance files (then --renderer and --data are required).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// Dataset (default: the run's): its train cameras set the distance, its test cameras the directions.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The exact geometry: a cnerf scene file (`.ron`, as `cnerf synth` reads) or a `scene_info.json`
    /// with `objects` spheres and a `ground` plane (as ../shared/data/garden has).
    #[arg(long)]
    pub geometry: PathBuf,
    /// How much farther than the farthest training camera the views are placed.
    #[arg(long, default_value_t = 1.3)]
    pub farther: f32,
    /// Test views used (evenly spaced).
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Opacity above which an environment-only ray counts as a floater.
    #[arg(long, default_value_t = 0.02)]
    pub threshold: f32,
    /// Output directory for the pictures and floaters.json (default: RUN/floaters).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub data_args: DataArgs,
}

/// What a ray hits in the exact scene.
enum Geometry {
    Scene(Box<crate::scene::LoadedScene>),
    /// Spheres (centre, radius) and a square ground plane `z = height`, `|x|, |y| <= half_size`.
    Analytic { spheres: Vec<(Vec3, f32)>, ground: Option<(f32, f32)> },
}

#[derive(Deserialize)]
struct InfoFile {
    #[serde(default)]
    objects: Vec<InfoObject>,
    ground: Option<InfoGround>,
}
#[derive(Deserialize)]
struct InfoObject {
    sphere: Option<InfoSphere>,
}
#[derive(Deserialize)]
struct InfoSphere {
    center: [f32; 3],
    radius: f32,
}
#[derive(Deserialize)]
struct InfoGround {
    z: f32,
    half_size: f32,
}

impl Geometry {
    fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        if path.extension().is_some_and(|e| e == "ron") {
            return Ok(Geometry::Scene(Box::new(crate::scene::load_scene(path)?)));
        }
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let info: InfoFile = serde_json::from_str(&text).with_context(|| format!("{}: expected a scene_info.json with `objects` (spheres) and `ground`", path.display()))?;
        if info.objects.iter().any(|o| o.sphere.is_none()) {
            bail!("{}: only sphere objects can be traced exactly; use the scene's .ron file instead", path.display());
        }
        let spheres = info.objects.iter().filter_map(|o| o.sphere.as_ref()).map(|s| (Vec3::from_array(s.center), s.radius)).collect();
        Ok(Geometry::Analytic { spheres, ground: info.ground.map(|g| (g.z, g.half_size)) })
    }
}

/// Sub-pixel offsets (in pixels, per axis) of the rays that test a pixel's footprint: the pixel
/// square's corners, edges and centre on a 5 × 5 grid.
const FOOTPRINT: [f32; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// What a pixel sees of the exact scene.
#[derive(Clone, Copy, PartialEq, Eq)]
enum PixelSees {
    /// Its centre ray hits geometry.
    Geometry,
    /// Its centre ray misses, but some ray of its footprint hits (a silhouette's edge).
    Edge,
    /// Every ray of its footprint misses: the environment only.
    Environment,
}

fn pixel_sees(geom: &Geometry, tracer: Option<&crate::scene::trace::Tracer>, camera: &crate::camera::Camera, i: usize, j: usize, scratch: &mut Vec<u32>) -> PixelSees {
    if hits(geom, tracer, &camera.ray_at(i as f32 + 0.5, j as f32 + 0.5), scratch) {
        return PixelSees::Geometry;
    }
    let edge = FOOTPRINT.iter().any(|&dy| FOOTPRINT.iter().any(|&dx| hits(geom, tracer, &camera.ray_at(i as f32 + dx, j as f32 + dy), scratch)));
    if edge {
        PixelSees::Edge
    } else {
        PixelSees::Environment
    }
}

/// Whether `ray` hits any surface of the exact scene.
fn hits(geom: &Geometry, tracer: Option<&crate::scene::trace::Tracer>, ray: &Ray, scratch: &mut Vec<u32>) -> bool {
    match geom {
        Geometry::Scene(_) => tracer.expect("a tracer for a scene").trace(ray, scratch).is_some(),
        Geometry::Analytic { spheres, ground } => {
            let sphere = spheres.iter().any(|&(c, r)| {
                let oc = ray.origin - c;
                let b = oc.dot(ray.dir);
                let disc = b * b - (oc.length_squared() - r * r);
                disc >= 0.0 && -b + disc.sqrt() > 0.0
            });
            let plane = ground.is_some_and(|(z, half)| {
                let t = (z - ray.origin.z) / ray.dir.z;
                let p = ray.origin + ray.dir * t;
                t > 0.0 && t.is_finite() && p.x.abs() <= half && p.y.abs() <= half
            });
            sphere || plane
        }
    }
}

/// Opacity statistics over the environment-only rays.
#[derive(Serialize, Clone, Copy)]
struct Stats {
    mean: f64,
    p99: f64,
    max: f64,
    /// Share of the rays above the threshold.
    above: f64,
}

impl Stats {
    fn of(values: &[f32], threshold: f32) -> Self {
        let mut s = values.to_vec();
        s.sort_by(f32::total_cmp);
        let n = s.len().max(1) as f64;
        Stats { mean: s.iter().map(|&x| x as f64).sum::<f64>() / n, p99: percentile(&s, 0.99), max: s.last().copied().unwrap_or(f32::NAN) as f64, above: s.iter().filter(|&&x| x > threshold).count() as f64 / n }
    }

    fn text(&self) -> String {
        format!("mean {:.4}  p99 {:.4}  max {:.4}  above {:.2} %", self.mean, self.p99, self.max, 100.0 * self.above)
    }
}

#[derive(Serialize)]
struct ViewReport {
    view: String,
    camera_distance: f32,
    environment_rays: usize,
    near: Option<Stats>,
    finite: Option<Stats>,
    /// Pixels at a silhouette's edge (centre ray misses, footprint touches geometry), and the
    /// near opacity over the centre-ray misses (environment and edge pixels together).
    edge_rays: usize,
    near_centre_misses: Option<Stats>,
    /// Transparency `1 - opacity` (all but the sky sample) of the rays whose centre hits geometry:
    /// what a surface lets through to the sky sample behind it.
    surface_transparency: Option<Stats>,
}

#[derive(Serialize)]
struct Report {
    farther: f32,
    threshold: f32,
    /// Largest distance of a training camera from the box centre.
    train_distance_max: f32,
    /// The near region's normalised radius.
    near_radius: f32,
    views: Vec<ViewReport>,
    environment_rays: usize,
    /// `None` (null) when no view saw an environment-only ray.
    near: Option<Stats>,
    finite: Option<Stats>,
    /// Silhouette-edge pixels, and the near opacity over every centre-ray miss (what the
    /// measure was before edge pixels were told apart, session 30).
    edge_rays: usize,
    near_centre_misses: Option<Stats>,
    /// Transparency `1 - opacity` (all but the sky sample) of the rays whose centre hits geometry.
    surface_transparency: Option<Stats>,
}

fn percentile(sorted: &[f32], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64
}

pub fn run(a: &FloatersArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.farther > 0.0 && a.farther.is_finite(), "--farther must be positive");
    let set = load_render_set(&a.inputs, a.renderer.as_deref())?;
    let geom = Geometry::load(&a.geometry)?;
    let tracer = match &geom {
        Geometry::Scene(s) => Some(crate::scene::trace::Tracer::new(s)),
        Geometry::Analytic { .. } => None,
    };
    let Some(scene) = set.scenes.first() else { bail!("nothing to render") };
    if set.scenes.len() > 1 {
        bail!("floaters measures one scene at a time; {} were given", set.scenes.len());
    }
    let ds_path = scene_dataset(&set, scene, a.data.as_deref())?;
    let train = load_split(&ds_path, Split::Train, &a.data_args)?;
    let test = load_split(&ds_path, Split::Test, &a.data_args)?;
    let centre = scene.volume.scene_box().centre();
    let d_max = train.train.iter().map(|f| (f.camera.world_from_camera.w_axis.truncate() - centre).length()).fold(0.0f32, f32::max);
    let out_dir = match (&a.out, &set.run_dir) {
        (Some(o), _) => o.clone(),
        (None, Some(r)) => r.join("floaters"),
        (None, None) => bail!("--out DIR is required for volume files"),
    };
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let half = scene.volume.view().space.contraction(scene.volume.scene_box()).map(|c| c.half().min_element()).unwrap_or(0.5 * scene.volume.scene_box().size().min_element());
    let near_radius = a.farther * d_max / half;
    let finite_opts = RenderOptions { sky: false, ..RenderOptions::default() };
    let near_opts = RenderOptions { within: near_radius, ..finite_opts };
    let n = a.views.clamp(1, test.test.len());
    let mut views = vec![];
    let (mut all_near, mut all_finite, mut all_centre_misses, mut all_surface) = (vec![], vec![], vec![], vec![]);
    let mut scratch = vec![];
    for v in 0..n {
        let f = &test.test[v * test.test.len() / n];
        let pose = f.camera.world_from_camera;
        let eye = pose.w_axis.truncate();
        let dir = (eye - centre).normalize_or(Vec3::Z);
        let far_eye = centre + dir * (a.farther * d_max);
        let camera = crate::camera::Camera { world_from_camera: Mat4::from_cols(pose.x_axis, pose.y_axis, pose.z_axis, far_eye.extend(1.0)), ..f.camera };
        let near_out = scene.render_cpu(&camera, &set.weights, &near_opts);
        let finite_out = scene.render_cpu(&camera, &set.weights, &finite_opts);
        let k = camera.intrinsics;
        let (mut near, mut finite, mut centre_misses, mut surface) = (vec![], vec![], vec![], vec![]);
        let mut pic = RgbaImage { width: k.width, height: k.height, pixels: vec![[0.0, 0.0, 0.0, 1.0]; k.width * k.height] };
        for j in 0..k.height {
            for i in 0..k.width {
                let idx = j * k.width + i;
                let o = near_out.opacity[idx];
                let sees = pixel_sees(&geom, tracer.as_ref(), &camera, i, j, &mut scratch);
                if sees == PixelSees::Geometry {
                    surface.push(1.0 - finite_out.opacity[idx]);
                } else {
                    centre_misses.push(o);
                }
                if sees == PixelSees::Environment {
                    near.push(o);
                    finite.push(finite_out.opacity[idx]);
                }
                // linear grey = near opacity; environment-only rays tinted blue, silhouette edges red
                pic.pixels[idx] = match sees {
                    PixelSees::Environment => [o, o, 0.25 + 0.75 * o, 1.0],
                    PixelSees::Edge => [0.25 + 0.75 * o, o, o, 1.0],
                    PixelSees::Geometry => [o * 0.6, o * 0.6, o * 0.6, 1.0],
                };
            }
        }
        let view = f.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        crate::io::png_io::write_png_opaque(&out_dir.join(format!("{view}_near_opacity.png")), &pic)?;
        let (ns, fs) = (!near.is_empty()).then(|| (Stats::of(&near, a.threshold), Stats::of(&finite, a.threshold))).unzip();
        let edge_rays = centre_misses.len() - near.len();
        let r = ViewReport { view: view.clone(), camera_distance: a.farther * d_max, environment_rays: near.len(), near: ns, finite: fs, edge_rays, near_centre_misses: (!centre_misses.is_empty()).then(|| Stats::of(&centre_misses, a.threshold)), surface_transparency: (!surface.is_empty()).then(|| Stats::of(&surface, a.threshold)) };
        match (ns, fs) {
            (Some(ns), Some(fs)) => println!("{:<12} {:>6} environment rays  near: {}  finite: {}", r.view, r.environment_rays, ns.text(), fs.text()),
            _ => println!("{:<12} no environment-only rays", r.view),
        }
        all_centre_misses.extend(centre_misses);
        all_surface.extend(surface);
        all_near.extend(near);
        all_finite.extend(finite);
        views.push(r);
    }
    let (near_all, finite_all) = (!all_near.is_empty()).then(|| (Stats::of(&all_near, a.threshold), Stats::of(&all_finite, a.threshold))).unzip();
    let near_centre_misses = (!all_centre_misses.is_empty()).then(|| Stats::of(&all_centre_misses, a.threshold));
    let report = Report { farther: a.farther, threshold: a.threshold, train_distance_max: d_max, near_radius, environment_rays: all_near.len(), near: near_all, finite: finite_all, edge_rays: all_centre_misses.len() - all_near.len(), near_centre_misses, surface_transparency: (!all_surface.is_empty()).then(|| Stats::of(&all_surface, a.threshold)), views };
    let seen_from = format!("seen from {:.2} x the farthest training camera ({:.2} -> {:.2})", a.farther, d_max, a.farther * d_max);
    match (report.near, report.finite) {
        (Some(ns), Some(fs)) => println!(
            "{} environment-only rays {seen_from}:\n  near (within {:.2} of the centre): {}\n  finite (all but the sky sample): {}\n  {} silhouette-edge pixels left out (centre ray misses, footprint touches); near over every centre-ray miss: {}\n  (threshold {}; pictures in {})",
            report.environment_rays,
            a.farther * d_max,
            ns.text(),
            fs.text(),
            report.edge_rays,
            report.near_centre_misses.map(|s| s.text()).unwrap_or_default(),
            a.threshold,
            out_dir.display()
        ),
        _ => println!("no environment-only rays {seen_from}: every pixel of these views sees the scene's geometry, so there is no floater figure (pictures in {})", out_dir.display()),
    }
    if let Some(t) = report.surface_transparency {
        println!("  surfaces (pixels whose centre ray hits geometry), transparency 1 - opacity without the sky sample: {}", t.text());
    }
    let p = out_dir.join("floaters.json");
    crate::io::atomic_write(&p, serde_json::to_string_pretty(&report)?.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics};

    /// A sphere seen face-on: the pixels its centre rays hit, the ring whose centre rays miss but
    /// whose footprint overlaps it, and the environment beyond, each where its projection says.
    #[test]
    fn a_silhouettes_edge_pixels_are_told_apart_from_the_environment() {
        let k = Intrinsics::from_fov_x(64, 64, 0.6);
        let camera = Camera::look_at(k, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y);
        let geom = Geometry::Analytic { spheres: vec![(Vec3::ZERO, 1.0)], ground: None };
        let mut scratch = vec![];
        // the silhouette's radius in pixels: the tangent cone's half-angle asin(1/5)
        let r_px = k.fx * (1.0f32 / 5.0).asin().tan();
        let (mut edge, mut env) = (0, 0);
        for j in 0..64 {
            for i in 0..64 {
                let sees = pixel_sees(&geom, None, &camera, i, j, &mut scratch);
                let centre = ((i as f32 + 0.5 - k.cx).powi(2) + (j as f32 + 0.5 - k.cy).powi(2)).sqrt();
                // the pixel square's nearest and farthest points from the image centre
                let dx = (i as f32 - k.cx).abs().min((i as f32 + 1.0 - k.cx).abs());
                let dy = (j as f32 - k.cy).abs().min((j as f32 + 1.0 - k.cy).abs());
                let inside_x = k.cx >= i as f32 && k.cx <= i as f32 + 1.0;
                let inside_y = k.cy >= j as f32 && k.cy <= j as f32 + 1.0;
                let nearest = ((if inside_x { 0.0 } else { dx }).powi(2) + (if inside_y { 0.0 } else { dy }).powi(2)).sqrt();
                match sees {
                    PixelSees::Geometry => assert!(centre <= r_px + 1e-3, "({i}, {j}) at {centre} px hits, radius {r_px}"),
                    PixelSees::Edge => {
                        edge += 1;
                        assert!(centre > r_px - 1e-3 && nearest <= r_px + 1e-3, "({i}, {j}): centre {centre}, nearest {nearest}, radius {r_px}");
                    }
                    PixelSees::Environment => {
                        env += 1;
                        // the 5 x 5 footprint may miss a sliver thinner than a quarter pixel
                        assert!(nearest > r_px - 0.25, "({i}, {j}): nearest {nearest}, radius {r_px}");
                    }
                }
            }
        }
        // a ring about one pixel wide around a circle of r_px pixels
        let ring = 2.0 * std::f32::consts::PI * r_px;
        assert!((edge as f32) > 0.5 * ring && (edge as f32) < 2.0 * ring, "{edge} edge pixels for a ring of {ring}");
        assert!(env > 2000, "{env}");
    }
}
