// The one uniform block every kernel reads (mirror: `GpuParams` in src/backend/wgpu/layout.rs; the
// byte layout is checked against naga's in a test). Fields a kernel does not use are ignored.
struct Params {
    box_min: vec4<f32>,
    box_max: vec4<f32>,
    box_size: vec4<f32>,
    grid_per_world: vec4<f32>,
    // occupancy cells per world unit (mirror: `Occupancy::cell_scale`); a block is a cell / OCC_COARSE
    occ_scale_fine: vec4<f32>,
    res: u32,
    occ_cells: u32,
    occ_coarse: u32,
    new_res: u32,
    n_rays: u32,
    n_items: u32,
    max_samples: u32,
    view_dependent: u32,
    dt: f32,
    loss_kind: u32,
    inv_rays: f32,
    upsample_scale: f32,
    row_width: u32,
    sparse: u32,
    n_tiles: u32,
    tile: u32,
    lr_c1: f32,
    c2: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    ray_base: u32,
    accumulate: u32,
    blend: u32,
    // contracted volumes (mirror: `Contraction`): the inner box, w = shell thickness k / the far
    // shell's normalised contracted radius; `contracted` 0 for a bounded volume
    inner_min: vec4<f32>,
    inner_max: vec4<f32>,
    contracted: u32,
    // end each contracted ray with the sky sample (RenderOptions::sky)
    sky: u32,
    // leave out shell samples beyond this normalised radius (RenderOptions::within)
    within: f32,
    // training: the shell penalty's weight per shell sample, already over the batch's rays
    shell_penalty: f32,
    // training: 1 when each ray carries its image's colour correction (targets, 4 vec4s per ray) and
    // composite_loss writes its gradient (ray_out, after the per-ray pairs)
    colour: u32,
    // training: the distortion loss's weight over the batch's rays (0: off), and its units: path
    // length per grid unit (1 / (R - 1)) and each sample's span (the step over R - 1)
    distortion: f32,
    dist_s_per_grid: f32,
    dist_ds: f32,
    // renders: 1 when the volume carries view frames (binding `frames`; mirror: GridView::frames)
    frames: u32,
    // training: the opacity term's weight v of v (a - a_gt)^2 (TrainBackground::Expected; 0: off),
    // a_gt in each target's w
    opacity_weight: f32,
    // training: the shell penalty's sky gate f + (1 - f) T_sky^p, T_sky the transmittance in front of
    // the ray's sky sample (0 when it ends before it): the power p (0: no gate) and the floor f
    shell_sky_power: f32,
    shell_sky_floor: f32,
    // training: 1 when the distortion loss takes the sky sample into its pair sums (no span of its own)
    dist_sky: u32,
    pad1: u32,
    pad2: u32,
    pad3: u32,
}

// A ray as the host uploads it: origin.w = jitter in [0, 1), dir.w = camera z per unit t, bg.xyz =
// background colour (mirror: `GpuRay`).
struct Ray {
    origin: vec4<f32>,
    dir: vec4<f32>,
    bg: vec4<f32>,
}

// Linear invocation index of a 1-D dispatch folded into x and y (x at most 65535 workgroups).
fn linear_id(wid: vec3<u32>, nwg: vec3<u32>, lid: u32, wg: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * wg + lid;
}
