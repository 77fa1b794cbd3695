// grad_add with native float atomics (adapters with SHADER_FLOAT32_ATOMIC).
@group(0) @binding(3) var<storage, read_write> vgrad: array<atomic<f32>>;

fn grad_add(i: u32, v: f32) {
    atomicAdd(&vgrad[i], v);
}
