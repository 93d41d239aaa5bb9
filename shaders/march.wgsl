#import groups
#import batch
#import random

// Ray marching through the occupancy grid into PACKED samples, one invocation per ray of
// `batch.n_rays`. A ray visits s0 + k ds (s in unit-cube lengths along the unit direction; s0
// the entry into the cube, or into the crop box inside it, jittered by up to one step in training); a position in an occupied cell
// emits a sample, an empty cell is skipped to its exit, re-aligned to the ds lattice. Passes:
// `count` (samples per ray), `scan_blocks` + `scan_totals` + `apply` (exclusive prefix sum over
// rays in a fixed order; a ray that does not fit inside `capacity` entirely is dropped, and
// with it every later ray), `write` (the samples: (u, t), (unit dir, dt), t and dt in world
// units). All arithmetic is mirrored by crates/wgnerf/src/cpu/march.rs; the only divisions are
// reciprocals.
//
// In rounds (`round_samples` > 0: renders, and a training step's two), a ray emits at most `round_samples` samples per march
// and `write` keeps where it paused in `resume`, so the next march goes on from there: volume
// rendering in between ends the rays it finds opaque, and samples behind a surface are never
// evaluated. A ray's samples over its rounds are the one march's, bit for bit.

struct March {
    lo: vec3<f32>,    // scene cube, world
    size: f32,
    inv_size: f32,
    ds: f32,          // step in unit-cube lengths
    inv_ds: f32,
    dt: f32,          // ds * size: the world length a sample stands for
    res: u32,
    max_samples: u32, // per ray
    max_steps: u32,   // lattice positions in the cube's diagonal, plus slack
    capacity: u32,    // packed samples the buffer holds
    jitter: u32,      // training: 1
    seed: u32,
    step: u32,
    contract: u32,    // 1: unbounded, the space beyond the cube contracted (march_contracted)
    crop_lo: vec3<f32>, // the part of the cube marched, unit coordinates: (0, 1) but for a crop box
    round_samples: u32, // samples a ray emits per round at most (0: one march, no rounds)
    crop_hi: vec3<f32>,
    fresh: u32,         // 1: every ray starts afresh, whatever `resume` holds (a training step's first round)
}

// Direction components smaller than this are treated as this (never divide by zero).
const TINY: f32 = 1e-9;
// Contracted marches end where the max norm reaches this (u within 1/4096 of the grid's edge).
const FAR_NORM: f32 = 1024.0;

override SALT_MARCH: u32;

@group(0) @binding(0) var<uniform> prm: March;
@group(0) @binding(1) var<storage, read_write> batch: Batch;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>;      // (o, |d|), (d, 0)
@group(0) @binding(3) var<storage, read> bits: array<u32>;            // occupied cells
@group(0) @binding(4) var<storage, read_write> ray_ranges: array<vec2<u32>>; // (first, count)
@group(0) @binding(5) var<storage, read_write> block_sums: array<u32>; // per 64 rays
@group(0) @binding(6) var<storage, read_write> samples: array<vec4<f32>>;
// Per ray in rounds: (lattice step k, s as bits, samples so far, state); written by `write`.
@group(0) @binding(7) var<storage, read_write> resume: array<vec4<u32>>;

var<workgroup> scan64: array<u32, 64>;
var<workgroup> scan256: array<u32, 256>;
var<workgroup> cut_block: atomic<u32>;
var<workgroup> cut_samples: atomic<u32>;

// Ray r in the cube's unit coordinates (origin, unit direction, the direction's safe
// reciprocals) and the part of it marched: from s0 (the entry into the cube or crop box, not
// before the origin, jittered in training) to s_out; `hit` false where that part is empty.
struct Span {
    ou: vec3<f32>,
    s0: f32,
    du: vec3<f32>,
    s_out: f32,
    inv: vec3<f32>,
    hit: bool,
    up: vec3<f32>, // 1 along the axes the ray goes up, else 0: a cell's exit face
}

fn span(r: u32) -> Span {
    let od = rays[2u * r];
    let du = rays[2u * r + 1u].xyz * (1.0 / od.w);
    let ou = (od.xyz - prm.lo) * prm.inv_size;
    let safe = select(du, vec3<f32>(TINY), abs(du) < vec3<f32>(TINY));
    let inv = 1.0 / safe;
    let ta = (prm.crop_lo - ou) * inv;
    let tb = (prm.crop_hi - ou) * inv;
    let lo = min(ta, tb);
    let hi = max(ta, tb);
    let s_in = max(max(max(lo.x, lo.y), lo.z), 0.0);
    let s_out = min(min(hi.x, hi.y), hi.z);
    var j = 0.0;
    if (prm.jitter != 0u) {
        j = unit(hash3(prm.seed ^ SALT_MARCH, prm.step, r));
    }
    let up = select(vec3<f32>(0.0), vec3<f32>(1.0), du > vec3<f32>(0.0));
    return Span(ou, s_in + prm.ds * j, du, s_out, inv, s_in < s_out, up);
}

// Where ray r's march starts: (k, s, samples before), from `resume` in rounds.
struct Cursor {
    k: u32,
    s: f32,
    before: u32,
}

fn rounds() -> bool {
    return prm.round_samples != 0u;
}

// Whether `resume` tells where ray r is (rounds after the first).
fn resumes() -> bool {
    return rounds() && prm.fresh == 0u;
}

// Whether ray r has nothing left to march (in rounds: done).
fn finished(r: u32) -> bool {
    return resumes() && resume[r].w == RESUME_DONE;
}

fn cursor(r: u32, s0: f32) -> Cursor {
    if (resumes() && resume[r].w == RESUME_PAUSED) {
        let c = resume[r];
        return Cursor(c.x, bitcast<f32>(c.y), c.z);
    }
    return Cursor(0u, s0, 0u);
}

// In rounds, the write pass keeps where ray r paused (`paused`) or that it is done.
fn keep(r: u32, emit: bool, k: u32, s: f32, total: u32, paused: bool) {
    if (emit && rounds()) {
        resume[r] = vec4<u32>(k, bitcast<u32>(s), total, select(RESUME_DONE, RESUME_PAUSED, paused));
    }
}

// Marches ray r; with `emit`, writes its samples from packed index `first`. Returns the count.
fn march_ray(r: u32, emit: bool, first: u32) -> u32 {
    let sp = span(r);
    if (!sp.hit || finished(r)) {
        keep(r, emit, 0u, 0.0, 0u, false);
        return 0u;
    }
    let res = f32(prm.res);
    let at = cursor(r, sp.s0);
    var n = 0u;
    var k = at.k;
    var paused = false;
    loop {
        if (at.before + n >= prm.max_samples || k > prm.max_steps) {
            break;
        }
        let s = sp.s0 + f32(k) * prm.ds;
        if (!(s < sp.s_out)) {
            break;
        }
        if (rounds() && n >= prm.round_samples) {
            paused = true;
            break;
        }
        let p = sp.ou + sp.du * s;
        let cf = clamp(floor(p * res), vec3<f32>(0.0), vec3<f32>(res - 1.0));
        let ci = vec3<u32>(cf);
        let c = ci.x + (ci.y + ci.z * prm.res) * prm.res;
        if ((bits[c >> 5u] & (1u << (c & 31u))) != 0u) {
            if (emit) {
                let i = first + n;
                samples[2u * i] = vec4<f32>(p, s * prm.size);
                samples[2u * i + 1u] = vec4<f32>(sp.du, prm.dt);
            }
            n += 1u;
            k += 1u;
        } else {
            // The first lattice position past the cell's exit (at least the next one).
            let sb = ((cf + sp.up) * (1.0 / res) - sp.ou) * sp.inv;
            let s_exit = min(min(sb.x, sb.y), sb.z);
            let kf = clamp(ceil((s_exit - sp.s0) * prm.inv_ds), 0.0, f32(prm.max_steps + 1u));
            k = max(k + 1u, u32(kf));
        }
    }
    keep(r, emit, k, 0.0, at.before + n, paused);
    return n;
}

// mip-NeRF 360's contraction in the max norm, of a point in the cube's unit coordinates:
// x = 2 p - 1 maps the cube to [-1, 1]³, beyond it x becomes (2 - 1/n) x / n with n = max |x_i|,
// and u = (c + 2) / 4 puts all of space in [0, 1]³, the cube in its middle half. Returns (u, n).
fn contract_unit(p: vec3<f32>) -> vec4<f32> {
    let x = 2.0 * p - 1.0;
    let a = abs(x);
    let n = max(max(a.x, a.y), a.z);
    var c = x;
    if (n > 1.0) {
        let r = 1.0 / n;
        c = x * ((2.0 - r) * r);
    }
    return vec4<f32>((c + 2.0) * 0.25, n);
}

// Marches ray r through contracted space (`prm.contract`): from the camera (or the crop box's
// entry) outward to FAR_NORM. Inside the cube the step is ds on the ray's lattice, empty cells
// skipped to their exit as in `march_ray`; beyond it ds n², so that a step spans about the same
// contracted length everywhere (an outward ray's outer part costs at most its inner part).
fn march_contracted(r: u32, emit: bool, first: u32) -> u32 {
    let sp = span(r);
    if (!sp.hit || finished(r)) {
        keep(r, emit, 0u, 0.0, 0u, false);
        return 0u;
    }
    let res = f32(prm.res);
    let at = cursor(r, sp.s0);
    var n = 0u;
    var k = at.k;
    var s = at.s;
    var paused = false;
    loop {
        if (at.before + n >= prm.max_samples || k > prm.max_steps || !(s < sp.s_out)) {
            break;
        }
        let un = contract_unit(sp.ou + sp.du * s);
        let norm = un.w;
        if (!(norm < FAR_NORM)) {
            break;
        }
        if (rounds() && n >= prm.round_samples) {
            paused = true;
            break;
        }
        let u = un.xyz;
        let cf = clamp(floor(u * res), vec3<f32>(0.0), vec3<f32>(res - 1.0));
        let ci = vec3<u32>(cf);
        let c = ci.x + (ci.y + ci.z * prm.res) * prm.res;
        let m = max(norm, 1.0);
        let ds = prm.ds * (m * m);
        if ((bits[c >> 5u] & (1u << (c & 31u))) != 0u) {
            if (emit) {
                let i = first + n;
                samples[2u * i] = vec4<f32>(u, s * prm.size);
                samples[2u * i + 1u] = vec4<f32>(sp.du, ds * prm.size);
            }
            n += 1u;
            s = s + ds;
        } else if (norm < 1.0) {
            // Inside the cube the map is affine (p = 2u - 1/2): the cell's exit, on the lattice.
            let sb = ((2.0 * ((cf + sp.up) * (1.0 / res)) - 0.5) - sp.ou) * sp.inv;
            let s_exit = min(min(sb.x, sb.y), sb.z);
            let kf = ceil((s_exit - sp.s0) * prm.inv_ds);
            s = max(s + ds, sp.s0 + kf * prm.ds);
        } else {
            s = s + ds;
        }
        k += 1u;
    }
    keep(r, emit, k, s, at.before + n, paused);
    return n;
}

// The march of ray r in the grid's space.
fn march(r: u32, emit: bool, first: u32) -> u32 {
    if (prm.contract != 0u) {
        return march_contracted(r, emit, first);
    }
    return march_ray(r, emit, first);
}

fn ray_index(wid: vec3<u32>, lid: u32) -> u32 {
    return group_index(wid) * 64u + lid;
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    ray_ranges[r] = vec2<u32>(0u, march(r, false, 0u));
}

// Per block of 64 rays: the exclusive prefix within the block into `first`, the block's total.
@compute @workgroup_size(64)
fn scan_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let g = group_index(wid);
    let r = g * 64u + lid;
    let n_rays = batch.n_rays;
    var c = 0u;
    if (r < n_rays) {
        c = ray_ranges[r].y;
    }
    scan64[lid] = c;
    workgroupBarrier();
    for (var off = 1u; off < 64u; off <<= 1u) {
        var v = scan64[lid];
        if (lid >= off) {
            v += scan64[lid - off];
        }
        workgroupBarrier();
        scan64[lid] = v;
        workgroupBarrier();
    }
    if (r < n_rays) {
        ray_ranges[r].x = scan64[lid] - c;
    }
    if (lid == 63u) {
        block_sums[g] = scan64[63];
    }
}

// One workgroup: block totals to exclusive block offsets, each invocation a contiguous run of
// blocks; then `batch.n_samples`: the samples of the rays that fit (a prefix of the rays).
@compute @workgroup_size(256)
fn scan_totals(@builtin(local_invocation_index) lid: u32) {
    let n_rays = batch.n_rays;
    let n_blocks = (n_rays + 63u) / 64u;
    let per = (n_blocks + 255u) / 256u;
    let begin = min(lid * per, n_blocks);
    let end = min(begin + per, n_blocks);
    var sum = 0u;
    for (var b = begin; b < end; b++) {
        sum += block_sums[b];
    }
    if (lid == 0u) {
        atomicStore(&cut_block, DROPPED);
        atomicStore(&cut_samples, 0u);
    }
    scan256[lid] = sum;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off <<= 1u) {
        var v = scan256[lid];
        if (lid >= off) {
            v += scan256[lid - off];
        }
        workgroupBarrier();
        scan256[lid] = v;
        workgroupBarrier();
    }
    let total = scan256[255];
    var run = scan256[lid] - sum;
    for (var b = begin; b < end; b++) {
        let v = block_sums[b];
        // The one block where the rays stop fitting: everything before it fits.
        if (run <= prm.capacity && run + v > prm.capacity) {
            atomicStore(&cut_block, b);
            atomicStore(&cut_samples, run);
        }
        block_sums[b] = run;
        run += v;
    }
    workgroupBarrier();
    let cut = atomicLoad(&cut_block);
    let base = atomicLoad(&cut_samples);
    workgroupBarrier();
    // Within the cut block, the rays that still fit.
    let r = cut * 64u + lid;
    if (cut != DROPPED && lid < 64u && r < n_rays) {
        let end_r = base + ray_ranges[r].x + ray_ranges[r].y;
        if (end_r <= prm.capacity) {
            atomicMax(&cut_samples, end_r);
        }
    }
    workgroupBarrier();
    if (lid == 0u) {
        batch.n_samples = select(atomicLoad(&cut_samples), total, cut == DROPPED);
    }
}

@compute @workgroup_size(64)
fn apply(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    let range = ray_ranges[r];
    let first = range.x + block_sums[r / 64u];
    if (first + range.y <= prm.capacity) {
        ray_ranges[r] = vec2<u32>(first, range.y);
    } else {
        ray_ranges[r] = vec2<u32>(DROPPED, 0u);
    }
}

@compute @workgroup_size(64)
fn write(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    let range = ray_ranges[r];
    if (range.x != DROPPED) {
        march(r, true, range.x);
    }
}
