//! The canonical **empty feature** of a renderer: the feature that clearing writes.
//!
//! It is derived from the renderer alone, so every volume that shares a renderer shares it: start at
//! the zero feature (where volumes are initialised) and descend the raw density
//! `g0(e) = sum_j w2[j,0] relu(sum_c w1[c,j] e_c + b1[j]) + b2[0]` (piecewise linear in `e`) with
//! normalised (leaky) gradient steps until `sigma = density_activation(g0) <= EMPTY_TARGET_DENSITY`.
//! Edits refuse a renderer whose empty feature stays above [`EMPTY_DENSITY_MAX`] (plan error), so a
//! cleared region provably renders nothing: over a ray of length `L` it adds optical depth at most
//! `EMPTY_DENSITY_MAX * L`.

use crate::math::activation::density_activation;
use crate::renderer::{Layout, Renderer, FEATURES, GEO, HIDDEN};

/// Density the descent aims for (per world unit).
pub const EMPTY_TARGET_DENSITY: f64 = 1e-4;
/// Largest density an empty feature may have (per world unit): over a ray through a 3-unit box it
/// absorbs at most `1 - exp(-3e-3) = 0.3 %`, under one 8-bit level.
pub const EMPTY_DENSITY_MAX: f32 = 1e-3;
/// Length of one descent step in feature units.
const STEP: f64 = 0.02;
const MAX_STEPS: usize = 20_000;

/// A renderer's empty feature and the density the renderer gives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmptyFeature {
    pub feature: [f32; FEATURES],
    /// `sigma(feature)` per world unit.
    pub density: f32,
}

/// Slope given to inactive hidden units in the search direction, so that the descent can switch on
/// units that lower the density (a plain gradient stalls once every unit is off).
const LEAK: f64 = 0.1;

/// Raw density `g0` at `e` and its gradient, exact when `leak = 0` (the ReLU pattern is fixed at
/// `e`); with `leak > 0` inactive units contribute `leak` times their slope.
pub(crate) fn raw_density_leaky(p: &[f32], l: &Layout, e: &[f64; FEATURES], leak: f64) -> (f64, [f64; FEATURES]) {
    let mut g0 = p[l.b2.start] as f64;
    let mut grad = [0.0; FEATURES];
    for j in 0..HIDDEN {
        let mut pre = p[l.b1.start + j] as f64;
        for c in 0..FEATURES {
            pre += p[l.w1.start + c * HIDDEN + j] as f64 * e[c];
        }
        let w = p[l.w2.start + j * GEO] as f64;
        let slope = if pre > 0.0 {
            g0 += w * pre;
            1.0
        } else {
            leak
        };
        if slope != 0.0 {
            for c in 0..FEATURES {
                grad[c] += slope * w * p[l.w1.start + c * HIDDEN + j] as f64;
            }
        }
    }
    (g0, grad)
}

/// Exact raw density and gradient.
pub(crate) fn raw_density(p: &[f32], l: &Layout, e: &[f64; FEATURES]) -> (f64, [f64; FEATURES]) {
    raw_density_leaky(p, l, e, 0.0)
}

/// Derive the empty feature of `renderer` (deterministic).
pub fn empty_feature(renderer: &Renderer<f32>) -> EmptyFeature {
    let l = Layout::new();
    let target = EMPTY_TARGET_DENSITY.ln();
    let mut e = [0.0f64; FEATURES];
    for _ in 0..MAX_STEPS {
        let (g0, grad) = raw_density_leaky(&renderer.params, &l, &e, LEAK);
        if g0 <= target {
            break;
        }
        let norm = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
        if !(norm > 1e-12) {
            break; // flat: no direction lowers the density
        }
        // do not overshoot far below the target (keeps the feature close to the origin)
        let step = STEP.min((g0 - target) / norm + 1e-6);
        for c in 0..FEATURES {
            e[c] -= step * grad[c] / norm;
        }
    }
    let feature = e.map(|v| v as f32);
    let (g0, _) = raw_density(&renderer.params, &l, &feature.map(|v| v as f64));
    EmptyFeature { feature, density: density_activation(g0) as f32 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::renderer::mlp::Weights;
    use crate::renderer::{MlpBatch, RendererSpec};

    #[test]
    fn empty_feature_has_near_zero_density_through_the_mlp() {
        for seed in 0..4 {
            let mut r: Renderer<f32> = Renderer::init(RendererSpec::default(), seed);
            // a renderer that puts density everywhere near the origin must still yield an empty feature
            let b2 = Layout::new().b2.start;
            r.params[b2] = 3.0;
            let e = empty_feature(&r);
            assert!(e.density <= EMPTY_DENSITY_MAX, "seed {seed}: density {}", e.density);
            let mut m = MlpBatch::default();
            m.feat.push(e.feature);
            m.density_forward(&Weights::new(&r));
            assert!((m.sigma[0] - e.density).abs() <= 1e-6 + 1e-3 * e.density, "{} vs {}", m.sigma[0], e.density);
            assert_eq!(empty_feature(&r), e, "deterministic");
        }
    }
}
