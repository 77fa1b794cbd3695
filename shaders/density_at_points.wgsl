// Density at given grid-unit points (occupancy refresh), one invocation per point:
// sigma = density_activation(g0(gather(p))).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> sigma: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let i = linear_id(wid, nwg, lid, WG);
    if (i >= P.n_items) {
        return;
    }
    let dens = density_forward(gather(points[i].xyz, P.res));
    sigma[i] = density_activation(dens.g[0].x);
}
