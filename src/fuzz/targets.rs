//! The fuzz targets: every reader of user files. A target gets a scratch directory (prepared once by
//! its `setup`) and the input bytes; it returns `Err` for a refusal and panics only on a bug. After a
//! successful read, targets also *use* the result the way cnerf would (render a few pixels, build
//! cameras) and check invariants (`assert!`), so "accepted but unusable" is found too.
//!
//! To add a target: write `fn my_target(dir: &Path, input: &[u8]) -> Result<(), String>` and add a
//! [`Target`] line to [`TARGETS`]; put seed files in `fuzz/corpus/<name>/`.

use super::{InputKind, Target};
use crate::camera::{Camera, Intrinsics};
use crate::dataset::{self, Aabb, LoadOptions};
use crate::io::RgbaImage;
use crate::render::{render_image, RenderOptions};
use crate::renderer::mlp::Weights;
use crate::renderer::{save_renderer, Renderer, RendererSpec, FEATURES};
use crate::volume::{save_volume, DenseVolume, VolumeMeta};
use glam::Vec3;
use std::path::Path;

/// Every target, by name.
pub const TARGETS: &[Target] = &[
    Target { name: "transforms-synthetic", kind: InputKind::Text, dict: JSON_DICT, setup: setup_images, seeds: seeds_synthetic, run: transforms_synthetic },
    Target { name: "transforms-ngp", kind: InputKind::Text, dict: JSON_DICT, setup: setup_images, seeds: seeds_ngp, run: transforms_ngp },
    Target { name: "scene-ron", kind: InputKind::Text, dict: RON_DICT, setup: setup_scenes, seeds: seeds_scenes, run: scene_ron },
    Target { name: "train-config-ron", kind: InputKind::Text, dict: RON_DICT, setup: setup_images, seeds: seeds_config, run: train_config_ron },
    Target { name: "volume-file", kind: InputKind::Binary, dict: ST_DICT, setup: setup_renderer, seeds: seeds_volume, run: volume_file },
    Target { name: "renderer-file", kind: InputKind::Binary, dict: ST_DICT, setup: no_setup, seeds: seeds_renderer, run: renderer_file },
    Target { name: "tensors", kind: InputKind::Binary, dict: ST_DICT, setup: no_setup, seeds: seeds_tensors, run: tensors },
    Target { name: "image-exr", kind: InputKind::Binary, dict: EXR_DICT, setup: no_setup, seeds: seeds_exr, run: image_exr },
    Target { name: "image-png", kind: InputKind::Binary, dict: PNG_DICT, setup: no_setup, seeds: seeds_png, run: image_png },
    Target { name: "camera-path", kind: InputKind::Text, dict: JSON_DICT, setup: no_setup, seeds: seeds_camera_path, run: camera_path },
    Target { name: "edit-ron", kind: InputKind::Text, dict: EDIT_DICT, setup: setup_edit, seeds: seeds_edit, run: edit_ron },
];

/// A target by name.
pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

const JSON_DICT: &[&str] = &[
    "\"frames\"", "\"file_path\"", "\"transform_matrix\"", "\"camera_angle_x\"", "\"camera_angle_y\"", "\"fl_x\"", "\"fl_y\"", "\"cx\"", "\"cy\"",
    "\"w\"", "\"h\"", "\"camera_path\"", "\"camera_to_world\"", "\"fov\"", "\"render_width\"", "\"render_height\"", "\"camera_type\"", "\"k1\"", "\"p1\"", "\"aabb_scale\"", "\"aabb\"", "\"train_filenames\"", "\"test_filenames\"", "\"rotation\"", "null",
    "true", "[]", "{}", "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]", "\"./r_0\"", "\"images/a.png\"", "\"c.exr\"", "\"../\"", "\"/\"", "\"\"",
    ":", ",", "\"\\u0000\"", "1e309", "-1",
];

const RON_DICT: &[&str] = &[
    "Scene(", "Composite(", "name:", "bounds:", "min:", "max:", "light:", "dataset:", "objects:", "shape:", "Sphere(radius: 0.1)",
    "Box(half_extents: (0.1, 0.1, 0.1))", "Torus(major: 0.2, minor: 0.05)", "placement:", "translate:", "scale:", "rotate:", "axis:",
    "degrees:", "material:", "albedo:", "Solid(", "Checker(", "Stripes(", "specular:", "scenes:", "(file: \"toy.ron\")", "placing:",
    "Hemisphere(", "Sphere", "radius:", "width:", "height:", "spp:", "train:", "stages:", "(resolution: 4, until: Steps(2))", "Share(", "Seconds(",
    "Steps(", "rays_per_batch:", "lr_volume:", "lr_renderer:", "occupancy_every:", "eval_every_seconds:", "init_scale:", "occupancy_alpha:",
    "checkpoint_every_seconds:", "Some(", "None", "true", "false", "[", "]", "(", ")", ",", ":", "//", "/*", "\"", "r#\"", "inf", "NaN",
];

const ST_DICT: &[&str] = &[
    "{\"__metadata__\":{}}", "\"dtype\":\"F32\"", "\"dtype\":\"F64\"", "\"dtype\":\"U8\"", "\"shape\":[]", "\"shape\":[0]", "\"shape\":[2,2,2,1]",
    "\"data_offsets\":[0,0]", "\"data_offsets\":[0,4294967295]", "\"resolution\":\"2\"", "\"resolution\":\"100000\"", "\"channels\":\"16\"",
    "\"channels\":\"3\"", "\"box_min\":\"-1,-1,-1\"", "\"box_max\":\"1e38,1,1\"", "\"spec\":\"{}\"", "\"format\"",
];

const EDIT_DICT: &[&str] = &[
    "Edit(", "renderer:", "inputs:", "File(\"a.safetensors\")", "Empty(resolution: 9, min: (-1, -1, -1), max: (1, 1, 1))", "operations:", "outputs:",
    "renders:", "Insert(", "Copy(", "Move(", "Remove(", "Crop(", "from:", "into:", "volume:", "region:", "to:", "blend:", "transform:", "Box(",
    "OrientedBox(", "Sphere(", "Density(", "Union([", "Intersection([", "Difference(", "center:", "radius:", "above:", "min:", "max:",
    "translate:", "rotate:", "scale:", "pivot:", "Replace", "Over", "Max", "\"a\"", "\"b\"", "(", ")", "[", "]", ",", ":", "1e30", "NaN", "-0",
];

const PNG_DICT: &[&str] = &["IHDR", "IDAT", "IEND", "PLTE", "tRNS", "gAMA", "sRGB", "iCCP", "acTL", "fcTL"];

const EXR_DICT: &[&str] = &["channels\0", "chlist\0", "compression\0", "dataWindow\0", "box2i\0", "R\0", "G\0", "B\0", "A\0", "Z\0", "\x76\x2f\x31\x01"];

fn no_setup(_: &Path) -> Result<(), String> {
    Ok(())
}

fn s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A tiny RGBA test image (4x4) with a gradient and partial alpha.
fn tiny_image() -> RgbaImage {
    let mut img = RgbaImage::new(4, 4);
    for (i, p) in img.pixels.iter_mut().enumerate() {
        let v = i as f32 / 15.0;
        *p = [v, 1.0 - v, 0.5, if i % 3 == 0 { 0.0 } else { 1.0 }];
    }
    img
}

/// Images referenced by the dataset seeds: `r_0.png`, `r_1.png`, `images/a.png`, `images/b.png`,
/// `c.exr` (4x4), `wide.png` (8x4).
fn setup_images(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir.join("images")).map_err(s)?;
    let img = tiny_image();
    for p in ["r_0.png", "r_1.png", "images/a.png", "images/b.png"] {
        crate::io::write_png(&dir.join(p), &img).map_err(s)?;
    }
    crate::io::write_exr(&dir.join("c.exr"), &img, None).map_err(s)?;
    let mut wide = RgbaImage::new(8, 4);
    wide.pixels.iter_mut().for_each(|p| *p = [0.2, 0.4, 0.6, 1.0]);
    crate::io::write_png(&dir.join("wide.png"), &wide).map_err(s)
}

/// A downscale factor picked from the input (1, 2 or 5: 5 exceeds the 4-pixel test images).
fn downscale_for(input: &[u8]) -> usize {
    [1, 2, 5][input.len() % 3]
}

/// A loaded dataset must be usable: non-empty images matching the intrinsics, finite cameras.
fn check_dataset(ds: &dataset::Dataset) {
    assert!(!ds.train.is_empty(), "dataset accepted without training frames");
    assert!(ds.scene_box.min.is_finite() && ds.scene_box.max.is_finite() && ds.scene_box.min.cmplt(ds.scene_box.max).all(), "bad scene box {:?}", ds.scene_box);
    assert!(ds.scene_box.size().is_finite(), "scene box size overflows: {:?}", ds.scene_box);
    for f in ds.train.iter().chain(&ds.val).chain(&ds.test) {
        let k = f.camera.intrinsics;
        assert!(k.width >= 1 && k.height >= 1, "frame {} accepted with an empty image {}x{}", f.file.display(), k.width, k.height);
        assert_eq!((k.width, k.height), (f.image.width, f.image.height), "intrinsics and image size differ");
        assert_eq!(f.image.pixels.len(), k.width * k.height);
        assert!(k.fx.is_finite() && k.fy.is_finite() && k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite(), "bad intrinsics {k:?}");
        assert!(f.camera.world_from_camera.is_finite(), "non-finite pose");
        assert!(f.image.pixels.iter().flatten().all(|v| v.is_finite()), "non-finite pixels accepted");
        let r = f.camera.ray_at(0.5 * k.width as f32, 0.5 * k.height as f32);
        assert!(r.origin.is_finite() && r.dir.is_finite(), "non-finite ray from an accepted camera: {r:?}");
    }
}

fn seeds_synthetic(_: &Path) -> Vec<Vec<u8>> {
    let m = "[[1.0,0.0,0.0,0.0],[0.0,1.0,0.0,0.0],[0.0,0.0,1.0,4.0],[0.0,0.0,0.0,1.0]]";
    let m2 = "[[0.0,0.0,1.0,4.0],[1.0,0.0,0.0,0.0],[0.0,1.0,0.0,0.0],[0,0,0,1]]";
    vec![
        format!("{{\"camera_angle_x\": 0.69, \"frames\": [{{\"file_path\": \"./r_0\", \"rotation\": 0.01, \"transform_matrix\": {m}}}, {{\"file_path\": \"./r_1\", \"transform_matrix\": {m2}}}]}}").into_bytes(),
        format!("{{\"camera_angle_x\": 1.2, \"frames\": [{{\"file_path\": \"c.exr\", \"transform_matrix\": {m}}}]}}").into_bytes(),
        format!("{{\"camera_angle_x\": 0.3, \"frames\": [{{\"file_path\": \"wide\", \"transform_matrix\": {m}, \"depth_file_path\": \"d.npy\"}}]}}").into_bytes(),
    ]
}

fn transforms_synthetic(dir: &Path, input: &[u8]) -> Result<(), String> {
    std::fs::write(dir.join("transforms_train.json"), input).map_err(s)?;
    let opts = LoadOptions { downscale: downscale_for(input), ..Default::default() };
    let ds = dataset::load(dir, &opts).map_err(s)?;
    check_dataset(&ds);
    Ok(())
}

fn seeds_ngp(_: &Path) -> Vec<Vec<u8>> {
    let m = "[[1.0,0.0,0.0,0.0],[0.0,1.0,0.0,0.0],[0.0,0.0,1.0,4.0],[0.0,0.0,0.0,1.0]]";
    vec![
        format!("{{\"fl_x\": 5.0, \"fl_y\": 5.0, \"cx\": 2.0, \"cy\": 2.0, \"w\": 4, \"h\": 4, \"aabb_scale\": 2, \"frames\": [{{\"file_path\": \"images/a.png\", \"transform_matrix\": {m}}}, {{\"file_path\": \"images/b.png\", \"transform_matrix\": {m}}}, {{\"file_path\": \"c.exr\", \"transform_matrix\": {m}, \"fl_x\": 6.0}}]}}").into_bytes(),
        format!("{{\"camera_angle_x\": 0.8, \"camera_model\": \"OPENCV\", \"k1\": 0.0, \"aabb\": [[-1,-1,-1],[1,1,2]], \"train_filenames\": [\"a.png\"], \"test_filenames\": [\"images/b.png\"], \"frames\": [{{\"file_path\": \"images/a.png\", \"transform_matrix\": {m}, \"sharpness\": 3.0}}, {{\"file_path\": \"images/b.png\", \"transform_matrix\": {m}}}]}}").into_bytes(),
        format!("{{\"frames\": [{{\"file_path\": \"wide.png\", \"transform_matrix\": {m}, \"fl_x\": 3.0, \"w\": 8, \"h\": 4}}, {{\"file_path\": \"r_0.png\", \"transform_matrix\": {m}, \"fl_x\": 3.0}}]}}").into_bytes(),
    ]
}

fn transforms_ngp(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("transforms.json");
    std::fs::write(&p, input).map_err(s)?;
    let opts = LoadOptions { downscale: downscale_for(input), holdout_every: 2, ..Default::default() };
    let ds = dataset::load(&p, &opts).map_err(s)?;
    check_dataset(&ds);
    Ok(())
}

const SCENE_FILES: &[(&str, &str)] = &[
    ("toy.ron", include_str!("../../scenes/toy.ron")),
    ("tabletop.ron", include_str!("../../scenes/tabletop.ron")),
    ("tabletop2.ron", include_str!("../../scenes/tabletop2.ron")),
    ("room.ron", include_str!("../../scenes/room.ron")),
    ("tabletop_with_toy.ron", include_str!("../../scenes/tabletop_with_toy.ron")),
    ("room_with_toy.ron", include_str!("../../scenes/room_with_toy.ron")),
];

fn setup_scenes(dir: &Path) -> Result<(), String> {
    for (n, t) in SCENE_FILES {
        std::fs::write(dir.join(n), t).map_err(s)?;
    }
    Ok(())
}

fn seeds_scenes(_: &Path) -> Vec<Vec<u8>> {
    SCENE_FILES.iter().map(|(_, t)| t.as_bytes().to_vec()).collect()
}

fn scene_ron(dir: &Path, input: &[u8]) -> Result<(), String> {
    let text = std::str::from_utf8(input).map_err(s)?;
    let scene = crate::scene::load_scene_str(text, &dir.join("input.ron")).map_err(s)?;
    let rig = &scene.rig;
    rig.validate().map_err(s)?;
    // use it: a few cameras of the rig (its own sizes) and a 3x3 sphere-traced view
    let small = crate::scene::RigDesc { width: 3, height: 3, train: rig.train.min(2), val: 0, test: 0, ..*rig };
    let cams = small.cameras(crate::scene::Split::Train);
    let tracer = crate::scene::Tracer::new(&scene);
    for c in &cams {
        assert!(c.world_from_camera.is_finite(), "accepted rig gives a non-finite camera");
        let f = tracer.render(c, 1);
        assert!(f.rgba.pixels.iter().flatten().all(|v| v.is_finite()), "non-finite pixels from an accepted scene");
    }
    Ok(())
}

fn seeds_config(_: &Path) -> Vec<Vec<u8>> {
    vec![
        b"()".to_vec(),
        b"(stages: [(resolution: 4, until: Steps(2)), (resolution: 6, until: Steps(3))], rays_per_batch: 16, eval_views: 1, eval_every_seconds: 1000.0, occupancy_warmup: 1, occupancy_every: 1)".to_vec(),
        b"(stages: [(resolution: 16, until: Share(0.05)), (resolution: 32, until: Seconds(2.0))], optimizer_at_stage: Carry, loss: Huber, tv_weight: 0.1, background: Dataset, view_dependent: false, eval_at_seconds: [1.0], checkpoint_every_seconds: 0.0, init_scale: 0.5, seed: 3, lr_final_factor: 1.0, occupancy_decay: 0.5, occupancy_alpha: 0.01, steps_per_round: 4, occupancy_cells_max: 8, step_per_voxel: 0.25, lr_volume: 0.1, lr_renderer: 0.01)".to_vec(),
    ]
}

/// A tiny in-memory dataset (two 4x4 views of nothing in particular).
fn tiny_dataset(dir: &Path) -> dataset::Dataset {
    let k = Intrinsics::from_fov_x(4, 4, 0.8);
    let frame = |eye: Vec3| dataset::Frame { camera: Camera::look_at(k, eye, Vec3::ZERO, Vec3::Z), image: tiny_image(), file: dir.join("r_0.png"), alpha_channel: true };
    let f = vec![frame(Vec3::new(0.0, -3.0, 0.5)), frame(Vec3::new(3.0, 0.0, 0.2))];
    dataset::Dataset {
        root: dir.to_path_buf(),
        name: "tiny".into(),
        dialect: dataset::Dialect::NerfSynthetic,
        train: f.clone(),
        val: vec![],
        test: f,
        scene_box: Aabb::cube(1.0),
        background: [1.0; 3],
        has_alpha: true,
    }
}

fn train_config_ron(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("train.ron");
    std::fs::write(&p, input).map_err(s)?;
    let mut cfg = crate::train::TrainConfig::load(&p).map_err(s)?;
    // use it: a few steps of training on tiny data, with the sizes capped so one input stays cheap
    cfg.rays_per_batch = cfg.rays_per_batch.min(32);
    for st in &mut cfg.stages {
        st.resolution = st.resolution.min(6);
    }
    cfg.stages.truncate(3);
    cfg.eval_every_seconds = cfg.eval_every_seconds.max(0.05);
    cfg.checkpoint_every_seconds = cfg.checkpoint_every_seconds.max(0.05);
    cfg.occupancy_cells_max = cfg.occupancy_cells_max.min(8);
    let job = crate::train::TrainJob {
        scenes: vec![("tiny".into(), tiny_dataset(dir))],
        config: cfg,
        budget: crate::train::Budget::Steps(3),
        renderer: crate::train::RendererSource::New,
        out: dir.join("run"),
        resume: false,
        progress: false,
        init_volumes: vec![],
    };
    crate::train::train(job).map_err(|e| format!("{e:#}"))?;
    Ok(())
}

/// The renderer the volume seeds belong to.
fn fixed_renderer() -> Renderer {
    Renderer::init(RendererSpec { view_dependent: true }, 1)
}

fn setup_renderer(dir: &Path) -> Result<(), String> {
    save_renderer(&dir.join("r.safetensors"), &fixed_renderer()).map_err(s)
}

fn file_bytes(dir: &Path, name: &str, write: impl FnOnce(&Path) -> Result<(), String>) -> Vec<u8> {
    let p = dir.join(name);
    write(&p).and_then(|_| std::fs::read(&p).map_err(s)).unwrap_or_default()
}

fn seeds_volume(dir: &Path) -> Vec<Vec<u8>> {
    let id = fixed_renderer().id;
    let meta = VolumeMeta { renderer_id: id };
    let v2 = DenseVolume::random(2, FEATURES, Aabb::cube(1.0), 1.0, 1);
    let v3 = DenseVolume::random(3, FEATURES, Aabb::new(Vec3::new(-1.0, -0.5, 0.0), Vec3::new(2.0, 0.5, 0.25)), 2.0, 2);
    let v1 = DenseVolume::random(2, 1, Aabb::cube(1.0), 1.0, 3);
    // a sparse file: 9^3 vertices in 3^3 bricks of 4^3, a third of them stored
    let v9 = DenseVolume::random(9, FEATURES, Aabb::cube(1.0), 1.0, 4);
    let nb = 9usize.div_ceil(crate::volume::BRICK);
    let keep: Vec<bool> = (0..nb * nb * nb).map(|b| b % 3 == 0).collect();
    let sparse = crate::volume::SparseVolume::from_dense(&v9, &keep, &[0.1; FEATURES]);
    vec![
        file_bytes(dir, "seed9s.safetensors", |p| crate::volume::save_sparse_volume(p, &sparse, &meta).map_err(s)),
        file_bytes(dir, "seed2.safetensors", |p| save_volume(p, &v2, &meta).map_err(s)),
        file_bytes(dir, "seed3.safetensors", |p| save_volume(p, &v3, &meta).map_err(s)),
        file_bytes(dir, "seed1.safetensors", |p| save_volume(p, &v1, &meta).map_err(s)),
    ]
}

/// Render a 3x3 view of `volume` with `renderer` from outside the box; every output must be finite.
fn render_check(renderer: &Renderer, volume: &crate::volume::GridView<'_, f32>, occupancy: &crate::volume::Occupancy) {
    let w = Weights::new(renderer);
    let b = volume.scene_box;
    let eye = b.centre() + Vec3::new(0.3, -2.0, 0.7) * b.size().max_element().max(1e-3);
    let cam = Camera::look_at(Intrinsics::from_fov_x(3, 3, 0.9), eye, b.centre(), Vec3::Z);
    let out = render_image(&cam, &w, volume, occupancy, &RenderOptions { step_per_voxel: 0.5, max_samples_per_ray: 256, spp: 1, sky: true, within: f32::INFINITY });
    assert!(out.premultiplied.iter().flatten().all(|v| v.is_finite()), "non-finite colour from accepted files");
    assert!(out.opacity.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)), "opacity outside [0,1] from accepted files");
}

fn volume_file(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("v.safetensors");
    std::fs::write(&p, input).map_err(s)?;
    let set = crate::render::load::load_volumes(std::slice::from_ref(&p), &dir.join("r.safetensors")).map_err(s)?;
    for sc in &set.scenes {
        render_check(&set.renderer, &sc.volume.view(), &sc.occupancy);
    }
    Ok(())
}

fn seeds_renderer(dir: &Path) -> Vec<Vec<u8>> {
    let a = fixed_renderer();
    let b: Renderer = Renderer::init(RendererSpec { view_dependent: false }, 5);
    vec![
        file_bytes(dir, "r1.safetensors", |p| save_renderer(p, &a).map_err(s)),
        file_bytes(dir, "r2.safetensors", |p| save_renderer(p, &b).map_err(s)),
    ]
}

fn renderer_file(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("r.safetensors");
    std::fs::write(&p, input).map_err(s)?;
    let r = crate::renderer::load_renderer(&p).map_err(s)?;
    let v = DenseVolume::random(4, FEATURES, Aabb::cube(1.0), 1.0, 7);
    let occ = crate::render::load::render_occupancy(&v.view(), &Weights::new(&r));
    render_check(&r, &v.view(), &occ);
    Ok(())
}

fn seeds_tensors(dir: &Path) -> Vec<Vec<u8>> {
    use crate::io::tensors::{write_tensors, Tensor, TensorFile};
    let mut f = TensorFile::default();
    f.metadata.insert("step".into(), "3".into());
    f.tensors.insert("m".into(), Tensor { shape: vec![3], data: vec![1.0, -2.0, 0.5] });
    f.tensors.insert("v".into(), Tensor { shape: vec![1, 3], data: vec![1.0, 2.0, 1e-30] });
    let mut g = TensorFile::default();
    g.tensors.insert("empty".into(), Tensor { shape: vec![0], data: vec![] });
    vec![
        file_bytes(dir, "t1.safetensors", |p| write_tensors(p, &f).map_err(s)),
        file_bytes(dir, "t2.safetensors", |p| write_tensors(p, &g).map_err(s)),
    ]
}

fn tensors(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("t.safetensors");
    std::fs::write(&p, input).map_err(s)?;
    let mut f = crate::io::tensors::read_tensors(&p).map_err(s)?;
    for (name, t) in &f.tensors {
        assert_eq!(t.shape.iter().product::<usize>(), t.data.len(), "tensor {name}: shape and data length differ");
    }
    let _ = f.meta_parse::<u64>(&p, "step", "an integer");
    let _ = f.take(&p, "m", &[3]);
    Ok(())
}

fn seeds_exr(dir: &Path) -> Vec<Vec<u8>> {
    let img = tiny_image();
    let z: Vec<f32> = (0..16).map(|i| if i == 3 { f32::INFINITY } else { i as f32 }).collect();
    vec![
        file_bytes(dir, "a.exr", |p| crate::io::write_exr(p, &img, Some(&z)).map_err(s)),
        file_bytes(dir, "b.exr", |p| crate::io::write_exr(p, &img, None).map_err(s)),
    ]
}

fn image_exr(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("i.exr");
    std::fs::write(&p, input).map_err(s)?;
    let l = crate::io::read_exr(&p).map_err(s)?;
    assert_eq!(l.rgba.pixels.len(), l.rgba.width * l.rgba.height);
    if let Some(z) = &l.depth {
        assert_eq!(z.len(), l.rgba.pixels.len());
    }
    Ok(())
}

fn seeds_png(dir: &Path) -> Vec<Vec<u8>> {
    let img = tiny_image();
    vec![file_bytes(dir, "a.png", |p| crate::io::write_png(p, &img).map_err(s))]
}

fn image_png(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("i.png");
    std::fs::write(&p, input).map_err(s)?;
    let img = crate::io::read_png(&p).map_err(s)?;
    assert_eq!(img.pixels.len(), img.width * img.height);
    assert!(img.pixels.iter().flatten().all(|v| v.is_finite()), "non-finite pixels decoded from a PNG");
    Ok(())
}

fn seeds_camera_path(_: &Path) -> Vec<Vec<u8>> {
    vec![
        br#"{"camera_type": "perspective", "render_height": 4, "render_width": 6, "fps": 24, "seconds": 1, "keyframes": [], "camera_path": [{"camera_to_world": [1,0,0,0, 0,1,0,0, 0,0,1,4, 0,0,0,1], "fov": 50, "aspect": 1.5}, {"camera_to_world": [[0,0,1,4],[1,0,0,0],[0,1,0,0],[0,0,0,1]], "fov": 30}]}"#.to_vec(),
    ]
}

fn camera_path(dir: &Path, input: &[u8]) -> Result<(), String> {
    let p = dir.join("camera_path.json");
    std::fs::write(&p, input).map_err(s)?;
    let cp = crate::render::camera_path::load_camera_path(&p, None).map_err(s)?;
    let v = DenseVolume::random(3, FEATURES, Aabb::cube(1.0), 1.0, 3);
    let r = fixed_renderer();
    let w = Weights::new(&r);
    let occ = crate::volume::Occupancy::full(2, v.scene_box);
    for c in cp.cameras.iter().take(4) {
        let k = c.intrinsics;
        assert!(k.width >= 1 && k.height >= 1 && k.fx.is_finite() && k.fy.is_finite() && k.fx > 0.0 && k.fy > 0.0, "bad intrinsics {k:?}");
        let ray = c.ray_at(0.5 * k.width as f32, 0.5 * k.height as f32);
        assert!(ray.origin.is_finite() && ray.dir.is_finite(), "non-finite ray from an accepted camera path: {ray:?}");
        let small = Camera { intrinsics: crate::render::camera_path::intrinsics_from_fov_y(3, 2, 2.0 * (0.5 * k.height as f32 / k.fy).atan()), ..*c };
        let out = render_image(&small, &w, &v.view(), &occ, &RenderOptions::default());
        assert!(out.premultiplied.iter().flatten().all(|x| x.is_finite()), "non-finite render from an accepted camera path");
    }
    Ok(())
}

fn setup_edit(dir: &Path) -> Result<(), String> {
    let r = fixed_renderer();
    save_renderer(&dir.join("r.safetensors"), &r).map_err(s)?;
    let meta = VolumeMeta { renderer_id: r.id.clone() };
    save_volume(&dir.join("a.safetensors"), &DenseVolume::random(6, FEATURES, Aabb::cube(1.0), 1.0, 1), &meta).map_err(s)?;
    save_volume(&dir.join("b.safetensors"), &DenseVolume::random(5, FEATURES, Aabb::new(Vec3::splat(-0.5), Vec3::new(0.5, 0.5, 1.0)), 1.0, 2), &meta).map_err(s)
}

fn seeds_edit(_: &Path) -> Vec<Vec<u8>> {
    vec![
        br#"Edit(
    renderer: "r.safetensors",
    inputs: { "a": File("a.safetensors"), "b": File("b.safetensors"), "c": Empty(resolution: 7, min: (-1, -1, -1), max: (1, 1, 1)) },
    operations: [
        Insert(from: "b", region: Sphere(center: (0, 0, 0.2), radius: 0.4), into: "a", transform: (translate: (0.1, 0, 0), rotate: (axis: (0, 0, 1), degrees: 30), scale: 0.8)),
        Copy(volume: "a", region: Box(min: (-0.5, -0.5, -0.5), max: (0, 0, 0)), to: [(translate: (0.4, 0.4, 0.4)), (translate: (-0.3, 0, 0), scale: 0.5)]),
        Move(volume: "a", region: Union([Sphere(center: (0.5, 0.5, 0.5), radius: 0.2), Density(above: 2.0)]), transform: (translate: (-0.2, 0, 0))),
        Remove(volume: "a", region: Difference(Box(min: (0.6, 0.6, 0.6), max: (1, 1, 1)), Sphere(center: (1, 1, 1), radius: 0.1))),
        Insert(from: "a", region: Intersection([Box(min: (-1, -1, -1), max: (1, 1, 1)), Density(above: 0.5)]), into: "c", blend: Max),
        Crop(volume: "b", region: OrientedBox(center: (0, 0, 0.2), half_extents: (0.3, 0.3, 0.3), rotate: (axis: (1, 1, 0), degrees: 45))),
    ],
    outputs: [(volume: "a", file: "out/a.safetensors")],
)"#
        .to_vec(),
    ]
    .into_iter()
    .chain([include_str!("../../edits/crop.ron"), include_str!("../../edits/regions.ron"), include_str!("../../edits/demo.ron")].map(|t| t.as_bytes().to_vec()))
    .collect()
}

/// Parse and plan an edit script against the files in `dir`, then apply its operations in memory
/// (outputs and renders are not written). Scripts creating Empty volumes above 64^3 are refused
/// here before planning: `plan` allocates them (up to 1024^3 x 16 floats), which is a memory limit
/// of the edit language, not something a fuzz run can survive.
fn edit_ron(dir: &Path, input: &[u8]) -> Result<(), String> {
    let text = std::str::from_utf8(input).map_err(s)?;
    let path = dir.join("edit.ron");
    let script = crate::edit::parse_script(text, &path).map_err(s)?;
    for i in script.inputs.values() {
        if let crate::edit::Input::Empty { resolution, .. } = i {
            if *resolution > 64 {
                return Err(format!("fuzz target: Empty resolution {resolution} above 64 not exercised"));
            }
        }
    }
    let plan = crate::edit::plan(script, dir, &path).map_err(s)?;
    let mut volumes = plan.volumes.clone();
    crate::edit::run::apply_operations(&plan, &mut volumes).map_err(s)?;
    for (name, v) in &volumes {
        assert!(v.is_finite(), "edit produced non-finite values in `{name}`");
        assert_eq!(v.data.len(), v.res * v.res * v.res * v.channels);
    }
    Ok(())
}
