// Mirrors src/render/march.rs: samples at t_k = t_enter + (k + jitter) dt for t_k < t_exit; a sample
// in an empty coarse block or cell jumps to the first index past that block's / cell's exit (the CPU
// leaves a whole empty cube at once, by the cell's free distance: the same samples are kept).
// Reads `P`, `occ_fine` and `occ_coarse` (one u32 per cell / block, 0 = empty).

struct March {
    t0: f32,
    t1: f32,
    k: u32,
    jitter: f32,
    emitted: u32,
    done: bool,
    // the current sample (after march_next returned true)
    t: f32,
    p_grid: vec3<f32>,
}

fn march_start(o: vec3<f32>, d: vec3<f32>, jitter: f32) -> March {
    let hit = ray_box_interval(o, d, P.box_min.xyz, P.box_max.xyz, 0.0);
    return March(hit.x, hit.y, 0u, jitter, 0u, hit.z == 0.0, 0.0, vec3<f32>(0.0));
}

// Integer cell coordinates of a world point at a level with n cells per axis and `scale` cells per
// world unit (clamped).
fn cell_coords(p: vec3<f32>, scale: vec3<f32>, n: u32) -> vec3<u32> {
    let g = (p - P.box_min.xyz) * scale;
    let m = f32(n - 1u);
    return vec3<u32>(clamp(g, vec3<f32>(0.0), vec3<f32>(m)));
}

// Distance along the ray to the exit of the axis-aligned cell [lo, lo + size].
fn cell_exit(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, lo: vec3<f32>, size: vec3<f32>) -> f32 {
    let hi = lo + size;
    var te = 3.4028235e38;
    for (var a = 0u; a < 3u; a++) {
        if (d[a] != 0.0) {
            let plane = select(lo[a], hi[a], d[a] > 0.0);
            te = min(te, (plane - o[a]) * inv_d[a]);
        }
    }
    return te;
}

// Advance to the next sample in an occupied cell; false (and done) when the ray has left the box
// or reached P.max_samples.
fn march_next(st: ptr<function, March>, o: vec3<f32>, d: vec3<f32>) -> bool {
    if ((*st).done) {
        return false;
    }
    let inv_d = vec3<f32>(1.0) / d;
    let cell_size = P.box_size.xyz / f32(P.occ_cells);
    let block_size = cell_size * f32(OCC_COARSE);
    loop {
        if ((*st).emitted >= P.max_samples) {
            (*st).done = true;
            return false;
        }
        let t = (*st).t0 + (f32((*st).k) + (*st).jitter) * P.dt;
        if (t >= (*st).t1) {
            (*st).done = true;
            return false;
        }
        let p = o + d * t;
        // the block is the cell's (not classified from p on its own), so a sample is kept exactly
        // when its cell is occupied, as on the CPU
        let c = cell_coords(p, P.occ_scale_fine.xyz, P.occ_cells);
        let cb = c / OCC_COARSE;
        var skip = false;
        var te = 0.0;
        if (occ_coarse[(cb.z * P.occ_coarse + cb.y) * P.occ_coarse + cb.x] == 0u) {
            skip = true;
            te = cell_exit(o, d, inv_d, P.box_min.xyz + vec3<f32>(cb) * block_size, block_size);
        } else {
            if (occ_fine[(c.z * P.occ_cells + c.y) * P.occ_cells + c.x] == 0u) {
                skip = true;
                te = cell_exit(o, d, inv_d, P.box_min.xyz + vec3<f32>(c) * cell_size, cell_size);
            }
        }
        if (skip) {
            let next = ceil((te - (*st).t0) / P.dt - (*st).jitter);
            if (next > f32((*st).k) && next < 4.0e9) {
                (*st).k = u32(next);
            } else {
                (*st).k += 1u;
            }
            continue;
        }
        (*st).t = t;
        (*st).p_grid = (p - P.box_min.xyz) * P.grid_per_world.xyz;
        (*st).emitted += 1u;
        (*st).k += 1u;
        return true;
    }
    return false;
}
