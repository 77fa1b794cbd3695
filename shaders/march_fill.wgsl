// Training pass 2, one invocation per ray: the same march as march_count, writing each live sample
// (p_grid.xyz, t) at offsets[r] + i, and its segment (delta, shell flag).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> occ_fine: array<u32>;
@group(0) @binding(4) var<storage, read> occ_coarse: array<u32>;
@group(0) @binding(5) var<storage, read> rays: array<Ray>;
@group(0) @binding(6) var<storage, read> offsets: array<u32>;
@group(0) @binding(7) var<storage, read_write> samples: array<vec4<f32>>;
// per sample: (segment length, 1 for a contracted volume's shell sample, 2 for its sky sample, else 0)
@group(0) @binding(8) var<storage, read_write> seg: array<vec2<f32>>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let r = linear_id(wid, nwg, lid, WG);
    if (r >= P.n_rays) {
        return;
    }
    let ray = rays[r];
    let o = ray.origin.xyz;
    let d = ray.dir.xyz;
    var st = march_start(o, d, ray.origin.w);
    let start = offsets[r];
    let count = offsets[r + 1u] - start;
    var tau_sum = 0.0;
    var n = 0u;
    loop {
        if (n >= count || transmittance(tau_sum) < T_MIN) {
            break;
        }
        if (!march_next(&st, o, d)) {
            break;
        }
        let dens = density_forward(gather(st.p_grid, P.res));
        tau_sum = tau_sum + optical_depth(density_activation(dens.g[0].x), st.delta);
        samples[start + n] = vec4<f32>(st.p_grid, st.t);
        seg[start + n] = vec2<f32>(st.delta, select(select(0.0, 1.0, st.shell), 2.0, st.sky));
        n += 1u;
    }
}
