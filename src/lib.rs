//! # cnerf — Control-NeRF scene editing
//!
//! Every scene is a **feature volume** ([`volume`]): a dense grid of `F` floats per vertex over the
//! scene box, read trilinearly. One small **renderer** MLP ([`renderer`]) is shared by all scenes and
//! maps a feature (plus the view direction) to density and colour. [`render`] marches rays through a
//! volume and composites; [`train`] fits volumes and the renderer coarse to fine, several scenes at
//! once, or a new volume against a frozen renderer. [`math`] is the single definition of the numerics
//! that every kernel mirrors. Data comes in through [`dataset`] (NeRF-synthetic and instant-ngp
//! `transforms.json`) and [`scene`] (exact procedural ground truth); [`metrics`] reports PSNR / SSIM
//! and error against run time; [`mesh`] exports surfaces; [`viewer`] serves the live view; [`cli`] is the command line.

// Two lints this codebase declines on purpose: `!(x > 0.0)` is how a check rejects NaN along with
// the out-of-range values (`x <= 0.0` would let NaN through), and numeric kernels index several
// arrays by one loop variable (`for k in 0..3 { rgb[k] = .. bg[k] .. }`), which reads as the formula.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod backend;
pub mod camera;
pub mod dataset;
pub mod deform;
pub mod edit;
pub mod fuzz;
pub mod cli;
pub mod io;
pub mod math;
pub mod mesh;
pub mod metrics;
pub mod prefetch;
pub mod render;
pub mod renderer;
pub mod scene;
pub mod train;
pub mod viewer;
pub mod volume;
