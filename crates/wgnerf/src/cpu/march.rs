//! Reference of `shaders/march.wgsl`, in the shader's f32 arithmetic operation for operation,
//! so that the samples match exactly.

use std::cmp::Ordering::Less;

use crate::estimator::contract_unit;
use crate::kernels::march::{MarchGpu, DROPPED, RESUME_DONE, RESUME_PAUSED};
use crate::rng;

const TINY: f32 = 1e-9;
/// Where a contracted march ends, in distance along the unit direction (mirrors
/// `march.wgsl`'s, checked by the shader tests).
pub const FAR_NORM: f32 = 1024.0;

fn occupied(bits: &[u32], c: u32) -> bool {
    bits[(c >> 5) as usize] & (1 << (c & 31)) != 0
}

fn v3(f: impl Fn(usize) -> f32) -> [f32; 3] {
    [f(0), f(1), f(2)]
}

/// The shader's `Span`: ray r in the cube's unit coordinates and the part of it marched.
#[derive(Clone, Copy)]
struct Span {
    ou: [f32; 3],
    du: [f32; 3],
    inv: [f32; 3],
    up: [f32; 3],
    s0: f32,
    s_out: f32,
}

fn span(prm: &MarchGpu, rays: &[[f32; 4]], r: u32) -> Option<Span> {
    let (od, d) = (rays[2 * r as usize], rays[2 * r as usize + 1]);
    let inv_n = 1.0 / od[3];
    let du = v3(|a| d[a] * inv_n);
    let ou = v3(|a| (od[a] - prm.lo[a]) * prm.inv_size);
    let inv = v3(|a| 1.0 / if du[a].abs() < TINY { TINY } else { du[a] });
    let ta = v3(|a| (prm.crop_lo[a] - ou[a]) * inv[a]);
    let tb = v3(|a| (prm.crop_hi[a] - ou[a]) * inv[a]);
    let lo = v3(|a| ta[a].min(tb[a]));
    let hi = v3(|a| ta[a].max(tb[a]));
    let s_in = lo[0].max(lo[1]).max(lo[2]).max(0.0);
    let s_out = hi[0].min(hi[1]).min(hi[2]);
    // NaN-safe like the shader: anything but a proper interval is empty.
    if s_in.partial_cmp(&s_out) != Some(Less) {
        return None;
    }
    let j = if prm.jitter != 0 { rng::march_jitter(prm.seed, prm.step, r) } else { 0.0 };
    let up = v3(|a| if du[a] > 0.0 { 1.0 } else { 0.0 });
    Some(Span { ou, du, inv, up, s0: s_in + prm.ds * j, s_out })
}

/// The packed samples of ray `r`: `[(u, t), (unit dir, dt)]` each.
pub fn march_ray(prm: &MarchGpu, rays: &[[f32; 4]], bits: &[u32], r: u32) -> Vec<[[f32; 4]; 2]> {
    march_round(prm, rays, bits, r, [0; 4]).0
}

/// Ray `r`'s samples in one round from its `resume` entry `(k, s bits, samples before,
/// state)`, and the entry the write pass leaves (`prm.round_samples` 0: the whole march, the
/// entry ignored).
pub fn march_round(
    prm: &MarchGpu,
    rays: &[[f32; 4]],
    bits: &[u32],
    r: u32,
    resume: [u32; 4],
) -> (Vec<[[f32; 4]; 2]>, [u32; 4]) {
    let resumes = prm.round_samples != 0 && prm.fresh == 0;
    let done = [0, 0, 0, RESUME_DONE];
    let Some(sp) = span(prm, rays, r) else { return (Vec::new(), done) };
    if resumes && resume[3] == RESUME_DONE {
        return (Vec::new(), done);
    }
    let at = if resumes && resume[3] == RESUME_PAUSED {
        Cursor { k: resume[0], s: f32::from_bits(resume[1]), before: resume[2] }
    } else {
        Cursor { k: 0, s: sp.s0, before: 0 }
    };
    let mut out = Vec::new();
    let (k, s, paused) = if prm.contract != 0 {
        march_contracted(prm, bits, &sp, at, &mut out)
    } else {
        march_lattice(prm, bits, &sp, at, &mut out)
    };
    let state = if paused { RESUME_PAUSED } else { RESUME_DONE };
    let total = at.before + out.len() as u32;
    (out, [k, s.to_bits(), total, state])
}

/// Where a march starts: the shader's `Cursor`.
#[derive(Clone, Copy)]
struct Cursor {
    k: u32,
    s: f32,
    before: u32,
}

/// Whether a round's march stops with `n` samples emitted (the shader checks it after the
/// march's own ends).
fn round_full(prm: &MarchGpu, n: usize) -> bool {
    prm.round_samples != 0 && n as u32 >= prm.round_samples
}

/// The shader's `march_ray`: (k, s, paused) where it stopped.
fn march_lattice(
    prm: &MarchGpu,
    bits: &[u32],
    sp: &Span,
    at: Cursor,
    out: &mut Vec<[[f32; 4]; 2]>,
) -> (u32, f32, bool) {
    let Span { ou, du, inv, up, s0, s_out } = *sp;
    let res = prm.res as f32;
    let mut k = at.k;
    while at.before + (out.len() as u32) < prm.max_samples && k <= prm.max_steps {
        let s = s0 + k as f32 * prm.ds;
        if s.partial_cmp(&s_out) != Some(Less) {
            break;
        }
        if round_full(prm, out.len()) {
            return (k, 0.0, true);
        }
        let p = v3(|a| ou[a] + du[a] * s);
        let cf = v3(|a| (p[a] * res).floor().clamp(0.0, res - 1.0));
        let c = cf[0] as u32 + (cf[1] as u32 + cf[2] as u32 * prm.res) * prm.res;
        if occupied(bits, c) {
            out.push([[p[0], p[1], p[2], s * prm.size], [du[0], du[1], du[2], prm.dt]]);
            k += 1;
        } else {
            let sb = v3(|a| ((cf[a] + up[a]) * (1.0 / res) - ou[a]) * inv[a]);
            let s_exit = sb[0].min(sb[1]).min(sb[2]);
            let kf = ((s_exit - s0) * prm.inv_ds).ceil().clamp(0.0, (prm.max_steps + 1) as f32);
            k = (k + 1).max(kf as u32);
        }
    }
    (k, 0.0, false)
}

/// The shader's `march_contracted`: (k, s, paused) where it stopped.
fn march_contracted(
    prm: &MarchGpu,
    bits: &[u32],
    sp: &Span,
    at: Cursor,
    out: &mut Vec<[[f32; 4]; 2]>,
) -> (u32, f32, bool) {
    let Span { ou, du, inv, up, s0, s_out } = *sp;
    let res = prm.res as f32;
    let (mut k, mut s) = (at.k, at.s);
    while at.before + (out.len() as u32) < prm.max_samples
        && k <= prm.max_steps
        && s.partial_cmp(&s_out) == Some(Less)
    {
        let (u, norm) = contract_unit(v3(|a| ou[a] + du[a] * s));
        if norm.partial_cmp(&FAR_NORM) != Some(Less) {
            break;
        }
        if round_full(prm, out.len()) {
            return (k, s, true);
        }
        let cf = v3(|a| (u[a] * res).floor().clamp(0.0, res - 1.0));
        let c = cf[0] as u32 + (cf[1] as u32 + cf[2] as u32 * prm.res) * prm.res;
        let m = norm.max(1.0);
        let ds = prm.ds * (m * m);
        if occupied(bits, c) {
            out.push([[u[0], u[1], u[2], s * prm.size], [du[0], du[1], du[2], ds * prm.size]]);
            s += ds;
        } else if norm < 1.0 {
            let sb = v3(|a| ((2.0 * ((cf[a] + up[a]) * (1.0 / res)) - 0.5) - ou[a]) * inv[a]);
            let s_exit = sb[0].min(sb[1]).min(sb[2]);
            let kf = ((s_exit - s0) * prm.inv_ds).ceil();
            s = (s + ds).max(s0 + kf * prm.ds);
        } else {
            s += ds;
        }
        k += 1;
    }
    (k, s, false)
}

/// `ray_ranges` and `n_samples` from per-ray counts: exclusive prefix sums, rays that do not
/// fit inside `capacity` entirely dropped.
pub fn pack(counts: &[u32], capacity: u32) -> (Vec<[u32; 2]>, u32) {
    let mut first = 0u32;
    let mut n_samples = 0;
    let ranges = counts
        .iter()
        .map(|&c| {
            let range = if first + c <= capacity {
                n_samples = first + c;
                [first, c]
            } else {
                [DROPPED, 0]
            };
            first += c;
            range
        })
        .collect();
    (ranges, n_samples)
}
