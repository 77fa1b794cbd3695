//! Merging separately rendered layers (straight RGBA + Z, as `cnerf render` writes them) by depth:
//! per pixel, layers are sorted front to back by `Z` and composited with the over operator on
//! premultiplied colour, `C = sum_i a_i c_i prod_{j<i} (1 - a_j)`, `A = 1 - prod_i (1 - a_i)`.
//! The merged `Z` is that of the front-most layer with alpha at least
//! [`DEPTH_OPACITY_FLOOR`](super::image::DEPTH_OPACITY_FLOOR) (`+inf` where none is).
//! Each pixel holds one depth per layer, so this is exact for layers that do not interpenetrate
//! within a pixel; rendering the volumes together (`cnerf render --together`) is exact in general.

use super::image::DEPTH_OPACITY_FLOOR;
use crate::io::{ExrLayers, RgbaImage};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LayerError {
    #[error("no layers to merge")]
    Empty,
    #[error("layer {index} is {width}x{height}, layer 0 is {w0}x{h0}: all layers must have one size")]
    Size { index: usize, width: usize, height: usize, w0: usize, h0: usize },
    #[error("layer {index} has no Z channel: depth compositing needs RGBA + Z (as `cnerf render` writes)")]
    NoDepth { index: usize },
}

/// Merge layers by depth; returns straight RGBA and Z.
pub fn merge_by_depth(layers: &[ExrLayers]) -> Result<(RgbaImage, Vec<f32>), LayerError> {
    let first = layers.first().ok_or(LayerError::Empty)?;
    let (w, h) = (first.rgba.width, first.rgba.height);
    for (i, l) in layers.iter().enumerate() {
        if l.rgba.width != w || l.rgba.height != h {
            return Err(LayerError::Size { index: i, width: l.rgba.width, height: l.rgba.height, w0: w, h0: h });
        }
        if l.depth.is_none() {
            return Err(LayerError::NoDepth { index: i });
        }
    }
    let mut out = RgbaImage::new(w, h);
    let mut z_out = vec![f32::INFINITY; w * h];
    let mut order: Vec<usize> = (0..layers.len()).collect();
    for px in 0..w * h {
        let z = |i: usize| layers[i].depth.as_ref().expect("checked")[px];
        order.sort_by(|&a, &b| z(a).total_cmp(&z(b)));
        let (mut c, mut trans) = ([0.0f32; 3], 1.0f32);
        for &i in &order {
            let p = layers[i].rgba.pixels[px];
            let a = p[3].clamp(0.0, 1.0);
            if a >= DEPTH_OPACITY_FLOOR && z_out[px] == f32::INFINITY {
                z_out[px] = z(i);
            }
            for k in 0..3 {
                c[k] += trans * a * p[k];
            }
            trans *= 1.0 - a;
        }
        let a = 1.0 - trans;
        out.pixels[px] = if a > 1e-6 { [c[0] / a, c[1] / a, c[2] / a, a] } else { [0.0, 0.0, 0.0, a] };
    }
    Ok((out, z_out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(c: [f32; 4], z: f32) -> ExrLayers {
        ExrLayers { rgba: RgbaImage { width: 1, height: 1, pixels: vec![c] }, depth: Some(vec![z]) }
    }

    #[test]
    fn nearer_layer_goes_over_in_any_input_order() {
        let red = layer([1.0, 0.0, 0.0, 0.5], 2.0);
        let blue = layer([0.0, 0.0, 1.0, 1.0], 3.0);
        for ls in [vec![red.clone(), blue.clone()], vec![blue.clone(), red.clone()]] {
            let (img, z) = merge_by_depth(&ls).unwrap();
            let p = img.pixels[0];
            // premultiplied: red 0.5, blue 0.5 * 1; alpha 1
            assert!((p[0] - 0.5).abs() < 1e-6 && (p[2] - 0.5).abs() < 1e-6 && (p[3] - 1.0).abs() < 1e-6, "{p:?}");
            assert_eq!(z[0], 2.0);
        }
        let empty = layer([0.0; 4], f32::INFINITY);
        let (img, z) = merge_by_depth(&[empty.clone(), empty]).unwrap();
        assert_eq!((img.pixels[0][3], z[0]), (0.0, f32::INFINITY));
        assert_eq!(merge_by_depth(&[]).unwrap_err(), LayerError::Empty);
        assert!(matches!(merge_by_depth(&[ExrLayers { depth: None, ..layer([0.0; 4], 1.0) }]), Err(LayerError::NoDepth { index: 0 })));
    }
}
