#import groups
#import batch

// Early ray termination ahead of the field's training passes (nerfacc's render_visibility):
// from σ̂ of every marched sample (the hash grid and the density MLP alone), each ray keeps
// the samples before its transmittance falls below `min_transmittance` — exactly those the
// volume pass goes on to use; it gives the rest zero gradient — and the kept samples are
// packed anew, so that the colour MLP, every backward pass and the weight gradients run on
// them only. Late in training about a third of the marched samples lie behind surfaces.
// Passes: `count` (kept samples per ray into `kept`, and the ray count into `kept_batch`),
// march.wgsl's scan over `kept` (offsets, `kept_batch.n_samples`), `copy` (the kept samples;
// a dropped ray stays dropped). The transmittance is volume.wgsl's, term for term, with the
// ngp model's exp density.

struct Visibility {
    min_transmittance: f32,
    geo_stride: u32, // floats per `geo` row
    sigma_col: u32,  // column of σ̂ in a row
    _p0: u32,
}

@group(0) @binding(0) var<uniform> prm: Visibility;
@group(0) @binding(1) var<storage, read> batch: Batch;                     // the march's
@group(0) @binding(2) var<storage, read> marched: array<vec2<u32>>;        // (first, count)
@group(0) @binding(3) var<storage, read> samples: array<vec4<f32>>;        // (u, t), (dir, dt)
@group(0) @binding(4) var<storage, read> geo: array<f32>;
@group(0) @binding(5) var<storage, read_write> kept_batch: Batch;
@group(0) @binding(6) var<storage, read_write> kept: array<vec2<u32>>;     // (first, count)
@group(0) @binding(7) var<storage, read_write> kept_samples: array<vec4<f32>>;

fn ray_index(wid: vec3<u32>, lid: u32) -> u32 {
    return group_index(wid) * 64u + lid;
}

// The samples of `range` that the volume pass's march visits.
fn visible(range: vec2<u32>) -> u32 {
    var trans = 1.0;
    var optical = 0.0;
    var used = 0u;
    for (; used < range.y; used++) {
        if (trans < prm.min_transmittance) {
            break;
        }
        let s = range.x + used;
        let tau = exp(geo[s * prm.geo_stride + prm.sigma_col]) * samples[2u * s + 1u].w;
        optical += tau;
        trans = exp(-optical);
    }
    return used;
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    let n_rays = batch.n_rays;
    if (r == 0u) {
        kept_batch.n_rays = n_rays;
    }
    if (r >= n_rays) {
        return;
    }
    let range = marched[r];
    var n = 0u;
    if (range.x != DROPPED) {
        n = visible(range);
    }
    kept[r] = vec2<u32>(0u, n);
}

@compute @workgroup_size(64)
fn copy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ray_index(wid, lid);
    if (r >= batch.n_rays) {
        return;
    }
    let src = marched[r];
    if (src.x == DROPPED) {
        kept[r] = vec2<u32>(DROPPED, 0u);
        return;
    }
    let to = kept[r];
    if (to.x == DROPPED) {
        return;
    }
    for (var i = 0u; i < to.y; i++) {
        kept_samples[2u * (to.x + i)] = samples[2u * (src.x + i)];
        kept_samples[2u * (to.x + i) + 1u] = samples[2u * (src.x + i) + 1u];
    }
}
