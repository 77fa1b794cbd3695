//! Training: losses and Adam, coarse-to-fine stages, several scenes sharing one renderer, and fitting
//! a new volume against a frozen renderer. All of it runs through [`trainer::train`].

pub mod adam;
pub mod backend;
pub mod checkpoint;
pub mod clock;
pub mod config;
pub mod ema;
pub mod evaluation;
pub mod hash_step;
pub mod nerf_step;
pub mod outputs;
pub mod progress;
pub mod refine;
pub mod scene;
pub mod schedule;
pub mod step;
pub mod trainer;

pub use config::{Stage, TrainConfig, Until};
pub use trainer::{train, Budget, RendererSource, TrainJob, TrainSummary};
