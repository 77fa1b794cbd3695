//! Checkpoints: everything needed to resume a run, in `OUT/checkpoint/`, each file written
//! atomically; `state.json` is written last, so a checkpoint is complete when it names its step.

use super::adam::AdamState;
use super::scene::SceneState;
use crate::io::tensors::{read_tensors, write_tensors, Tensor, TensorFile};
use crate::renderer::{load_renderer, save_renderer, Renderer};
use crate::volume::{load_volume, save_volume, VolumeMeta};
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
    save_renderer(&dir.join("renderer.safetensors"), renderer)?;
    write_tensors(&dir.join("renderer_adam.safetensors"), &moments_file(renderer_adam))?;
    for s in scenes {
        save_volume(&dir.join(format!("{}.safetensors", s.name)), &s.volume, &VolumeMeta { renderer_id: renderer.id.clone() })?;
        write_tensors(&dir.join(format!("{}_adam.safetensors", s.name)), &moments_file(&s.adam))?;
    }
    crate::io::atomic_write(&dir.join("state.json"), serde_json::to_string_pretty(state)?.as_bytes())?;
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
    let renderer = load_renderer(&dir.join("renderer.safetensors"))?;
    let radam = read_moments(&dir.join("renderer_adam.safetensors"), renderer.params.len())?;
    for s in scenes.iter_mut() {
        let vp = dir.join(format!("{}.safetensors", s.name));
        let (v, _) = load_volume(&vp)?;
        if v.channels != s.volume.channels || v.scene_box != s.volume.scene_box {
            anyhow::bail!("{}: checkpoint volume has {} channels over {:?}, this run needs {} over {:?}", vp.display(), v.channels, v.scene_box, s.volume.channels, s.volume.scene_box);
        }
        let n = v.data.len();
        s.adam = read_moments(&dir.join(format!("{}_adam.safetensors", s.name)), n)?;
        s.grad = vec![0.0; n];
        s.touched = vec![false; v.vertex_count()];
        s.volume = v;
    }
    Ok((state, renderer, radam))
}
