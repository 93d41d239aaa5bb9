#import groups

// The yardstick: a register-blocked matrix multiply Y[N][M] = X[N][K] W[K][M] with the same
// inner loop as the fused MLP kernels (invocation = output column, TILE rows of accumulators in
// registers, X staged in workgroup memory as [k][TILE]). Its FLOP rate on an adapter is what
// the MLP kernels are measured against.

// The shape is fixed at pipeline creation (overrides), so the compiler sees constant bounds.
override WG: u32 = 128u; // output columns per workgroup
override N: u32 = 1u;
override K: u32 = 1u;
override M: u32 = 1u;
const TILE: u32 = 32u;
const TQ: u32 = 8u;
const KC: u32 = 128u;    // rows of k staged per barrier (k up to 2 * KC)

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

var<workgroup> xs: array<vec4<f32>, KC * TQ>;

// Accumulates rows [c * KC, c * KC + KC) of k. Written as guarded calls rather than a loop:
// a loop around barriers costs lavapipe half its speed.
fn k_chunk(c: u32, col: u32, row0: u32, lid: u32, acc: ptr<function, array<vec4<f32>, TQ>>) {
    let k0 = c * KC;
    if (k0 < K) {
        let kn = min(KC, K - k0);
        for (var e = lid; e < KC * TILE; e += WG) {
            let r = e / KC;
            let kk = e % KC;
            var v = 0.0;
            if (row0 + r < N && kk < kn) {
                v = x[(row0 + r) * K + k0 + kk];
            }
            xs[kk * TQ + r / 4u][r % 4u] = v;
        }
        workgroupBarrier();
        if (col < M) {
            for (var kk = 0u; kk < kn; kk++) {
                let wv = vec4<f32>(w[(k0 + kk) * M + col]);
                for (var q = 0u; q < TQ; q++) {
                    (*acc)[q] = fma(wv, xs[kk * TQ + q], (*acc)[q]);
                }
            }
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(WG)
fn matmul(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let g = group_index(wid);
    let col = (g % ((M + WG - 1u) / WG)) * WG + lid;
    let row0 = (g / ((M + WG - 1u) / WG)) * TILE;
    var acc: array<vec4<f32>, TQ>;
    k_chunk(0u, col, row0, lid, &acc);
    k_chunk(1u, col, row0, lid, &acc);
    if (col < M) {
        for (var r = 0u; r < TILE; r++) {
            if (row0 + r < N) {
                y[(row0 + r) * M + col] = acc[r / 4u][r % 4u];
            }
        }
    }
}
