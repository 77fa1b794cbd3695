// grad_add by a compare-and-swap loop on the bit pattern (adapters without float atomics).
@group(0) @binding(3) var<storage, read_write> vgrad: array<atomic<u32>>;

fn grad_add(i: u32, v: f32) {
    var old = atomicLoad(&vgrad[i]);
    loop {
        let r = atomicCompareExchangeWeak(&vgrad[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if (r.exchanged) {
            break;
        }
        old = r.old_value;
    }
}
