#import groups
#import batch
#import grad_add

// Camera refinement (nerfacto's camera optimizer, SO(3) × R³): a learned correction of each
// training image's pose, PER_IMAGE floats at `params[offset + PER_IMAGE image ..]`: a rotation vector ω, then
// a translation τ in units of the scene cube's side (so that one learning rate suits every
// scene's scale), each padded to four. `correct` moves each training ray of the step:
// o' = o + size τ, d' = R(ω) d (Rodrigues; the camera turns about its centre). `backward` adds
// each ray's share of dL/dω and dL/dτ from dL/du of its samples (u: the hash grid's input; the
// estimator's sample positions s along the ray are held fixed): with p = (o' - lo) / size + s
// d̂' and u = p, or u = contract(p) in contracted space, dL/dτ = Σ dL/dp and, for the rotation,
// dL/dω = J_l(ω)ᵀ (d̂' × Σ s dL/dp) (J_l: SO(3)'s left Jacobian). The colour's dependence on
// the direction is not differentiated: the rays' samples carry the poses' gradient.

override WG: u32 = 64u; // invocations per workgroup (the host sizes dispatches by it)
const PER_IMAGE: u32 = 8u; // floats of an image's correction (ω, pad, τ, pad)

struct Poses {
    lo: vec3<f32>,   // scene cube, world
    size: f32,
    inv_size: f32,
    offset: u32,     // image j's correction is params[offset + PER_IMAGE j ..]
    n_images: u32,
    contract: u32,   // 1: u = contract(p) (march.wgsl's contract_unit)
}

@group(0) @binding(0) var<uniform> prm: Poses;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> params: array<f32>;
@group(0) @binding(3) var<storage, read_write> rays: array<vec4<f32>>; // (o, |d|), (d, image)
@group(0) @binding(4) var<storage, read> ray_ranges: array<vec2<u32>>; // (first, count)
@group(0) @binding(5) var<storage, read> samples: array<vec4<f32>>;   // (u, t), (d̂, dt)
@group(0) @binding(6) var<storage, read> d_points: array<vec4<f32>>;  // (dL/du, 0)
@group(0) @binding(7) var<storage, read_write> grad: array<atomic<u32>>;

fn ray_image(r: u32) -> u32 {
    return min(u32(rays[2u * r + 1u].w), prm.n_images - 1u);
}

fn rotation_of(image: u32) -> vec3<f32> {
    let at = prm.offset + PER_IMAGE * image;
    return vec3<f32>(params[at], params[at + 1u], params[at + 2u]);
}

fn translation_of(image: u32) -> vec3<f32> {
    let at = prm.offset + PER_IMAGE * image + 4u;
    return vec3<f32>(params[at], params[at + 1u], params[at + 2u]);
}

// Below this angle the coefficients below come from their series: 1 - cos θ and θ - sin θ
// cancel, and Vulkan lets sin and cos err by 2^-11.
const SMALL_ANGLE: f32 = 1e-2;

// R(ω) v by Rodrigues' formula, v + (sin θ / θ) ω × v + ((1 - cos θ) / θ²) ω × (ω × v).
fn rotate(w: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    let theta = length(w);
    let t2 = theta * theta;
    var a = 1.0 - t2 / 6.0;
    var b = 0.5 - t2 / 24.0;
    if (theta >= SMALL_ANGLE) {
        a = sin(theta) / theta;
        b = (1.0 - cos(theta)) / t2;
    }
    let wv = cross(w, v);
    return v + a * wv + b * cross(w, wv);
}

// J_l(ω)ᵀ g, with J_l = I + (1 - cos θ)/θ² [ω]× + (θ - sin θ)/θ³ [ω]×².
fn left_jacobian_t(w: vec3<f32>, g: vec3<f32>) -> vec3<f32> {
    let theta = length(w);
    let t2 = theta * theta;
    var a = 0.5 - t2 / 24.0;
    var b = 1.0 / 6.0 - t2 / 120.0;
    if (theta >= SMALL_ANGLE) {
        a = (1.0 - cos(theta)) / t2;
        b = (theta - sin(theta)) / (t2 * theta);
    }
    // [ω]×ᵀ = -[ω]×, and ([ω]×²)ᵀ = [ω]×².
    return g - a * cross(w, g) + b * cross(w, cross(w, g));
}

@compute @workgroup_size(WG)
fn correct(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = group_index(wid) * WG + lid;
    if (r >= batch.n_rays) {
        return;
    }
    let od = rays[2u * r];
    let dv = rays[2u * r + 1u];
    let image = ray_image(r);
    rays[2u * r] = vec4<f32>(od.xyz + prm.size * translation_of(image), od.w);
    rays[2u * r + 1u] = vec4<f32>(rotate(rotation_of(image), dv.xyz), dv.w);
}

// dL/dp from dL/du at p (unit-cube coordinates): u = p in the box; contracted,
// u = (c(2p - 1) + 2) / 4 with c(x) = x inside the unit max-norm ball, (2 - 1/n) x / n beyond
// it (n = max |x_i|, reached on axis k).
fn through_contraction(p: vec3<f32>, g: vec3<f32>) -> vec3<f32> {
    if (prm.contract == 0u) {
        return g;
    }
    let x = 2.0 * p - 1.0;
    let a = abs(x);
    let n = max(max(a.x, a.y), a.z);
    if (n <= 1.0) {
        return 0.5 * g;
    }
    let inv = 1.0 / n;
    var e = vec3<f32>(0.0, 0.0, 1.0);
    if (a.x >= a.y && a.x >= a.z) {
        e = vec3<f32>(1.0, 0.0, 0.0);
    } else if (a.y >= a.z) {
        e = vec3<f32>(0.0, 1.0, 0.0);
    }
    // dc/dx = (2/n - 1/n²) I + x ⊗ ∇n (2/n³ - 2/n²), ∇n = sign(x_k) e_k; du/dp = dc/dx / 2.
    let grad_n = e * sign(dot(x, e));
    let radial = (2.0 * inv - 2.0) * inv * inv;
    return 0.5 * ((2.0 - inv) * inv * g + grad_n * (radial * dot(x, g)));
}

@compute @workgroup_size(WG)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = group_index(wid) * WG + lid;
    if (r >= batch.n_rays) {
        return;
    }
    let range = ray_ranges[r];
    if (range.x == DROPPED || range.y == 0u) {
        return;
    }
    let od = rays[2u * r];
    let du = rays[2u * r + 1u].xyz * (1.0 / od.w);
    let ou = (od.xyz - prm.lo) * prm.inv_size;
    var g_t = vec3<f32>(0.0);
    var g_d = vec3<f32>(0.0);
    for (var i = range.x; i < range.x + range.y; i++) {
        let s = samples[2u * i].w * prm.inv_size;
        let g = through_contraction(ou + du * s, d_points[i].xyz);
        g_t += g;
        g_d += s * g;
    }
    // No gradient (empty space, a ray of faint samples) costs no atomics.
    if (all(g_t == vec3<f32>(0.0)) && all(g_d == vec3<f32>(0.0))) {
        return;
    }
    let image = ray_image(r);
    let g_w = left_jacobian_t(rotation_of(image), cross(du, g_d));
    let at = prm.offset + PER_IMAGE * image;
    for (var k = 0u; k < 3u; k++) {
        add_grad(at + k, g_w[k]);
        add_grad(at + 4u + k, g_t[k]);
    }
}
