//! Rendering on wgpu: a scene (renderer weights, volume, occupancy) uploaded once, then one kernel
//! dispatch per frame (`shaders/render.wgsl`: march, gather, MLP, composite, one invocation per
//! pixel). Rays are generated on the host exactly as the CPU renderer does.

use super::context::{groups, GpuContext, GpuError};
use super::layout::{GpuParams, GpuRay};
use super::shaders::{Kernel, WG};
use crate::camera::{Camera, Ray};
use crate::dataset::Aabb;
use crate::render::{RenderOptions, RenderOutputs};
use crate::renderer::Renderer;
use crate::volume::{DenseVolume, Occupancy, VolumeSpace};

pub use super::layout::OCC_COARSE;

/// Occupancy on the device: one u32 per fine cell and per coarse block of [`OCC_COARSE`]^3 cells
/// (occupied if any of its cells is, [`Occupancy::blocks_occupied`]; the CPU march uses free
/// distances over cells and its own blocks instead).
pub struct GpuOccupancy {
    pub cells: usize,
    pub coarse_cells: usize,
    pub fine: wgpu::Buffer,
    pub coarse: wgpu::Buffer,
}

impl GpuOccupancy {
    pub fn upload(ctx: &GpuContext, occ: &Occupancy) -> Self {
        let fine: Vec<u32> = occ.occupied.iter().map(|&o| o as u32).collect();
        let (c, cc) = (occ.cells, occ.cells.div_ceil(OCC_COARSE));
        let coarse: Vec<u32> = occ.blocks_occupied(OCC_COARSE).iter().map(|&o| o as u32).collect();
        Self { cells: c, coarse_cells: cc, fine: ctx.buffer_init("occupancy", &fine), coarse: ctx.buffer_init("occupancy coarse", &coarse) }
    }
}

/// A renderer's parameters and a volume with its occupancy, resident on the device.
pub struct GpuScene {
    pub res: usize,
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    pub view_dependent: bool,
    pub weights: wgpu::Buffer,
    pub volume: wgpu::Buffer,
    /// View frames per vertex (`DenseVolume::frames`), when the volume has them.
    pub frames: Option<wgpu::Buffer>,
    pub occupancy: GpuOccupancy,
}

impl GpuScene {
    pub fn upload(ctx: &GpuContext, renderer: &Renderer, volume: &DenseVolume, occ: &Occupancy) -> Result<Self, GpuError> {
        let bytes = (volume.data.len() * 4) as u64;
        if bytes > ctx.max_binding {
            return Err(GpuError::TooLarge { what: format!("volume {}^3", volume.res), bytes, limit: ctx.max_binding });
        }
        if let Some(f) = &volume.frames {
            let bytes = (f.len() * 16) as u64;
            if bytes > ctx.max_binding {
                return Err(GpuError::TooLarge { what: format!("view frames of a {}^3 volume", volume.res), bytes, limit: ctx.max_binding });
            }
        }
        Ok(Self {
            res: volume.res,
            scene_box: volume.scene_box,
            space: volume.space,
            view_dependent: renderer.spec.view_dependent,
            weights: ctx.buffer_init("renderer", &renderer.params),
            volume: ctx.buffer_init("volume", &volume.data),
            frames: volume.frames.as_ref().map(|f| ctx.buffer_init("view frames", f)),
            occupancy: GpuOccupancy::upload(ctx, occ),
        })
    }
}

/// What the march kernels read of a scene, wherever its buffers live (a [`GpuScene`] or a scene
/// being trained).
#[derive(Clone, Copy)]
pub struct SceneRefs<'a> {
    pub res: usize,
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    pub view_dependent: bool,
    pub weights: &'a wgpu::Buffer,
    pub volume: &'a wgpu::Buffer,
    pub frames: Option<&'a wgpu::Buffer>,
    pub occupancy: &'a GpuOccupancy,
}

impl GpuScene {
    pub fn refs(&self) -> SceneRefs<'_> {
        SceneRefs { res: self.res, scene_box: self.scene_box, space: self.space, view_dependent: self.view_dependent, weights: &self.weights, volume: &self.volume, frames: self.frames.as_ref(), occupancy: &self.occupancy }
    }
}

/// The uniform block for marching `scene` as `opts` say (the step, the per-ray cap, and for a
/// contracted volume the sky sample and the shell's radius cap), as [`RenderOptions::marcher`]
/// sets up the CPU march.
pub fn march_params(scene: SceneRefs<'_>, opts: &RenderOptions) -> GpuParams {
    let (scene_box, res) = (scene.scene_box, scene.res);
    let size = scene_box.size();
    let gpw = glam::Vec3::splat((res - 1) as f32) / size;
    let voxel = size.min_element() / (res - 1) as f32;
    let mut p = GpuParams {
        box_min: scene_box.min.extend(0.0).to_array(),
        box_max: scene_box.max.extend(0.0).to_array(),
        box_size: size.extend(0.0).to_array(),
        grid_per_world: gpw.extend(0.0).to_array(),
        occ_scale_fine: crate::volume::occupancy_cell_scale(scene_box, scene.occupancy.cells).extend(0.0).to_array(),
        res: res as u32,
        occ_cells: scene.occupancy.cells as u32,
        occ_coarse: scene.occupancy.coarse_cells as u32,
        max_samples: opts.max_samples_per_ray.min(u32::MAX as usize) as u32,
        view_dependent: scene.view_dependent as u32,
        dt: opts.step_per_voxel * voxel,
        frames: scene.frames.is_some() as u32,
        ..Default::default()
    };
    // a bounded volume leaves the contraction's fields zero
    if let Some(c) = scene.space.contraction(scene_box) {
        p.inner_min = c.inner_min.extend(c.shell).to_array();
        p.inner_max = c.inner_max.extend(crate::render::march::far_shell_radius(gpw, &c)).to_array();
        p.contracted = 1;
        p.sky = opts.sky as u32;
        p.within = opts.within;
    }
    p
}

/// A host ray in the device layout.
pub fn gpu_ray(ray: &Ray, jitter: f32, bg: [f32; 3]) -> GpuRay {
    GpuRay { origin: ray.origin.extend(jitter).to_array(), dir: ray.dir.extend(ray.z_per_t).to_array(), bg: [bg[0], bg[1], bg[2], 0.0] }
}

/// Per-ray results of the render kernel.
pub struct RayResults {
    /// `(rgb, opacity)` and `(sum w t, live samples, T_n, 0)` per ray.
    pub out: Vec<[f32; 4]>,
}

/// Render arbitrary rays (with their jitter and background) through `scene`.
pub fn render_rays(ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay], opts: &RenderOptions) -> Result<RayResults, GpuError> {
    render_rays_refs(ctx, scene.refs(), rays, opts)
}

/// [`render_rays`] for any [`SceneRefs`].
pub fn render_rays_refs(ctx: &GpuContext, scene: SceneRefs<'_>, rays: &[GpuRay], opts: &RenderOptions) -> Result<RayResults, GpuError> {
    let occ = scene.occupancy;
    let mut p = march_params(scene, opts);
    p.n_rays = rays.len() as u32;
    let rbuf = ctx.buffer_init("rays", rays);
    let placeholder;
    let frames = match scene.frames {
        Some(f) => f,
        None => {
            placeholder = ctx.buffer_init("view frames (none)", &[crate::math::frame::IDENTITY_FRAME]);
            &placeholder
        }
    };
    let obuf = ctx.buffer_zeroed("render out", (rays.len() * 32) as u64)?;
    let mut enc = ctx.encoder();
    ctx.dispatch(&mut enc, Kernel::Render, &p, &[(1, scene.weights), (2, scene.volume), (3, &occ.fine), (4, &occ.coarse), (5, &rbuf), (6, &obuf), (7, frames)], groups(rays.len(), WG));
    ctx.submit(enc);
    let out = ctx.read::<[f32; 4]>(&obuf, rays.len() * 2)?;
    if let Some(i) = out.chunks(2).position(|p| p[1][3] != 0.0) {
        return Err(GpuError::LoopCut(format!("render: ray {i} after {} samples", out[2 * i + 1][1])));
    }
    Ok(RayResults { out })
}

/// Render one camera view (pixel centres, black background: colour premultiplied by opacity), as
/// [`crate::render::render_image`] does on the CPU.
pub fn render_image(ctx: &GpuContext, scene: &GpuScene, camera: &Camera, opts: &RenderOptions) -> Result<RenderOutputs, GpuError> {
    render_image_refs(ctx, scene.refs(), camera, opts)
}

/// [`render_image`] for any [`SceneRefs`] (`opts.spp` rays per pixel, box filtered on the host
/// as the CPU does).
pub fn render_image_refs(ctx: &GpuContext, scene: SceneRefs<'_>, camera: &Camera, opts: &RenderOptions) -> Result<RenderOutputs, GpuError> {
    let k = camera.intrinsics;
    let n = k.width * k.height;
    let spp = opts.spp.max(1);
    let mut rays = Vec::with_capacity(n * spp);
    let mut z_per_t = Vec::with_capacity(n * spp);
    for px in 0..n {
        for ray in crate::render::image::pixel_rays(camera, px % k.width, px / k.width, spp) {
            rays.push(gpu_ray(&ray, 0.5, [0.0; 3]));
            z_per_t.push(ray.z_per_t);
        }
    }
    // bound one dispatch's output and ray buffers by the binding limit
    let per = ((ctx.max_binding / 48) as usize).max(1);
    let (mut rgb, mut opacity, mut depth) = (Vec::with_capacity(n * spp), Vec::with_capacity(n * spp), Vec::with_capacity(n * spp));
    let mut samples = 0;
    for chunk in rays.chunks(per) {
        let r = render_rays_refs(ctx, scene, chunk, opts)?;
        for pair in r.out.chunks(2) {
            let (a, b) = (pair[0], pair[1]);
            rgb.push([a[0], a[1], a[2]]);
            opacity.push(a[3]);
            depth.push(b[0]);
            samples += b[1] as usize;
        }
    }
    let (premultiplied, opacity, z) = crate::render::image::pixels_from_rays(rgb, opacity, &depth, &z_per_t, spp);
    Ok(RenderOutputs { width: k.width, height: k.height, premultiplied, opacity, z, samples })
}
