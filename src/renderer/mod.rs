//! The shared renderer: a small MLP turning an interpolated feature (and the view direction) into
//! density and colour. One renderer serves every scene's volume.
//!
//! ```text
//! f (F = FEATURES, 16) --L1 relu--> h1 (HIDDEN, 32) --L2--> g (GEO, 16) ; sigma = density_activation(g[0])
//! [g (16), SH3(d) (16)] --L3 relu--> h3 (COLOR_HIDDEN, 64) --L4 sigmoid--> rgb (3)
//! ```
//! Density depends on the feature alone; colour on the feature (through `g`) and the view direction.
//! The SH part of L3 is constant along a ray, so it is folded into a per-ray bias
//! `b3 + W3s^T SH(d)` (skipped when the renderer is view-independent).
//! Parameters live in one flat buffer described by [`Layout`]; weights are stored input-major.

pub mod empty;
pub mod kernels;
pub mod mlp;
mod file;

pub use file::{check_renderer, load_renderer, save_renderer};
pub use mlp::{GradMode, MlpBatch};

use crate::math::sh::SH_COEFFS;
use crate::math::Real;
use std::ops::Range;

/// Feature channels per voxel (`F`): 16 unless the build sets `CNERF_FEATURES` (a multiple of 4 in
/// 4..=64, e.g. `CNERF_FEATURES=8 cargo build --release`). The width is fixed at compile time so the
/// CPU kernels unroll over it; volume and renderer files record it, and a build refuses files of
/// another width. The wgpu kernels are written for 16.
pub const FEATURES: usize = features_from_build(option_env!("CNERF_FEATURES"));

/// `CNERF_FEATURES` parsed at compile time (a bad value is a compile error).
const fn features_from_build(v: Option<&str>) -> usize {
    let Some(s) = v else { return 16 };
    let b = s.as_bytes();
    assert!(!b.is_empty(), "CNERF_FEATURES: expected a number");
    let mut n = 0;
    let mut i = 0;
    while i < b.len() {
        assert!(b[i].is_ascii_digit(), "CNERF_FEATURES: expected a number");
        n = n * 10 + (b[i] - b'0') as usize;
        i += 1;
    }
    assert!(n >= 4 && n <= 64 && n % 4 == 0, "CNERF_FEATURES: expected a multiple of 4 in 4..=64");
    n
}
/// Width of the density MLP's hidden layer.
pub const HIDDEN: usize = 32;
/// Width of the density output (`g[0]` is raw density; all of `g` feeds the colour head).
pub const GEO: usize = 16;
/// Width of the colour MLP's hidden layer.
pub const COLOR_HIDDEN: usize = 64;

/// What a renderer computes; stored in its file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RendererSpec {
    /// Colour depends on view direction (SH degree 3). Off for diffuse scenes: the SH work is skipped.
    pub view_dependent: bool,
}

impl Default for RendererSpec {
    fn default() -> Self {
        Self { view_dependent: true }
    }
}

/// Ranges of each parameter block in the flat buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub w1: Range<usize>,
    pub b1: Range<usize>,
    pub w2: Range<usize>,
    pub b2: Range<usize>,
    pub w3g: Range<usize>,
    pub w3s: Range<usize>,
    pub b3: Range<usize>,
    pub w4: Range<usize>,
    pub b4: Range<usize>,
    pub total: usize,
}

impl Layout {
    pub fn new() -> Self {
        let mut at = 0;
        let mut take = |n: usize| {
            let r = at..at + n;
            at += n;
            r
        };
        let w1 = take(FEATURES * HIDDEN);
        let b1 = take(HIDDEN);
        let w2 = take(HIDDEN * GEO);
        let b2 = take(GEO);
        let w3g = take(GEO * COLOR_HIDDEN);
        let w3s = take(SH_COEFFS * COLOR_HIDDEN);
        let b3 = take(COLOR_HIDDEN);
        let w4 = take(COLOR_HIDDEN * 3);
        let b4 = take(3);
        Self { w1, b1, w2, b2, w3g, w3s, b3, w4, b4, total: at }
    }

    /// Named blocks with their shapes `[rows (inputs), cols (outputs)]`, in buffer order.
    pub fn blocks(&self) -> [(&'static str, Range<usize>, [usize; 2]); 9] {
        [
            ("w1", self.w1.clone(), [FEATURES, HIDDEN]),
            ("b1", self.b1.clone(), [1, HIDDEN]),
            ("w2", self.w2.clone(), [HIDDEN, GEO]),
            ("b2", self.b2.clone(), [1, GEO]),
            ("w3g", self.w3g.clone(), [GEO, COLOR_HIDDEN]),
            ("w3s", self.w3s.clone(), [SH_COEFFS, COLOR_HIDDEN]),
            ("b3", self.b3.clone(), [1, COLOR_HIDDEN]),
            ("w4", self.w4.clone(), [COLOR_HIDDEN, 3]),
            ("b4", self.b4.clone(), [1, 3]),
        ]
    }
}

impl Default for Layout {
    fn default() -> Self {
        Self::new()
    }
}

/// Renderer parameters (flat) with its spec and identity.
#[derive(Clone, Debug, PartialEq)]
pub struct Renderer<T = f32> {
    pub spec: RendererSpec,
    /// Identity written into every volume trained with this renderer.
    pub id: String,
    pub params: Vec<T>,
}

/// FLOPs of one sample's forward pass (2 per multiply-add; the SH part of L3 is per ray, not
/// counted). Backward is about twice this (input and weight gradients).
pub const fn flops_per_sample_forward() -> usize {
    2 * (FEATURES * HIDDEN + HIDDEN * GEO + GEO * COLOR_HIDDEN + COLOR_HIDDEN * 3)
}

/// Initial raw density bias: `sigma = e^-1` per unit before training.
pub const INITIAL_DENSITY_BIAS: f64 = -1.0;

impl<T: Real> Renderer<T> {
    /// Seeded He-uniform initialisation; biases 0 except the raw-density bias.
    pub fn init(spec: RendererSpec, seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x005e_ed0f_4e4d);
        let l = Layout::new();
        let mut p = vec![T::zero(); l.total];
        for (name, range, [fan_in, _]) in l.blocks() {
            if name.starts_with('w') {
                let bound = (6.0 / fan_in as f64).sqrt() * if name == "w4" || name == "w2" { 0.5 } else { 1.0 };
                for v in &mut p[range] {
                    *v = T::c(rng.random_range(-bound..bound));
                }
            }
        }
        p[l.b2.start] = T::c(INITIAL_DENSITY_BIAS);
        let id = format!("{:016x}", rng.random::<u64>());
        Self { spec, id, params: p }
    }

    /// Convert the scalar type (e.g. to f64 for gradient checks).
    pub fn cast<U: Real>(&self) -> Renderer<U> {
        Renderer { spec: self.spec, id: self.id.clone(), params: self.params.iter().map(|v| U::c(v.to_f64().unwrap_or(0.0))).collect() }
    }

    pub fn is_finite(&self) -> bool {
        self.params.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::features_from_build;

    #[test]
    fn the_feature_width_comes_from_the_build() {
        assert_eq!(features_from_build(None), 16);
        assert_eq!(features_from_build(Some("8")), 8);
        assert_eq!(features_from_build(Some("32")), 32);
        for bad in ["", "x", "6", "0", "68", "-8"] {
            assert!(std::panic::catch_unwind(|| features_from_build(Some(bad))).is_err(), "{bad:?} accepted");
        }
    }
}
