//! Every example script in `edits/` parses and plans. The volumes it names are made up on the fly
//! (seeded random features, boxes of the scenes they stand for), at the paths the script resolves,
//! inside a temporary copy of the repository layout.

use cnerf::dataset::Aabb;
use cnerf::edit::{parse_script, plan, Input};
use cnerf::renderer::{save_renderer, Renderer, RendererSpec, FEATURES};
use cnerf::volume::{save_volume, DenseVolume, VolumeMeta};
use glam::Vec3;
use std::path::Path;

/// The box of the scene a volume file stands for (the toy's tight box; every other scene is [-1, 1]^3).
fn box_for(file: &Path) -> Aabb {
    if file.file_stem().is_some_and(|s| s.to_string_lossy().contains("toy")) {
        Aabb::cube(0.4)
    } else {
        Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0))
    }
}

#[test]
fn every_example_script_parses_and_plans() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<_> = std::fs::read_dir(repo.join("edits")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "ron")).collect();
    files.sort();
    assert!(files.len() >= 6, "expected examples for every operation, found {files:?}");
    let mut ops = std::collections::BTreeSet::new();
    for f in &files {
        let tmp = tempfile::tempdir().unwrap();
        let base = tmp.path().join("edits");
        std::fs::create_dir_all(&base).unwrap();
        let text = std::fs::read_to_string(f).unwrap();
        let script = parse_script(&text, f).unwrap_or_else(|e| panic!("{e}"));
        for op in &script.operations {
            ops.insert(op.kind());
        }
        let r: Renderer = Renderer::init(RendererSpec::default(), 5);
        let rf = base.join(&script.renderer);
        std::fs::create_dir_all(rf.parent().unwrap()).unwrap();
        save_renderer(&rf, &r).unwrap();
        for input in script.inputs.values() {
            if let Input::File(p) = input {
                let p = base.join(p);
                std::fs::create_dir_all(p.parent().unwrap()).unwrap();
                save_volume(&p, &DenseVolume::random(33, FEATURES, box_for(&p), 0.3, 1), &VolumeMeta { renderer_id: r.id.clone() }).unwrap();
            }
        }
        for req in &script.renders {
            if let cnerf::edit::script::Views::Dataset { path, .. } = &req.views {
                std::fs::create_dir_all(base.join(path)).unwrap();
            }
        }
        let p = plan(script, &base, f).unwrap_or_else(|e| panic!("{e}"));
        assert!(!p.script.operations.is_empty());
    }
    for kind in ["Insert", "Copy", "Move", "Remove", "Crop", "Deform"] {
        assert!(ops.contains(kind), "no example in edits/ uses {kind}");
    }
}
