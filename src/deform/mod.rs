//! Deformations: non-rigid maps of 3-D space used by edits (`Insert`, `Copy`, `Move` placements
//! and the `Deform` operation) and by scene files (exact ground truth of deformed objects).
//!
//! - [`spec`]: the RON types users write and the checks of their numbers.
//! - [`analytic`]: Affine, Twist, Bend (Barr), Taper in closed form: forward, Jacobian, backward.
//! - [`lattice`]: Bézier free-form deformation and its Newton inversion.
//! - [`map`]: a spec compiled into one evaluable map (chains composed in order).
//! - [`check`]: the Jacobian sampled over a region (folding, degenerate, image bounds).
//!
//! Resampling is destination driven: each destination vertex asks `D^-1` where it comes from.
//! Density is **kept**: a deformed feature renders with the density it had, so an opaque surface
//! stays opaque; a semi-transparent medium's optical depth along a direction scales with the
//! stretch along it (see the README's Deformations section for the measurement).

pub mod analytic;
pub mod check;
pub mod lattice;
pub mod map;
pub mod spec;

pub use check::{jacobian_problem, sample_jacobian, JacobianSummary, DET_FLOOR};
pub use map::{InversionFailure, Map, NewtonStats, Solver};
pub use spec::{ControlMove, Deformation};

#[cfg(test)]
mod tests;
