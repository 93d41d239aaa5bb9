// Float adds into the parameter gradient `grad`, an `array<atomic<u32>>` that the importing
// file binds: a compare-exchange loop on the f32 bits, as WGSL has no float atomics in core
// (and lavapipe's native ones add wrongly).

fn add_grad(e: u32, v: f32) {
    var old = atomicLoad(&grad[e]);
    loop {
        let r = atomicCompareExchangeWeak(&grad[e], old, bitcast<u32>(bitcast<f32>(old) + v));
        if (r.exchanged) {
            break;
        }
        old = r.old_value;
    }
}
