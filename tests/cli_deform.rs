//! `cnerf edit` with deformations: a folding lattice is refused before any work, naming the
//! operation and the worst point, and nothing is written; a valid `Deform` runs and reports its
//! Newton solves.

use assert_cmd::Command;
use cnerf::dataset::Aabb;
use cnerf::renderer::{save_renderer, Renderer, RendererSpec, FEATURES};
use cnerf::volume::{save_volume, DenseVolume, VolumeMeta};
use std::path::{Path, PathBuf};

fn cnerf() -> Command {
    Command::cargo_bin("cnerf").unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(root).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_file()).map(|p| (p.clone(), std::fs::read(&p).unwrap())).collect();
    v.sort();
    v
}

fn setup(root: &Path) {
    let r: Renderer = Renderer::init(RendererSpec::default(), 1);
    save_renderer(&root.join("renderer.safetensors"), &r).unwrap();
    save_volume(&root.join("v.safetensors"), &DenseVolume::random(17, FEATURES, Aabb::cube(1.0), 0.3, 1), &VolumeMeta { renderer_id: r.id.clone() }).unwrap();
}

#[test]
fn a_folding_lattice_is_refused_names_the_operation_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    setup(root);
    let before = files(root);
    let script = root.join("fold.ron");
    // the centre control point of a 3x3x3 lattice pushed past its neighbours along x: det J < 0
    // around the centre; a twist that carries the region's corners out of the box; a typo'd axis
    std::fs::write(
        &script,
        r#"Edit(
    renderer: "renderer.safetensors",
    inputs: { "v": File("v.safetensors") },
    operations: [
        Remove(volume: "v", region: Sphere(center: (0.8, 0.8, 0.8), radius: 0.1)),
        Deform(volume: "v", region: Box(min: (-0.5, -0.5, -0.5), max: (0.5, 0.5, 0.5)),
               deformation: Lattice(min: (-0.5, -0.5, -0.5), max: (0.5, 0.5, 0.5), points: (3, 3, 3),
                                    moves: [(at: (1, 1, 1), by: (-4.0, 0.0, 0.0))])),
        Insert(from: "v", region: Box(min: (-0.9, -0.9, -0.5), max: (0.9, 0.9, 0.5)), into: "v",
               transform: (deform: Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 45.0))),
        Move(volume: "v", region: All, transform: (deform: Taper(axis: (0.0, 0.0, 0.0), rate: 1.0))),
    ],
    outputs: [(volume: "v", file: "edited.safetensors")],
)
"#,
    )
    .unwrap();
    let a = cnerf().args(["edit", s(&script)]).assert().failure();
    let e = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    for want in [
        "operations[1] (Deform).deformation (Lattice): the deformation folds: det J = -",
        "operations[2] (Insert).transform.deform (Twist): the deformed, placed region spans",
        "operations[3] (Move).transform.deform (Taper): axis [0.0, 0.0, 0.0] has zero length",
        "3 problems found before any work (nothing was written)",
    ] {
        assert!(e.contains(want), "missing `{want}` in:\n{e}");
    }
    // the worst point is named
    assert!(e.contains("at (") && e.contains("the worst of"), "{e}");
    assert_eq!(files(root).into_iter().filter(|(p, _)| p != &script).collect::<Vec<_>>(), before, "nothing written");
}

#[test]
fn a_valid_deform_runs_and_reports_its_newton_solves() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    setup(root);
    let script = root.join("ok.ron");
    std::fs::write(
        &script,
        r#"Edit(
    renderer: "renderer.safetensors",
    inputs: { "v": File("v.safetensors") },
    operations: [
        Deform(volume: "v", region: Box(min: (-0.5, -0.5, -0.5), max: (0.5, 0.5, 0.5)),
               deformation: Chain([Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 60.0),
                                   Lattice(min: (-0.8, -0.8, -0.8), max: (0.8, 0.8, 0.8), points: (3, 3, 3), moves: [(at: (1, 1, 1), by: (0.2, 0.0, 0.0))])]),
               blend: Replace),
    ],
    outputs: [(volume: "v", file: "edited.safetensors")],
)
"#,
    )
    .unwrap();
    let a = cnerf().args(["edit", s(&script)]).assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(out.contains("operations[0] Deform") && out.contains("Newton:"), "{out}");
    assert!(root.join("edited.safetensors").exists());
    // the deformed volume carries view frames, the input none; `cnerf info` says so
    let info = |f: &str| String::from_utf8_lossy(&cnerf().args(["info", s(&root.join(f))]).assert().success().get_output().stdout).into_owned();
    let (before, after) = (info("v.safetensors"), info("edited.safetensors"));
    assert!(before.contains("feature volume 17^3 x 16 channels") && before.contains("view frames: none"), "{before}");
    let turned: usize = after.split("view frames: ").nth(1).and_then(|t| t.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(turned > 100, "the twist turns the region's vertices: {after}");
}
