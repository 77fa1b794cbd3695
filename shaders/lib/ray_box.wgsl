// Mirrors src/math/ray_box.rs: the slab test. Returns (t_enter, t_exit, hit) with hit 1.0 or 0.0.
// A zero direction component constrains nothing when the origin lies in the closed slab and misses
// otherwise (no 0 * inf NaN on face planes).
fn ray_box_interval(origin: vec3<f32>, dir: vec3<f32>, box_min: vec3<f32>, box_max: vec3<f32>, t_min: f32) -> vec3<f32> {
    var t0 = t_min;
    var t1 = 3.4028235e38;
    for (var a = 0u; a < 3u; a++) {
        if (dir[a] == 0.0) {
            if (origin[a] < box_min[a] || origin[a] > box_max[a]) {
                return vec3<f32>(0.0, 0.0, 0.0);
            }
            continue;
        }
        let inv = 1.0 / dir[a];
        let ta = (box_min[a] - origin[a]) * inv;
        let tb = (box_max[a] - origin[a]) * inv;
        t0 = max(t0, min(ta, tb));
        t1 = min(t1, max(ta, tb));
    }
    if (t0 <= t1 && t1 < 3.4028235e38) {
        return vec3<f32>(t0, t1, 1.0);
    }
    return vec3<f32>(0.0, 0.0, 0.0);
}
