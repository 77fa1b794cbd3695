//! Volume files: safetensors with one tensor `features` of shape `[R, R, R, F]` (z, y, x, channel)
//! and metadata `format`, `resolution`, `channels`, `box_min`, `box_max`, `renderer_id`.

use super::DenseVolume;
use crate::dataset::Aabb;
use crate::io::tensors::{read_tensors, write_tensors, Tensor, TensorFile, TensorFileError};
use glam::Vec3;
use std::path::Path;

pub const VOLUME_FORMAT: &str = "cnerf-dense-volume-1";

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
    check_volume(path, v)?;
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

pub fn load_volume(path: &Path) -> Result<(DenseVolume, VolumeMeta), VolumeFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let format = f.meta(path, "format")?;
    if format != VOLUME_FORMAT {
        return Err(content(format!("metadata `format` is `{format}`, expected `{VOLUME_FORMAT}`")));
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
    let data = f.take(path, "features", &[res, res, res, channels])?;
    let v = DenseVolume { res, channels, scene_box: Aabb::new(lo, hi), data };
    check_volume(path, &v)?;
    Ok((v, VolumeMeta { renderer_id }))
}

/// What every volume file must satisfy (checked before writing and after reading): a box with a
/// finite positive size, and features within `±VALUE_ABS_MAX` (so rendering cannot overflow).
pub fn check_volume(path: &Path, v: &DenseVolume) -> Result<(), VolumeFileError> {
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let size = v.scene_box.size();
    if !(v.scene_box.min.is_finite() && v.scene_box.max.is_finite() && size.is_finite() && size.cmpgt(Vec3::ZERO).all()) {
        return Err(content(format!("scene box {}..{} must be finite with min below max", v.scene_box.min, v.scene_box.max)));
    }
    if let Some((i, x)) = crate::math::first_out_of_range(&v.data) {
        return Err(content(format!("feature {i} is {x}, outside the supported range ±{} (a diverged or corrupt volume)", crate::math::VALUE_ABS_MAX)));
    }
    Ok(())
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
}
