#import groups
#import batch
#import random

// Volume rendering over packed ray ranges (the ngp pipeline), one invocation per pixel, with
// early ray termination as in instant-ngp:
//   sigma_i = act(sigma_hat_i),  a_i = 1 - exp(-sigma_i dt_i),  T_i = prod_{j<i} (1 - a_j),
//   w_i = T_i a_i,  C = sum_{i<N} w_i c_i + T_N bg,
// where the march stops before the first sample that finds T below `min_transmittance`
// (N samples used): the samples behind contribute nothing and get zero gradient.
// `train` fuses forward, loss and backward (instant-ngp's compute_loss kernel): dL/dC, then
// dL/dsigma_hat and dL/drgb of every sample of the ray, re-marching with the colour behind
// sample i taken as the forward total minus the running prefix. `render` is the forward on a
// constant background, with the opacity and the expected z-depth. A pixel is the mean of its
// `sub_rays` consecutive rays (supersampling; 1 for a ray a pixel): an invocation renders a
// pixel, the loss is taken on the mean, and each ray gets its share of dL/dC. Training may
// add mip-NeRF 360's distortion loss of every ray, `distortion` times
//   sum_{i,j} w_i w_j |t_i - t_j| + 1/3 sum_i w_i^2 dt_i
// over its used samples, averaged over the rays: it pulls a ray's weights together, against
// floaters. Its gradient is added; the loss slots keep the photometric loss alone (the batch's
// PSNR is read from it).
// A render in rounds (`march.wgsl`'s `round_samples`) composites each round's samples onto a
// ray's `carry` (`render_round`, one invocation per ray: the march above, resumed), ends the
// rays it finds opaque and counts the rest; `render_finish` then makes the pixels as `render`.

struct Volume {
    sigma_col: u32,          // column of sigma_hat in a `geo` row
    geo_stride: u32,         // floats per `geo` row
    min_transmittance: f32,
    huber_delta: f32,
    background: vec4<f32>,   // constant background (rgb); render always uses it
    random_background: u32,  // train: 1 = a random colour per pixel and step, 0 = `background`
    seed: u32,
    step: u32,
    sub_rays: u32,           // rays per pixel, at most MAX_SUB_RAYS
    distortion: f32,         // train: the distortion loss's weight per unit of t (0: none)
    loss_pixels: u32,        // train: pixels the loss is a mean over (0: the batch's)
    // Render: samples of optical thickness below this are empty space, as training's
    // visibility.wgsl skips them (its kept samples reach train, which takes 0).
    min_tau: f32,
}

override WG: u32;         // invocations per workgroup (the host's indirect group size)
override ACTIVATION: u32; // 0: sigma = exp(sigma_hat), 1: sigma = relu(sigma_hat)
override LOSS: u32;       // 0: squared error, 1: Huber with `huber_delta`

const MAX_SUB_RAYS: u32 = 16u;
// instant-ngp clamps the exponent of the exp activation's derivative, so that one huge
// sigma_hat cannot blow up its gradient (the forward stays unclamped).
const SIGMA_HAT_CLAMP: f32 = 15.0;

@group(0) @binding(0) var<uniform> prm: Volume;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> ray_ranges: array<vec2<u32>>; // (first, count)
@group(0) @binding(3) var<storage, read> samples: array<vec4<f32>>;    // (u, t), (dir, dt)
@group(0) @binding(4) var<storage, read> geo: array<f32>;
@group(0) @binding(5) var<storage, read> rgb: array<vec4<f32>>;
// Bindings 6-8 mean one thing per entry, so that neither binds a storage buffer it does not
// use (train needs 10, past the portable 8 that render keeps to); accessors below name them.
//   6: train `targets` (straight RGBA per pixel), render `rays` ((o, |d|), (d, 0) per ray)
//   7: train `d_sigma` (dL/dsigma_hat per sample), render `depth` (per pixel)
//   8: train `d_rgb` (dL/drgb per sample, xyz), render `color` ((rgb, opacity) per pixel)
@group(0) @binding(6) var<storage, read> per_ray: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> out_scalar: array<f32>;
@group(0) @binding(8) var<storage, read_write> out_vec: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> loss_partials: array<f32>; // per workgroup
@group(0) @binding(10) var<storage, read_write> ray_used: array<u32>;     // samples marched
// Rounds: per ray (fg, optical depth), (depth_t, 0, 0, 0); the march's `resume` entries; the
// rays left to march after the round.
@group(0) @binding(11) var<storage, read_write> carry: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read_write> resume: array<vec4<u32>>;
@group(0) @binding(13) var<storage, read_write> alive: atomic<u32>;

var<workgroup> sums: array<f32, WG>;

// rng::background.
fn random_background(pixel: u32) -> vec3<f32> {
    let key = prm.seed ^ 0x6a09e667u;
    let c = pixel * 3u;
    return vec3<f32>(
        unit(hash3(key, prm.step, c)),
        unit(hash3(key, prm.step, c + 1u)),
        unit(hash3(key, prm.step, c + 2u)),
    );
}

// 1 - exp(-tau) without the cancellation of the direct form for small tau, which turns
// exp's own error (several ulp on some devices) into a large relative error of alpha: the
// series up to tau^6 is exact in f32 below 0.1.
fn one_minus_exp_neg(tau: f32) -> f32 {
    if (tau < 0.1) {
        let t = tau;
        return t * (1.0 - t / 2.0 * (1.0 - t / 3.0 * (1.0 - t / 4.0 * (1.0 - t / 5.0 * (1.0 - t / 6.0)))));
    }
    return 1.0 - exp(-tau);
}

fn sigma_hat(s: u32) -> f32 {
    return geo[s * prm.geo_stride + prm.sigma_col];
}

fn density(sh: f32) -> f32 {
    if (ACTIVATION == 0u) {
        return exp(sh);
    }
    return max(sh, 0.0);
}

fn density_derivative(sh: f32) -> f32 {
    if (ACTIVATION == 0u) {
        return exp(clamp(sh, -SIGMA_HAT_CLAMP, SIGMA_HAT_CLAMP));
    }
    return select(0.0, 1.0, sh > 0.0);
}

struct March {
    fg: vec3<f32>,  // sum_i w_i c_i
    trans: f32,     // T_N
    depth_t: f32,   // sum_i w_i t_i (with depth or distortion)
    used: u32,      // N
    w_sum: f32,     // sum_i w_i (with distortion)
    dist: f32,      // the distortion sum, unweighted (with distortion)
    optical: f32,   // sum_i tau_i: T_N = exp(-optical)
}

fn unmarched() -> March {
    return March(vec3<f32>(0.0), 1.0, 0.0, 0u, 0.0, 0.0, 0.0);
}

fn march(first: u32, count: u32, with_depth: bool, with_distortion: bool) -> March {
    return march_on(unmarched(), first, count, with_depth, with_distortion);
}

// The march over `count` samples from `first`, going on from `m` (its `used` counts this
// call's samples). T is exp of the summed optical depth rather than a running product: the
// product's rounding (and exp's bias) would compound over hundreds of samples.
fn march_on(start: March, first: u32, count: u32, with_depth: bool, with_distortion: bool) -> March {
    var m = start;
    m.used = 0u;
    var optical = m.optical;
    for (; m.used < count; m.used++) {
        if (m.trans < prm.min_transmittance) {
            break;
        }
        let s = first + m.used;
        let dt = samples[2u * s + 1u].w;
        let tau = density(sigma_hat(s)) * dt;
        if (tau < prm.min_tau) {
            continue;
        }
        let w = m.trans * one_minus_exp_neg(tau);
        m.fg += w * rgb[s].xyz;
        if (with_distortion) {
            // Against the samples before: 2 w_i sum_{j<i} w_j (t_i - t_j), and i with itself.
            let t = samples[2u * s].w;
            m.dist += 2.0 * w * (t * m.w_sum - m.depth_t) + w * w * dt / 3.0;
            m.w_sum += w;
            m.depth_t += w * t;
        } else if (with_depth) {
            m.depth_t += w * samples[2u * s].w;
        }
        optical += tau;
        m.trans = exp(-optical);
    }
    m.optical = optical;
    return m;
}

fn n_pixels() -> u32 {
    return batch.n_rays / prm.sub_rays;
}

// Loss of one pixel (already divided by 3 n_pixels) and dL/dC into `grad`.
fn pixel_loss(color: vec3<f32>, target_rgb: vec3<f32>, grad: ptr<function, vec3<f32>>) -> f32 {
    let scale = 1.0 / (3.0 * f32(select(n_pixels(), prm.loss_pixels, prm.loss_pixels != 0u)));
    let diff = color - target_rgb;
    if (LOSS == 0u) {
        *grad = 2.0 * scale * diff;
        return scale * dot(diff, diff);
    }
    // instant-ngp's Huber: d^2 / (2 delta) inside delta, |d| - delta / 2 outside.
    let delta = prm.huber_delta;
    let a = abs(diff);
    let inside = a <= vec3<f32>(delta);
    *grad = scale * select(sign(diff), diff / delta, inside);
    let l = select(a - 0.5 * delta, 0.5 * diff * diff / delta, inside);
    return scale * (l.x + l.y + l.z);
}

// Zero gradients for the samples of ray `ray` from its `start`-th on.
fn zero_gradients(ray: u32, start: u32) {
    let range = ray_ranges[ray];
    if (range.x == DROPPED) {
        return;
    }
    for (var i = start; i < range.y; i++) {
        out_scalar[range.x + i] = 0.0;
        out_vec[range.x + i] = vec4<f32>(0.0);
    }
}

// Forward, loss and backward of one pixel; returns its loss. A pixel with a dropped ray
// has no mean colour: it adds nothing, and its rays' samples get zero gradients.
fn train_pixel(pixel: u32) -> f32 {
    let k = prm.sub_rays;
    var marches: array<March, MAX_SUB_RAYS>;
    var fg = vec3<f32>(0.0);
    var trans_sum = 0.0;
    var dropped = false;
    for (var j = 0u; j < k; j++) {
        let ray = pixel * k + j;
        let range = ray_ranges[ray];
        if (range.x == DROPPED) {
            dropped = true;
            ray_used[ray] = 0u;
            continue;
        }
        marches[j] = march(range.x, range.y, false, prm.distortion != 0.0);
        ray_used[ray] = marches[j].used;
        fg += marches[j].fg;
        trans_sum += marches[j].trans;
    }
    if (dropped) {
        for (var j = 0u; j < k; j++) {
            ray_used[pixel * k + j] = 0u;
            zero_gradients(pixel * k + j, 0u);
        }
        return 0.0;
    }

    var bg = prm.background.rgb;
    if (prm.random_background != 0u) {
        bg = random_background(pixel);
    }
    let tgt = per_ray[pixel];
    var g: vec3<f32>;
    let inv = 1.0 / f32(k);
    let loss = pixel_loss((fg + trans_sum * bg) * inv, tgt.rgb * tgt.a + (1.0 - tgt.a) * bg, &g);
    for (var j = 0u; j < k; j++) {
        backward_ray(pixel * k + j, marches[j], g * inv, bg);
    }
    return loss;
}

// One ray's backward from its share `g` of dL/dC.
fn backward_ray(ray: u32, m: March, g: vec3<f32>, bg: vec3<f32>) {
    let first = ray_ranges[ray].x;
    // dC/dtau_i = T_{i+1} c_i - sum_{j>i} w_j c_j - T_N bg (d w_i/d tau_i = T_{i+1},
    // d w_j/d tau_i = -w_j for j > i, d T_N/d tau_i = -T_N).
    let end = m.trans * bg;
    // The distortion loss D of this ray (weight `lambda`) through its weights likewise:
    // dD/dw_i = 2 (t_i (2 W_<i - W) + S - 2 S_<i) + 2/3 w_i dt_i, with W = sum w and
    // S = sum w t, and sum_j w_j dD/dw_j = 2 D (D is quadratic in w) gives the suffix.
    let lambda = prm.distortion / f32(batch.n_rays);
    let wd_total = 2.0 * m.dist;
    var w_prefix = 0.0;
    var wt_prefix = 0.0;
    var wd_prefix = 0.0;
    var trans = 1.0;
    var optical = 0.0;
    var prefix = vec3<f32>(0.0);
    for (var i = 0u; i < m.used; i++) {
        let s = first + i;
        let sh = sigma_hat(s);
        let dt = samples[2u * s + 1u].w;
        let c = rgb[s].xyz;
        let tau = density(sh) * dt;
        let w = trans * one_minus_exp_neg(tau);
        optical += tau;
        let next = exp(-optical);
        prefix += w * c;
        // Nothing lies behind the last used sample: the rounding of total - prefix there
        // would be all there is, and the seed's far bin (dt 1e10 |d|) would blow it up.
        var behind = m.fg - prefix;
        if (i + 1u == m.used) {
            behind = vec3<f32>(0.0);
        }
        var d_tau = dot(g, next * c - behind - end);
        if (lambda != 0.0) {
            let t = samples[2u * s].w;
            let d_w = 2.0 * (t * (2.0 * w_prefix - m.w_sum) + m.depth_t - 2.0 * wt_prefix) + 2.0 / 3.0 * w * dt;
            w_prefix += w;
            wt_prefix += w * t;
            wd_prefix += w * d_w;
            d_tau += lambda * (next * d_w - (wd_total - wd_prefix));
        }
        out_scalar[s] = d_tau * dt * density_derivative(sh);
        out_vec[s] = vec4<f32>(w * g, 0.0);
        trans = next;
    }
    zero_gradients(ray, m.used);
}

@compute @workgroup_size(WG)
fn train(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let group = group_index(wid);
    let pixel = group * WG + lid;
    var loss = 0.0;
    if (pixel < n_pixels()) {
        loss = train_pixel(pixel);
    }
    sums[lid] = loss;
    workgroupBarrier();
    for (var half = WG / 2u; half > 0u; half /= 2u) {
        if (lid < half) {
            sums[lid] += sums[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        loss_partials[group] = sums[0];
    }
    // Slots past this batch's workgroups may hold an earlier, larger batch's sums: zero
    // them, so that all slots always add up to this step's loss.
    if (group == 0u) {
        let groups = max((n_pixels() + WG - 1u) / WG, 1u);
        for (var slot = groups + lid; slot < arrayLength(&loss_partials); slot += WG) {
            loss_partials[slot] = 0.0;
        }
    }
}

@compute @workgroup_size(WG)
fn render(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let pixel = group_index(wid) * WG + lid;
    if (pixel >= n_pixels()) {
        return;
    }
    let k = prm.sub_rays;
    var color = vec4<f32>(0.0);
    var depth = 0.0;
    for (var j = 0u; j < k; j++) {
        let ray = pixel * k + j;
        let range = ray_ranges[ray];
        var m = unmarched();
        if (range.x != DROPPED) {
            m = march(range.x, range.y, true, false);
        }
        depth += ray_depth(m, ray);
        color += ray_color(m);
    }
    let inv = 1.0 / f32(k);
    out_scalar[pixel] = depth * inv;
    out_vec[pixel] = color * inv;
}

// t runs along the unit direction; z-depth is t / |d| (d has camera z-depth 1).
fn ray_depth(m: March, ray: u32) -> f32 {
    return m.depth_t / per_ray[2u * ray].w;
}

fn ray_color(m: March) -> vec4<f32> {
    return vec4<f32>(m.fg + m.trans * prm.background.rgb, 1.0 - m.trans);
}

fn carried(ray: u32) -> March {
    let a = carry[2u * ray];
    var m = unmarched();
    m.fg = a.xyz;
    m.optical = a.w;
    m.trans = exp(-a.w);
    m.depth_t = carry[2u * ray + 1u].x;
    return m;
}

@compute @workgroup_size(WG)
fn render_round(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let ray = group_index(wid) * WG + lid;
    if (ray >= batch.n_rays) {
        return;
    }
    let range = ray_ranges[ray];
    // Ended in an earlier round (the march gave it nothing since).
    if (resume[ray].w == RESUME_DONE && range.y == 0u) {
        return;
    }
    if (range.x != DROPPED) {
        let m = march_on(carried(ray), range.x, range.y, true, false);
        carry[2u * ray] = vec4<f32>(m.fg, m.optical);
        carry[2u * ray + 1u] = vec4<f32>(m.depth_t, 0.0, 0.0, 0.0);
        if (m.trans < prm.min_transmittance) {
            resume[ray].w = RESUME_DONE;
        }
    }
    if (resume[ray].w != RESUME_DONE) {
        atomicAdd(&alive, 1u);
    }
}

@compute @workgroup_size(WG)
fn render_finish(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let pixel = group_index(wid) * WG + lid;
    if (pixel >= n_pixels()) {
        return;
    }
    let k = prm.sub_rays;
    var color = vec4<f32>(0.0);
    var depth = 0.0;
    for (var j = 0u; j < k; j++) {
        let ray = pixel * k + j;
        let m = carried(ray);
        depth += ray_depth(m, ray);
        color += ray_color(m);
    }
    let inv = 1.0 / f32(k);
    out_scalar[pixel] = depth * inv;
    out_vec[pixel] = color * inv;
}
