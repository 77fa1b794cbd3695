// Weight gradients, step 1: workgroup `tile` sums x_k dy_o over its P.tile samples for every
// renderer parameter (x = the layer input, 1 for biases; dy = the layer's output delta, both from
// `act`) into partial[tile * N_PARAMS + p]. Sums run over samples in order: deterministic.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> act: array<f32>;
@group(0) @binding(2) var<storage, read_write> partial: array<f32>;

const NO_INPUT: u32 = 0xffffffffu;

// (input offset or NO_INPUT for a bias, delta offset) of parameter p in the act record.
fn param_source(p: u32) -> vec2<u32> {
    if (p < OFF_B1) {
        let q = p - OFF_W1;
        return vec2<u32>(ACT_FEAT + q / HIDDEN, ACT_DH1 + q % HIDDEN);
    }
    if (p < OFF_W2) {
        return vec2<u32>(NO_INPUT, ACT_DH1 + (p - OFF_B1));
    }
    if (p < OFF_B2) {
        let q = p - OFF_W2;
        return vec2<u32>(ACT_H1 + q / GEO, ACT_DG + q % GEO);
    }
    if (p < OFF_W3G) {
        return vec2<u32>(NO_INPUT, ACT_DG + (p - OFF_B2));
    }
    if (p < OFF_W3S) {
        let q = p - OFF_W3G;
        return vec2<u32>(ACT_G + q / COLOR_HIDDEN, ACT_DH3 + q % COLOR_HIDDEN);
    }
    if (p < OFF_B3) {
        let q = p - OFF_W3S;
        return vec2<u32>(ACT_SH + q / COLOR_HIDDEN, ACT_DH3 + q % COLOR_HIDDEN);
    }
    if (p < OFF_W4) {
        return vec2<u32>(NO_INPUT, ACT_DH3 + (p - OFF_B3));
    }
    if (p < OFF_B4) {
        let q = p - OFF_W4;
        return vec2<u32>(ACT_H3 + q / 3u, ACT_DZ4 + q % 3u);
    }
    return vec2<u32>(NO_INPUT, ACT_DZ4 + (p - OFF_B4));
}

@compute @workgroup_size(REDUCE_WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let tile = wid.y * nwg.x + wid.x;
    if (tile >= P.n_tiles) {
        return;
    }
    let s0 = tile * P.tile;
    let s1 = min(s0 + P.tile, P.n_items);
    for (var p = lid; p < N_PARAMS; p += REDUCE_WG) {
        let src = param_source(p);
        var acc = 0.0;
        let skip = P.view_dependent == 0u && p >= OFF_W3S && p < OFF_B3;
        if (!skip) {
            for (var s = s0; s < s1; s++) {
                let x = select(act[s * ACT_STRIDE + src.x], 1.0, src.x == NO_INPUT);
                acc = fma(x, act[s * ACT_STRIDE + src.y], acc);
            }
        }
        partial[tile * N_PARAMS + p] = acc;
    }
}
