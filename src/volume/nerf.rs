//! NeRF's positional-encoding MLP as a scene encoding (the baseline of the seed's lecture): one MLP
//! per scene on Fourier features of the position gives the 16 features the renderer reads, so the
//! renderer plays the part of NeRF's colour head (density, and colour from the view direction's
//! spherical harmonics instead of its Fourier features).
//!
//! - Input: `p = 2 x - 1` for `x` in the grid box's unit cube; `PE(p) = (p, sin(2^k π p),
//!   cos(2^k π p))` for `k < frequencies`: `3 + 6 frequencies` values.
//! - Layers: `PE -> width` (ReLU), `depth - 1` times `width -> width` (ReLU), `width -> F` (linear).
//! - Parameters, flat: per layer `W` (`out × in`, row-major) then `b` (`out`).
//!
//! A baseline for error against time only: it has no voxels to cut, so `fit` and `edit` refuse it.

use super::VolumeSpace;
use crate::dataset::Aabb;
use crate::math::Real;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// `Nerf(frequencies: 10, width: 64, depth: 3)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NerfSpec {
    pub frequencies: usize,
    pub width: usize,
    /// Hidden layers (each `width` wide, ReLU).
    pub depth: usize,
}

impl Default for NerfSpec {
    fn default() -> Self {
        Self { frequencies: 10, width: 64, depth: 3 }
    }
}

/// Widths at most (the forward keeps activations on the stack).
pub const NERF_MAX_WIDTH: usize = 256;
pub const NERF_MAX_FREQUENCIES: usize = 16;

impl NerfSpec {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=NERF_MAX_FREQUENCIES).contains(&self.frequencies) || !(4..=NERF_MAX_WIDTH).contains(&self.width) || !(1..=8).contains(&self.depth) {
            return Err(format!("encoding Nerf: expected frequencies 1..={NERF_MAX_FREQUENCIES}, width 4..={NERF_MAX_WIDTH}, depth 1..=8 (got {}, {}, {})", self.frequencies, self.width, self.depth));
        }
        Ok(())
    }

    /// Inputs of the first layer: `3 + 6 frequencies`.
    pub fn inputs(&self) -> usize {
        3 + 6 * self.frequencies
    }

    /// `(inputs, outputs)` of each layer, the last giving `features`.
    pub fn layers(&self, features: usize) -> Vec<(usize, usize)> {
        let mut l = vec![(self.inputs(), self.width)];
        l.extend((1..self.depth).map(|_| (self.width, self.width)));
        l.push((self.width, features));
        l
    }

    /// Parameters in all.
    pub fn params(&self, features: usize) -> usize {
        self.layers(features).iter().map(|(i, o)| i * o + o).sum()
    }
}

/// A scene's MLP: its spec, the box it spans and its parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct NerfField {
    pub spec: NerfSpec,
    pub features: usize,
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    pub params: Vec<f32>,
}

impl NerfField {
    /// He-uniform weights (`± sqrt(6 / in)`), the last layer scaled by `out_scale`; zero biases.
    pub fn random(spec: NerfSpec, features: usize, scene_box: Aabb, space: VolumeSpace, out_scale: f32, seed: u64) -> Self {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let layers = spec.layers(features);
        let mut params = Vec::with_capacity(spec.params(features));
        for (k, &(i, o)) in layers.iter().enumerate() {
            let a = (6.0 / i as f32).sqrt() * if k + 1 == layers.len() { out_scale } else { 1.0 };
            params.extend((0..i * o).map(|_| rng.random_range(-a..=a)));
            params.extend(std::iter::repeat_n(0.0, o));
        }
        Self { spec, features, scene_box, space, params }
    }

    /// A view for marching at `res` vertices per axis.
    pub fn view(&self, res: usize) -> NerfView<'_, f32> {
        NerfView { field: self, params: &self.params, res }
    }
}

/// The MLP read at grid-unit points of a march at `res` vertices per axis.
#[derive(Clone, Copy, Debug)]
pub struct NerfView<'a, T> {
    pub field: &'a NerfField,
    /// The parameters (the field's, or another array of the same layout, e.g. f64 for checks).
    pub params: &'a [T],
    pub res: usize,
}

/// A sample's point in the grid box's unit cube (the backward recomputes the activations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NerfLookup<T> {
    pub x: [T; 3],
}

/// `PE(2 x - 1)` into `out` (`3 + 6 L` values: p, then per frequency the sines and cosines).
fn encode<T: Real>(x: &[T; 3], frequencies: usize, out: &mut [T]) {
    let p = x.map(|v| T::c(2.0) * v - T::one());
    out[..3].copy_from_slice(&p);
    for k in 0..frequencies {
        let f = T::c(std::f64::consts::PI * (1u64 << k) as f64);
        for a in 0..3 {
            let (s, c) = (p[a] * f).sin_cos();
            out[3 + 6 * k + a] = s;
            out[3 + 6 * k + 3 + a] = c;
        }
    }
}

impl<T: Real> NerfView<'_, T> {
    /// Forward, keeping each layer's input (after ReLU) in `acts` (layer `k`'s input at
    /// `acts[k]`); returns the output.
    fn forward_acts(&self, x: &[T; 3], acts: &mut Vec<Vec<T>>) -> Vec<T> {
        let spec = &self.field.spec;
        let layers = spec.layers(self.field.features);
        acts.resize_with(layers.len(), Vec::new);
        acts[0].clear();
        acts[0].resize(spec.inputs(), T::zero());
        encode(x, spec.frequencies, &mut acts[0]);
        let mut off = 0;
        let mut out = Vec::new();
        for (k, &(ni, no)) in layers.iter().enumerate() {
            let (w, b) = (&self.params[off..off + ni * no], &self.params[off + ni * no..off + ni * no + no]);
            off += ni * no + no;
            let input = &acts[k];
            let mut y: Vec<T> = (0..no).map(|o| w[o * ni..(o + 1) * ni].iter().zip(input).fold(b[o], |s, (&wv, &iv)| wv.mul_add(iv, s))).collect();
            if k + 1 < layers.len() {
                y.iter_mut().for_each(|v| *v = v.max(T::zero()));
                acts[k + 1] = y;
            } else {
                out = y;
            }
        }
        out
    }

    /// `dL/dθ` of one sample from `dfeat = dL/d features`, added into `grad` (layout of the
    /// parameters). `acts` is scratch.
    pub fn backward(&self, l: &NerfLookup<T>, dfeat: &[T], grad: &mut [T], acts: &mut Vec<Vec<T>>) {
        let spec = &self.field.spec;
        let layers = spec.layers(self.field.features);
        self.forward_acts(&l.x, acts);
        let offs: Vec<usize> = layers.iter().scan(0, |o, &(ni, no)| {
            let here = *o;
            *o += ni * no + no;
            Some(here)
        }).collect();
        let mut dy: Vec<T> = dfeat[..self.field.features].to_vec();
        for k in (0..layers.len()).rev() {
            let (ni, no) = layers[k];
            let off = offs[k];
            let input = &acts[k];
            for o in 0..no {
                let g = dy[o];
                if g == T::zero() {
                    continue;
                }
                let row = &mut grad[off + o * ni..off + (o + 1) * ni];
                for (r, &iv) in row.iter_mut().zip(input) {
                    *r = g.mul_add(iv, *r);
                }
                grad[off + ni * no + o] = grad[off + ni * no + o] + g;
            }
            if k == 0 {
                break;
            }
            // through W, then the ReLU of the layer below (its output is this layer's input)
            let w = &self.params[off..off + ni * no];
            let mut dx = vec![T::zero(); ni];
            for o in 0..no {
                let g = dy[o];
                if g == T::zero() {
                    continue;
                }
                for (d, &wv) in dx.iter_mut().zip(&w[o * ni..(o + 1) * ni]) {
                    *d = g.mul_add(wv, *d);
                }
            }
            for (d, &a) in dx.iter_mut().zip(input) {
                if a <= T::zero() {
                    *d = T::zero();
                }
            }
            dy = dx;
        }
    }
}

impl<T: Real> super::FeatureField<T> for NerfView<'_, T> {
    type Lookup = NerfLookup<T>;

    #[inline]
    fn lookup(&self, g: [T; 3]) -> NerfLookup<T> {
        let s = T::c(1.0 / (self.res - 1) as f64);
        NerfLookup { x: g.map(|v| (v * s).max(T::zero()).min(T::one())) }
    }

    /// The forward on two stack buffers (no activations kept).
    fn gather<const F: usize>(&self, l: &NerfLookup<T>) -> [T; F] {
        let spec = &self.field.spec;
        let (mut a, mut b) = ([T::zero(); NERF_MAX_WIDTH], [T::zero(); NERF_MAX_WIDTH]);
        let ni0 = spec.inputs();
        encode(&l.x, spec.frequencies, &mut a[..ni0]);
        let layers = spec.depth + 1;
        let (mut ni, mut off) = (ni0, 0);
        let mut out = [T::zero(); F];
        for k in 0..layers {
            let last = k + 1 == layers;
            let no = if last { self.field.features } else { spec.width };
            let (w, bias) = (&self.params[off..off + ni * no], &self.params[off + ni * no..off + ni * no + no]);
            off += ni * no + no;
            let input = &a[..ni];
            for o in 0..no {
                let row = &w[o * ni..(o + 1) * ni];
                let mut s = bias[o];
                for (wv, iv) in row.iter().zip(input) {
                    s = wv.mul_add(*iv, s);
                }
                if last {
                    out[o] = s;
                } else {
                    b[o] = s.max(T::zero());
                }
            }
            std::mem::swap(&mut a, &mut b);
            ni = no;
        }
        out
    }

    fn all_empty(&self, _: &NerfLookup<T>) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::FeatureField;

    #[test]
    fn gradients_match_finite_differences() {
        let spec = NerfSpec { frequencies: 2, width: 8, depth: 2 };
        let f = NerfField::random(spec, 4, Aabb::cube(1.0), VolumeSpace::Box, 1.0, 5);
        assert_eq!(f.params.len(), spec.params(4));
        let p: Vec<f64> = f.params.iter().map(|&v| v as f64).collect();
        let v = NerfView { field: &f, params: &p, res: 9 };
        let l = v.lookup([2.3, 5.1, 7.7]);
        let d = [0.7, -1.1, 0.4, 2.0];
        let mut grad = vec![0.0; p.len()];
        v.backward(&l, &d, &mut grad, &mut Vec::new());
        let loss = |q: &[f64]| -> f64 {
            let y: [f64; 4] = NerfView { field: &f, params: q, res: 9 }.gather(&l);
            y.iter().zip(&d).map(|(a, b)| a * b).sum()
        };
        let base = loss(&p);
        let mut checked = 0;
        for i in (0..p.len()).step_by(7) {
            let h = 1e-6;
            let mut q = p.clone();
            q[i] += h;
            let fd = (loss(&q) - base) / h;
            assert!((fd - grad[i]).abs() < 1e-4 * (1.0 + fd.abs()), "param {i}: fd {fd} vs {}", grad[i]);
            checked += 1;
        }
        assert!(checked > 20 && grad.iter().any(|g| *g != 0.0));
    }

    #[test]
    fn encoding_has_its_frequencies() {
        let mut out = [0.0f64; 9];
        encode(&[0.75, 0.5, 0.25], 1, &mut out);
        // p = (0.5, 0, -0.5): sin(π p), cos(π p)
        assert_eq!(&out[..3], &[0.5, 0.0, -0.5]);
        assert!((out[3] - 1.0).abs() < 1e-12 && out[4].abs() < 1e-12 && (out[5] + 1.0).abs() < 1e-12);
        assert!(out[6].abs() < 1e-12 && (out[7] - 1.0).abs() < 1e-12);
    }
}
