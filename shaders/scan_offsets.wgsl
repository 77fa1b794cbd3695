// Exclusive prefix sum of the per-ray sample counts in one workgroup: offsets[r] = sum_{q<r} counts[q],
// offsets[n_rays] = total. Each invocation scans a contiguous chunk; chunk sums are scanned in order
// by invocation 0 (deterministic, no atomics).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> counts: array<u32>;
@group(0) @binding(2) var<storage, read_write> offsets: array<u32>;

var<workgroup> sums: array<u32, REDUCE_WG>;

@compute @workgroup_size(REDUCE_WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    let n = P.n_rays;
    let chunk = (n + REDUCE_WG - 1u) / REDUCE_WG;
    let a = min(lid * chunk, n);
    let b = min(a + chunk, n);
    var s = 0u;
    for (var i = a; i < b; i++) {
        s += counts[i];
    }
    sums[lid] = s;
    workgroupBarrier();
    if (lid == 0u) {
        var acc = 0u;
        for (var i = 0u; i < REDUCE_WG; i++) {
            let v = sums[i];
            sums[i] = acc;
            acc += v;
        }
        offsets[n] = acc;
    }
    workgroupBarrier();
    var acc = sums[lid];
    for (var i = a; i < b; i++) {
        offsets[i] = acc;
        acc += counts[i];
    }
}
