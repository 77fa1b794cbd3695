//! The edit language: RON scripts that insert, copy, move, remove and crop regions of feature
//! volumes that share one renderer.
//!
//! `script` (the AST users write) -> `plan` (every path resolved, inputs loaded, all problems
//! collected before any work) -> `run` (operations in memory, then atomic writes and renders).
//! `apply` holds the destination-driven resampling (similarities, and deformations through their
//! backward maps, [`crate::deform`]) and blend modes, `region` the regions, `transform` the
//! placements; clearing writes the renderer's canonical empty feature
//! (`renderer::empty`).

pub mod apply;
pub mod instances;
pub mod locate;
pub mod plan;
pub mod region;
pub mod run;
pub mod script;
pub mod transform;

pub use apply::Blend;
pub use crate::renderer::empty::{empty_feature, EmptyFeature, EMPTY_DENSITY_MAX};
pub use plan::{parse_script, plan, plan_file, EditError, Plan};
pub use region::Region;
pub use run::{execute, EditReport};
pub use script::{EditScript, Input, Operation};
pub use transform::{Rotation, Similarity, Transform};

#[cfg(test)]
mod tests;
