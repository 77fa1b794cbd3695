// Weight gradients, step 1: workgroup `tile` sums x_k dy_o over its P.tile samples for every
// renderer parameter (x = the layer input, 1 for biases; dy = the layer's output delta, both from
// the sample records of `act`) into partial[tile * N_PARAMS + p]. One invocation owns groups of 4
// consecutive outputs of one input row (a vec4 of deltas), so each sample costs it one vec4 fma per
// group. Sums run over samples in order: deterministic.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> act: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> partial: array<f32>;

const NO_INPUT: u32 = 0xffffffffu;
const STRIDE4: u32 = ACT_STRIDE / 4u;
// parameter groups per block: inputs x (outputs / 4); W4 and b4 have 3 outputs: one group per row
const G_W1: u32 = 0u;
const G_B1: u32 = G_W1 + FEATURES * (HIDDEN / 4u);
const G_W2: u32 = G_B1 + HIDDEN / 4u;
const G_B2: u32 = G_W2 + HIDDEN * (GEO / 4u);
const G_W3G: u32 = G_B2 + GEO / 4u;
const G_W3S: u32 = G_W3G + GEO * (COLOR_HIDDEN / 4u);
const G_B3: u32 = G_W3S + SH_COEFFS * (COLOR_HIDDEN / 4u);
const G_W4: u32 = G_B3 + COLOR_HIDDEN / 4u;
const G_B4: u32 = G_W4 + COLOR_HIDDEN;
const G_TOTAL: u32 = G_B4 + 1u;

struct Group {
    // input offset in act (NO_INPUT for a bias), delta offset (a multiple of 4), first parameter,
    // number of outputs (4, or 3 for the last layer)
    x: u32,
    dy: u32,
    p: u32,
    n: u32,
}

// The q-th group of a block of `width` outputs starting at parameter `off`, inputs at `x0`
// (NO_INPUT: a bias), deltas at `dy0`.
fn block(q: u32, width: u32, off: u32, x0: u32, dy0: u32) -> Group {
    let per_row = width / 4u;
    let k = q / per_row;
    let j = q % per_row;
    return Group(select(x0 + k, NO_INPUT, x0 == NO_INPUT), dy0 + 4u * j, off + k * width + 4u * j, 4u);
}

fn group(g: u32) -> Group {
    if (g < G_B1) {
        return block(g - G_W1, HIDDEN, OFF_W1, ACT_FEAT, ACT_DH1);
    }
    if (g < G_W2) {
        return block(g - G_B1, HIDDEN, OFF_B1, NO_INPUT, ACT_DH1);
    }
    if (g < G_B2) {
        return block(g - G_W2, GEO, OFF_W2, ACT_H1, ACT_DG);
    }
    if (g < G_W3G) {
        return block(g - G_B2, GEO, OFF_B2, NO_INPUT, ACT_DG);
    }
    if (g < G_W3S) {
        return block(g - G_W3G, COLOR_HIDDEN, OFF_W3G, ACT_G, ACT_DH3);
    }
    if (g < G_B3) {
        return block(g - G_W3S, COLOR_HIDDEN, OFF_W3S, ACT_SH, ACT_DH3);
    }
    if (g < G_W4) {
        return block(g - G_B3, COLOR_HIDDEN, OFF_B3, NO_INPUT, ACT_DH3);
    }
    if (g < G_B4) {
        let k = g - G_W4;
        return Group(ACT_H3 + k, ACT_DZ4, OFF_W4 + 3u * k, 3u);
    }
    return Group(NO_INPUT, ACT_DZ4, OFF_B4, 3u);
}

@compute @workgroup_size(REDUCE_WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let tile = wid.y * nwg.x + wid.x;
    if (tile >= P.n_tiles) {
        return;
    }
    let s0 = tile * P.tile;
    let s1 = min(s0 + P.tile, P.n_items);
    for (var gi = lid; gi < G_TOTAL; gi += REDUCE_WG) {
        let g = group(gi);
        var acc = vec4<f32>(0.0);
        let skip = P.view_dependent == 0u && gi >= G_W3S && gi < G_B3;
        if (!skip) {
            for (var s = s0; s < s1; s++) {
                let r = s * STRIDE4;
                var x = 1.0;
                if (g.x != NO_INPUT) {
                    x = act[r + g.x / 4u][g.x % 4u];
                }
                acc = fma(vec4<f32>(x), act[r + g.dy / 4u], acc);
            }
        }
        for (var c = 0u; c < g.n; c++) {
            partial[tile * N_PARAMS + g.p + c] = acc[c];
        }
    }
}
