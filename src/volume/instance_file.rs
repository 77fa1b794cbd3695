//! Instance files: several volumes, each placed in the world by a similarity, as one scene.
//!
//! An edit that places a region at another scale or rotation loses detail when it resamples the
//! region into the destination's grid (a 0.45 scale puts 2.2 source voxels in one destination
//! voxel). An instance file keeps the placed region in its own grid instead; `render`, `eval`,
//! `convert` and `edit` read it, and every ray composites the instances by sample depth
//! ([`crate::render::multi`]). It is RON beside its volume files (paths relative to it):
//!
//! ```ron
//! Instances(
//!     renderer_id: "3f2a…",
//!     instances: [
//!         (volume: "insert.0.safetensors"),
//!         (volume: "insert.1.safetensors", scale: 0.45, rotation: (0.0, 0.0, 0.0, 1.0), translation: (-0.3, -0.35, -0.16)),
//!     ],
//! )
//! ```
//!
//! `rotation` is a unit quaternion `(x, y, z, w)`; the placement is `p_world = rotation (scale
//! p_volume) + translation` ([`Similarity`]). Every field but `volume` defaults to the identity.

use super::Similarity;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One placed volume of an instance file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceEntry {
    /// Volume file, relative to the instance file.
    pub volume: PathBuf,
    #[serde(default = "one")]
    pub scale: f32,
    #[serde(default = "identity_quat")]
    pub rotation: [f32; 4],
    #[serde(default)]
    pub translation: [f32; 3],
}

fn one() -> f32 {
    1.0
}

fn identity_quat() -> [f32; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl InstanceEntry {
    pub fn new(volume: PathBuf, s: &Similarity) -> Self {
        Self { volume, scale: s.scale, rotation: s.rotation.to_array(), translation: s.translation.to_array() }
    }

    /// The placement, or why it is unusable.
    pub fn similarity(&self) -> Result<Similarity, String> {
        let q = Quat::from_array(self.rotation);
        let t = Vec3::from(self.translation);
        if !(self.scale.is_finite() && self.scale > 1e-4 && self.scale < 1e4) {
            return Err(format!("scale {}: expected a finite value in (1e-4, 1e4)", self.scale));
        }
        if !(q.is_finite() && (q.length() - 1.0).abs() < 1e-3) {
            return Err(format!("rotation {:?}: expected a unit quaternion (x, y, z, w)", self.rotation));
        }
        if !t.is_finite() {
            return Err(format!("translation {:?}: expected finite numbers", self.translation));
        }
        Ok(Similarity { scale: self.scale, rotation: q.normalize(), translation: t })
    }
}

/// The file: the renderer the volumes belong to, and the placed volumes (the first is usually the
/// destination, at the identity).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Instances")]
pub struct InstanceFile {
    pub renderer_id: String,
    pub instances: Vec<InstanceEntry>,
}

#[derive(Debug, thiserror::Error)]
pub enum InstanceFileError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}:{line}:{col}: {msg}")]
    Parse { path: String, line: usize, col: usize, msg: String },
    #[error("{path}: instances[{index}]: {msg}")]
    Invalid { path: String, index: usize, msg: String },
    #[error("{path}: lists no instances")]
    Empty { path: String },
    #[error("{path}: cannot write: {err}")]
    Write { path: String, err: std::io::Error },
}

/// Whether `path` names an instance file (by its `.ron` extension).
pub fn is_instance_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ron"))
}

/// Read an instance file: each entry's volume path (resolved against the file's directory) and
/// placement. The volumes themselves are not read here.
pub fn read_instance_file(path: &Path) -> Result<(String, Vec<(PathBuf, Similarity)>), InstanceFileError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|err| InstanceFileError::Read { path: p.clone(), err })?;
    let f: InstanceFile = ron::from_str(&text).map_err(|e| InstanceFileError::Parse { path: p.clone(), line: e.position.line, col: e.position.col, msg: e.code.to_string() })?;
    if f.instances.is_empty() {
        return Err(InstanceFileError::Empty { path: p });
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let entries = f
        .instances
        .iter()
        .enumerate()
        .map(|(index, e)| e.similarity().map(|s| (dir.join(&e.volume), s)).map_err(|msg| InstanceFileError::Invalid { path: p.clone(), index, msg }))
        .collect::<Result<_, _>>()?;
    Ok((f.renderer_id, entries))
}

/// Write an instance file atomically (its volumes are written by the caller, before it).
pub fn write_instance_file(path: &Path, file: &InstanceFile) -> Result<(), InstanceFileError> {
    let text = ron::ser::to_string_pretty(file, ron::ser::PrettyConfig::default().struct_names(true)).expect("instance files serialise");
    crate::io::atomic_write(path, text.as_bytes()).map_err(|err| InstanceFileError::Write { path: path.display().to_string(), err })
}

/// The volume file of instance `i` of the instance file `path`: `<stem>.<i>.safetensors` beside it.
pub fn instance_volume_path(path: &Path, i: usize) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "instances".into());
    path.with_file_name(format!("{stem}.{i}.safetensors"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors_name_the_entry() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene.ron");
        let s = Similarity { scale: 0.45, rotation: Quat::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.6), translation: Vec3::new(0.1, -0.2, 0.3) };
        let f = InstanceFile { renderer_id: "abc".into(), instances: vec![InstanceEntry::new("scene.0.safetensors".into(), &Similarity::IDENTITY), InstanceEntry::new("scene.1.safetensors".into(), &s)] };
        write_instance_file(&p, &f).unwrap();
        let (id, e) = read_instance_file(&p).unwrap();
        assert_eq!(id, "abc");
        assert_eq!(e[0], (d.path().join("scene.0.safetensors"), Similarity::IDENTITY));
        assert_eq!(e[1].0, instance_volume_path(&p, 1));
        assert!((e[1].1.rotation.dot(s.rotation) - 1.0).abs() < 1e-6 && e[1].1.scale == 0.45 && e[1].1.translation == s.translation);
        // defaults: only the volume
        std::fs::write(&p, "Instances(renderer_id: \"x\", instances: [(volume: \"a.safetensors\")])").unwrap();
        assert_eq!(read_instance_file(&p).unwrap().1[0].1, Similarity::IDENTITY);
        std::fs::write(&p, "Instances(renderer_id: \"x\", instances: [(volume: \"a.safetensors\"), (volume: \"b.safetensors\", scale: -1.0)])").unwrap();
        let e = read_instance_file(&p).unwrap_err().to_string();
        assert!(e.contains("instances[1]") && e.contains("scale"), "{e}");
        std::fs::write(&p, "Instances(\n  renderer_id: \"x\",\n  instancs: [],\n)").unwrap();
        let e = read_instance_file(&p).unwrap_err().to_string();
        assert!(e.contains("scene.ron:3:") && e.contains("instancs"), "{e}");
    }
}
