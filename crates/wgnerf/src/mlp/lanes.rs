//! The fused MLP kernels for CPU rasterizers (lavapipe): one invocation per sample. A CPU
//! driver runs a workgroup's invocations as the lanes of SIMD registers; a load whose
//! address differs between lanes becomes one scalar load per lane, while a load at the same
//! address for every lane is one broadcast. So the whole network's weights are staged once
//! into workgroup memory and read at literal (lane-uniform) addresses, each sample's
//! activations stay in its lane's registers, and every layer is written out as straight-line
//! multiply-adds. On GPUs the tiled kernels (neuron per invocation) stay the better layout.
//!
//! Weight gradients reduce over samples, which are now lanes: each invocation accumulates a
//! (KB inputs × 4·JQ outputs) block over its share of a slice's samples, then the lanes'
//! blocks are summed through workgroup memory into the slice's partial sums. (Lanes over
//! weights with samples walked in order measured 1.6× slower on lavapipe, 4× with the rows
//! staged in workgroup memory: its loads at loop-varying addresses cost as much as per-lane
//! ones.)

use std::fmt::Write as _;

use super::{
    count_field, forward_bindings, header, partial_sums_head, storage, weight_grad_bindings, GradIo, MlpIo,
    MlpSpec, OutActivation, TASK_STRUCT,
};

/// Samples (invocations) per workgroup of every lanes kernel.
pub const LANES: u32 = 64;
/// Samples each invocation of the weight-gradient kernel takes of a slice.
const ROWS_PER_LANE: u32 = 16;
/// Samples per split-K slice of the weight gradients.
pub const SLICE_ROWS: u32 = LANES * ROWS_PER_LANE;
/// Inputs and output quads of one weight-gradient block.
const KB: u32 = 32;
const JQ: u32 = 4;
/// Quads of workgroup memory the reduction of one block uses per lane and round.
const RED_QUADS: u32 = 16;

const COMP: [&str; 4] = ["x", "y", "z", "w"];

/// Output quads of a layer of `fan_out` neurons.
fn quads(fan_out: u32) -> u32 {
    fan_out.div_ceil(4)
}

/// Quad offsets of each layer's weights (then biases) in the staged copy, and its length.
fn staged(spec: &MlpSpec) -> (Vec<(u32, u32)>, u32) {
    let mut offs = Vec::new();
    let mut at = 0;
    for l in spec.layers() {
        let mq = quads(l.fan_out);
        let w = at;
        at += l.fan_in * mq;
        let b = at;
        if spec.bias {
            at += mq;
        }
        offs.push((w, b));
    }
    (offs, at)
}

/// Bytes of workgroup memory the forward and backward kernels need: all weights, padded to
/// quads.
pub fn workgroup_bytes(spec: &MlpSpec) -> u32 {
    staged(spec).1 * 16
}

/// Copies every layer's weights (and biases) from the store into `ws` as `[k][quad]`, zeros
/// past `fan_out`, then waits for the whole workgroup.
fn stage_weights(s: &mut String, spec: &MlpSpec, io: &MlpIo) {
    let (offs, len) = staged(spec);
    let _ = writeln!(s, "var<workgroup> ws: array<vec4<f32>, {len}u>;");
    let _ = writeln!(s, "fn stage_weights(t: u32) {{");
    for (l, &(w, b)) in spec.layers().iter().zip(&offs) {
        let (fo, mq) = (l.fan_out, quads(l.fan_out));
        let _ = writeln!(
            s,
            "    for (var i = t; i < {n}u; i += {LANES}u) {{
        let k = i / {m}u;
        let j = i % {m}u;
        var v = 0.0;
        if (j < {fo}u) {{
            v = params[{p}u + k * {fo}u + j];
        }}
        ws[{w}u + i / 4u][i % 4u] = v;
    }}",
            n = l.fan_in * mq * 4,
            m = mq * 4,
            p = io.offset + l.w_off
        );
        if spec.bias {
            let _ = writeln!(
                s,
                "    for (var j = t; j < {m}u; j += {LANES}u) {{
        var v = 0.0;
        if (j < {fo}u) {{
            v = params[{p}u + j];
        }}
        ws[{b}u + j / 4u][j % 4u] = v;
    }}",
                m = mq * 4,
                p = io.offset + l.b_off
            );
        }
    }
    let _ = writeln!(s, "    workgroupBarrier();\n}}");
}

/// Bytes of workgroup memory the weight-gradient kernel needs.
pub fn wgrad_workgroup_bytes() -> u32 {
    LANES * RED_QUADS * 16
}

/// The entry point `name` up to the per-sample body: weights staged, `smp` the lane's sample.
/// No early return: code after a lane-dependent return runs under an execution mask on a CPU
/// rasterizer, which makes every load a masked one; lanes past the batch compute on sample 0
/// and their stores are guarded by `live`.
fn entry(s: &mut String, name: &str, io: &MlpIo) {
    let _ = writeln!(
        s,
        "@compute @workgroup_size({LANES})
fn {name}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {{
    stage_weights(t);
    let n = batch.{};
    let live = group_index(wid) * {LANES}u + t < n;
    let smp = select(0u, group_index(wid) * {LANES}u + t, live);",
        count_field(io.count)
    );
}

/// The WGSL expression of input `k` of layer `l`: the previous layer's output `k`, or
/// network input `k - n_prev` (`i{..}`).
fn input(spec: &MlpSpec, l: usize, k: u32) -> String {
    let n_prev = spec.layers()[l].n_prev;
    if k < n_prev {
        format!("h{}_{}.{}", l - 1, k / 4, COMP[(k % 4) as usize])
    } else {
        format!("i{}", k - n_prev)
    }
}

/// The forward kernel (entry point `forward`), the same bindings as the tiled one.
pub fn forward_source(spec: &MlpSpec, io: &MlpIo, training: bool) -> String {
    let layers = spec.layers();
    let (offs, _) = staged(spec);
    let n_hidden = spec.hidden.len();
    let mut s = String::new();
    header(&mut s, if training { "lanes forward, training" } else { "lanes forward, inference" }, spec);
    forward_bindings(&mut s, training);
    stage_weights(&mut s, spec, io);
    entry(&mut s, "forward", io);
    for k in 0..spec.n_in {
        let _ = writeln!(s, "    let i{k} = x[smp * {}u + {}u];", io.x.stride, io.x.col + k);
    }
    for (l, (shape, &(w, b))) in layers.iter().zip(&offs).enumerate() {
        let mq = quads(shape.fan_out);
        let last = l == n_hidden;
        for q in 0..mq {
            let init = if spec.bias { format!("ws[{}u]", b + q) } else { "vec4<f32>(0.0)".into() };
            let _ = writeln!(s, "    var z{l}_{q} = {init};");
            for k in 0..shape.fan_in {
                let _ = writeln!(
                    s,
                    "    z{l}_{q} = fma(vec4<f32>({}), ws[{}u], z{l}_{q});",
                    input(spec, l, k),
                    w + k * mq + q
                );
            }
            if last {
                let act = match spec.out_activation {
                    OutActivation::None => format!("z{l}_{q}"),
                    OutActivation::Sigmoid => format!("1.0 / (1.0 + exp(-z{l}_{q}))"),
                };
                let _ = writeln!(s, "    let o_{q} = {act};");
            } else {
                let _ = writeln!(s, "    let h{l}_{q} = max(z{l}_{q}, vec4<f32>(0.0));");
            }
        }
        s.push_str("    if (live) {\n");
        if last {
            for j in 0..spec.n_out {
                let _ = writeln!(
                    s,
                    "    y[smp * {}u + {}u] = o_{}.{};",
                    io.y.stride,
                    io.y.col + j,
                    j / 4,
                    COMP[(j % 4) as usize]
                );
            }
        } else if training {
            let col = spec.act_col(l);
            for j in 0..shape.fan_out {
                let _ = writeln!(
                    s,
                    "    acts[smp * {}u + {}u] = h{l}_{}.{};",
                    spec.acts_width(),
                    col + j,
                    j / 4,
                    COMP[(j % 4) as usize]
                );
            }
        }
        s.push_str("    }\n");
    }
    s.push_str("}\n");
    crate::shaders::compose(&s, &[crate::shaders::Prelude::Batch])
}

/// `v` packed into quads named `{name}_{q}` (zeros past `len`).
fn pack(s: &mut String, name: &str, len: u32, elem: impl Fn(u32) -> String) {
    for q in 0..quads(len) {
        let c: Vec<String> =
            (0..4).map(|e| if 4 * q + e < len { elem(4 * q + e) } else { "0.0".into() }).collect();
        let _ = writeln!(s, "    let {name}_{q} = vec4<f32>({});", c.join(", "));
    }
}

/// Σ_j W[k][j] g_j of layer `l` as a sum of quad dot products over `g{l}_{q}`.
fn transposed(spec: &MlpSpec, offs: &[(u32, u32)], l: usize, k: u32) -> String {
    let mq = quads(spec.layers()[l].fan_out);
    let w = offs[l].0;
    (0..mq).map(|q| format!("dot(ws[{}u], g{l}_{q})", w + k * mq + q)).collect::<Vec<_>>().join(" + ")
}

/// The backward kernel (entry point `backward`), the same bindings as the tiled one
/// (`super::backward_bindings`).
pub fn backward_source(spec: &MlpSpec, io: &MlpIo, grads: &GradIo) -> String {
    let layers = spec.layers();
    let (offs, _) = staged(spec);
    let n_hidden = spec.hidden.len();
    let (aw, dw, no) = (spec.acts_width(), spec.dz_width(), spec.n_out);
    let mut s = String::new();
    header(&mut s, "lanes backward", spec);
    for (i, name) in super::backward_bindings(spec, grads).iter().enumerate() {
        match *name {
            "batch" => storage(&mut s, i, name, false, "Batch"),
            "dz" | "dx" => storage(&mut s, i, name, true, "array<f32>"),
            _ => storage(&mut s, i, name, false, "array<f32>"),
        }
    }
    stage_weights(&mut s, spec, io);
    entry(&mut s, "backward", io);
    // The output gradient: the sources' sum through the output activation.
    let a = grads.dy_a;
    for c in 0..no {
        let mut terms = Vec::new();
        if (a.out..a.out + a.width).contains(&c) {
            terms.push(format!("dy_a[smp * {}u + {}u]", a.at.stride, a.at.col + c - a.out));
        }
        if let Some(b) = grads.dy_b.filter(|b| b.out == c) {
            terms.push(format!("dy_b[smp * {}u + {}u]", b.at.stride, b.at.col));
        }
        let sum = if terms.is_empty() { "0.0".into() } else { terms.join(" + ") };
        let _ = writeln!(s, "    var go{c} = {sum};");
        if spec.out_activation == OutActivation::Sigmoid {
            let _ = writeln!(
                s,
                "    let y{c} = y[smp * {}u + {}u];\n    go{c} *= y{c} * (1.0 - y{c});",
                io.y.stride,
                io.y.col + c
            );
        }
        let _ = writeln!(
            s,
            "    if (live) {{\n        dz[smp * {dw}u + {}u] = go{c};\n    }}",
            spec.dz_col(n_hidden) + c
        );
    }
    pack(&mut s, &format!("g{n_hidden}"), no, |c| format!("go{c}"));
    // dx accumulates over the layers that read the network input (the first and the skip).
    let mut dx_terms: Vec<Vec<String>> = vec![Vec::new(); grads.n_dx as usize];
    for l in (1..=n_hidden).rev() {
        let shape = layers[l];
        let h = shape.n_prev;
        let col = spec.act_col(l - 1);
        for k in 0..h {
            let _ = writeln!(
                s,
                "    let gp{l}_{k} = select(0.0, {}, acts[smp * {aw}u + {}u] > 0.0);
    if (live) {{
        dz[smp * {dw}u + {}u] = gp{l}_{k};
    }}",
                transposed(spec, &offs, l, k),
                col + k,
                spec.dz_col(l - 1) + k
            );
        }
        if spec.skip == Some(l) {
            for (k, terms) in dx_terms.iter_mut().enumerate() {
                terms.push(transposed(spec, &offs, l, h + k as u32));
            }
        }
        pack(&mut s, &format!("g{}", l - 1), h, |k| format!("gp{l}_{k}"));
    }
    for (k, terms) in dx_terms.iter_mut().enumerate() {
        terms.push(transposed(spec, &offs, 0, k as u32));
        let _ = writeln!(
            s,
            "    let dx{k} = {};\n    if (live) {{\n        dx[smp * {}u + {}u] = dx{k};\n    }}",
            terms.join(" + "),
            grads.dx.stride,
            grads.dx.col + k as u32
        );
    }
    s.push_str("}\n");
    crate::shaders::compose(&s, &[crate::shaders::Prelude::Batch])
}

/// Workgroups of the weight-gradient partial sums per slice.
pub fn wgrad_tasks_per_slice(spec: &MlpSpec) -> u32 {
    spec.wgrad_tasks(KB, 4 * JQ).len() as u32
}

/// The weight-gradient kernels (entry points `partial_sums` and `reduce`), the same
/// bindings and partials layout as the tiled ones, over slices of `SLICE_ROWS` samples.
pub fn weight_grad_source(spec: &MlpSpec, io: &MlpIo, max_samples: u32) -> String {
    let tasks = spec.wgrad_tasks(KB, 4 * JQ);
    let np = spec.n_params();
    let (aw, dw) = (spec.acts_width(), spec.dz_width());
    let cap = max_samples.div_ceil(SLICE_ROWS).max(1) * SLICE_ROWS;
    let mut s = String::new();
    header(&mut s, "lanes weight gradients", spec);
    weight_grad_bindings(&mut s);
    let nacc = KB * JQ;
    let _ = writeln!(
        s,
        "var<workgroup> red: array<vec4<f32>, {}u>;
{TASK_STRUCT}
fn input(p: Task, smp: u32, k: u32) -> f32 {{
    if (k >= p.k_len) {{
        return 0.0;
    }}
    if (p.from_x) {{
        return x[smp * {xs}u + {xc}u + p.col + k];
    }}
    return acts[smp * {aw}u + p.col + k];
}}

fn out_grad(p: Task, smp: u32, j: u32) -> f32 {{
    if (j >= p.j_len) {{
        return 0.0;
    }}
    return dz[smp * {dw}u + p.dz_col + j];
}}",
        LANES * RED_QUADS,
        xs = io.x.stride,
        xc = io.x.col,
    );
    partial_sums_head(&mut s, &tasks, LANES, io.count, SLICE_ROWS, cap);
    let _ = writeln!(
        s,
        "    var acc: array<vec4<f32>, {nacc}u>;
    var bacc: array<vec4<f32>, {JQ}u>;
    // Rows past the slice's end read row 0 and count for nothing: a lane-dependent branch
    // would run the block under an execution mask on a CPU rasterizer.
    for (var r = 0u; r < {ROWS_PER_LANE}u; r++) {{
        let row = slice * {SLICE_ROWS}u + r * {LANES}u + t;
        let smp = select(0u, row, row < row_end);
        let keep = select(0.0, 1.0, row < row_end);"
    );
    for q in 0..JQ {
        let o: Vec<String> = (0..4).map(|e| format!("out_grad(p, smp, {}u)", 4 * q + e)).collect();
        let _ =
            writeln!(s, "        let d{q} = keep * vec4<f32>({});\n        bacc[{q}] += d{q};", o.join(", "));
    }
    for k in 0..KB {
        let _ = writeln!(s, "        let a{k} = vec4<f32>(input(p, smp, {k}u));");
        for q in 0..JQ {
            let i = k * JQ + q;
            let _ = writeln!(s, "        acc[{i}] = fma(a{k}, d{q}, acc[{i}]);");
        }
    }
    // Sum the lanes' blocks through `red`, RED_QUADS quads a round; then lane e of the
    // workgroup owns float e of the round.
    let _ = writeln!(s, "    }}\n    let dst = slice * {np}u;");
    for round in 0..nacc.div_ceil(RED_QUADS) {
        let q0 = round * RED_QUADS;
        let nq = RED_QUADS.min(nacc - q0);
        let _ = writeln!(
            s,
            "    for (var i = 0u; i < {nq}u; i++) {{
        red[t * {RED_QUADS}u + i] = acc[{q0}u + i];
    }}
    workgroupBarrier();
    if (t < {f}u) {{
        var sum = 0.0;
        for (var l = 0u; l < {LANES}u; l++) {{
            sum += red[l * {RED_QUADS}u + t / 4u][t % 4u];
        }}
        // Float t of the round is accumulator quad {q0} + t / 4, component t % 4.
        let a = {q0}u + t / 4u;
        let k = a / {JQ}u;
        let j = (a % {JQ}u) * 4u + t % 4u;
        if (k < p.k_len && j < p.j_len) {{
            partials[dst + p.w_dst + k * p.w_row + j] = sum;
        }}
    }}
    workgroupBarrier();",
            f = nq * 4
        );
    }
    let _ = writeln!(
        s,
        "    // Every task reduces its bias sums (keeping barriers in uniform control flow); those
    // with a bias write them.
    for (var i = 0u; i < {JQ}u; i++) {{
        red[t * {RED_QUADS}u + i] = bacc[i];
    }}
    workgroupBarrier();
    if (p.has_b && t < p.j_len) {{
        var sum = 0.0;
        for (var l = 0u; l < {LANES}u; l++) {{
            sum += red[l * {RED_QUADS}u + t / 4u][t % 4u];
        }}
        partials[dst + p.b_dst + t] = sum;
    }}
}}"
    );
    super::reduce_entry(&mut s, io, np, SLICE_ROWS, cap);
    crate::shaders::compose(&s, &[crate::shaders::Prelude::Batch])
}
