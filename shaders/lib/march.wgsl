// Mirrors src/render/march.rs: samples at t_k = t_enter + (k + jitter) dt for t_k < t_exit; a sample
// in an empty coarse block or cell jumps to the first index past that block's / cell's exit (the CPU
// leaves a whole empty cube at once, by the cell's free distance: the same samples are kept).
// A contracted volume (P.contracted = 1) is marched as Marcher::march_contracted does: the shell from
// where the ray enters the far box to the inner box (steps of dt in contracted length), the inner box
// as above, the shell out to the far box, then one sky sample on the far shell in the ray's direction.
// Reads `P`, `occ_fine` and `occ_coarse` (one u32 per cell / block, 0 = empty).

const PHASE_SHELL_IN: u32 = 0u;
const PHASE_INNER: u32 = 1u;
const PHASE_SHELL_OUT: u32 = 2u;
const PHASE_SKY: u32 = 3u;

struct March {
    // the box's (a contracted volume's inner box's) entry and exit
    t0: f32,
    t1: f32,
    k: u32,
    jitter: f32,
    emitted: u32,
    done: bool,
    // the current sample (after march_next returned true): distance, grid point, segment length
    t: f32,
    p_grid: vec3<f32>,
    delta: f32,
    // a contracted volume's shell sample (beyond the inner box, not the sky sample), its sky sample
    shell: bool,
    sky: bool,
    // contracted volumes: where the ray is, the shell interval it is stepping through, whether it
    // meets the inner box, and where it leaves the far box
    phase: u32,
    shell_t: f32,
    shell_end: f32,
    has_inner: bool,
    far_exit: f32,
}

fn march_start(o: vec3<f32>, d: vec3<f32>, jitter: f32) -> March {
    if (P.contracted == 0u) {
        let hit = ray_box_interval(o, d, P.box_min.xyz, P.box_max.xyz, 0.0);
        return March(hit.x, hit.y, 0u, jitter, 0u, hit.z == 0.0, 0.0, vec3<f32>(0.0), P.dt, false, false, PHASE_INNER, 0.0, 0.0, false, 0.0);
    }
    let inner = ray_box_interval(o, d, P.inner_min.xyz, P.inner_max.xyz, 0.0);
    let r_far = uncontract_radius(P.inner_max.w, P.inner_min.w);
    let c = inner_centre();
    let h = inner_half() * r_far;
    let far = ray_box_interval(o, d, c - h, c + h, 0.0);
    let has_inner = inner.z != 0.0;
    var st = March(inner.x, inner.y, 0u, jitter, 0u, false, 0.0, vec3<f32>(0.0), P.dt, false, false, PHASE_SHELL_IN, far.x, select(far.y, inner.x, has_inner), has_inner, far.y);
    if (far.z == 0.0) {
        st.phase = PHASE_SKY;
    }
    return st;
}

// Whether the occupancy cell of a grid-box point is occupied (false outside the box), as
// Occupancy::is_occupied.
fn occupied_at(p: vec3<f32>) -> bool {
    if (any(p < P.box_min.xyz) || any(p > P.box_max.xyz)) {
        return false;
    }
    let c = cell_coords(p, P.occ_scale_fine.xyz, P.occ_cells);
    return occ_fine[(c.z * P.occ_cells + c.y) * P.occ_cells + c.x] != 0u;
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

// Advance to the next sample; false (and done) when the ray is over or reached P.max_samples.
fn march_next(st: ptr<function, March>, o: vec3<f32>, d: vec3<f32>) -> bool {
    if (P.contracted == 0u) {
        return march_box_next(st, o, d);
    }
    return march_contracted_next(st, o, d);
}

// Marcher::march_contracted, one sample at a time.
fn march_contracted_next(st: ptr<function, March>, o: vec3<f32>, d: vec3<f32>) -> bool {
    loop {
        if ((*st).done) {
            return false;
        }
        if ((*st).emitted >= P.max_samples) {
            (*st).done = true;
            return false;
        }
        let phase = (*st).phase;
        if (phase == PHASE_SHELL_IN || phase == PHASE_SHELL_OUT) {
            if (march_shell_next(st, o, d)) {
                (*st).emitted += 1u;
                return true;
            }
            (*st).phase = select(PHASE_SKY, PHASE_INNER, phase == PHASE_SHELL_IN && (*st).has_inner);
            continue;
        }
        if (phase == PHASE_INNER) {
            if (march_box_next(st, o, d)) {
                return true;
            }
            if ((*st).emitted < P.max_samples) {
                // the shell takes over where the inner lattice's last segment ends
                (*st).done = false;
                (*st).phase = PHASE_SHELL_OUT;
                let lattice = max(ceil(((*st).t1 - (*st).t0) / P.dt - (*st).jitter), 0.0);
                (*st).shell_t = (*st).t0 + lattice * P.dt;
                (*st).shell_end = (*st).far_exit;
            }
            continue;
        }
        // the sky sample: the point at infinity in the ray's direction, on the far shell
        (*st).done = true;
        if (P.sky == 0u) {
            return false;
        }
        let v = d / inner_half();
        let a = abs(v);
        let m = max(a.x, max(a.y, a.z));
        if (m > 0.0 && m < 3.4028235e38) {
            let p = inner_centre() + inner_half() * (v / m) * P.inner_max.w;
            if (occupied_at(p)) {
                (*st).t = max((*st).far_exit, (*st).shell_t);
                (*st).p_grid = (p - P.box_min.xyz) * P.grid_per_world.xyz;
                (*st).delta = SKY_STRETCH * P.dt;
                (*st).shell = false;
                (*st).sky = true;
                (*st).emitted += 1u;
                return true;
            }
        }
        return false;
    }
    return false;
}

// Marcher::march_shell up to its next sample: steps of dt in contracted length (the shorter of the
// steps for the speed at the step's start and at its trial midpoint), the sample at `jitter` of
// the step; false when the interval ends first.
fn march_shell_next(st: ptr<function, March>, o: vec3<f32>, d: vec3<f32>) -> bool {
    loop {
        let end = (*st).shell_end;
        let t = (*st).shell_t;
        if (!(t < end)) {
            return false;
        }
        let d1 = P.dt / max(contraction_speed(o + d * t, d), 1e-12);
        let d2 = P.dt / max(contraction_speed(o + d * min(t + 0.5 * d1, end), d), 1e-12);
        var step = min(min(d1, d2), end - t);
        if (!(step > 0.0) || t + step <= t) {
            step = end - t;
        }
        (*st).shell_t = select(t + step, end, end - (t + step) < 1e-3 * step);
        let dd = (*st).shell_t - t;
        let ts = t + (*st).jitter * dd;
        let pw = o + d * ts;
        let p = contract(pw);
        let r = contraction_radius(pw);
        if (occupied_at(p) && r <= P.within) {
            (*st).t = ts;
            (*st).p_grid = (p - P.box_min.xyz) * P.grid_per_world.xyz;
            (*st).delta = dd;
            (*st).shell = r > 1.0;
            (*st).sky = false;
            return true;
        }
    }
    return false;
}

// The march through the box (the whole grid, or a contraction's inner box) to its next sample in
// an occupied cell.
fn march_box_next(st: ptr<function, March>, o: vec3<f32>, d: vec3<f32>) -> bool {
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
        (*st).delta = P.dt;
        (*st).shell = false;
        (*st).sky = false;
        (*st).emitted += 1u;
        (*st).k += 1u;
        return true;
    }
    return false;
}
