//! PNG images: 8/16-bit grey, grey+alpha, RGB or RGBA in; 8-bit sRGB RGBA (or opaque RGB) out.
//! Colour channels are sRGB-decoded to linear on read and encoded on write; alpha is linear.

use super::{atomic_write, RgbaImage};
use crate::math::srgb::{linear_to_srgb, srgb_to_linear};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum PngError {
    #[error("{path}: cannot read image: {err}")]
    Read { path: String, err: image::ImageError },
    #[error("{path}: cannot encode PNG: {err}")]
    Encode { path: String, err: image::ImageError },
    #[error("{path}: cannot write: {err}")]
    Write { path: String, err: std::io::Error },
}

/// Read a PNG into linear RGBA (alpha 1 where the file has none).
pub fn read_png(path: &Path) -> Result<RgbaImage, PngError> {
    read_png_alpha(path).map(|(img, _)| img)
}

/// [`read_png`], and whether the file has an alpha channel (grey+alpha or RGBA).
pub fn read_png_alpha(path: &Path) -> Result<(RgbaImage, bool), PngError> {
    let img = image::ImageReader::open(path)
        .map_err(|e| PngError::Read { path: path.display().to_string(), err: image::ImageError::IoError(e) })?
        .with_guessed_format()
        .map_err(|e| PngError::Read { path: path.display().to_string(), err: image::ImageError::IoError(e) })?
        .decode()
        .map_err(|e| PngError::Read { path: path.display().to_string(), err: e })?;
    let rgba = img.to_rgba32f();
    let (w, h) = (rgba.width() as usize, rgba.height() as usize);
    // Decode through a 256-entry table when the source is 8-bit (exact and fast).
    let lut: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
    let eight_bit = matches!(img.color().bytes_per_pixel() / img.color().channel_count().max(1), 1);
    let pixels = rgba
        .pixels()
        .map(|p| {
            let dec = |c: f32| if eight_bit { lut[(c * 255.0).round() as usize & 255] } else { srgb_to_linear(c) };
            [dec(p[0]), dec(p[1]), dec(p[2]), p[3]]
        })
        .collect();
    Ok((RgbaImage { width: w, height: h, pixels }, img.color().has_alpha()))
}

/// Encode linear RGBA into 8-bit sRGB RGBA bytes.
pub fn encode_srgb8(img: &RgbaImage) -> Vec<u8> {
    let mut out = Vec::with_capacity(img.pixels.len() * 4);
    for p in &img.pixels {
        for c in &p[..3] {
            out.push((linear_to_srgb(*c) * 255.0).round() as u8);
        }
        out.push((p[3].clamp(0.0, 1.0) * 255.0).round() as u8);
    }
    out
}

/// Encode the linear colour channels of `img` into 8-bit sRGB RGB bytes (alpha dropped).
pub fn encode_srgb8_rgb(img: &RgbaImage) -> Vec<u8> {
    img.pixels.iter().flat_map(|p| [p[0], p[1], p[2]]).map(|c| (linear_to_srgb(c) * 255.0).round() as u8).collect()
}

/// Write the linear colour of `img` as an opaque 8-bit sRGB RGB PNG (no alpha channel), atomically.
pub fn write_png_opaque(path: &Path, img: &RgbaImage) -> Result<(), PngError> {
    encode_png(path, &encode_srgb8_rgb(img), img, image::ExtendedColorType::Rgb8)
}

fn encode_png(path: &Path, bytes: &[u8], img: &RgbaImage, colour: image::ExtendedColorType) -> Result<(), PngError> {
    let mut buf = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut buf);
    use image::ImageEncoder;
    enc.write_image(bytes, img.width as u32, img.height as u32, colour).map_err(|e| PngError::Encode { path: path.display().to_string(), err: e })?;
    atomic_write(path, &buf).map_err(|e| PngError::Write { path: path.display().to_string(), err: e })
}

/// Write linear RGBA as an 8-bit sRGB PNG, atomically.
pub fn write_png(path: &Path, img: &RgbaImage) -> Result<(), PngError> {
    encode_png(path, &encode_srgb8(img), img, image::ExtendedColorType::Rgba8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_is_exact_on_8bit_values() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.png");
        let mut img = RgbaImage::new(5, 3);
        for (i, px) in img.pixels.iter_mut().enumerate() {
            let v = srgb_to_linear((i * 17 % 256) as f32 / 255.0);
            *px = [v, 1.0 - v, 0.25, (i % 4) as f32 / 3.0];
        }
        write_png(&p, &img).unwrap();
        let back = read_png(&p).unwrap();
        assert_eq!((back.width, back.height), (5, 3));
        assert_eq!(encode_srgb8(&back), encode_srgb8(&img));
        assert!((back.pixels[3][0] - img.pixels[3][0]).abs() < 1e-6);
    }

    #[test]
    fn opaque_png_has_no_alpha_and_keeps_colour() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("o.png");
        let mut img = RgbaImage::new(3, 2);
        img.pixels[4] = [srgb_to_linear(40.0 / 255.0), 0.5, 2.0, 0.25];
        write_png_opaque(&p, &img).unwrap();
        let (back, alpha) = read_png_alpha(&p).unwrap();
        assert!(!alpha);
        assert_eq!(image::open(&p).unwrap().color(), image::ColorType::Rgb8);
        assert_eq!(encode_srgb8_rgb(&back), encode_srgb8_rgb(&img));
        assert_eq!(&encode_srgb8_rgb(&back)[12..15], &[40, 188, 255]);
        assert_eq!(back.pixels[4][3], 1.0);
    }

    #[test]
    fn missing_file_names_path() {
        let e = read_png(Path::new("/nonexistent/q.png")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/q.png"), "{e}");
    }
}
