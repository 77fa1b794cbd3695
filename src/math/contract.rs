//! Scene contraction for unbounded scenes: space outside the **inner box** is mapped into a shell
//! of finite thickness around it, so one grid holds the objects at full detail and everything
//! beyond them out to infinity.
//!
//! In the inner box's normalised coordinates `u = (x - c) / h` (centre `c`, half-size `h` per axis)
//! with `r = |u|_inf`, the map is the identity for `r <= 1` and radial beyond:
//!
//! `u' = s(r) u / r`,  `s(r) = 1 + k q / (1 + q)`,  `q = (r - 1) / k`,
//!
//! so the shell `1 < |u'|_inf < 1 + k` holds all of `r > 1`. For `k = 1` this is mip-NeRF 360's
//! contraction `2 - 1/r` (with the L-inf norm, as nerfacto, so cubes map to cubes). The map is C1 at
//! `r = 1` (`ds/dr = 1 / (1 + q)^2 = 1` there) and linear in disparity far out
//! (`s ~ 1 + k - k^2 / r`). The grid of a contracted volume spans the **outer box**
//! `c +- (1 + k) h` uniformly in contracted coordinates.

use glam::Vec3;

/// The sky sample's segment length, in marching steps `dt`: far beyond anything a shell step
/// reaches, so a feature of modest density there is opaque (the sky), and still finite.
pub const SKY_STRETCH: f32 = 1e5;

/// Contracted radius `s(r)` of a normalised L-inf radius `r >= 1`, for shell thickness `k > 0`.
#[inline]
pub fn contract_radius(r: f32, k: f32) -> f32 {
    let q = (r - 1.0) / k;
    1.0 + k * q / (1.0 + q)
}

/// `ds/dr` at `r >= 1`: `1 / (1 + q)^2`. A world step `dt` outside the inner box moves the
/// contracted point by at most about `dt ds/dr` radially.
#[inline]
pub fn contract_radius_slope(r: f32, k: f32) -> f32 {
    let q = (r - 1.0) / k;
    1.0 / ((1.0 + q) * (1.0 + q))
}

/// Inverse of [`contract_radius`] for `1 <= s < 1 + k`: `r = 1 + k q`, `q = (s - 1) / (k - (s - 1))`.
#[inline]
pub fn uncontract_radius(s: f32, k: f32) -> f32 {
    let e = s - 1.0;
    1.0 + k * e / (k - e)
}

/// The contraction of one volume: its inner box and shell thickness `k` (in units of the inner
/// box's half-size).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contraction {
    pub inner_min: Vec3,
    pub inner_max: Vec3,
    pub shell: f32,
}

impl Contraction {
    /// The contraction whose grid spans `outer` with shell thickness `k`.
    pub fn from_outer(outer_min: Vec3, outer_max: Vec3, k: f32) -> Self {
        let c = (outer_min + outer_max) * 0.5;
        let h = (outer_max - outer_min) * 0.5 / (1.0 + k);
        Self { inner_min: c - h, inner_max: c + h, shell: k }
    }

    pub fn centre(&self) -> Vec3 {
        (self.inner_min + self.inner_max) * 0.5
    }

    /// Half-size of the inner box per axis.
    pub fn half(&self) -> Vec3 {
        (self.inner_max - self.inner_min) * 0.5
    }

    /// The box the grid spans: `c +- (1 + k) h`.
    pub fn outer(&self) -> (Vec3, Vec3) {
        let (c, h) = (self.centre(), self.half() * (1.0 + self.shell));
        (c - h, c + h)
    }

    /// Normalised L-inf radius of a world point (`<= 1` inside the inner box).
    #[inline]
    pub fn radius(&self, p_in_world: Vec3) -> f32 {
        ((p_in_world - self.centre()) / self.half()).abs().max_element()
    }

    /// World point -> contracted point (world units, inside the outer box).
    #[inline]
    pub fn contract(&self, p_in_world: Vec3) -> Vec3 {
        let (c, h) = (self.centre(), self.half());
        let u = (p_in_world - c) / h;
        let r = u.abs().max_element();
        if r <= 1.0 {
            return p_in_world;
        }
        if !r.is_finite() {
            // the point at infinity in direction u: onto the outer surface
            let d = Vec3::new(finite_sign(u.x), finite_sign(u.y), finite_sign(u.z));
            let m = d.abs().max_element().max(f32::MIN_POSITIVE);
            return c + h * d / m * (1.0 + self.shell);
        }
        c + h * u * (contract_radius(r, self.shell) / r)
    }

    /// Contracted point -> world point (inverse of [`Contraction::contract`] inside the outer box).
    pub fn uncontract(&self, p_contracted: Vec3) -> Vec3 {
        let (c, h) = (self.centre(), self.half());
        let u = (p_contracted - c) / h;
        let s = u.abs().max_element();
        if s <= 1.0 {
            return p_contracted;
        }
        c + h * u * (uncontract_radius(s, self.shell) / s)
    }

    /// Speed of the contracted point (world units per unit `t`) moving along the unit direction
    /// `dir` at `p_in_world`: `|h (g du/dt + u g' dr/dt)|` with `g = s(r) / r`, `u` the normalised
    /// point and `r = |u_m|` on its largest axis `m`. 1 inside the inner box; far out it falls as
    /// `k^2 / r^2` along radial rays and as `(1 + k) / r` across them.
    pub fn speed(&self, p_in_world: Vec3, dir: Vec3) -> f32 {
        let (c, h) = (self.centre(), self.half());
        let u = (p_in_world - c) / h;
        let a = u.abs();
        let r = a.max_element();
        if r <= 1.0 || !r.is_finite() {
            return if r <= 1.0 { dir.length() } else { 0.0 };
        }
        let m = if a.x >= a.y && a.x >= a.z { 0 } else if a.y >= a.z { 1 } else { 2 };
        let du = dir / h;
        let dr = u[m].signum() * du[m];
        let sr = contract_radius(r, self.shell);
        let g = sr / r;
        let dg = (contract_radius_slope(r, self.shell) * r - sr) / (r * r);
        (h * (du * g + u * (dg * dr))).length()
    }

    /// How much longer than `dt` a march step at the **contracted** point `p` may be (what a density
    /// threshold set for `dt` must be scaled by there): 1 in the inner box, [`Contraction::stretch`]
    /// in the shell, and [`SKY_STRETCH`] within `outer_layer` (normalised) of the outer box, where
    /// the sky samples sit.
    pub fn step_scale(&self, p: Vec3, outer_layer: f32) -> f32 {
        let s = ((p - self.centre()) / self.half()).abs().max_element();
        if s >= 1.0 + self.shell - outer_layer - 1e-4 {
            SKY_STRETCH
        } else if s <= 1.0 {
            1.0
        } else {
            self.stretch(uncontract_radius(s, self.shell)).min(SKY_STRETCH)
        }
    }

    /// How many times longer a world step outside the inner box may be than inside for the same
    /// contracted length along a radial ray: `(1 + q)^2` at radius `r` (1 inside), the longest
    /// over all directions.
    #[inline]
    pub fn stretch(&self, r: f32) -> f32 {
        if r <= 1.0 {
            1.0
        } else {
            1.0 / contract_radius_slope(r, self.shell)
        }
    }
}

/// `+-1` for an infinite component, 0 for a finite or NaN one.
fn finite_sign(v: f32) -> f32 {
    if v.is_infinite() {
        v.signum()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radius_map_is_c1_at_the_box_and_tends_to_the_shell() {
        for k in [0.25f32, 0.5, 1.0] {
            assert_eq!(contract_radius(1.0, k), 1.0);
            assert!((contract_radius_slope(1.0, k) - 1.0).abs() < 1e-6);
            // slope against a finite difference
            for r in [1.0f32, 1.3, 2.0, 7.0, 40.0] {
                let h = 1e-3 * r;
                let fd = (contract_radius(r + h, k) as f64 - contract_radius(r, k) as f64) / h as f64;
                let an = contract_radius_slope(r + 0.5 * h, k) as f64;
                assert!((fd - an).abs() < 1e-2 * an.max(1e-3), "k {k} r {r}: fd {fd} vs {an}");
            }
            assert!(contract_radius(1e6, k) <= 1.0 + k && contract_radius(1e6, k) > 1.0 + k - 1e-4);
            // disparity-linear far out: s ~ 1 + k - k^2 / r
            let r = 1e3f32;
            assert!((contract_radius(r, k) - (1.0 + k - k * k / r)).abs() < 1e-5);
        }
        // k = 1 is mip-NeRF 360's 2 - 1/r
        for r in [1.0f32, 1.5, 3.0, 100.0] {
            assert!((contract_radius(r, 1.0) - (2.0 - 1.0 / r)).abs() < 1e-6);
        }
    }

    #[test]
    fn speed_matches_finite_differences_of_the_contraction() {
        let c = Contraction { inner_min: Vec3::new(-1.0, -2.0, -0.5), inner_max: Vec3::new(1.0, 2.0, 1.5), shell: 0.5 };
        for (p, d) in [(Vec3::new(0.2, 0.1, 0.3), Vec3::X), (Vec3::new(3.0, 0.5, 0.2), Vec3::new(1.0, 0.2, -0.1)), (Vec3::new(2.0, 7.0, 0.5), Vec3::Z), (Vec3::new(-30.0, 4.0, 9.0), Vec3::new(-0.3, 0.9, 0.1)), (Vec3::new(0.3, -1.0, 12.0), Vec3::new(0.0, 0.6, 0.8))] {
            let d = d.normalize();
            let e = 1e-3 * c.radius(p).max(1.0);
            let fd = (c.contract(p + d * e) - c.contract(p - d * e)).length() / (2.0 * e);
            let an = c.speed(p, d);
            assert!((fd - an).abs() < 2e-3 * an.max(1e-3), "at {p} along {d}: fd {fd} vs {an}");
            assert!(an <= 1.0 + 1e-5 && an >= 1.0 / c.stretch(c.radius(p)) - 1e-6, "speed {an} outside [1 / stretch, 1]");
        }
    }

    #[test]
    fn contraction_round_trips_and_keeps_the_inner_box() {
        let c = Contraction { inner_min: Vec3::new(-1.0, -2.0, -0.5), inner_max: Vec3::new(1.0, 2.0, 1.5), shell: 0.5 };
        let (lo, hi) = c.outer();
        assert!((lo - Vec3::new(-1.5, -3.0, -1.0)).abs().max_element() < 1e-6 && (hi - Vec3::new(1.5, 3.0, 2.0)).abs().max_element() < 1e-6);
        assert_eq!(Contraction::from_outer(lo, hi, 0.5), c);
        let inside = Vec3::new(0.3, -1.9, 1.2);
        assert_eq!(c.contract(inside), inside);
        for p in [Vec3::new(3.0, 0.0, 0.0), Vec3::new(-40.0, 17.0, 2.0), Vec3::new(0.2, 0.1, -9.0), Vec3::new(1e5, -3e4, 2e4)] {
            let q = c.contract(p);
            assert!(q.cmpge(lo).all() && q.cmple(hi).all(), "{p} -> {q} outside the outer box");
            let back = c.uncontract(q);
            assert!((back - p).length() < 1e-4 * p.length().max(1.0) * (1.0 + p.length() / 100.0), "{p} -> {q} -> {back}");
        }
        let inf = c.contract(Vec3::new(f32::INFINITY, 0.0, 0.0));
        assert!((inf - Vec3::new(1.5, 0.0, 0.5)).abs().max_element() < 1e-6, "{inf}");
        // continuous across the inner box's surface
        let on = Vec3::new(1.0, 0.5, 0.5);
        assert!((c.contract(on + Vec3::X * 1e-4) - (on + Vec3::X * 1e-4)).length() < 1e-6);
    }
}
