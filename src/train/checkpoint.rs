//! Checkpoints: everything needed to resume a run, in `OUT/checkpoint/`.
//!
//! Crash safety: each checkpoint is written completely into its own directory
//! `OUT/checkpoint/step-<N>/` (every file atomically: temporary file, fsync, rename, fsync of the
//! directory), and only then does `OUT/checkpoint/state.json` — itself replaced atomically — name
//! it. A kill at any moment leaves `state.json` pointing at a complete checkpoint (the new one or the
//! previous one); older step directories are removed only after the pointer moved on.
//! (Checkpoints written before this layout keep their files directly in `checkpoint/`; `load` still
//! reads them.)

use crate::math::colour::COLOUR_PARAMS;
use super::adam::{AdamState, RowMoments};
use super::scene::SceneState;
use crate::io::tensors::{read_tensors, write_tensors, Tensor, TensorFile};
use crate::renderer::{load_renderer, save_renderer, Renderer};
use crate::volume::{load_volume_any, save_sparse_volume, SparseVolume, Volume, VolumeMeta};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CheckpointState {
    pub step: u64,
    pub seconds: f64,
    pub stage: usize,
    pub stage_start_step: u64,
    pub stage_start_seconds: f64,
    pub renderer_adam_step: u64,
    pub scenes: Vec<String>,
    /// The step directory (inside `checkpoint/`) holding this checkpoint's files; `None`: the
    /// files sit beside `state.json` (the older layout).
    #[serde(default)]
    pub dir: Option<String>,
}

fn moments_file(a: &AdamState) -> TensorFile {
    let mut f = TensorFile::default();
    f.metadata.insert("step".into(), a.step.to_string());
    f.tensors.insert("m".into(), Tensor { shape: vec![a.m.len()], data: a.m.clone() });
    f.tensors.insert("v".into(), Tensor { shape: vec![a.v.len()], data: a.v.clone() });
    f
}

fn read_moments(path: &Path, n: usize) -> anyhow::Result<AdamState> {
    let mut f = read_tensors(path)?;
    let step = f.meta_parse(path, "step", "an integer")?;
    Ok(AdamState { m: f.take(path, "m", &[n])?, v: f.take(path, "v", &[n])?, step })
}

pub fn save(dir: &Path, state: &CheckpointState, renderer: &Renderer, renderer_adam: &AdamState, scenes: &[SceneState]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // a fresh name every time (the same step may be saved twice), never the one state.json names
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    let name = format!("step-{:010}-{:x}", state.step, stamp ^ ((std::process::id() as u128) << 64));
    let sub = dir.join(&name);
    std::fs::create_dir_all(&sub).with_context(|| format!("creating {}", sub.display()))?;
    crate::io::atomic::sync_dir(dir);
    let written = (|| -> anyhow::Result<()> {
        save_renderer(&sub.join("renderer.safetensors"), renderer)?;
        write_tensors(&sub.join("renderer_adam.safetensors"), &moments_file(renderer_adam))?;
        for s in scenes {
            // the training layout as it is (every stored brick, the empty one's feature), so a
            // resume continues exactly
            save_sparse_volume(&sub.join(format!("{}.safetensors", s.name)), &s.volume, &VolumeMeta { renderer_id: renderer.id.clone() })?;
            let (m, v) = s.adam.split();
            write_tensors(&sub.join(format!("{}_adam.safetensors", s.name)), &moments_file(&AdamState { m, v, step: s.adam.step }))?;
            if let Some(n) = &s.nerf {
                crate::volume::save_nerf_field(&sub.join(format!("{}_nerf.safetensors", s.name)), &n.field, &VolumeMeta { renderer_id: renderer.id.clone() }, s.volume.res)?;
                write_tensors(&sub.join(format!("{}_nerf_adam.safetensors", s.name)), &moments_file(&n.adam))?;
            }
            if let Some(h) = &s.hash {
                // a hash scene: the volume above is its march geometry; the table and its moments
                crate::volume::save_hash_grid(&sub.join(format!("{}_hash.safetensors", s.name)), &h.grid, &VolumeMeta { renderer_id: renderer.id.clone() }, s.volume.res)?;
                write_tensors(&sub.join(format!("{}_hash_adam.safetensors", s.name)), &moments_file(&h.adam))?;
            }
            if let Some(c) = &s.colour {
                let mut f = moments_file(&c.adam);
                f.tensors.insert("params".into(), Tensor { shape: vec![c.params.len(), COLOUR_PARAMS], data: c.params.as_flattened().to_vec() });
                write_tensors(&sub.join(format!("{}_colour.safetensors", s.name)), &f)?;
            }
        }
        let state = CheckpointState { dir: Some(name.clone()), ..state.clone() };
        crate::io::atomic_write(&dir.join("state.json"), serde_json::to_string_pretty(&state)?.as_bytes()).with_context(|| format!("writing {}", dir.join("state.json").display()))?;
        Ok(())
    })();
    if let Err(e) = written {
        // the previous checkpoint is still the one state.json names; drop the partial one
        let _ = std::fs::remove_dir_all(&sub);
        return Err(e.context(format!("writing checkpoint {} (the previous checkpoint is kept)", sub.display())));
    }
    // the pointer moved: older step directories and files of the older flat layout can go
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            let p = e.path();
            if n.starts_with("step-") && n != name && p.is_dir() {
                let _ = std::fs::remove_dir_all(&p);
            } else if n.ends_with(".safetensors") && p.is_file() {
                let _ = std::fs::remove_file(&p);
            }
        }
    }
    Ok(())
}

/// Load a checkpoint into existing scene states (matched by name) and return the renderer state.
pub fn load(dir: &Path, scenes: &mut [SceneState]) -> anyhow::Result<(CheckpointState, Renderer, AdamState)> {
    let sp = dir.join("state.json");
    let state: CheckpointState = serde_json::from_str(&std::fs::read_to_string(&sp).with_context(|| format!("reading {}", sp.display()))?)
        .with_context(|| format!("parsing {}", sp.display()))?;
    let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
    if state.scenes != names {
        anyhow::bail!("{}: checkpoint is for scenes {:?}, this run has {:?}", sp.display(), state.scenes, names);
    }
    let files = match &state.dir {
        Some(d) if !d.is_empty() && !d.contains(['/', '\\']) && d != ".." => dir.join(d),
        Some(d) => anyhow::bail!("{}: `dir` must name a directory inside the checkpoint, got {d:?}", sp.display()),
        None => dir.to_path_buf(),
    };
    let renderer = load_renderer(&files.join("renderer.safetensors"))?;
    let radam = read_moments(&files.join("renderer_adam.safetensors"), renderer.params.len())?;
    for s in scenes.iter_mut() {
        let vp = files.join(format!("{}.safetensors", s.name));
        let v = match load_volume_any(&vp)?.0 {
            Volume::Sparse(v) => v,
            Volume::Dense(v) => SparseVolume::full(&v, &vec![0.0; v.channels]),
        };
        if v.channels != s.volume.channels || v.scene_box != s.volume.scene_box || v.space != s.volume.space {
            anyhow::bail!("{}: checkpoint volume has {} channels over {:?} ({:?}), this run needs {} over {:?} ({:?})", vp.display(), v.channels, v.scene_box, v.space, s.volume.channels, s.volume.scene_box, s.volume.space);
        }
        if let Some(n) = &mut s.nerf {
            let np = files.join(format!("{}_nerf.safetensors", s.name));
            let f = crate::volume::load_nerf_field(&np).with_context(|| format!("{}: this run trains a NeRF MLP; the checkpoint has none", np.display()))?;
            if f.spec != n.field.spec || f.scene_box != n.field.scene_box {
                anyhow::bail!("{}: checkpoint MLP is {:?} over {:?}, this run needs {:?} over {:?}", np.display(), f.spec, f.scene_box, n.field.spec, n.field.scene_box);
            }
            let adam = read_moments(&files.join(format!("{}_nerf_adam.safetensors", s.name)), f.params.len())?;
            *n = super::nerf_step::NerfState { field: f, adam };
        }
        if let Some(h) = &mut s.hash {
            let hp = files.join(format!("{}_hash.safetensors", s.name));
            let (g, _, _) = crate::volume::load_hash_grid(&hp, crate::renderer::FEATURES).with_context(|| format!("{}: this run trains a hash grid; the checkpoint has none", hp.display()))?;
            if g.spec != h.grid.spec || g.scene_box != h.grid.scene_box || g.space != h.grid.space {
                anyhow::bail!("{}: checkpoint hash grid is {:?} over {:?}, this run needs {:?} over {:?}", hp.display(), g.spec, g.scene_box, h.grid.spec, h.grid.scene_box);
            }
            let adam = read_moments(&files.join(format!("{}_hash_adam.safetensors", s.name)), g.data.len())?;
            *h = super::hash_step::HashState::new(g);
            h.adam = adam;
        }
        if let Some(c) = &mut s.colour {
            let cp = files.join(format!("{}_colour.safetensors", s.name));
            let n = c.params.len() * COLOUR_PARAMS;
            let mut f = read_tensors(&cp).with_context(|| format!("{}: this run learns colour corrections; the checkpoint has none", cp.display()))?;
            let params = f.take(&cp, "params", &[c.params.len(), COLOUR_PARAMS])?;
            c.adam = read_moments(&cp, n)?;
            c.params.as_flattened_mut().copy_from_slice(&params);
        }
        let n = v.data.len();
        let a = read_moments(&files.join(format!("{}_adam.safetensors", s.name)), n)?;
        s.adam = RowMoments::from_split(&a.m, &a.v, a.step);
        s.touched = vec![super::scene::UNTOUCHED; v.rows()];
        s.volume = v;
    }
    Ok((state, renderer, radam))
}
