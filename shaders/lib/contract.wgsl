// Mirrors src/math/contract.rs: scene contraction. In the inner box's normalised coordinates
// u = (x - c) / h, r = |u|_inf, points with r > 1 map to s(r) u / r with s(r) = 1 + k q / (1 + q),
// q = (r - 1) / k. Reads P.inner_min.xyz, P.inner_max.xyz and the shell thickness k = P.inner_min.w.

const SKY_STRETCH: f32 = 1e5;

fn contract_radius(r: f32, k: f32) -> f32 {
    let q = (r - 1.0) / k;
    return 1.0 + k * q / (1.0 + q);
}

fn contract_radius_slope(r: f32, k: f32) -> f32 {
    let q = (r - 1.0) / k;
    return 1.0 / ((1.0 + q) * (1.0 + q));
}

fn uncontract_radius(s: f32, k: f32) -> f32 {
    let e = s - 1.0;
    return 1.0 + k * e / (k - e);
}

fn inner_centre() -> vec3<f32> {
    return (P.inner_min.xyz + P.inner_max.xyz) * 0.5;
}

fn inner_half() -> vec3<f32> {
    return (P.inner_max.xyz - P.inner_min.xyz) * 0.5;
}

// A world point in the inner box's normalised coordinates u = (p - c) / h, with r = |u|_inf in w.
fn normalised(p: vec3<f32>) -> vec4<f32> {
    let u = (p - inner_centre()) / inner_half();
    let a = abs(u);
    return vec4<f32>(u, max(a.x, max(a.y, a.z)));
}

// Normalised L-inf radius of a world point (<= 1 inside the inner box).
fn contraction_radius(p: vec3<f32>) -> f32 {
    return normalised(p).w;
}

// World point -> contracted point (finite points: the march never samples at infinity).
fn contract(p: vec3<f32>) -> vec3<f32> {
    let n = normalised(p);
    if (n.w <= 1.0) {
        return p;
    }
    return inner_centre() + inner_half() * n.xyz * (contract_radius(n.w, P.inner_min.w) / n.w);
}

// Speed of the contracted point along the unit direction `dir` at world point `p`
// (Contraction::speed): 1 inside the inner box.
fn contraction_speed(p: vec3<f32>, dir: vec3<f32>) -> f32 {
    let n = normalised(p);
    let u = n.xyz;
    let r = n.w;
    if (r <= 1.0) {
        return length(dir);
    }
    let a = abs(u);
    var m = 2u;
    if (a.x >= a.y && a.x >= a.z) {
        m = 0u;
    } else if (a.y >= a.z) {
        m = 1u;
    }
    let h = inner_half();
    let du = dir / h;
    let dr = sign(u[m]) * du[m];
    let k = P.inner_min.w;
    let sr = contract_radius(r, k);
    let g = sr / r;
    let dg = (contract_radius_slope(r, k) * r - sr) / (r * r);
    return length(h * (du * g + u * (dg * dr)));
}
