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

// Normalised L-inf radius of a world point (<= 1 inside the inner box).
fn contraction_radius(p: vec3<f32>) -> f32 {
    let a = abs((p - inner_centre()) / inner_half());
    return max(a.x, max(a.y, a.z));
}

// World point -> contracted point (finite points: the march never samples at infinity).
fn contract(p: vec3<f32>) -> vec3<f32> {
    let c = inner_centre();
    let h = inner_half();
    let u = (p - c) / h;
    let a = abs(u);
    let r = max(a.x, max(a.y, a.z));
    if (r <= 1.0) {
        return p;
    }
    return c + h * u * (contract_radius(r, P.inner_min.w) / r);
}

// Speed of the contracted point along the unit direction `dir` at world point `p`
// (Contraction::speed): 1 inside the inner box.
fn contraction_speed(p: vec3<f32>, dir: vec3<f32>) -> f32 {
    let c = inner_centre();
    let h = inner_half();
    let u = (p - c) / h;
    let a = abs(u);
    let r = max(a.x, max(a.y, a.z));
    if (r <= 1.0) {
        return length(dir);
    }
    var m = 2u;
    if (a.x >= a.y && a.x >= a.z) {
        m = 0u;
    } else if (a.y >= a.z) {
        m = 1u;
    }
    let du = dir / h;
    let dr = sign(u[m]) * du[m];
    let k = P.inner_min.w;
    let sr = contract_radius(r, k);
    let g = sr / r;
    let dg = (contract_radius_slope(r, k) * r - sr) / (r * r);
    return length(h * (du * g + u * (dg * dr)));
}
