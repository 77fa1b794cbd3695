//! Volume files: safetensors with metadata `format`, `resolution`, `channels`, `box_min`, `box_max`,
//! `renderer_id`, and either
//! - dense (`cnerf-dense-volume-1`): one tensor `features` of shape `[R, R, R, F]` (z, y, x, channel), or
//! - sparse (`cnerf-sparse-volume-1`): `brick_coords` `[n, 3]` (bx, by, bz), `features`
//!   `[n, B, B, B, F]` (the stored bricks, metadata `brick` = B) and `empty` `[F]` (every other vertex).
//!
//! Either may hold `frames` (`[R, R, R, 4]`, or `[n, B, B, B, 4]` per stored brick): the view
//! frames an edit that rotates or deforms content wrote ([`crate::math::frame`]).
//!
//! [`load_volume`] reads either and returns the dense grid.

use super::sparse::{SparseVolume, BRICK, BRICK3, EMPTY_SLOT};
use super::{DenseVolume, Volume};
use crate::dataset::Aabb;
use crate::io::tensors::{read_tensors, write_tensors, Tensor, TensorFile, TensorFileError};
use glam::Vec3;
use std::path::Path;

pub const VOLUME_FORMAT: &str = "cnerf-dense-volume-1";
pub const SPARSE_VOLUME_FORMAT: &str = "cnerf-sparse-volume-1";

pub type VolumeFileError = TensorFileError;

/// What travels with a volume besides its features.
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeMeta {
    /// Identity of the renderer the features are meant for.
    pub renderer_id: String,
}

fn vec3_str(v: Vec3) -> String {
    format!("{},{},{}", v.x, v.y, v.z)
}

/// Metadata `space`: `box`, or `contracted:K` with the shell thickness `K` (absent: `box`).
fn space_str(space: super::VolumeSpace) -> String {
    match space {
        super::VolumeSpace::Box => "box".into(),
        super::VolumeSpace::Contracted { shell } => format!("contracted:{shell}"),
    }
}

fn parse_space(path: &Path, f: &TensorFile) -> Result<super::VolumeSpace, VolumeFileError> {
    let Some(s) = f.metadata.get("space") else { return Ok(super::VolumeSpace::Box) };
    let bad = || TensorFileError::Content { path: path.display().to_string(), what: format!("metadata `space` is `{s}`, expected `box` or `contracted:K` with K a shell thickness in (0, 4]") };
    match s.split_once(':') {
        None if s == "box" => Ok(super::VolumeSpace::Box),
        Some(("contracted", k)) => {
            let shell: f32 = k.trim().parse().map_err(|_| bad())?;
            if shell > 0.0 && shell <= 4.0 {
                Ok(super::VolumeSpace::Contracted { shell })
            } else {
                Err(bad())
            }
        }
        _ => Err(bad()),
    }
}

fn parse_vec3(s: &str) -> Option<Vec3> {
    let p: Vec<f32> = s.split(',').map(|x| x.trim().parse().ok()).collect::<Option<_>>()?;
    (p.len() == 3 && p.iter().all(|v| v.is_finite())).then(|| Vec3::new(p[0], p[1], p[2]))
}

pub fn save_volume(path: &Path, v: &DenseVolume, meta: &VolumeMeta) -> Result<(), VolumeFileError> {
    check_volume(path, v)?;
    let mut f = TensorFile::default();
    f.metadata.insert("format".into(), VOLUME_FORMAT.into());
    f.metadata.insert("resolution".into(), v.res.to_string());
    f.metadata.insert("channels".into(), v.channels.to_string());
    f.metadata.insert("box_min".into(), vec3_str(v.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(v.scene_box.max));
    f.metadata.insert("space".into(), space_str(v.space));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    f.tensors.insert("features".into(), Tensor { shape: vec![v.res, v.res, v.res, v.channels], data: v.data.clone() });
    if let Some(fr) = &v.frames {
        f.tensors.insert("frames".into(), Tensor { shape: vec![v.res, v.res, v.res, 4], data: fr.iter().flatten().copied().collect() });
    }
    write_tensors(path, &f)
}

/// Save only the stored bricks of a sparse volume.
pub fn save_sparse_volume(path: &Path, v: &SparseVolume, meta: &VolumeMeta) -> Result<(), VolumeFileError> {
    check_box_and_values(path, v.scene_box, &[&v.data])?;
    let mut f = TensorFile::default();
    f.metadata.insert("format".into(), SPARSE_VOLUME_FORMAT.into());
    f.metadata.insert("resolution".into(), v.res.to_string());
    f.metadata.insert("channels".into(), v.channels.to_string());
    f.metadata.insert("brick".into(), BRICK.to_string());
    f.metadata.insert("box_min".into(), vec3_str(v.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(v.scene_box.max));
    f.metadata.insert("space".into(), space_str(v.space));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    let nb = v.bricks_per_axis;
    let coords: Vec<f32> = v.brick_of_slot[1..].iter().flat_map(|&b| {
        let b = b as usize;
        [(b % nb) as f32, ((b / nb) % nb) as f32, (b / (nb * nb)) as f32]
    }).collect();
    let n = v.brick_count();
    f.tensors.insert("brick_coords".into(), Tensor { shape: vec![n, 3], data: coords });
    f.tensors.insert("features".into(), Tensor { shape: vec![n, BRICK, BRICK, BRICK, v.channels], data: v.data[BRICK3 * v.channels..].to_vec() });
    f.tensors.insert("empty".into(), Tensor { shape: vec![v.channels], data: v.empty_feature().to_vec() });
    if let Some(fr) = &v.frames {
        f.tensors.insert("frames".into(), Tensor { shape: vec![n, BRICK, BRICK, BRICK, 4], data: fr[BRICK3..].iter().flatten().copied().collect() });
    }
    write_tensors(path, &f)
}

fn load_sparse(path: &Path, mut f: TensorFile, res: usize, channels: usize, scene_box: Aabb) -> Result<SparseVolume, VolumeFileError> {
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let brick: usize = f.meta_parse(path, "brick", "an integer")?;
    if brick != BRICK {
        return Err(content(format!("metadata `brick` is {brick}, this build reads bricks of {BRICK}")));
    }
    let n = f.tensors.get("brick_coords").map(|t| t.shape.first().copied().unwrap_or(0)).unwrap_or(0);
    let nb = res.div_ceil(BRICK);
    if n > nb * nb * nb {
        return Err(content(format!("{n} bricks for a grid of {} bricks", nb * nb * nb)));
    }
    let coords = f.take(path, "brick_coords", &[n, 3])?;
    let data = f.take(path, "features", &[n, BRICK, BRICK, BRICK, channels])?;
    let empty = f.take(path, "empty", &[channels])?;
    // the empty slot's rows read the identity
    let frames = take_frames(path, &mut f, &[n, BRICK, BRICK, BRICK, 4], BRICK3)?;
    let mut index = vec![EMPTY_SLOT; nb * nb * nb];
    let mut brick_of_slot = vec![u32::MAX];
    for (i, c) in coords.chunks_exact(3).enumerate() {
        let ok = c.iter().all(|&x| x >= 0.0 && x.fract() == 0.0 && (x as usize) < nb);
        if !ok {
            return Err(content(format!("brick {i} has coordinates {c:?} outside 0..{nb}")));
        }
        let b = ((c[2] as usize) * nb + c[1] as usize) * nb + c[0] as usize;
        if index[b] != EMPTY_SLOT {
            return Err(content(format!("brick {c:?} is stored twice")));
        }
        index[b] = brick_of_slot.len() as u32;
        brick_of_slot.push(b as u32);
    }
    let mut all = Vec::with_capacity((n + 1) * BRICK3 * channels);
    for _ in 0..BRICK3 {
        all.extend_from_slice(&empty);
    }
    all.extend_from_slice(&data);
    Ok(SparseVolume { res, channels, scene_box, space: Default::default(), bricks_per_axis: nb, index, brick_of_slot, data: all, frames })
}

/// The optional tensor `frames` of `shape` (last axis 4), after `lead` identity frames; each one
/// must be a finite unit quaternion (within 1e-3).
fn take_frames(path: &Path, f: &mut TensorFile, shape: &[usize], lead: usize) -> Result<Option<Vec<[f32; 4]>>, VolumeFileError> {
    if !f.tensors.contains_key("frames") {
        return Ok(None);
    }
    let flat = f.take(path, "frames", shape)?;
    let mut frames = vec![crate::math::frame::IDENTITY_FRAME; lead];
    frames.extend(flat.chunks_exact(4).map(|q| [q[0], q[1], q[2], q[3]]));
    if let Some(i) = frames.iter().position(|q| !(q.iter().map(|v| v * v).sum::<f32>().sqrt() - 1.0).abs().le(&1e-3)) {
        return Err(TensorFileError::Content { path: path.display().to_string(), what: format!("tensor `frames`: entry {} is {:?}, expected a unit quaternion [x, y, z, w]", i - lead, frames[i]) });
    }
    Ok(Some(frames))
}

/// Load a volume file of either format, keeping its storage (a sparse file stays sparse in memory).
pub fn load_volume_any(path: &Path) -> Result<(Volume, VolumeMeta), VolumeFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let format = f.meta(path, "format")?.to_string();
    if format == NERF_FORMAT {
        return Err(content(format!(
            "a NeRF-baseline scene (`encoding: Nerf`): an MLP with no voxels, trained to compare encodings by error against time (`cnerf compare`); it cannot be rendered from a file, edited, exported or fitted — train a feature volume or a hash grid for that (`{}`)",
            path.display()
        )));
    }
    if format == HASH_FORMAT {
        return Err(content(format!(
            "a hash-grid scene, not a feature volume: bake it into one for this command with `cnerf convert {} --renderer RENDERER --to volume --resolution 256 --out VOLUME.safetensors`",
            path.display()
        )));
    }
    if format != VOLUME_FORMAT && format != SPARSE_VOLUME_FORMAT {
        return Err(content(format!("metadata `format` is `{format}`, expected `{VOLUME_FORMAT}` or `{SPARSE_VOLUME_FORMAT}`")));
    }
    let res: usize = f.meta_parse(path, "resolution", "an integer >= 2")?;
    let channels: usize = f.meta_parse(path, "channels", "an integer >= 1")?;
    if !(2..=2048).contains(&res) || !(1..=1024).contains(&channels) {
        return Err(content(format!("resolution {res} / channels {channels} out of range")));
    }
    let lo = parse_vec3(f.meta(path, "box_min")?).ok_or_else(|| content("metadata `box_min`: expected x,y,z".into()))?;
    let hi = parse_vec3(f.meta(path, "box_max")?).ok_or_else(|| content("metadata `box_max`: expected x,y,z".into()))?;
    if !lo.cmplt(hi).all() {
        return Err(content("box_min must be below box_max on every axis".into()));
    }
    let renderer_id = f.meta(path, "renderer_id")?.to_string();
    let space = parse_space(path, &f)?;
    if format == SPARSE_VOLUME_FORMAT {
        let mut s = load_sparse(path, f, res, channels, Aabb::new(lo, hi))?;
        s.space = space;
        check_box_and_values(path, s.scene_box, &[&s.data])?;
        return Ok((Volume::Sparse(s), VolumeMeta { renderer_id }));
    }
    let data = f.take(path, "features", &[res, res, res, channels])?;
    let frames = take_frames(path, &mut f, &[res, res, res, 4], 0)?;
    let v = DenseVolume { res, channels, scene_box: Aabb::new(lo, hi), space, data, frames };
    check_volume(path, &v)?;
    Ok((Volume::Dense(v), VolumeMeta { renderer_id }))
}

pub fn load_volume(path: &Path) -> Result<(DenseVolume, VolumeMeta), VolumeFileError> {
    let (v, meta, _) = load_volume_with_format(path)?;
    Ok((v, meta))
}

/// How a volume file stores its features.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub enum VolumeStorage {
    Dense,
    /// Only occupied bricks; `kept` of the grid's bricks.
    Sparse { kept: f64 },
    /// A multiresolution hash grid of `bytes` bytes ([`super::hash`]).
    Hash { bytes: usize },
    /// The NeRF baseline's MLP of `params` parameters ([`super::nerf`]).
    Mlp { params: usize },
}

/// [`load_volume`], also saying how the file stored the features.
pub fn load_volume_with_format(path: &Path) -> Result<(DenseVolume, VolumeMeta, VolumeStorage), VolumeFileError> {
    let (v, meta) = load_volume_any(path)?;
    let storage = v.storage();
    Ok((v.into_dense(), meta, storage))
}

pub fn check_volume(path: &Path, v: &DenseVolume) -> Result<(), VolumeFileError> {
    check_box_and_values(path, v.scene_box, &[&v.data])
}

fn check_box_and_values(path: &Path, scene_box: Aabb, values: &[&[f32]]) -> Result<(), VolumeFileError> {
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let size = scene_box.size();
    if !(scene_box.min.is_finite() && scene_box.max.is_finite() && size.is_finite() && size.cmpgt(Vec3::ZERO).all()) {
        return Err(content(format!("scene box {}..{} must be finite with min below max", scene_box.min, scene_box.max)));
    }
    for vals in values {
        if let Some((i, x)) = crate::math::first_out_of_range(vals) {
            return Err(content(format!("feature {i} is {x}, outside the supported range ±{} (a diverged or corrupt volume)", crate::math::VALUE_ABS_MAX)));
        }
    }
    Ok(())
}

/// The `format` of a hash-grid file ([`super::hash`]): tensor `table` `[entries, features_per_level]`
/// (levels one after another); metadata `levels`, `table_size_log2`, `features_per_level`,
/// `base_resolution`, `max_resolution`, `active`, `box_min`, `box_max`, `space`, `renderer_id`.
pub const HASH_FORMAT: &str = "cnerf-hash-grid-1";

/// Write a hash grid atomically (refused, writing nothing, if a value is non-finite).
/// `march_res`: the vertices per axis of the march it was trained with (renders march the same).
pub fn save_hash_grid(path: &Path, g: &super::hash::HashGrid, meta: &VolumeMeta, march_res: usize) -> Result<(), VolumeFileError> {
    let mut f = TensorFile::default();
    f.metadata.insert("march_resolution".into(), march_res.to_string());
    let s = &g.spec;
    for (k, v) in [("levels", s.levels), ("table_size_log2", s.table_size_log2 as usize), ("features_per_level", s.features_per_level), ("base_resolution", s.base_resolution), ("max_resolution", s.max_resolution), ("active", g.active)] {
        f.metadata.insert(k.into(), v.to_string());
    }
    f.metadata.insert("format".into(), HASH_FORMAT.into());
    f.metadata.insert("box_min".into(), vec3_str(g.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(g.scene_box.max));
    f.metadata.insert("space".into(), space_str(g.space));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    f.tensors.insert("table".into(), Tensor { shape: vec![g.data.len() / s.features_per_level, s.features_per_level], data: g.data.clone() });
    write_tensors(path, &f)
}

/// Whether a tensor file holds a hash grid (reads its header only).
pub fn is_hash_grid_file(path: &Path) -> bool {
    crate::io::tensors::read_metadata_value(path, "format").is_some_and(|f| f == HASH_FORMAT)
}

/// Read a hash grid; every field is checked (the spec against `features`, the table's shape
/// against the spec's levels, the box, the values' range).
/// Also returns the march resolution it was trained with.
pub fn load_hash_grid(path: &Path, features: usize) -> Result<(super::hash::HashGrid, VolumeMeta, usize), VolumeFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| VolumeFileError::from(TensorFileError::Content { path: path.display().to_string(), what });
    let format = f.meta(path, "format")?.to_string();
    if format != HASH_FORMAT {
        return Err(content(format!("metadata `format` is `{format}`, expected `{HASH_FORMAT}`")));
    }
    let n = |f: &TensorFile, k: &str| f.meta_parse::<usize>(path, k, "an integer");
    let spec = super::hash::HashSpec { levels: n(&f, "levels")?, table_size_log2: n(&f, "table_size_log2")? as u32, features_per_level: n(&f, "features_per_level")?, base_resolution: n(&f, "base_resolution")?, max_resolution: n(&f, "max_resolution")? };
    spec.validate(features).map_err(content)?;
    let active = n(&f, "active")?;
    if active == 0 || active > spec.levels {
        return Err(content(format!("metadata `active` is {active}, expected 1..={}", spec.levels)));
    }
    let lo = parse_vec3(f.meta(path, "box_min")?).ok_or_else(|| content("metadata `box_min`: expected x,y,z".into()))?;
    let hi = parse_vec3(f.meta(path, "box_max")?).ok_or_else(|| content("metadata `box_max`: expected x,y,z".into()))?;
    if !lo.cmplt(hi).all() {
        return Err(content("box_min must be below box_max on every axis".into()));
    }
    let space = parse_space(path, &f)?;
    let renderer_id = f.meta(path, "renderer_id")?.to_string();
    let levels = super::hash::levels_of(&spec);
    let entries = levels.last().map(|l| l.offset + l.entries).unwrap_or(0);
    let data = f.take(path, "table", &[entries, spec.features_per_level])?;
    let scene_box = Aabb::new(lo, hi);
    check_box_and_values(path, scene_box, &[&data])?;
    let march_res = n(&f, "march_resolution")?;
    if !(2..=2048).contains(&march_res) {
        return Err(content(format!("metadata `march_resolution` is {march_res}, expected 2..=2048")));
    }
    Ok((super::hash::HashGrid { spec, levels, scene_box, space, active, data }, VolumeMeta { renderer_id }, march_res))
}

/// The `format` of a NeRF-baseline file ([`super::nerf`]): tensor `params` (the MLP's flat
/// parameters); metadata `frequencies`, `width`, `depth`, `features`, `box_min`, `box_max`, `space`,
/// `march_resolution`, `renderer_id`.
pub const NERF_FORMAT: &str = "cnerf-nerf-mlp-1";

/// Write a NeRF-baseline MLP atomically (refused, writing nothing, if a value is non-finite).
pub fn save_nerf_field(path: &Path, n: &super::nerf::NerfField, meta: &VolumeMeta, march_res: usize) -> Result<(), VolumeFileError> {
    let mut f = TensorFile::default();
    for (k, v) in [("frequencies", n.spec.frequencies), ("width", n.spec.width), ("depth", n.spec.depth), ("features", n.features), ("march_resolution", march_res)] {
        f.metadata.insert(k.into(), v.to_string());
    }
    f.metadata.insert("format".into(), NERF_FORMAT.into());
    f.metadata.insert("box_min".into(), vec3_str(n.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(n.scene_box.max));
    f.metadata.insert("space".into(), space_str(n.space));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    f.tensors.insert("params".into(), Tensor { shape: vec![n.params.len()], data: n.params.clone() });
    write_tensors(path, &f)
}

/// Read a NeRF-baseline MLP (checkpoints resume from it).
pub fn load_nerf_field(path: &Path) -> Result<super::nerf::NerfField, VolumeFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| VolumeFileError::from(TensorFileError::Content { path: path.display().to_string(), what });
    let format = f.meta(path, "format")?.to_string();
    if format != NERF_FORMAT {
        return Err(content(format!("metadata `format` is `{format}`, expected `{NERF_FORMAT}`")));
    }
    let n = |f: &TensorFile, k: &str| f.meta_parse::<usize>(path, k, "an integer");
    let spec = super::nerf::NerfSpec { frequencies: n(&f, "frequencies")?, width: n(&f, "width")?, depth: n(&f, "depth")? };
    spec.validate().map_err(content)?;
    let features = n(&f, "features")?;
    let lo = parse_vec3(f.meta(path, "box_min")?).ok_or_else(|| content("metadata `box_min`: expected x,y,z".into()))?;
    let hi = parse_vec3(f.meta(path, "box_max")?).ok_or_else(|| content("metadata `box_max`: expected x,y,z".into()))?;
    let space = parse_space(path, &f)?;
    let params = f.take(path, "params", &[spec.params(features)])?;
    Ok(super::nerf::NerfField { spec, features, scene_box: Aabb::new(lo, hi), space, params })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_frames_survive_dense_and_sparse_files_and_bad_ones_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let mut v = DenseVolume::random(9, 2, Aabb::cube(1.0), 0.3, 4);
        let turn = crate::math::frame::frame_of(glam::DMat3::from_axis_angle(glam::DVec3::Z, 0.7));
        let mut fr = vec![crate::math::frame::IDENTITY_FRAME; 9 * 9 * 9];
        for (i, q) in fr.iter_mut().enumerate().filter(|(i, _)| i % 5 == 0) {
            *q = if i % 2 == 0 { turn } else { crate::math::frame::compose_frames(turn, turn) };
        }
        v.frames = Some(fr);
        let m = VolumeMeta { renderer_id: "abc".into() };
        let p = d.path().join("dense.safetensors");
        save_volume(&p, &v, &m).unwrap();
        assert_eq!(load_volume(&p).unwrap().0, v);
        // sparse: every brick kept, and a subset
        let s = SparseVolume::full(&v, &[0.0, 0.0]);
        let q = d.path().join("sparse.safetensors");
        save_sparse_volume(&q, &s, &m).unwrap();
        assert_eq!(load_volume(&q).unwrap().0, v);
        let mut keep = vec![false; s.index.len()];
        keep[0] = true;
        let sub = s.subset(&keep);
        save_sparse_volume(&q, &sub, &m).unwrap();
        let back = load_volume(&q).unwrap().0;
        assert_eq!(back.frames.as_ref().unwrap()[0], v.frames.as_ref().unwrap()[0], "a kept brick keeps its frames");
        assert_eq!(back.frames.as_ref().unwrap()[8 * 81 + 8 * 9 + 8], crate::math::frame::IDENTITY_FRAME, "an absent brick reads the identity");
        // a frame that is not a unit quaternion is refused, naming the tensor
        v.frames.as_mut().unwrap()[3] = [0.0, 0.0, 0.0, 2.0];
        save_volume(&p, &v, &m).unwrap();
        let e = load_volume(&p).unwrap_err().to_string();
        assert!(e.contains("frames") && e.contains("unit quaternion"), "{e}");
    }

    #[test]
    fn save_load_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("v.safetensors");
        let v = DenseVolume::random(5, 3, Aabb::new(Vec3::new(-1.0, -2.0, -0.5), Vec3::new(1.0, 2.0, 0.5)), 0.3, 7);
        let m = VolumeMeta { renderer_id: "abc".into() };
        save_volume(&p, &v, &m).unwrap();
        let (w, n) = load_volume(&p).unwrap();
        assert_eq!(w, v);
        assert_eq!(n, m);
    }

    #[test]
    fn contracted_space_round_trips_and_bad_spaces_are_named() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("v.safetensors");
        let mut v = DenseVolume::random(5, 2, Aabb::cube(1.5), 0.3, 7);
        v.space = crate::volume::VolumeSpace::Contracted { shell: 0.5 };
        let m = VolumeMeta { renderer_id: "abc".into() };
        save_volume(&p, &v, &m).unwrap();
        assert_eq!(load_volume(&p).unwrap().0, v);
        let nb = 5usize.div_ceil(BRICK);
        let s = SparseVolume::from_dense(&v, &vec![true; nb * nb * nb], &[0.0, 0.0]);
        assert_eq!(s.space, v.space);
        save_sparse_volume(&p, &s, &m).unwrap();
        assert_eq!(load_volume(&p).unwrap().0, v);
        for bad in ["contracted:0", "contracted:x", "sphere"] {
            let mut f = read_tensors(&p).unwrap();
            f.metadata.insert("space".into(), bad.into());
            write_tensors(&p, &f).unwrap();
            let e = load_volume(&p).unwrap_err().to_string();
            assert!(e.contains("`space`") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn out_of_range_or_non_finite_volumes_are_never_written() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("v.safetensors");
        let m = VolumeMeta { renderer_id: "abc".into() };
        let good = DenseVolume::random(3, 2, Aabb::cube(1.0), 1.0, 1);
        save_volume(&p, &good, &m).unwrap();
        for bad_value in [2e4, -1e30, f32::NAN, f32::INFINITY] {
            let mut bad = good.clone();
            bad.data[5] = bad_value;
            let e = save_volume(&p, &bad, &m).unwrap_err().to_string();
            assert!(e.contains("feature 5") || e.contains("non-finite"), "{e}");
            assert_eq!(load_volume(&p).unwrap().0, good, "the earlier file is kept");
        }
        let mut flat = good.clone();
        flat.scene_box.max.x = flat.scene_box.min.x;
        assert!(save_volume(&p, &flat, &m).unwrap_err().to_string().contains("scene box"));
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1, "no temporary files left");
    }

    #[test]
    fn sparse_round_trip_and_bad_bricks() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.safetensors");
        let v = DenseVolume::random(19, 2, Aabb::cube(1.0), 0.3, 7);
        let nb = 19usize.div_ceil(BRICK);
        let keep: Vec<bool> = (0..nb * nb * nb).map(|b| b % 3 == 0).collect();
        let s = SparseVolume::from_dense(&v, &keep, &[0.5, -0.5]);
        let m = VolumeMeta { renderer_id: "r".into() };
        save_sparse_volume(&p, &s, &m).unwrap();
        let (w, n, storage) = load_volume_with_format(&p).unwrap();
        assert_eq!(w, s.to_dense());
        assert_eq!(n, m);
        assert_eq!(storage, VolumeStorage::Sparse { kept: s.kept_fraction() });
        // a brick outside the grid is an error, not an out-of-bounds write
        let mut f = read_tensors(&p).unwrap();
        f.tensors.get_mut("brick_coords").unwrap().data[0] = 99.0;
        write_tensors(&p, &f).unwrap();
        assert!(load_volume(&p).unwrap_err().to_string().contains("outside"));
    }
}
