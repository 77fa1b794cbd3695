//! Bézier free-form deformation (Sederberg & Parry 1986) and its inversion by Newton's method.
//!
//! Control points `P_ijk = rest_ijk + by_ijk` over a `n_x x n_y x n_z` lattice spanning the box
//! `min..max`. With `(u, v, w) = (p - min) / (max - min)` and `B` the Bernstein polynomials of
//! degree `n - 1` per axis ([`crate::math::bernstein`]), the map inside the box is
//! `D(p) = p + sum_ijk B_i(u) B_j(v) B_k(w) by_ijk` (the rest lattice reproduces `p` by linear
//! precision, so only the moved points enter, and a lattice at rest is the identity bit for bit).
//! Outside the box `D(p) = p`; that is continuous when the boundary control points stay at rest
//! (then the box maps onto itself). The Jacobian is `I + sum_ijk by_ijk grad(B_i B_j B_k)^T`.
//!
//! **Inversion.** `D^-1(q)` solves `D(p) = q` by damped Newton steps `p <- p - J^-1 (D(p) - q)`
//! (step halved up to 10 times while the residual does not shrink), from a hint (the preimage of
//! the neighbouring destination vertex) or else from the inverse of the lattice's least-squares
//! affine part. It has converged when a step is shorter than the tolerance (callers pass 1e-3 source
//! voxels); a solve that has not converged in [`NEWTON_MAX_ITERATIONS`] is an error, unless its
//! iterate left the lattice box (then `q` has no preimage in the box).

use crate::math::bernstein::{bernstein, MAX_POINTS};
use glam::{DMat3, DVec3};

/// Newton iterations per solve before it counts as not converged.
pub const NEWTON_MAX_ITERATIONS: u32 = 50;

#[derive(Clone, Debug, PartialEq)]
pub struct Lattice {
    pub min: DVec3,
    pub size: DVec3,
    pub points: [usize; 3],
    /// Moved control points: (index per axis, displacement).
    pub moves: Vec<([usize; 3], DVec3)>,
    /// Whether a control point on the lattice's boundary moves (then the map is only continuous
    /// inside the box, and regions must stay in it).
    pub boundary_moved: bool,
    /// Least-squares affine part `A p + b` of the control points, inverted: Newton's first start.
    pub affine_inv: (DMat3, DVec3),
}

/// How one backward solve went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Solve {
    /// Converged to `p` in `iterations` steps; `last_step` is the length of the last Newton step
    /// (world units).
    Converged { p: DVec3, iterations: u32, last_step: f64 },
    /// The iterate left the lattice box: no preimage in it.
    Outside,
    /// Not converged within the box.
    Failed { iterations: u32, last_step: f64 },
}

impl Lattice {
    pub fn new(min: DVec3, max: DVec3, points: [usize; 3], moves: Vec<([usize; 3], DVec3)>) -> Self {
        let size = max - min;
        let moves: Vec<_> = moves.into_iter().filter(|(_, by)| *by != DVec3::ZERO).collect();
        let boundary_moved = moves.iter().any(|(at, _)| (0..3).any(|k| at[k] == 0 || at[k] == points[k] - 1));
        // affine fit: P = r + by over all control points; A = I + Cov(by, r) Cov(r, r)^-1
        let n = (points[0] * points[1] * points[2]) as f64;
        let rest = |at: [usize; 3]| min + size * DVec3::new(at[0] as f64 / (points[0] - 1) as f64, at[1] as f64 / (points[1] - 1) as f64, at[2] as f64 / (points[2] - 1) as f64);
        let mean_r = min + 0.5 * size;
        let mean_by = moves.iter().map(|(_, b)| *b).sum::<DVec3>() / n;
        // Cov(r, r) is diagonal: per axis the variance of a uniform grid of n_k points over size_k
        let var = DVec3::new(grid_var(points[0], size.x), grid_var(points[1], size.y), grid_var(points[2], size.z));
        let mut cross = DMat3::ZERO; // sum (by - mean_by)(r - mean_r)^T / n, with by = 0 off the moves
        for (at, b) in &moves {
            let dr = rest(*at) - mean_r;
            cross += DMat3::from_cols(*b * dr.x, *b * dr.y, *b * dr.z);
        }
        cross *= 1.0 / n; // the unmoved points add -mean_by (r - mean_r)^T, which sums to zero
        let a = DMat3::IDENTITY + DMat3::from_cols(cross.x_axis / var.x, cross.y_axis / var.y, cross.z_axis / var.z);
        let b = mean_r + mean_by - a * mean_r;
        let affine_inv = if a.determinant().abs() > 1e-9 {
            let ai = a.inverse();
            (ai, -(ai * b))
        } else {
            (DMat3::IDENTITY, DVec3::ZERO)
        };
        Self { min, size, points, moves, boundary_moved, affine_inv }
    }

    /// Whether `p` lies in the lattice box, grown by `eps` (world units).
    pub fn contains(&self, p: DVec3, eps: f64) -> bool {
        p.cmpge(self.min - eps).all() && p.cmple(self.min + self.size + eps).all()
    }

    /// The polynomial displacement and its Jacobian at any `p` (also outside the box: Newton's
    /// iterates may pass there).
    pub fn displacement(&self, p: DVec3) -> (DVec3, DMat3) {
        let uvw = (p - self.min) / self.size;
        let mut b = [[0.0f64; MAX_POINTS]; 3];
        let mut db = [[0.0f64; MAX_POINTS]; 3];
        for k in 0..3 {
            let n = self.points[k];
            let (bv, dv) = (&mut b[k][..n], &mut db[k][..n]);
            bernstein(uvw[k], bv, dv);
        }
        let mut disp = DVec3::ZERO;
        let mut grads = DMat3::ZERO; // column k: d disp / d p_k
        for (at, by) in &self.moves {
            let (bx, b_y, bz) = (b[0][at[0]], b[1][at[1]], b[2][at[2]]);
            disp += *by * (bx * b_y * bz);
            grads.x_axis += *by * (db[0][at[0]] * b_y * bz / self.size.x);
            grads.y_axis += *by * (bx * db[1][at[1]] * bz / self.size.y);
            grads.z_axis += *by * (bx * b_y * db[2][at[2]] / self.size.z);
        }
        (disp, grads)
    }

    pub fn forward(&self, p: DVec3) -> DVec3 {
        if self.moves.is_empty() || !self.contains(p, 0.0) {
            return p;
        }
        p + self.displacement(p).0
    }

    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        if self.moves.is_empty() || !self.contains(p, 0.0) {
            return DMat3::IDENTITY;
        }
        DMat3::IDENTITY + self.displacement(p).1
    }

    /// Damped Newton from `start` on the polynomial map, to `tol` (world units).
    fn newton(&self, q: DVec3, start: DVec3, tol: f64) -> Solve {
        let mut p = start;
        let (d, g) = self.displacement(p);
        let mut r = p + d - q;
        let mut j = DMat3::IDENTITY + g;
        let mut last = f64::INFINITY;
        let margin = 0.5 * self.size.max_element();
        for it in 1..=NEWTON_MAX_ITERATIONS {
            if j.determinant().abs() < 1e-12 {
                return Solve::Failed { iterations: it, last_step: last };
            }
            let step = j.inverse() * r;
            last = step.length();
            let mut scale = 1.0;
            let mut next = p - step;
            let (mut d, mut g) = self.displacement(next);
            let mut rn = next + d - q;
            for _ in 0..10 {
                if rn.length() < r.length() || last * scale <= tol {
                    break;
                }
                scale *= 0.5;
                next = p - step * scale;
                (d, g) = self.displacement(next);
                rn = next + d - q;
            }
            p = next;
            r = rn;
            j = DMat3::IDENTITY + g;
            if last * scale <= tol {
                return Solve::Converged { p, iterations: it, last_step: last * scale };
            }
            if !self.contains(p, margin) {
                return Solve::Outside;
            }
        }
        Solve::Failed { iterations: NEWTON_MAX_ITERATIONS, last_step: last }
    }

    /// The affine start for `q`.
    pub fn affine_start(&self, q: DVec3) -> DVec3 {
        self.affine_inv.0 * q + self.affine_inv.1
    }

    /// Solve `D(p) = q` from `hint` (or the affine start), retrying from the affine start. A point
    /// outside the box of a lattice whose boundary stays put is its own preimage (0 iterations).
    pub fn solve(&self, q: DVec3, hint: Option<DVec3>, tol: f64) -> Solve {
        if self.moves.is_empty() || (!self.boundary_moved && !self.contains(q, 0.0)) {
            return Solve::Converged { p: q, iterations: 0, last_step: 0.0 };
        }
        let eps = 1e-9 * self.size.max_element();
        let accept = |s: Solve| match s {
            Solve::Converged { p, .. } if !self.contains(p, eps) => Solve::Outside,
            s => s,
        };
        let first = accept(self.newton(q, hint.unwrap_or_else(|| self.affine_start(q)), tol));
        match (first, hint) {
            (Solve::Converged { .. }, _) | (_, None) => first,
            // the hint led astray: start again from the affine part (iterations of both count)
            (_, Some(_)) => match accept(self.newton(q, self.affine_start(q), tol)) {
                Solve::Converged { p, iterations, last_step } => Solve::Converged { p, iterations: iterations + iterations_of(first), last_step },
                Solve::Failed { iterations, last_step } => Solve::Failed { iterations: iterations + iterations_of(first), last_step },
                Solve::Outside => Solve::Outside,
            },
        }
    }
}

fn iterations_of(s: Solve) -> u32 {
    match s {
        Solve::Converged { iterations, .. } | Solve::Failed { iterations, .. } => iterations,
        Solve::Outside => 0,
    }
}

/// Variance of `n` points spaced uniformly over `size`: `size^2 (n + 1) / (12 (n - 1))`.
fn grid_var(n: usize, size: f64) -> f64 {
    let n = n as f64;
    size * size * (n + 1.0) / (12.0 * (n - 1.0))
}
