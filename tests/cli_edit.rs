//! `cnerf edit`, `cnerf render --together` and `cnerf composite` end to end, on volumes trained for a
//! few steps (and on hand-made files for the failure cases).

use assert_cmd::Command;
use cnerf::dataset::Aabb;
use cnerf::edit::empty_feature;
use cnerf::renderer::{load_renderer, save_renderer, Renderer, RendererSpec, FEATURES};
use cnerf::volume::{load_volume, save_volume, DenseVolume, VolumeMeta};
use std::path::{Path, PathBuf};

fn cnerf() -> Command {
    Command::cargo_bin("cnerf").unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).into_owned()
}

/// A toy volume trained for 40 steps at 16^3 on a 24x24 dataset; returns (dir, run dir).
fn trained_toy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = root.join("toyds");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    cnerf().args(["synth", s(&scene), "--out", s(&data), "--train", "8", "--val", "1", "--test", "2", "--width", "24", "--height", "24"]).assert().success();
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 1)").unwrap();
    let run = root.join("run");
    cnerf().args(["train", s(&data), "--out", s(&run), "--steps", "40", "--config", s(&cfg)]).assert().success();
    (dir, run)
}

#[test]
fn edit_render_together_and_composite_on_trained_volumes() {
    let (dir, run) = trained_toy();
    let root = dir.path();
    let toy = run.join("volumes/toyds.safetensors");
    let toy_bytes = std::fs::read(&toy).unwrap();
    let script = root.join("scripts/edit.ron");
    std::fs::create_dir_all(script.parent().unwrap()).unwrap();
    std::fs::write(
        &script,
        r#"// relative paths resolve against this file's directory
Edit(
    renderer: "../run/renderer.safetensors",
    inputs: {
        "toy": File("../run/volumes/toyds.safetensors"),
        "canvas": Empty(resolution: 41, min: (-1.0, -1.0, -0.5), max: (1.0, 1.0, 0.5)),
    },
    operations: [
        Insert(from: "toy", region: All, into: "canvas", transform: (translate: (0.5, 0.0, 0.0)), blend: Replace),
        Copy(volume: "canvas", region: Box(min: (0.1, -0.4, -0.4), max: (0.9, 0.4, 0.4)), to: [(translate: (-1.0, 0.0, 0.0))], blend: Replace),
        Remove(volume: "canvas", region: Sphere(center: (-0.5, 0.0, 0.0), radius: 0.1)),
    ],
    outputs: [(volume: "canvas", file: "../edited/canvas.safetensors")],
    renders: [(volumes: ["canvas"], out: "../edited/renders", views: Orbit(views: 2, width: 20, height: 16), background: Transparent)],
)
"#,
    )
    .unwrap();
    // --check validates and writes nothing
    cnerf().args(["edit", s(&script), "--check"]).assert().success();
    assert!(!root.join("edited").exists());
    let a = cnerf().args(["edit", s(&script)]).assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(out.contains("operations[0] Insert") && out.contains("operations[2] Remove"), "{out}");
    assert_eq!(std::fs::read(&toy).unwrap(), toy_bytes, "inputs are never modified");
    let renderer = load_renderer(&run.join("renderer.safetensors")).unwrap();
    let empty = empty_feature(&renderer).feature;
    let (canvas, meta) = load_volume(&root.join("edited/canvas.safetensors")).unwrap();
    let (toy_v, _) = load_volume(&toy).unwrap();
    assert_eq!(meta.renderer_id, renderer.id);
    assert_eq!((canvas.res, canvas.channels), (41, FEATURES));
    let at = |v: &DenseVolume, x: usize, y: usize, z: usize| v.data[((z * v.res + y) * v.res + x) * FEATURES..][..FEATURES].to_vec();
    assert_eq!(at(&canvas, 0, 0, 0), empty.to_vec(), "untouched space holds the empty feature");
    // grid spacing 0.05 in x and y, 0.025 in z: vertex (30, 20, 20) is (0.5, 0, 0), (10, 20, 20) is (-0.5, 0, 0)
    let (right, left) = (at(&canvas, 30, 20, 20), at(&canvas, 10, 20, 20));
    assert_eq!(left, empty.to_vec(), "the removed sphere is empty");
    let (r2, l2) = (at(&canvas, 33, 23, 22), at(&canvas, 13, 23, 22)); // (0.65, 0.15, 0.05) and its copy at x - 1
    assert_eq!(r2, l2, "Copy by whole voxels is exact");
    assert_ne!(right, empty.to_vec());
    let mut f = [0.0f32; FEATURES];
    toy_v.sample_world(glam::Vec3::new(0.15, 0.15, 0.05), &mut f);
    assert!(r2.iter().zip(&f).all(|(a, b)| (a - b).abs() < 1e-4), "the insert samples the source: {r2:?} vs {f:?}");
    for v in ["orbit_000", "orbit_001"] {
        assert!(root.join(format!("edited/renders/{v}.png")).is_file() && root.join(format!("edited/renders/{v}.exr")).is_file());
    }
    // two copies of the toy rendered together, and the same as separate layers merged by depth
    let rf = run.join("renderer.safetensors");
    let tog = root.join("together");
    cnerf()
        .args(["render", s(&toy), s(&toy), "--renderer", s(&rf), "--together", "--place", "(translate: (0.5, 0.0, 0.0))", "--place", "(translate: (-0.5, 0.0, 0.0), rotate: (axis: (0, 0, 1), degrees: 90))", "--orbit", "1", "--width", "24", "--height", "20", "--out", s(&tog)])
        .assert()
        .success();
    let both = cnerf::io::read_exr(&tog.join("together/orbit_000.exr")).unwrap();
    assert_eq!((both.rgba.width, both.rgba.height), (24, 20));
    let bad = cnerf().args(["render", s(&toy), "--renderer", s(&rf), "--together", "--place", "(scale: 0.0)", "--orbit", "1", "--out", s(&tog)]).assert().failure();
    assert!(stderr_of(&bad).contains("degenerate transform"), "{}", stderr_of(&bad));
    let single = root.join("single");
    cnerf().args(["render", s(&toy), "--renderer", s(&rf), "--orbit", "1", "--width", "24", "--height", "20", "--out", s(&single)]).assert().success();
    let layer = single.join("toyds/orbit_000.exr");
    let merged = root.join("merged/m.exr");
    cnerf().args(["composite", s(&layer), s(&tog.join("together/orbit_000.exr")), "--out", s(&merged), "--png", s(&root.join("merged/m.png"))]).assert().success();
    let m = cnerf::io::read_exr(&merged).unwrap();
    let l = cnerf::io::read_exr(&layer).unwrap();
    for i in 0..m.rgba.pixels.len() {
        let (a, b, c) = (m.rgba.pixels[i][3], l.rgba.pixels[i][3], both.rgba.pixels[i][3]);
        assert!(a + 1e-5 >= b.max(c) && a <= 1.0 + 1e-6, "over never loses coverage: {a} vs {b}, {c}");
        let z = m.depth.as_ref().unwrap()[i];
        let zmin = l.depth.as_ref().unwrap()[i].min(both.depth.as_ref().unwrap()[i]);
        assert!(z >= zmin - 1e-5, "merged depth {z} is a layer's depth (nearest visible), min {zmin}");
    }
    let bad = cnerf().args(["composite", s(&layer), s(&root.join("merged/m.png")), "--out", s(&root.join("x.exr"))]).assert().failure();
    assert!(stderr_of(&bad).contains("m.png"), "{}", stderr_of(&bad));
}

/// Hand-made files: a renderer, a volume of it, a volume of another renderer, a volume with 8 channels.
fn hand_made(root: &Path) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let r: Renderer = Renderer::init(RendererSpec::default(), 1);
    let other: Renderer = Renderer::init(RendererSpec::default(), 2);
    let rf = root.join("renderer.safetensors");
    save_renderer(&rf, &r).unwrap();
    let good = root.join("good.safetensors");
    save_volume(&good, &DenseVolume::random(9, FEATURES, Aabb::cube(1.0), 0.3, 1), &VolumeMeta { renderer_id: r.id.clone() }).unwrap();
    let foreign = root.join("foreign.safetensors");
    save_volume(&foreign, &DenseVolume::random(9, FEATURES, Aabb::cube(1.0), 0.3, 2), &VolumeMeta { renderer_id: other.id.clone() }).unwrap();
    let narrow = root.join("narrow.safetensors");
    save_volume(&narrow, &DenseVolume::random(9, 8, Aabb::cube(1.0), 0.3, 3), &VolumeMeta { renderer_id: r.id.clone() }).unwrap();
    (rf, good, foreign, narrow)
}

fn snapshot(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(root).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_file()).map(|p| (p.clone(), std::fs::read(&p).unwrap())).collect();
    v.sort();
    v
}

#[test]
fn bad_scripts_report_every_problem_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    hand_made(root);
    // a typo: line and column of the unknown field
    let typo = root.join("typo.ron");
    std::fs::write(&typo, "Edit(\n    renderer: \"renderer.safetensors\",\n    inputs: {},\n    operatons: [],\n)\n").unwrap();
    let a = cnerf().args(["edit", s(&typo)]).assert().failure();
    let e = stderr_of(&a);
    assert!(e.contains("typo.ron:4:") && e.contains("operatons"), "{e}");
    let before = snapshot(root);
    let plan = root.join("plan.ron");
    std::fs::write(
        &plan,
        r#"Edit(
    renderer: "renderer.safetensors",
    inputs: { "good": File("good.safetensors"), "foreign": File("foreign.safetensors"), "narrow": File("narrow.safetensors"),
              "missing": File("missing.safetensors") },
    operations: [
        Insert(from: "good", region: All, into: "nowhere"),
        Move(volume: "good", region: Sphere(center: (5.0, 0.0, 0.0), radius: 0.5), transform: ()),
        Copy(volume: "good", region: Sphere(center: (0.0, 0.0, 0.0), radius: 0.5), to: [(translate: (0.8, 0.0, 0.0))]),
        Remove(volume: "good", region: Box(min: (0.5, 0.0, 0.0), max: (0.0, 1.0, 1.0))),
        Insert(from: "good", region: All, into: "good", transform: (scale: 0.0)),
        Crop(volume: "good", region: Union([])),
    ],
    outputs: [(volume: "good", file: "foreign.safetensors"), (volume: "good", file: "out/new.safetensors")],
)
"#,
    )
    .unwrap();
    let a = cnerf().args(["edit", s(&plan)]).assert().failure();
    let e = stderr_of(&a);
    for want in [
        "inputs.foreign: renderer mismatch",
        "inputs.narrow: feature-size mismatch",
        "inputs.missing: ",
        "operations[0] (Insert): unknown volume `nowhere`",
        "operations[1] (Move).region: lies outside the box of `good`",
        "operations[2] (Copy).to[0]: the placed region spans",
        "operations[3] (Remove).region: Box needs finite min < max",
        "operations[4] (Insert).transform: degenerate transform: scale 0",
        "operations[5] (Crop).region: an empty list",
        "outputs[0]: writing `good` over the file of input `foreign`",
    ] {
        assert!(e.contains(want), "missing `{want}` in:\n{e}");
    }
    assert!(e.contains("10 problems found before any work (nothing was written)"), "{e}");
    assert_eq!(snapshot(root).into_iter().filter(|(p, _)| p != &plan).collect::<Vec<_>>(), before, "nothing written, inputs untouched");
    assert!(!root.join("out").exists());
    // naming an input as an output overwrites it (and only then)
    let own = root.join("own.ron");
    std::fs::write(&own, r#"Edit(renderer: "renderer.safetensors", inputs: { "good": File("good.safetensors") }, operations: [Remove(volume: "good", region: All)], outputs: [(volume: "good", file: "good.safetensors")])"#).unwrap();
    let old = std::fs::read(root.join("good.safetensors")).unwrap();
    cnerf().args(["edit", s(&own)]).assert().success();
    assert_ne!(std::fs::read(root.join("good.safetensors")).unwrap(), old);
}

/// Instance files: an identity instance renders bit-identical to the plain volume; a scaled,
/// rotated insert kept as an instance (`.ron` output) renders as `render --together` with the same
/// placement, while the `.safetensors` output of the same script is the baked volume; `convert`
/// bakes an instance file, and `eval` scores it.
#[test]
fn instance_outputs_render_like_together_and_bake_on_request() {
    let (dir, run) = trained_toy();
    let root = dir.path();
    let toy = run.join("volumes/toyds.safetensors");
    let rf = run.join("renderer.safetensors");
    let renderer = load_renderer(&rf).unwrap();
    // an identity instance of the plain volume
    let inst = root.join("ident.ron");
    std::fs::write(&inst, format!("Instances(renderer_id: \"{}\", instances: [(volume: \"run/volumes/toyds.safetensors\")])", renderer.id)).unwrap();
    for (input, out) in [(&toy, "plain"), (&inst, "inst")] {
        cnerf().args(["render", s(input), "--renderer", s(&rf), "--orbit", "2", "--width", "20", "--height", "16", "--out", s(&root.join(out))]).assert().success();
    }
    for v in ["orbit_000", "orbit_001"] {
        let a = std::fs::read(root.join(format!("plain/toyds/{v}.exr"))).unwrap();
        let b = std::fs::read(root.join(format!("inst/ident/{v}.exr"))).unwrap();
        assert!(a == b, "{v}: an identity instance renders bit-identical to the plain volume");
    }
    // a scaled, rotated insert into an empty canvas, written both ways
    let place = "(translate: (0.2, -0.1, 0.0), scale: 0.45, rotate: (axis: (1, 1, 0), degrees: 37), pivot: (0.0, 0.0, 0.0))";
    let script = root.join("insert.ron");
    std::fs::write(
        &script,
        format!(
            r#"Edit(
    renderer: "run/renderer.safetensors",
    inputs: {{ "toy": File("run/volumes/toyds.safetensors"), "canvas": Empty(resolution: 17, min: (-1.0, -1.0, -1.0), max: (1.0, 1.0, 1.0)) }},
    operations: [ Insert(from: "toy", region: All, into: "canvas", transform: {place}) ],
    outputs: [(volume: "canvas", file: "edited/canvas.ron"), (volume: "canvas", file: "edited/canvas.safetensors")],
    renders: [(volumes: ["canvas"], out: "edited/renders", views: Orbit(views: 1, width: 20, height: 16), spp: 4)],
)"#
        ),
    )
    .unwrap();
    let a = cnerf().args(["edit", s(&script)]).assert().success();
    assert!(String::from_utf8_lossy(&a.get_output().stdout).contains("kept as instance"));
    let text = std::fs::read_to_string(root.join("edited/canvas.ron")).unwrap();
    assert!(text.contains("canvas.0.safetensors") && text.contains("canvas.1.safetensors") && text.contains("0.45"), "{text}");
    assert!(root.join("edited/renders/orbit_000.exr").is_file());
    // the instance file against --together of the canvas and the toy with the same placement
    let canvas0 = root.join("edited/canvas.0.safetensors");
    cnerf().args(["render", s(&root.join("edited/canvas.ron")), "--renderer", s(&rf), "--orbit", "1", "--width", "20", "--height", "16", "--out", s(&root.join("r_inst"))]).assert().success();
    cnerf()
        .args(["render", s(&canvas0), s(&toy), "--renderer", s(&rf), "--together", "--place", "(scale: 1.0)", "--place", place, "--orbit", "1", "--width", "20", "--height", "16", "--out", s(&root.join("r_tog"))])
        .assert()
        .success();
    let a = cnerf::io::read_exr(&root.join("r_inst/canvas/orbit_000.exr")).unwrap();
    let b = cnerf::io::read_exr(&root.join("r_tog/together/orbit_000.exr")).unwrap();
    let worst = a.rgba.pixels.iter().zip(&b.rgba.pixels).map(|(p, q)| (0..4).map(|k| (p[k] * p[3] - q[k] * q[3]).abs()).fold(0.0f32, f32::max)).fold(0.0f32, f32::max);
    // the instance's volume is stored pruned (empty bricks away from density): renders agree closely
    assert!(worst < 2e-2, "instance file vs --together: max premultiplied difference {worst}");
    assert!(a.rgba.pixels.iter().any(|p| p[3] > 0.1), "the placed toy is visible");
    // the baked output is a plain volume of the canvas's grid; convert bakes the instance file alike
    let (baked, _) = load_volume(&root.join("edited/canvas.safetensors")).unwrap();
    assert_eq!(baked.res, 17);
    let conv = root.join("converted.safetensors");
    cnerf().args(["convert", s(&root.join("edited/canvas.ron")), "--renderer", s(&rf), "--out", s(&conv), "--storage", "dense"]).assert().success();
    let (c, _) = load_volume(&conv).unwrap();
    assert_eq!(c.res, 17);
    let diff = c.data.iter().zip(&baked.data).filter(|(x, y)| (*x - *y).abs() > 1e-3).count();
    assert!(diff * 20 < c.data.len(), "convert's bake should match the edit's bake nearly everywhere: {diff} of {} values differ", c.data.len());
    // a typo in an instance file names the file and line
    std::fs::write(&inst, "Instances(\n  renderer_id: \"x\",\n  instancs: [],\n)").unwrap();
    let a = cnerf().args(["render", s(&inst), "--renderer", s(&rf), "--orbit", "1", "--out", s(&root.join("bad"))]).assert().failure();
    let err = stderr_of(&a);
    assert!(err.contains("ident.ron:3:") && err.contains("instancs"), "{err}");
}

/// An edit script's orbit follows the training cameras of a volume that sits in its run directory
/// (as `render --orbit` does), and circles the box for a volume file elsewhere.
#[test]
fn edit_orbits_follow_the_training_cameras_of_a_run() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("toy");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    let ok = |args: &[&str]| String::from_utf8_lossy(&assert_cmd::Command::new(env!("CARGO_BIN_EXE_cnerf")).args(args).assert().success().get_output().stdout).to_string();
    ok(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--width", "16", "--height", "16", "--train", "7", "--val", "1", "--test", "1"]);
    let cfg = t.path().join("c.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 1, eval_every_seconds: 1000.0)").unwrap();
    let run = t.path().join("run");
    ok(&["train", data.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "5", "--config", cfg.to_str().unwrap()]);
    let outside = t.path().join("loose.safetensors");
    std::fs::copy(run.join("volumes/toy.safetensors"), &outside).unwrap();
    for (vol, follows) in [(run.join("volumes/toy.safetensors"), true), (outside, false)] {
        let script = t.path().join("e.ron");
        std::fs::write(
            &script,
            format!(
                "Edit(renderer: {:?}, inputs: {{ \"t\": File({vol:?}) }}, operations: [], renders: [(volumes: [\"t\"], out: {:?}, views: Orbit(views: 2, width: 8, height: 8))])",
                run.join("renderer.safetensors"),
                t.path().join("r")
            ),
        )
        .unwrap();
        let text = ok(&["edit", script.to_str().unwrap()]);
        assert_eq!(text.contains("the orbit follows the 7 training cameras"), follows, "{}: {text}", vol.display());
        assert!(text.contains("rendered 2 views"), "{text}");
    }
}
