//! Volume files: safetensors with metadata `format`, `resolution`, `channels`, `box_min`, `box_max`,
//! `renderer_id`, and either
//! - dense (`cnerf-dense-volume-1`): one tensor `features` of shape `[R, R, R, F]` (z, y, x, channel), or
//! - sparse (`cnerf-sparse-volume-1`): `brick_coords` `[n, 3]` (bx, by, bz), `features`
//!   `[n, B, B, B, F]` (the stored bricks, metadata `brick` = B) and `empty` `[F]` (every other vertex).
//!
//! [`load_volume`] reads either and returns the dense grid.

use super::sparse::{SparseVolume, ABSENT as ABSENT_BRICK, BRICK};
use super::DenseVolume;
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

fn parse_vec3(s: &str) -> Option<Vec3> {
    let p: Vec<f32> = s.split(',').map(|x| x.trim().parse().ok()).collect::<Option<_>>()?;
    (p.len() == 3 && p.iter().all(|v| v.is_finite())).then(|| Vec3::new(p[0], p[1], p[2]))
}

pub fn save_volume(path: &Path, v: &DenseVolume, meta: &VolumeMeta) -> Result<(), VolumeFileError> {
    let mut f = TensorFile::default();
    f.metadata.insert("format".into(), VOLUME_FORMAT.into());
    f.metadata.insert("resolution".into(), v.res.to_string());
    f.metadata.insert("channels".into(), v.channels.to_string());
    f.metadata.insert("box_min".into(), vec3_str(v.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(v.scene_box.max));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    f.tensors.insert("features".into(), Tensor { shape: vec![v.res, v.res, v.res, v.channels], data: v.data.clone() });
    write_tensors(path, &f)
}

/// Save only the stored bricks of a sparse volume.
pub fn save_sparse_volume(path: &Path, v: &SparseVolume, meta: &VolumeMeta) -> Result<(), VolumeFileError> {
    let mut f = TensorFile::default();
    f.metadata.insert("format".into(), SPARSE_VOLUME_FORMAT.into());
    f.metadata.insert("resolution".into(), v.res.to_string());
    f.metadata.insert("channels".into(), v.channels.to_string());
    f.metadata.insert("brick".into(), BRICK.to_string());
    f.metadata.insert("box_min".into(), vec3_str(v.scene_box.min));
    f.metadata.insert("box_max".into(), vec3_str(v.scene_box.max));
    f.metadata.insert("renderer_id".into(), meta.renderer_id.clone());
    let nb = v.bricks_per_axis;
    let mut coords = vec![0.0f32; v.brick_count() * 3];
    for (b, &slot) in v.index.iter().enumerate() {
        if slot != ABSENT_BRICK {
            let s = slot as usize * 3;
            coords[s..s + 3].copy_from_slice(&[(b % nb) as f32, ((b / nb) % nb) as f32, (b / (nb * nb)) as f32]);
        }
    }
    let n = v.brick_count();
    f.tensors.insert("brick_coords".into(), Tensor { shape: vec![n, 3], data: coords });
    f.tensors.insert("features".into(), Tensor { shape: vec![n, BRICK, BRICK, BRICK, v.channels], data: v.data.clone() });
    f.tensors.insert("empty".into(), Tensor { shape: vec![v.channels], data: v.empty.clone() });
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
    let mut index = vec![ABSENT_BRICK; nb * nb * nb];
    for (slot, c) in coords.chunks_exact(3).enumerate() {
        let ok = c.iter().all(|&x| x >= 0.0 && x.fract() == 0.0 && (x as usize) < nb);
        if !ok {
            return Err(content(format!("brick {slot} has coordinates {c:?} outside 0..{nb}")));
        }
        let b = ((c[2] as usize) * nb + c[1] as usize) * nb + c[0] as usize;
        if index[b] != ABSENT_BRICK {
            return Err(content(format!("brick {c:?} is stored twice")));
        }
        index[b] = slot as u32;
    }
    Ok(SparseVolume { res, channels, scene_box, bricks_per_axis: nb, index, data, empty })
}

/// Load a volume file, dense or sparse (returned as the dense grid it stands for).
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
}

/// [`load_volume`], also saying how the file stored the features.
pub fn load_volume_with_format(path: &Path) -> Result<(DenseVolume, VolumeMeta, VolumeStorage), VolumeFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let format = f.meta(path, "format")?.to_string();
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
    if format == SPARSE_VOLUME_FORMAT {
        let s = load_sparse(path, f, res, channels, Aabb::new(lo, hi))?;
        let kept = s.kept_fraction();
        return Ok((s.to_dense(), VolumeMeta { renderer_id }, VolumeStorage::Sparse { kept }));
    }
    let data = f.take(path, "features", &[res, res, res, channels])?;
    Ok((DenseVolume { res, channels, scene_box: Aabb::new(lo, hi), data }, VolumeMeta { renderer_id }, VolumeStorage::Dense))
}

#[cfg(test)]
mod tests {
    use super::*;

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
