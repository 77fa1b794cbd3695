//! A [`Deformation`] compiled into maps ready to evaluate (f64): forward, Jacobian, backward.

use super::analytic::{Affine, Bend, Taper, Twist};
use super::lattice::{Lattice, Solve};
use super::spec::Deformation;
use glam::{DMat3, DVec3, Vec3};

/// A compiled deformation. Build with [`Map::compile`] from a spec whose
/// [`Deformation::problems`] are empty.
#[derive(Clone, Debug, PartialEq)]
pub enum Map {
    Affine(Affine),
    Twist(Twist),
    Bend(Bend),
    Taper(Taper),
    /// `slot`: the lattice's index among the lattices of the whole map (for Newton hints).
    Lattice { lattice: Box<Lattice>, slot: usize },
    Chain(Vec<Map>),
    /// The backward map of the inner one used as a forward map (tests: `Chain([D, Inverse(D)])`).
    Inverse(Box<Map>),
}

/// Why a backward map failed: a lattice solve that did not converge at the point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InversionFailure {
    /// The point being inverted (in the lattice's space).
    pub q: DVec3,
    pub iterations: u32,
    /// Length of the last Newton step, world units.
    pub last_step: f64,
}

/// Newton statistics over the lattice solves of a resampling.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NewtonStats {
    /// Solves inside a lattice box (points a lattice leaves alone are not counted).
    pub solves: u64,
    pub iterations: u64,
    pub max_iterations: u32,
    /// Longest last Newton step of a converged solve (world units).
    pub max_last_step: f64,
}

impl NewtonStats {
    pub fn merge(&mut self, o: &NewtonStats) {
        self.solves += o.solves;
        self.iterations += o.iterations;
        self.max_iterations = self.max_iterations.max(o.max_iterations);
        self.max_last_step = self.max_last_step.max(o.max_last_step);
    }
    pub fn mean_iterations(&self) -> f64 {
        self.iterations as f64 / self.solves.max(1) as f64
    }
}

/// Per-thread state of backward solves: a hint per lattice (the last preimage) and statistics.
#[derive(Clone, Debug, Default)]
pub struct Solver {
    pub hints: Vec<Option<DVec3>>,
    pub stats: NewtonStats,
    /// Newton tolerance, world units of the lattice's space.
    pub tol: f64,
}

impl Solver {
    pub fn new(tol: f64) -> Self {
        Self { hints: vec![], stats: NewtonStats::default(), tol }
    }
    /// Forget the hints (at the start of a row of vertices).
    pub fn reset_hints(&mut self) {
        self.hints.iter_mut().for_each(|h| *h = None);
    }
}

fn v64(p: [f32; 3]) -> DVec3 {
    Vec3::from(p).as_dvec3()
}

impl Map {
    /// Compile `spec`; pivots left out are `default_pivot`.
    pub fn compile(spec: &Deformation, default_pivot: Vec3) -> Map {
        let mut slots = 0;
        Self::compile_with(spec, default_pivot.as_dvec3(), &mut slots)
    }

    fn compile_with(spec: &Deformation, dp: DVec3, slots: &mut usize) -> Map {
        let pivot = |p: &Option<[f32; 3]>| p.map(v64).unwrap_or(dp);
        match spec {
            Deformation::Affine { matrix, translate, pivot: p } => {
                let m = DMat3::from_cols_array_2d(&matrix.map(|r| r.map(f64::from))).transpose();
                Map::Affine(Affine::new(m, v64(*translate), pivot(p)))
            }
            Deformation::Twist { axis, pivot: p, degrees_per_unit } => Map::Twist(Twist { a: v64(*axis).normalize(), c: pivot(p), k: f64::from(*degrees_per_unit).to_radians() }),
            Deformation::Bend { axis, toward, pivot: p, degrees, length } => Map::Bend(Bend::new(v64(*axis), v64(*toward), pivot(p), f64::from(*degrees), f64::from(*length))),
            Deformation::Taper { axis, pivot: p, rate } => Map::Taper(Taper { a: v64(*axis).normalize(), c: pivot(p), rate: f64::from(*rate) }),
            Deformation::Lattice { min, max, points, moves } => {
                let slot = *slots;
                *slots += 1;
                let l = Lattice::new(v64(*min), v64(*max), *points, moves.iter().map(|m| (m.at, v64(m.by))).collect());
                Map::Lattice { lattice: Box::new(l), slot }
            }
            Deformation::Chain(list) => Map::Chain(list.iter().map(|d| Self::compile_with(d, dp, slots)).collect()),
        }
    }

    /// `D(p)`.
    pub fn forward(&self, p: DVec3) -> DVec3 {
        match self {
            Map::Affine(m) => m.forward(p),
            Map::Twist(m) => m.forward(p),
            Map::Bend(m) => m.forward(p),
            Map::Taper(m) => m.forward(p),
            Map::Lattice { lattice, .. } => lattice.forward(p),
            Map::Chain(list) => list.iter().fold(p, |p, m| m.forward(p)),
            Map::Inverse(m) => m.backward(p, &mut Solver::new(1e-12)).ok().flatten().unwrap_or(DVec3::NAN),
        }
    }

    /// `J = dD/dp` at `p` (column `k` = `dD/dp_k`).
    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        match self {
            Map::Affine(m) => m.jacobian(p),
            Map::Twist(m) => m.jacobian(p),
            Map::Bend(m) => m.jacobian(p),
            Map::Taper(m) => m.jacobian(p),
            Map::Lattice { lattice, .. } => lattice.jacobian(p),
            Map::Chain(list) => {
                let mut j = DMat3::IDENTITY;
                let mut x = p;
                for m in list {
                    j = m.jacobian(x) * j;
                    x = m.forward(x);
                }
                j
            }
            Map::Inverse(m) => {
                let x = self.forward(p);
                m.jacobian(x).inverse()
            }
        }
    }

    /// The orientation measure the planner checks: `det J`, except that a taper reports
    /// `s |s|` (its `det J = s^2` is positive also where the cross-section has turned inside out
    /// through `s = 0`). Positive where the map is locally one to one and orientation keeping.
    pub fn orientation(&self, p: DVec3) -> f64 {
        match self {
            Map::Taper(t) => {
                let s = t.scale_at(p);
                s * s.abs()
            }
            Map::Bend(b) => b.det(p),
            Map::Twist(_) => 1.0,
            Map::Chain(list) => {
                let mut d = 1.0;
                let mut x = p;
                for m in list {
                    d *= m.orientation(x);
                    x = m.forward(x);
                }
                d
            }
            _ => self.jacobian(p).determinant(),
        }
    }

    /// `D^-1(q)`: `Ok(None)` where no point maps to `q` (beyond a taper's `s = 0`, outside the
    /// box of a lattice whose boundary moves); `Err` where a lattice solve does not converge.
    pub fn backward(&self, q: DVec3, solver: &mut Solver) -> Result<Option<DVec3>, InversionFailure> {
        Ok(Some(match self {
            Map::Affine(m) => m.backward(q),
            Map::Twist(m) => m.backward(q),
            Map::Bend(m) => m.backward(q),
            Map::Taper(m) => match m.backward(q) {
                Some(p) => p,
                None => return Ok(None),
            },
            Map::Lattice { lattice, slot } => {
                if solver.hints.len() <= *slot {
                    solver.hints.resize(slot + 1, None);
                }
                match lattice.solve(q, solver.hints[*slot], solver.tol) {
                    Solve::Converged { p, iterations, last_step } => {
                        if iterations > 0 {
                            let s = &mut solver.stats;
                            s.solves += 1;
                            s.iterations += u64::from(iterations);
                            s.max_iterations = s.max_iterations.max(iterations);
                            s.max_last_step = s.max_last_step.max(last_step);
                            solver.hints[*slot] = Some(p);
                        }
                        p
                    }
                    Solve::Outside if lattice.boundary_moved => {
                        solver.hints[*slot] = None;
                        return Ok(None);
                    }
                    Solve::Outside => return Err(InversionFailure { q, iterations: 0, last_step: f64::NAN }),
                    Solve::Failed { iterations, last_step } => return Err(InversionFailure { q, iterations, last_step }),
                }
            }
            Map::Chain(list) => {
                let mut x = q;
                for m in list.iter().rev() {
                    match m.backward(x, solver)? {
                        Some(p) => x = p,
                        None => return Ok(None),
                    }
                }
                x
            }
            Map::Inverse(m) => m.forward(q),
        }))
    }

    /// The lattices of the map (in slot order).
    pub fn lattices(&self) -> Vec<&Lattice> {
        match self {
            Map::Lattice { lattice, .. } => vec![lattice],
            Map::Chain(list) => list.iter().flat_map(Map::lattices).collect(),
            Map::Inverse(m) => m.lattices(),
            _ => vec![],
        }
    }
}
