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
    #[error("{path}: the EXR decoder failed on malformed data")]
    Decoder { path: String },
    #[error("{path}: implausible header ({what}); cnerf reads images up to 16384 x 16384")]
    TooLarge { path: String, what: String },
    #[error("{path}: channel {channel} has {got} samples, expected {want} (subsampled channels are not supported)")]
    Subsampled { path: String, channel: String, got: usize, want: usize },
    #[error("{path}: missing channel {channel} (found: {found})")]
    MissingChannel { path: String, channel: &'static str, found: String },
}

/// Largest EXR (pixels per layer) cnerf reads: 16k x 16k.
pub const MAX_EXR_PIXELS: usize = 1 << 28;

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
    // increasing line order: the parallel compressor writes its blocks in order, so the same image
    // always gives the same bytes (`FAST_LOSSLESS` leaves the order to whichever thread finishes first)
    let encoding = Encoding { line_order: LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    let layer = Layer::new((w, h), LayerAttributes::default(), encoding, channels);
    let image = Image::from_layer(layer);
    let mut buf = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut buf).map_err(|e| ExrError::Exr { path: path.display().to_string(), err: e })?;
    atomic_write(path, buf.get_ref()).map_err(|e| ExrError::Write { path: path.display().to_string(), err: e })
}

/// Read an EXR's first layer: R, G, B (half or float), A (1 if absent), Z if present.
/// The decoder is third-party code: a panic inside it on malformed data becomes an error here.
pub fn read_exr(path: &Path) -> std::result::Result<ExrLayers, ExrError> {
    std::panic::catch_unwind(|| read_exr_unguarded(path)).unwrap_or_else(|_| Err(ExrError::Decoder { path: path.display().to_string() }))
}

fn read_exr_unguarded(path: &Path) -> std::result::Result<ExrLayers, ExrError> {
    let p = path.display().to_string();
    // Headers first: refuse absurd sizes before the decoder allocates for them.
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| ExrError::Exr { path: p.clone(), err: e })?;
    let file_len = std::fs::metadata(path).map(|m| m.len() as usize).unwrap_or(0);
    for h in &meta.headers {
        let (w, hgt) = (h.layer_size.0, h.layer_size.1);
        let bytes = h.total_pixel_bytes();
        // a tile larger than the image (beyond 64 x 64) only makes the decoder allocate for nothing
        let tile_ok = match h.blocks {
            exr::meta::BlockDescription::ScanLines => true,
            exr::meta::BlockDescription::Tiles(t) => t.tile_size.0 >= 1 && t.tile_size.1 >= 1 && t.tile_size.0.checked_mul(t.tile_size.1).is_some_and(|n| n <= (w * hgt).max(64 * 64)),
        };
        let what = if !tile_ok {
            "tiles larger than the image"
        } else if w.checked_mul(hgt).is_none_or(|n| n > MAX_EXR_PIXELS) || bytes > MAX_EXR_PIXELS * 64 {
            "image size"
        } else if h.chunk_count > file_len {
            "more chunks than the file has bytes"
        } else {
            continue;
        };
        return Err(ExrError::TooLarge { path: p.clone(), what: format!("{what}, {w}x{hgt}") });
    }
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
    let full = |name: &str, v: Vec<f32>| -> std::result::Result<Vec<f32>, ExrError> {
        if v.len() == w * h {
            Ok(v)
        } else {
            Err(ExrError::Subsampled { path: p.clone(), channel: name.to_string(), got: v.len(), want: w * h })
        }
    };
    let (r, g, b) = (full("R", get("R")?)?, full("G", get("G")?)?, full("B", get("B")?)?);
    let a = match find("A").map(values) {
        Some(v) => full("A", v)?,
        None => vec![1.0; w * h],
    };
    let depth = find("Z").map(values).map(|v| full("Z", v)).transpose()?;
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

    /// Many tiles compressed on several threads: the bytes must not depend on which finishes first.
    #[test]
    fn same_image_same_bytes() {
        let d = tempfile::tempdir().unwrap();
        let mut img = RgbaImage::new(300, 260);
        for (i, px) in img.pixels.iter_mut().enumerate() {
            *px = [((i * 7919) % 1000) as f32 / 999.0, (i % 13) as f32, 0.25, 1.0];
        }
        let first = d.path().join("0.exr");
        write_exr(&first, &img, None).unwrap();
        let bytes = std::fs::read(&first).unwrap();
        for i in 1..8 {
            let p = d.path().join(format!("{i}.exr"));
            write_exr(&p, &img, None).unwrap();
            assert!(std::fs::read(&p).unwrap() == bytes, "write {i} differs");
        }
        assert_eq!(read_exr(&first).unwrap().rgba, img);
    }
}
