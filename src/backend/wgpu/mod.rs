//! The wgpu backend: the kernels of `shaders/` (WGSL compute), run through wgpu on Vulkan, Metal or
//! DX12 adapters, and tested against the CPU reference. See `shaders/README.md` for how modules are
//! composed and the README's "Backends" section for what runs here.

pub mod context;
pub mod layout;
pub mod render;
pub mod shaders;
pub mod train;

pub use context::{list_adapters, test_context, test_context_cas, AdapterPick, AdapterSummary, GpuContext, GpuError};
