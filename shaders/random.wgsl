// Shared by the kernels that draw random numbers: the counter-based generator of
// crates/wgnerf/src/rng.rs, bit for bit.

fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn hash3(a: u32, b: u32, c: u32) -> u32 {
    return pcg(a ^ pcg(b ^ pcg(c)));
}

// 24 bits of randomness in [0, 1).
fn unit(h: u32) -> f32 {
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

// 16 bits of randomness in [0, 1): a cell index plus this stays exact in f32 and inside the
// cell (up to 256 cells a side).
fn cell_offset(h: u32) -> f32 {
    return f32(h & 0xffffu) * (1.0 / 65536.0);
}

// A point of cell `cell` of a res³ grid over the unit cube, placed in the cell by hash `r`
// (mirrored by cpu::occupancy::point_in).
fn point_in_cell(cell: u32, res: u32, r: u32) -> vec3<f32> {
    let xyz = vec3<u32>(cell % res, (cell / res) % res, cell / (res * res));
    let off = vec3<f32>(cell_offset(r), cell_offset(r >> 16u), cell_offset(pcg(r)));
    return (vec3<f32>(xyz) + off) * (1.0 / f32(res));
}
