// The yardstick: a register-blocked matrix multiply Y[N][M] = X[N][K] W[K][M] with the same
// inner loop as the fused MLP kernels (invocation = output column, TILE rows of accumulators in
// registers, X staged in workgroup memory as [k][TILE]). Its FLOP rate on an adapter is what
// the MLP kernels are measured against.

override WG: u32 = 128u; // output columns per workgroup
const TILE: u32 = 32u;
const TQ: u32 = 8u;
const KC: u32 = 64u;     // rows of k staged per barrier
const GROUP_STRIDE: u32 = 32768u;

struct Dims {
    n: u32,
    k: u32,
    m: u32,
    col_blocks: u32, // ceil(m / WG)
}

@group(0) @binding(0) var<uniform> dims: Dims;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

var<workgroup> xs: array<vec4<f32>, KC * TQ>;

@compute @workgroup_size(WG)
fn matmul(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let g = wid.x + wid.y * GROUP_STRIDE;
    let col = (g % dims.col_blocks) * WG + lid;
    let row0 = (g / dims.col_blocks) * TILE;
    var acc: array<vec4<f32>, TQ>;
    for (var k0 = 0u; k0 < dims.k; k0 += KC) {
        let kn = min(KC, dims.k - k0);
        for (var e = lid; e < KC * TILE; e += WG) {
            let r = e / KC;
            let kk = e % KC;
            var v = 0.0;
            if (row0 + r < dims.n && kk < kn) {
                v = x[(row0 + r) * dims.k + k0 + kk];
            }
            xs[kk * TQ + r / 4u][r % 4u] = v;
        }
        workgroupBarrier();
        if (col < dims.m) {
            for (var kk = 0u; kk < kn; kk++) {
                let wv = vec4<f32>(w[(k0 + kk) * dims.m + col]);
                for (var q = 0u; q < TQ; q++) {
                    acc[q] = fma(wv, xs[kk * TQ + q], acc[q]);
                }
            }
        }
        workgroupBarrier();
    }
    if (col < dims.m) {
        for (var r = 0u; r < TILE; r++) {
            if (row0 + r < dims.n) {
                y[(row0 + r) * dims.m + col] = acc[r / 4u][r % 4u];
            }
        }
    }
}
