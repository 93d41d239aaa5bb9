#import groups
#import batch

// Early ray termination ahead of the field's training passes (nerfacc's render_visibility):
// from σ̂ of every marched sample (the hash grid and the density MLP alone), each ray keeps
// the samples before its transmittance falls below `min_transmittance`, less those thinner
// than `min_tau` (empty space) — exactly those the volume pass goes on to use; it gives the
// rest zero gradient — and the kept samples are packed anew, so that the colour MLP, every
// backward pass and the weight gradients run on them only.
//
// A training step marches in two rounds (march.wgsl's `round_samples`): a first of a few
// samples a ray, whose σ̂ `end_opaque` reads to end the rays already opaque (their `resume`
// entry set done), then the rest of the rays still going. Late in training most marched
// samples lie behind surfaces, and the first round's room keeps their σ̂ from being evaluated.
// Passes: `end_opaque` (after the first round; also the ray count into `kept_batch`), `count`
// (kept samples per ray over both rounds, into `kept`), march.wgsl's scan over `kept`
// (offsets, `kept_batch.n_samples`), `copy` (the kept samples; a ray dropped in either round
// is dropped). The transmittance is volume.wgsl's, term for term, with the ngp model's exp
// density, over a ray's first round and then its rest: the one march's.

struct Visibility {
    min_transmittance: f32,
    geo_stride: u32, // floats per `geo` row
    sigma_col: u32,  // column of σ̂ in a row
    // Samples of optical thickness below this are empty space (nerfacc's alpha_thre): not
    // kept, and no part of the transmittance here or in the volume pass after (0: none).
    min_tau: f32,
}

@group(0) @binding(0) var<uniform> prm: Visibility;
@group(0) @binding(1) var<storage, read> batch: Batch;                     // the march's
@group(0) @binding(2) var<storage, read> marched: array<vec2<u32>>;        // (first, count), first round
@group(0) @binding(3) var<storage, read> samples: array<vec4<f32>>;        // (u, t), (dir, dt)
@group(0) @binding(4) var<storage, read> geo: array<f32>;
@group(0) @binding(5) var<storage, read_write> kept_batch: Batch;
@group(0) @binding(6) var<storage, read_write> kept: array<vec2<u32>>;     // (first, count)
@group(0) @binding(7) var<storage, read_write> kept_samples: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> resume: array<vec4<u32>>;   // march.wgsl's
@group(0) @binding(9) var<storage, read> rest: array<vec2<u32>>;           // the second round's
@group(0) @binding(10) var<storage, read> rest_samples: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read> rest_geo: array<f32>;

fn ray_index(wid: vec3<u32>, lid: u32) -> u32 {
    return group_index(wid) * 64u + lid;
}

// A ray's march: transmittance, optical depth, samples kept.
struct Seen {
    trans: f32,
    optical: f32,
    kept: u32,
}

// Sample i of a ray's march through its first round's range `first`, then its second's:
// (round, index in that round's samples).
fn sample_at(first: vec2<u32>, second: vec2<u32>, i: u32) -> vec2<u32> {
    if (i < first.y) {
        return vec2<u32>(0u, first.x + i);
    }
    return vec2<u32>(1u, second.x + i - first.y);
}

fn tau_of(at: vec2<u32>) -> f32 {
    let s = at.y;
    if (at.x == 0u) {
        return exp(geo[s * prm.geo_stride + prm.sigma_col]) * samples[2u * s + 1u].w;
    }
    return exp(rest_geo[s * prm.geo_stride + prm.sigma_col]) * rest_samples[2u * s + 1u].w;
}

// Whether the march keeps a sample of optical thickness `tau` (not empty space), and if so
// `m` past it.
fn take(m: ptr<function, Seen>, tau: f32) -> bool {
    if (tau < prm.min_tau) {
        return false;
    }
    (*m).optical += tau;
    (*m).trans = exp(-(*m).optical);
    (*m).kept++;
    return true;
}

fn unseen() -> Seen {
    return Seen(1.0, 0.0, 0u);
}

// A ray's march through `first` then `second` until it is opaque.
fn see(first: vec2<u32>, second: vec2<u32>) -> Seen {
    var m = unseen();
    for (var i = 0u; i < first.y + second.y && m.trans >= prm.min_transmittance; i++) {
        _ = take(&m, tau_of(sample_at(first, second, i)));
    }
    return m;
}

@compute @workgroup_size(64)
fn end_opaque(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    let n_rays = batch.n_rays;
    if (r == 0u) {
        kept_batch.n_rays = n_rays;
    }
    if (r >= n_rays) {
        return;
    }
    let range = marched[r];
    // A ray the first round dropped is not marched further (its entry is not its own).
    if (range.x == DROPPED || see(range, vec2<u32>(0u)).trans < prm.min_transmittance) {
        resume[r] = vec4<u32>(0u, 0u, 0u, RESUME_DONE);
    }
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    let first = marched[r];
    let second = rest[r];
    var n = 0u;
    if (first.x != DROPPED && second.x != DROPPED) {
        n = see(first, second).kept;
    }
    kept[r] = vec2<u32>(0u, n);
}

@compute @workgroup_size(64)
fn copy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    let first = marched[r];
    let second = rest[r];
    if (first.x == DROPPED || second.x == DROPPED) {
        kept[r] = vec2<u32>(DROPPED, 0u);
        return;
    }
    let to = kept[r].x;
    if (to == DROPPED) {
        return;
    }
    // `see`'s march, copying what it keeps.
    var m = unseen();
    for (var i = 0u; i < first.y + second.y && m.trans >= prm.min_transmittance; i++) {
        let at = sample_at(first, second, i);
        let k = to + m.kept;
        if (take(&m, tau_of(at))) {
            if (at.x == 0u) {
                kept_samples[2u * k] = samples[2u * at.y];
                kept_samples[2u * k + 1u] = samples[2u * at.y + 1u];
            } else {
                kept_samples[2u * k] = rest_samples[2u * at.y];
                kept_samples[2u * k + 1u] = rest_samples[2u * at.y + 1u];
            }
        }
    }
}
