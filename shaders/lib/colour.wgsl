// Mirrors src/math/colour.rs: a per-image colour correction, `correct(p) = linear_to_srgb(M lin(p)
// + b)` for a display colour p, `lin` = srgb_to_linear per channel, stored as 12 values (row-major
// M, then b), here as three vec4s: c0 = (m00 m01 m02 m10), c1 = (m11 m12 m20 m21), c2 = (m22 b0 b1 b2).

struct Colour {
    c: array<f32, 12>,
}

fn colour_from(c0: vec4<f32>, c1: vec4<f32>, c2: vec4<f32>) -> Colour {
    return Colour(array<f32, 12>(c0.x, c0.y, c0.z, c0.w, c1.x, c1.y, c1.z, c1.w, c2.x, c2.y, c2.z, c2.w));
}

fn affine_linear(k: Colour, lin: vec3<f32>) -> vec3<f32> {
    var y = vec3<f32>(0.0);
    for (var r = 0u; r < 3u; r++) {
        y[r] = k.c[3u * r] * lin.x + k.c[3u * r + 1u] * lin.y + k.c[3u * r + 2u] * lin.z + k.c[9u + r];
    }
    return y;
}

fn srgb_to_linear3(p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(srgb_to_linear(p.x), srgb_to_linear(p.y), srgb_to_linear(p.z));
}

fn correct_display(k: Colour, p: vec3<f32>) -> vec3<f32> {
    let y = affine_linear(k, srgb_to_linear3(p));
    return vec3<f32>(linear_to_srgb(y.x), linear_to_srgb(y.y), linear_to_srgb(y.z));
}

// Backward of correct_display from d_out = dL / d correct(p): dL / dp, and dL / dc in `d_params`.
struct ColourBack {
    d_p: vec3<f32>,
    d_params: array<f32, 12>,
}

fn correct_display_backward(k: Colour, p: vec3<f32>, d_out: vec3<f32>) -> ColourBack {
    let lin = srgb_to_linear3(p);
    let y = affine_linear(k, lin);
    var d_y = vec3<f32>(0.0);
    for (var r = 0u; r < 3u; r++) {
        d_y[r] = d_out[r] * linear_to_srgb_grad(y[r]);
    }
    var out: ColourBack;
    for (var r = 0u; r < 3u; r++) {
        for (var j = 0u; j < 3u; j++) {
            out.d_params[3u * r + j] = d_y[r] * lin[j];
        }
        out.d_params[9u + r] = d_y[r];
    }
    for (var j = 0u; j < 3u; j++) {
        var s = 0.0;
        for (var r = 0u; r < 3u; r++) {
            s += d_y[r] * k.c[3u * r + j];
        }
        out.d_p[j] = s * srgb_to_linear_grad(p[j]);
    }
    return out;
}
