//! Surfaces out of volumes: marching cubes on the renderer's density ([`marching`], tables in
//! [`tables`]), coloured by the renderer ([`extract`]), written as PLY / OBJ / glTF binary
//! ([`write`]), and measured against exact surfaces ([`chamfer`]).

pub mod chamfer;
pub mod extract;
pub mod marching;
pub mod snap;
pub mod tables;
pub mod visibility;
pub mod write;

pub use extract::{extract_mesh, Level, Mesh, MeshOptions, MeshReport, SeenBy, SeenDepth, SurfaceAt, DEFAULT_OPACITY, DEFAULT_RAY_OPACITY, DEFAULT_SEEN_OPACITY, DEFAULT_SEEN_TOLERANCE};
pub use marching::{marching_cubes, ScalarGrid, Surface};
pub use write::{write_mesh, write_points, MeshFormat};
