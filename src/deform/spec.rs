//! Deformations as users write them in RON (edit scripts and scene files), and the checks of their
//! numbers. Every position is in world units of the space the deformation acts in; axes need not be
//! unit length. A `pivot` left out means the centre of what is deformed (an edit's region bounds, a
//! scene object's origin).
//!
//! ```ron
//! Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 150.0)
//! Bend(axis: (0.0, 0.0, 1.0), toward: (1.0, 0.0, 0.0), pivot: (0.0, 0.0, -0.25), degrees: 60.0, length: 0.5)
//! Taper(axis: (0.0, 0.0, 1.0), rate: -0.8)
//! Affine(matrix: ((1.5, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
//! Lattice(min: (-0.2, -0.2, -0.4), max: (0.2, 0.2, 0.4), points: (4, 4, 5),
//!         moves: [(at: (1, 1, 2), by: (0.08, 0.0, 0.0)), (at: (2, 1, 2), by: (0.08, 0.0, 0.0))])
//! Chain([Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 90.0), Affine(matrix: ((1.2, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))])
//! ```

use crate::math::bernstein::MAX_POINTS;
use serde::{Deserialize, Serialize};

/// A deformation `p -> D(p)` of 3-D space (the forward map, from the undeformed to the deformed
/// shape). Formulas in [`super::analytic`] and [`super::lattice`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Deformation {
    /// `D(p) = c + M (p - c) + translate`: any invertible 3x3 `matrix` (rows), so non-uniform scale
    /// and shear.
    Affine {
        matrix: [[f32; 3]; 3],
        #[serde(default)]
        translate: [f32; 3],
        #[serde(default)]
        pivot: Option<[f32; 3]>,
    },
    /// Rotation about the line through `pivot` along `axis` by `degrees_per_unit * t`, `t` the
    /// signed distance along the axis from the pivot (right-handed).
    Twist {
        axis: [f32; 3],
        #[serde(default)]
        pivot: Option<[f32; 3]>,
        degrees_per_unit: f32,
    },
    /// Barr's bend: the span `0 <= t <= length` along `axis` from `pivot` is bent by `degrees` in
    /// total towards `toward` (made perpendicular to the axis) onto a circular arc; points before the
    /// span stay put, points after it follow rigidly along the end tangent. Continuous (and C1).
    Bend {
        axis: [f32; 3],
        toward: [f32; 3],
        #[serde(default)]
        pivot: Option<[f32; 3]>,
        degrees: f32,
        length: f32,
    },
    /// The cross-section perpendicular to `axis` is scaled about the axis line by
    /// `s(t) = 1 + rate * t`, `t` the signed distance along the axis from the pivot.
    Taper {
        axis: [f32; 3],
        #[serde(default)]
        pivot: Option<[f32; 3]>,
        rate: f32,
    },
    /// Bézier free-form deformation (Sederberg & Parry 1986) over a `points.0 x points.1 x points.2`
    /// control lattice spanning the box `min..max` (at rest: a uniform grid). `moves` displaces
    /// control points (index `(i, j, k)`, `i` along x). Inside the box
    /// `D(p) = p + sum_ijk B_i(u) B_j(v) B_k(w) by_ijk`, `(u, v, w) = (p - min) / (max - min)`,
    /// `B` the Bernstein polynomials of degree `points - 1`; outside the box `D(p) = p`, which is
    /// continuous where the lattice's boundary control points stay at rest.
    Lattice {
        min: [f32; 3],
        max: [f32; 3],
        points: [usize; 3],
        #[serde(default)]
        moves: Vec<ControlMove>,
    },
    /// The deformations applied in order (the first one first).
    Chain(Vec<Deformation>),
}

/// One displaced control point of a [`Deformation::Lattice`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlMove {
    /// Control-point index per axis, `0..points`.
    pub at: [usize; 3],
    /// Displacement from the rest position (world units).
    pub by: [f32; 3],
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn axis_problem(name: &str, a: [f32; 3]) -> Option<String> {
    if !finite(&a) {
        return Some(format!("{name} {a:?} is not finite"));
    }
    (glam::Vec3::from(a).length() < 1e-6).then(|| format!("{name} {a:?} has zero length"))
}

impl Deformation {
    pub fn kind(&self) -> &'static str {
        match self {
            Deformation::Affine { .. } => "Affine",
            Deformation::Twist { .. } => "Twist",
            Deformation::Bend { .. } => "Bend",
            Deformation::Taper { .. } => "Taper",
            Deformation::Lattice { .. } => "Lattice",
            Deformation::Chain(_) => "Chain",
        }
    }

    /// Problems with the numbers (each prefixed with `at`, the field path); the Jacobian checks over
    /// a region are [`super::check`].
    pub fn problems(&self, at: &str, out: &mut Vec<String>) {
        let at = format!("{at} ({})", self.kind());
        let pivot_ok = |p: &Option<[f32; 3]>, out: &mut Vec<String>| {
            if let Some(p) = p {
                if !finite(p) {
                    out.push(format!("{at}: pivot {p:?} is not finite"));
                }
            }
        };
        match self {
            Deformation::Affine { matrix, translate, pivot } => {
                pivot_ok(pivot, out);
                if !finite(matrix.as_flattened()) || !finite(translate) {
                    out.push(format!("{at}: matrix and translate must be finite"));
                } else {
                    let m = glam::DMat3::from_cols_array_2d(&matrix.map(|r| r.map(f64::from))).transpose();
                    let det = m.determinant();
                    if det.abs() < 1e-6 {
                        out.push(format!("{at}: matrix is singular (det {det:.3e}): expected an invertible 3x3 matrix"));
                    } else if det < 0.0 {
                        out.push(format!("{at}: matrix mirrors space (det {det:.3}): a deformation must keep orientation (det > 0)"));
                    }
                }
            }
            Deformation::Twist { axis, pivot, degrees_per_unit } => {
                pivot_ok(pivot, out);
                out.extend(axis_problem("axis", *axis).map(|p| format!("{at}: {p}")));
                if !degrees_per_unit.is_finite() {
                    out.push(format!("{at}: degrees_per_unit {degrees_per_unit} is not finite"));
                }
            }
            Deformation::Bend { axis, toward, pivot, degrees, length } => {
                pivot_ok(pivot, out);
                out.extend(axis_problem("axis", *axis).map(|p| format!("{at}: {p}")));
                out.extend(axis_problem("toward", *toward).map(|p| format!("{at}: {p}")));
                if axis_problem("axis", *axis).is_none() && axis_problem("toward", *toward).is_none() {
                    let (a, d) = (glam::Vec3::from(*axis).normalize(), glam::Vec3::from(*toward).normalize());
                    if a.cross(d).length() < 1e-3 {
                        out.push(format!("{at}: toward {toward:?} is parallel to the axis {axis:?}: it must have a component perpendicular to it"));
                    }
                }
                if !(degrees.is_finite() && degrees.abs() < 180.0) {
                    out.push(format!("{at}: degrees {degrees} out of range: expected |degrees| < 180"));
                }
                if !(length.is_finite() && *length > 0.0) {
                    out.push(format!("{at}: length {length} must be positive and finite"));
                }
            }
            Deformation::Taper { axis, pivot, rate } => {
                pivot_ok(pivot, out);
                out.extend(axis_problem("axis", *axis).map(|p| format!("{at}: {p}")));
                if !rate.is_finite() {
                    out.push(format!("{at}: rate {rate} is not finite"));
                }
            }
            Deformation::Lattice { min, max, points, moves } => {
                if !(finite(min) && finite(max) && (0..3).all(|k| min[k] < max[k])) {
                    out.push(format!("{at}: the lattice box needs finite min < max on every axis, got min {min:?} max {max:?}"));
                }
                if points.iter().any(|&n| !(2..=MAX_POINTS).contains(&n)) {
                    out.push(format!("{at}: points {points:?}: expected 2..={MAX_POINTS} control points per axis"));
                    return;
                }
                let mut seen = std::collections::BTreeSet::new();
                for (i, m) in moves.iter().enumerate() {
                    if (0..3).any(|k| m.at[k] >= points[k]) {
                        out.push(format!("{at}.moves[{i}]: control point {:?} outside the lattice of {points:?} points (indices start at 0)", m.at));
                    }
                    if !finite(&m.by) {
                        out.push(format!("{at}.moves[{i}]: by {:?} is not finite", m.by));
                    }
                    if !seen.insert(m.at) {
                        out.push(format!("{at}.moves[{i}]: control point {:?} is moved twice", m.at));
                    }
                }
            }
            Deformation::Chain(list) => {
                if list.is_empty() {
                    out.push(format!("{at}: an empty chain: list at least one deformation"));
                }
                for (i, d) in list.iter().enumerate() {
                    d.problems(&format!("{at}[{i}]"), out);
                }
            }
        }
    }
}
