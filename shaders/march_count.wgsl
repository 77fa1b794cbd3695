// Training pass 1, one invocation per ray: march + gather + density + transmittance scan, counting
// the live samples (those before T < T_MIN), as ChunkWork::forward keeps them.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> occ_fine: array<u32>;
@group(0) @binding(4) var<storage, read> occ_coarse: array<u32>;
@group(0) @binding(5) var<storage, read> rays: array<Ray>;
@group(0) @binding(6) var<storage, read_write> counts: array<u32>;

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
    var tau_sum = 0.0;
    var n = 0u;
    loop {
        if (transmittance(tau_sum) < T_MIN) {
            break;
        }
        if (!march_next(&st, o, d)) {
            break;
        }
        let dens = density_forward(gather(st.p_grid, P.res));
        tau_sum = tau_sum + optical_depth(density_activation(dens.g[0].x), st.delta);
        n += 1u;
    }
    // a loop cut short by the adapter (see lib/mlp.wgsl) makes the total absurd: the host fails
    counts[r] = select(n, CUT_COUNT, !st.done && transmittance(tau_sum) >= T_MIN);
}
