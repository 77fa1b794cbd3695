//! Backends behind one narrow boundary: [`Backend`] is a closed enum (CPU, the reference; wgpu,
//! compute shaders on any GPU vendor), chosen once from [`BackendChoice`] (`--backend cpu|wgpu|auto`).
//! `auto` takes a hardware GPU adapter when there is one and the CPU otherwise; a software adapter
//! (llvmpipe) is used only when asked for with `wgpu` (tests, CI).
//!
//! The operations a backend provides are the methods of [`SceneRenderer`] here and the training
//! step of `train::trainer` (which dispatches on the same enum).

pub mod cpu;
pub mod wgpu;

use crate::camera::Camera;
use crate::render::{RenderOptions, RenderOutputs};
use crate::renderer::mlp::Weights;
use crate::renderer::Renderer;
use crate::volume::{GridView, Occupancy};
use std::sync::Arc;

/// What the user asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// The CPU reference.
    #[default]
    Cpu,
    /// wgpu: a hardware GPU if any, else a software adapter (llvmpipe); an error when none exists.
    Wgpu,
    /// A hardware GPU through wgpu if one exists, else the CPU.
    Auto,
}

/// A resolved backend.
#[derive(Clone, Debug)]
pub enum Backend {
    Cpu,
    Wgpu(Arc<wgpu::GpuContext>),
}

impl Backend {
    /// Resolve a choice (opens the device for wgpu).
    pub fn select(choice: BackendChoice) -> Result<Self, wgpu::GpuError> {
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Wgpu => Ok(Backend::Wgpu(Arc::new(wgpu::GpuContext::new(wgpu::AdapterPick::Any)?))),
            BackendChoice::Auto => match wgpu::GpuContext::new(wgpu::AdapterPick::Hardware) {
                Ok(c) => Ok(Backend::Wgpu(Arc::new(c))),
                Err(_) => Ok(Backend::Cpu),
            },
        }
    }

    /// One line naming the backend (and adapter).
    pub fn describe(&self) -> String {
        match self {
            Backend::Cpu => cpu::describe(),
            Backend::Wgpu(c) => format!("wgpu: {}", c.adapter),
        }
    }

    pub fn is_gpu(&self) -> bool {
        matches!(self, Backend::Wgpu(_))
    }

    /// Prepare a scene for rendering (uploads it on wgpu).
    pub fn scene<'a>(&self, renderer: &'a Renderer, weights: &'a Weights<f32>, volume: GridView<'a, f32>, occupancy: &'a Occupancy) -> Result<SceneRenderer<'a>, wgpu::GpuError> {
        Ok(match self {
            Backend::Cpu => SceneRenderer::Cpu { weights, volume, occupancy },
            // the device renders the dense layout (a sparse volume is densified for the upload)
            Backend::Wgpu(c) => SceneRenderer::Wgpu { ctx: c.clone(), scene: Box::new(wgpu::render::GpuScene::upload(c, renderer, &volume.to_dense(), occupancy)?) },
        })
    }
}

/// A scene ready to render on one backend.
pub enum SceneRenderer<'a> {
    Cpu { weights: &'a Weights<f32>, volume: GridView<'a, f32>, occupancy: &'a Occupancy },
    Wgpu { ctx: Arc<wgpu::GpuContext>, scene: Box<wgpu::render::GpuScene> },
}

impl SceneRenderer<'_> {
    /// Render one view (colour on black, premultiplied; opacity; z-depth).
    pub fn render(&self, camera: &Camera, opts: &RenderOptions) -> Result<RenderOutputs, wgpu::GpuError> {
        match self {
            SceneRenderer::Cpu { weights, volume, occupancy } => Ok(crate::render::render_image(camera, weights, volume, occupancy, opts)),
            SceneRenderer::Wgpu { ctx, scene } => wgpu::render::render_image(ctx, scene, camera, opts),
        }
    }
}
