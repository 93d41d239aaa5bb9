// The frequency (positional) encoding of a vector v, [v, sin(2^k v), cos(2^k v)] for k < N
// (k-major, as in the reference), one column at a time. Arguments are range-reduced before
// sin/cos because GPU sin/cos are only specified to be accurate near [-pi, pi].

const TWO_PI_HI: f32 = 6.28125;              // exact in f32, so k * TWO_PI_HI is exact
const TWO_PI_LO: f32 = 0.0019353071795864769; // 2 pi - TWO_PI_HI
const INV_TWO_PI: f32 = 0.15915494309189535;

fn reduce_angle(a: f32) -> f32 {
    let n = round(a * INV_TWO_PI);
    return (a - n * TWO_PI_HI) - n * TWO_PI_LO;
}

// Column `col` (< 3 + 6 freqs) of the encoding of `v`.
fn frequency(v: vec3<f32>, freqs: u32, col: u32) -> f32 {
    if (col < 3u) {
        return v[col];
    }
    let j = col - 3u;
    let cosine = j >= 3u * freqs;
    let m = select(j, j - 3u * freqs, cosine);
    let a = reduce_angle(v[m % 3u] * f32(1u << (m / 3u)));
    return select(sin(a), cos(a), cosine);
}
