//! The exact reference renderer: sphere tracing of the union SDF of a [`LoadedScene`].
//!
//! Per ray: clip to the scene box (slab test), keep the objects whose world bounding sphere the ray
//! meets, then march `t += sdf(o + t d)` until `sdf < HIT_EPS` (hit) or `t` leaves the interval (miss).
//! Normals are the gradient of the hit object's SDF (analytic for spheres, central differences in
//! object space otherwise). Per pixel, `k x k` stratum-centre samples: alpha = hits / k^2, colour and
//! camera z-depth (`t * z_per_t`) are averaged over hitting samples (straight alpha); depth is
//! `+inf` where nothing was hit.
//!
//! A scene's ground plane ([`super::env`]) is intersected in closed form, outside the scene box, and
//! the nearer of it and the objects wins. With an environment, samples that hit nothing take the
//! environment radiance: colour is the mean over all `k^2` samples and alpha is 1 (depth still
//! averages the hitting samples only).

use super::load::{LoadedScene, PlacedObject};
use super::sdf::shape_sdf;
use super::shade::{albedo_at, shade, Light};
use super::desc::Shape;
use super::env::{EnvMap, GroundPlane};
use crate::camera::{Camera, Ray};
use crate::io::RgbaImage;
use crate::math::ray_box::ray_box_interval;
use glam::Vec3;
use rayon::prelude::*;

/// A surface is hit where the SDF falls below this (world units).
pub const HIT_EPS: f32 = 1e-4;
/// Sphere-tracing step limit; at the limit a ray counts as a hit only if `sdf < GRAZE_EPS` (both
/// scaled by the largest Lipschitz bound of the deformed objects a ray meets).
pub const MAX_STEPS: usize = 384;
pub const GRAZE_EPS: f32 = 1e-3;
/// Step of the tracer where a deformed object's backward map has no preimage (world units).
pub const NO_PREIMAGE_STEP: f32 = 1e-3;
/// Shadow rays start this far off the surface along the normal.
pub const SHADOW_OFFSET: f32 = 2e-3;

/// A rendered view: straight-alpha linear RGBA and camera z-depth per pixel (`+inf` on misses).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    pub rgba: RgbaImage,
    pub depth: Vec<f32>,
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    /// Index into the scene's objects.
    Object(usize),
    Ground,
}

/// A ray's first surface hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub surface: Surface,
    pub p_in_world: Vec3,
}

/// Renders one [`LoadedScene`]; cheap to build, shareable across threads.
pub struct Tracer<'a> {
    scene: &'a LoadedScene,
    light: Light,
    box_min: [f32; 3],
    box_max: [f32; 3],
    env: Option<EnvMap>,
    ground: Option<GroundPlane>,
}

impl<'a> Tracer<'a> {
    pub fn new(scene: &'a LoadedScene) -> Self {
        let up = scene.rig.world_up();
        Self {
            scene,
            light: Light::new(&scene.light),
            box_min: scene.bounds.min,
            box_max: scene.bounds.max,
            env: scene.environment.map(|e| EnvMap::new(e, up)),
            ground: scene.ground.map(|g| GroundPlane::new(g, up)),
        }
    }

    /// The environment, if the scene has one.
    pub fn environment(&self) -> Option<&EnvMap> {
        self.env.as_ref()
    }

    /// World SDF of one object: `s * sdf_object(R^T (p - t) / s)`; of a deformed object, the
    /// Lipschitz-scaled lower bound of [`super::deformed`] (a point without preimage creeps on by
    /// [`NO_PREIMAGE_STEP`]).
    #[inline]
    fn object_sdf(o: &PlacedObject, p: Vec3) -> f32 {
        match &o.deform {
            None => o.world_from_object.scale * shape_sdf(&o.shape, o.to_object(p)),
            Some(f) => match f.to_object(p) {
                Some(q) => f.distance_scale() * shape_sdf(&o.shape, q),
                None => NO_PREIMAGE_STEP,
            },
        }
    }

    /// Union SDF over `candidates`, skipping objects whose bounding-sphere distance already exceeds
    /// the best so far. Returns `(distance, object index)`.
    #[inline]
    fn union_sdf(&self, p: Vec3, candidates: &[u32]) -> (f32, usize) {
        let mut best = f32::INFINITY;
        let mut who = usize::MAX;
        for &k in candidates {
            let o = &self.scene.objects[k as usize];
            let lower = (p - o.bound_centre).length() - o.bound_radius;
            if lower >= best {
                continue;
            }
            let d = Self::object_sdf(o, p);
            if d < best {
                best = d;
                who = k as usize;
            }
        }
        (best, who)
    }

    /// First hit of `ray` on the objects (within the scene box) or the ground, or `None`.
    /// `scratch` holds the candidate list.
    pub fn trace(&self, ray: &Ray, scratch: &mut Vec<u32>) -> Option<Hit> {
        let hit = self.trace_objects(ray, scratch);
        let Some(g) = &self.ground else { return hit };
        match g.intersect(ray.origin, ray.dir, 0.0) {
            Some(t) if hit.is_none_or(|h| t < h.t) => Some(Hit { t, surface: Surface::Ground, p_in_world: ray.origin + ray.dir * t }),
            _ => hit,
        }
    }

    /// First hit of `ray` on the objects, within the scene box, or `None`.
    pub fn trace_objects(&self, ray: &Ray, scratch: &mut Vec<u32>) -> Option<Hit> {
        let (t0, t1) = ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), self.box_min, self.box_max, 0.0)?;
        // Candidates: objects whose bounding sphere meets the ray within [t0, t1]; tighten the interval.
        scratch.clear();
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for (k, o) in self.scene.objects.iter().enumerate() {
            let c = o.bound_centre - ray.origin;
            let tc = c.dot(ray.dir);
            let r2 = o.bound_radius * o.bound_radius;
            let disc = r2 - (c.length_squared() - tc * tc);
            if disc < 0.0 {
                continue;
            }
            let half = disc.sqrt();
            let (a, b) = (tc - half, tc + half);
            if b < t0 || a > t1 {
                continue;
            }
            scratch.push(k as u32);
            lo = lo.min(a);
            hi = hi.max(b);
        }
        if scratch.is_empty() {
            return None;
        }
        let mut t = t0.max(lo);
        let t_end = t1.min(hi);
        let mut last = (f32::INFINITY, usize::MAX);
        // a deformed object's SDF is divided by its Lipschitz bound L: hit and graze thresholds
        // shrink by L (so hits stay within HIT_EPS of the true surface) and the step budget grows by it
        let l = scratch.iter().map(|&k| self.scene.objects[k as usize].deform.as_ref().map_or(1.0, |f| f.lipschitz)).fold(1.0f32, f32::max);
        let (hit_eps, graze_eps) = (HIT_EPS / l, GRAZE_EPS / l);
        let max_steps = MAX_STEPS * (l.ceil() as usize).min(32);
        for _ in 0..max_steps {
            let p = ray.origin + ray.dir * t;
            let (d, k) = self.union_sdf(p, scratch);
            last = (d, k);
            if d < hit_eps {
                return Some(Hit { t, surface: Surface::Object(k), p_in_world: p });
            }
            t += d;
            if t > t_end {
                return None;
            }
        }
        if last.0 < graze_eps {
            return Some(Hit { t, surface: Surface::Object(last.1), p_in_world: ray.origin + ray.dir * t });
        }
        None
    }

    /// Unit world-space outward normal of object `k` at `p` (of a deformed object with carried
    /// shading: the undeformed object's normal at the preimage).
    pub fn normal(&self, k: usize, p: Vec3) -> Vec3 {
        let o = &self.scene.objects[k];
        if o.deform.as_ref().is_some_and(|f| !f.carried_shading) {
            // world-space central differences of the (scaled) deformed SDF
            let h = 1e-4;
            let f = |v: Vec3| Self::object_sdf(o, v);
            let g = Vec3::new(f(p + Vec3::X * h) - f(p - Vec3::X * h), f(p + Vec3::Y * h) - f(p - Vec3::Y * h), f(p + Vec3::Z * h) - f(p - Vec3::Z * h));
            return g.normalize_or_zero();
        }
        let q = o.to_object(p);
        let n_obj = match o.shape {
            Shape::Sphere { .. } => q,
            _ => {
                let h = 1e-4;
                let f = |v: Vec3| shape_sdf(&o.shape, v);
                Vec3::new(
                    f(q + Vec3::X * h) - f(q - Vec3::X * h),
                    f(q + Vec3::Y * h) - f(q - Vec3::Y * h),
                    f(q + Vec3::Z * h) - f(q - Vec3::Z * h),
                )
            }
        };
        (o.world_from_object.rotation * n_obj).normalize_or_zero()
    }

    /// Linear radiance leaving the hit towards the ray origin.
    pub fn shade_hit(&self, ray: &Ray, hit: &Hit, scratch: &mut Vec<u32>) -> Vec3 {
        let (material, n, albedo) = match (hit.surface, &self.ground) {
            (Surface::Object(k), _) => {
                let o = &self.scene.objects[k];
                (&o.material, self.normal(k, hit.p_in_world), albedo_at(&o.material.albedo, o.to_object(hit.p_in_world)))
            }
            (Surface::Ground, Some(g)) => (&g.material, g.normal, g.albedo(hit.p_in_world)),
            (Surface::Ground, None) => return Vec3::ZERO,
        };
        let visible = if self.light.shadows && n.dot(self.light.to_light) > 0.0 {
            let shadow = Ray { origin: hit.p_in_world + n * SHADOW_OFFSET, dir: self.light.to_light, z_per_t: 1.0 };
            if self.trace(&shadow, scratch).is_some() { 0.0 } else { 1.0 }
        } else {
            1.0
        };
        shade(material, albedo, n, -ray.dir, &self.light, visible)
    }

    /// One pixel with `k x k` samples at stratum centres: `([r, g, b, a], z-depth)`.
    pub fn render_pixel(&self, camera: &Camera, i: usize, j: usize, k: u32, scratch: &mut Vec<u32>) -> ([f32; 4], f32) {
        let mut rgb = Vec3::ZERO;
        let mut z = 0.0f32;
        let mut hits = 0u32;
        let mut sky = Vec3::ZERO;
        for b in 0..k {
            for a in 0..k {
                let u = i as f32 + (a as f32 + 0.5) / k as f32;
                let v = j as f32 + (b as f32 + 0.5) / k as f32;
                let ray = camera.ray_at(u, v);
                if let Some(hit) = self.trace(&ray, scratch) {
                    rgb += self.shade_hit(&ray, &hit, scratch);
                    z += hit.t * ray.z_per_t;
                    hits += 1;
                } else if let Some(env) = &self.env {
                    sky += env.radiance(ray.dir);
                }
            }
        }
        if self.env.is_some() {
            let c = (rgb + sky) / (k * k) as f32;
            let z = if hits == 0 { f32::INFINITY } else { z / hits as f32 };
            return ([c.x, c.y, c.z, 1.0], z);
        }
        if hits == 0 {
            return ([0.0; 4], f32::INFINITY);
        }
        let n = hits as f32;
        let c = rgb / n;
        ([c.x, c.y, c.z, n / (k * k) as f32], z / n)
    }

    /// Render a full view, rows in parallel. `samples_per_axis = k` gives `k^2` samples per pixel.
    pub fn render(&self, camera: &Camera, samples_per_axis: u32) -> RenderedFrame {
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let mut rgba = RgbaImage::new(w, h);
        let mut depth = vec![f32::INFINITY; w * h];
        if w == 0 {
            return RenderedFrame { rgba, depth };
        }
        rgba.pixels.par_chunks_mut(w).zip(depth.par_chunks_mut(w)).enumerate().for_each(|(j, (row, zrow))| {
            let mut scratch = Vec::with_capacity(self.scene.objects.len());
            for i in 0..w {
                let (c, z) = self.render_pixel(camera, i, j, samples_per_axis, &mut scratch);
                row[i] = c;
                zrow[i] = z;
            }
        });
        RenderedFrame { rgba, depth }
    }
}

/// Render `scene` from `camera` with `k x k` samples per pixel.
pub fn render_view(scene: &LoadedScene, camera: &Camera, samples_per_axis: u32) -> RenderedFrame {
    Tracer::new(scene).render(camera, samples_per_axis)
}
