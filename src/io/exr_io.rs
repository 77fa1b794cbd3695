//! OpenEXR images as compositing tools expect them: channels R, G, B, A (linear, straight alpha,
//! 32-bit float) and an optional Z (32-bit float, camera z-depth; `+inf` where nothing was hit).

use super::{atomic_write, RgbaImage};
use exr::prelude::*;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ExrError {
    #[error("{path}: {err}")]
    Exr { path: String, err: exr::error::Error },
    #[error("{path}: cannot write: {err}")]
    Write { path: String, err: std::io::Error },
    #[error("{path}: missing channel {channel} (found: {found})")]
    MissingChannel { path: String, channel: &'static str, found: String },
}

/// What an EXR file holds for cnerf: RGBA and, if present, Z.
#[derive(Clone, Debug, PartialEq)]
pub struct ExrLayers {
    pub rgba: RgbaImage,
    pub depth: Option<Vec<f32>>,
}

/// Write RGBA (+ Z when given) as float channels, atomically.
pub fn write_exr(path: &Path, rgba: &RgbaImage, depth: Option<&[f32]>) -> std::result::Result<(), ExrError> {
    let (w, h) = (rgba.width, rgba.height);
    let chan = |name: &str, k: usize| AnyChannel::new(name, FlatSamples::F32(rgba.pixels.iter().map(|p| p[k]).collect()));
    let mut list = vec![chan("R", 0), chan("G", 1), chan("B", 2), chan("A", 3)];
    if let Some(z) = depth {
        assert_eq!(z.len(), w * h, "depth buffer size");
        list.push(AnyChannel::new("Z", FlatSamples::F32(z.to_vec())));
    }
    let channels = AnyChannels::sort(list.into());
    let layer = Layer::new((w, h), LayerAttributes::default(), Encoding::FAST_LOSSLESS, channels);
    let image = Image::from_layer(layer);
    let mut buf = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut buf).map_err(|e| ExrError::Exr { path: path.display().to_string(), err: e })?;
    atomic_write(path, buf.get_ref()).map_err(|e| ExrError::Write { path: path.display().to_string(), err: e })
}

/// Read an EXR's first layer: R, G, B (half or float), A (1 if absent), Z if present.
pub fn read_exr(path: &Path) -> std::result::Result<ExrLayers, ExrError> {
    let p = path.display().to_string();
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| ExrError::Exr { path: p.clone(), err: e })?;
    let layer = image.layer_data;
    let size = layer.size;
    let (w, h) = (size.0, size.1);
    let names: Vec<String> = layer.channel_data.list.iter().map(|c| c.name.to_string()).collect();
    let find = |n: &str| layer.channel_data.list.iter().find(|c| c.name.to_string() == n);
    let values = |c: &AnyChannel<FlatSamples>| -> Vec<f32> { c.sample_data.values_as_f32().collect() };
    let get = |n: &'static str| -> std::result::Result<Vec<f32>, ExrError> {
        find(n).map(values).ok_or(ExrError::MissingChannel { path: p.clone(), channel: n, found: names.join(",") })
    };
    let (r, g, b) = (get("R")?, get("G")?, get("B")?);
    let a = find("A").map(values).unwrap_or_else(|| vec![1.0; w * h]);
    let depth = find("Z").map(values);
    let pixels = (0..w * h).map(|i| [r[i], g[i], b[i], a[i]]).collect();
    Ok(ExrLayers { rgba: RgbaImage { width: w, height: h, pixels }, depth })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_with_depth() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.exr");
        let mut img = RgbaImage::new(4, 3);
        for (i, px) in img.pixels.iter_mut().enumerate() {
            *px = [i as f32 * 0.1, 2.5, 1e-3, 0.5];
        }
        let z: Vec<f32> = (0..12).map(|i| if i == 5 { f32::INFINITY } else { i as f32 * 0.25 }).collect();
        write_exr(&p, &img, Some(&z)).unwrap();
        let back = read_exr(&p).unwrap();
        assert_eq!(back.rgba, img);
        assert_eq!(back.depth.unwrap(), z);
    }
}
