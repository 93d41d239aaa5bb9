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
    count_field, forward_bindings, header, partial_sums_head, storage, weight_grad_bindings, Cols, GradIo,
    MlpIo, MlpSpec, OutActivation, TASK_STRUCT,
};

/// Samples (invocations) per workgroup of every lanes kernel.
pub const LANES: u32 = 64;
/// Samples each invocation of the weight-gradient kernel takes of a slice.
const ROWS_PER_LANE: u32 = 64;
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

/// A per-sample row of `n` floats at `c` that a kernel reads (`store` false) or writes a quad
/// at a time: each load or store at a per-lane address costs a CPU rasterizer a scalar loop
/// over the lanes whatever its width, so four floats a step pay a quarter. Loads need the
/// row aligned to quads (a last partial quad stays inside the row); stores need whole quads.
struct Row {
    name: &'static str,
    c: Cols,
    quads: bool,
}

impl Row {
    fn new(name: &'static str, c: Cols, n: u32, store: bool) -> Self {
        let quads = c.stride.is_multiple_of(4) && c.col.is_multiple_of(4) && (!store || n.is_multiple_of(4));
        Row { name, c, quads }
    }

    /// The binding's element type.
    fn ty(&self) -> &'static str {
        if self.quads {
            "array<vec4<f32>>"
        } else {
            "array<f32>"
        }
    }

    /// Index of quad q (quads) or float q (scalars) of sample `smp`'s row.
    fn at(&self, q: u32) -> String {
        if self.quads {
            format!("{}[smp * {}u + {}u]", self.name, self.c.stride / 4, self.c.col / 4 + q)
        } else {
            format!("{}[smp * {}u + {}u]", self.name, self.c.stride, self.c.col + q)
        }
    }

    /// `let {tag}{k} = float k;` for the row's first `n` floats (through quads `{tag}q{q}`).
    fn load(&self, s: &mut String, tag: &str, n: u32) {
        if self.quads {
            for q in 0..quads(n) {
                let _ = writeln!(s, "    let {tag}q{q} = {};", self.at(q));
            }
            for k in 0..n {
                let _ = writeln!(s, "    let {tag}{k} = {tag}q{}.{};", k / 4, COMP[(k % 4) as usize]);
            }
        } else {
            for k in 0..n {
                let _ = writeln!(s, "    let {tag}{k} = {};", self.at(k));
            }
        }
    }

    /// Stores the row's first `n` floats from quads `{quad}{q}` (which are zero past `n`).
    fn store(&self, s: &mut String, quad: &str, n: u32) {
        s.push_str("    if (live) {\n");
        if self.quads {
            for q in 0..quads(n) {
                let _ = writeln!(s, "        {} = {quad}{q};", self.at(q));
            }
        } else {
            for k in 0..n {
                let _ = writeln!(s, "        {} = {quad}{}.{};", self.at(k), k / 4, COMP[(k % 4) as usize]);
            }
        }
        s.push_str("    }\n");
    }
}

/// Whether every hidden layer is whole quads, so that `acts` and `dz` rows are too.
fn hidden_quads(spec: &MlpSpec) -> bool {
    spec.hidden.iter().all(|h| h % 4 == 0)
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
    let aw = spec.acts_width();
    let x = Row::new("x", io.x, spec.n_in, false);
    let y = Row::new("y", io.y, spec.n_out, true);
    let acts = |col: u32| Row { name: "acts", c: Cols { col, stride: aw }, quads: hidden_quads(spec) };
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, if training { "lanes forward, training" } else { "lanes forward, inference" }, spec);
    forward_bindings(&mut s, training, [x.ty(), y.ty(), acts(0).ty()]);
    stage_weights(&mut s, spec, io);
    entry(&mut s, "forward", io);
    x.load(&mut s, "i", spec.n_in);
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
        if last {
            y.store(&mut s, "o_", spec.n_out);
        } else if training {
            acts(spec.act_col(l)).store(&mut s, &format!("h{l}_"), shape.fan_out);
        }
    }
    s.push_str("}\n");
    crate::shaders::compose("generated lanes MLP forward", &s)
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
    let a = grads.dy_a;
    let q = hidden_quads(spec);
    let acts_at = |l: usize| Row { name: "acts", c: Cols { col: spec.act_col(l), stride: aw }, quads: q };
    let dz_at = |col: u32| Row { name: "dz", c: Cols { col, stride: dw }, quads: q };
    let y = Row::new("y", io.y, no, false);
    let dy_a = Row::new("dy_a", a.at, a.width, false);
    let dx = Row::new("dx", grads.dx, grads.n_dx, true);
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, "lanes backward", spec);
    for (i, name) in super::backward_bindings(spec, grads).iter().enumerate() {
        match *name {
            "batch" => storage(&mut s, i, name, false, "Batch"),
            "params" | "dy_b" => storage(&mut s, i, name, false, "array<f32>"),
            "acts" => storage(&mut s, i, name, false, acts_at(0).ty()),
            "y" => storage(&mut s, i, name, false, y.ty()),
            "dy_a" => storage(&mut s, i, name, false, dy_a.ty()),
            "dz" => storage(&mut s, i, name, true, dz_at(0).ty()),
            _ => storage(&mut s, i, name, true, dx.ty()),
        }
    }
    stage_weights(&mut s, spec, io);
    entry(&mut s, "backward", io);
    // The output gradient: the sources' sum through the output activation.
    dy_a.load(&mut s, "dya", a.width);
    if spec.out_activation == OutActivation::Sigmoid {
        y.load(&mut s, "y", no);
    }
    for c in 0..no {
        let mut terms = Vec::new();
        if (a.out..a.out + a.width).contains(&c) {
            terms.push(format!("dya{}", c - a.out));
        }
        if let Some(b) = grads.dy_b.filter(|b| b.out == c) {
            terms.push(format!("dy_b[smp * {}u + {}u]", b.at.stride, b.at.col));
        }
        let sum = if terms.is_empty() { "0.0".into() } else { terms.join(" + ") };
        let _ = writeln!(s, "    var go{c} = {sum};");
        if spec.out_activation == OutActivation::Sigmoid {
            let _ = writeln!(s, "    go{c} *= y{c} * (1.0 - y{c});");
        }
    }
    pack(&mut s, &format!("g{n_hidden}"), no, |c| format!("go{c}"));
    // The output quads, with the row's zero padding.
    dz_at(aw).store(&mut s, &format!("g{n_hidden}_"), dw - aw);
    // dx accumulates over the layers that read the network input (the first and the skip).
    let mut dx_terms: Vec<Vec<String>> = vec![Vec::new(); grads.n_dx as usize];
    for l in (1..=n_hidden).rev() {
        let shape = layers[l];
        let h = shape.n_prev;
        acts_at(l - 1).load(&mut s, &format!("h{l}_"), h);
        for k in 0..h {
            let _ = writeln!(
                s,
                "    let gp{l}_{k} = select(0.0, {}, h{l}_{k} > 0.0);",
                transposed(spec, &offs, l, k),
            );
        }
        if spec.skip == Some(l) {
            for (k, terms) in dx_terms.iter_mut().enumerate() {
                terms.push(transposed(spec, &offs, l, h + k as u32));
            }
        }
        pack(&mut s, &format!("g{}", l - 1), h, |k| format!("gp{l}_{k}"));
        dz_at(spec.dz_col(l - 1)).store(&mut s, &format!("g{}_", l - 1), h);
    }
    for (k, terms) in dx_terms.iter_mut().enumerate() {
        terms.push(transposed(spec, &offs, 0, k as u32));
        let _ = writeln!(s, "    let dx{k} = {};", terms.join(" + "));
    }
    if grads.n_dx > 0 {
        pack(&mut s, "dx", grads.n_dx, |k| format!("dx{k}"));
        dx.store(&mut s, "dx_", grads.n_dx);
    }
    s.push_str("}\n");
    crate::shaders::compose("generated lanes MLP backward", &s)
}

/// Workgroups of the weight-gradient partial sums per slice.
pub fn wgrad_tasks_per_slice(spec: &MlpSpec) -> u32 {
    spec.wgrad_tasks(KB, 4 * JQ).len() as u32
}

/// The weight-gradient kernels (entry points `partial_sums` and `reduce`), the same
/// bindings and partials layout as the tiled ones, over slices of `SLICE_ROWS` samples.
pub fn weight_grad_source(spec: &MlpSpec, io: &MlpIo, max_samples: u32, write: super::GradWrite) -> String {
    let tasks = spec.wgrad_tasks(KB, 4 * JQ);
    let np = spec.n_params();
    let (aw, dw) = (spec.acts_width(), spec.dz_width());
    let cap = max_samples.div_ceil(SLICE_ROWS).max(1) * SLICE_ROWS;
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, "lanes weight gradients", spec);
    // Rows are read a quad at a time where they are laid out in whole quads (see `Row`).
    // acts and dz rows are whole quads together, when every hidden layer is.
    let x_quads = Row::new("x", io.x, spec.n_in, false).quads;
    let rows_quads = hidden_quads(spec);
    weight_grad_bindings(&mut s, [x_quads, rows_quads, rows_quads]);
    let nacc = KB * JQ;
    let quad = |name: &str, quads: bool, base: &str| {
        if quads {
            format!("{name}[({base}) / 4u + q]")
        } else {
            let c: Vec<String> =
                (0..4).map(|e| format!("{name}[min({base} + 4u * q + {e}u, last)]")).collect();
            format!("vec4<f32>({})", c.join(", "))
        }
    };
    let _ = writeln!(
        s,
        "var<workgroup> red: array<vec4<f32>, {}u>;
{TASK_STRUCT}
// Quad q of the task's inputs of sample `smp`, zero past k_len (a quad's reads past k_len stay
// inside the row, or in the scalar form are clamped to the buffer's `last` float).
fn input(p: Task, smp: u32, q: u32, last: u32) -> vec4<f32> {{
    if (4u * q >= p.k_len) {{
        return vec4<f32>(0.0);
    }}
    var v: vec4<f32>;
    if (p.from_x) {{
        v = {};
    }} else {{
        v = {};
    }}
    return select(vec4<f32>(0.0), v, 4u * q + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(p.k_len));
}}

fn out_grad(p: Task, smp: u32, q: u32, last: u32) -> vec4<f32> {{
    if (4u * q >= p.j_len) {{
        return vec4<f32>(0.0);
    }}
    let v = {};
    return select(vec4<f32>(0.0), v, 4u * q + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(p.j_len));
}}",
        LANES * RED_QUADS,
        quad("x", x_quads, &format!("smp * {}u + {}u + p.col", io.x.stride, io.x.col)),
        quad("acts", rows_quads, &format!("smp * {aw}u + p.col")),
        quad("dz", rows_quads, &format!("smp * {dw}u + p.dz_col")),
    );
    partial_sums_head(&mut s, &tasks, LANES, io.count, SLICE_ROWS, cap);
    let _ = writeln!(
        s,
        "    var acc: array<vec4<f32>, {nacc}u>;
    var bacc: array<vec4<f32>, {JQ}u>;
    let last_x = arrayLength(&x){} - 1u;
    let last_acts = arrayLength(&acts){} - 1u;
    let last_dz = arrayLength(&dz){} - 1u;
    // Rows past the slice's end read row 0 and count for nothing: a lane-dependent branch
    // would run the block under an execution mask on a CPU rasterizer.
    for (var r = 0u; r < {ROWS_PER_LANE}u; r++) {{
        let row = slice * {SLICE_ROWS}u + r * {LANES}u + t;
        let smp = select(0u, row, row < row_end);
        let keep = select(0.0, 1.0, row < row_end);
        let last_in = select(last_acts, last_x, p.from_x);",
        if x_quads { " * 4u" } else { "" },
        if rows_quads { " * 4u" } else { "" },
        if rows_quads { " * 4u" } else { "" },
    );
    for q in 0..JQ {
        let _ = writeln!(
            s,
            "        let d{q} = keep * out_grad(p, smp, {q}u, last_dz);\n        bacc[{q}] += d{q};"
        );
    }
    for kq in 0..KB / 4 {
        let _ = writeln!(s, "        let a{kq} = input(p, smp, {kq}u, last_in);");
        for e in 0..4 {
            let k = 4 * kq + e;
            for q in 0..JQ {
                let i = k * JQ + q;
                let _ = writeln!(
                    s,
                    "        acc[{i}] = fma(vec4<f32>(a{kq}.{}), d{q}, acc[{i}]);",
                    COMP[e as usize]
                );
            }
        }
    }
    // Sum the lanes' blocks through `red`, RED_QUADS quads a round, lane i of the workgroup
    // summing quad i of the round (quads, not floats: a CPU rasterizer pays per load, not per
    // float). Stores into `red` at literal indices of `acc`, which keeps it in registers.
    let _ = writeln!(s, "    }}\n    let dst = slice * {np}u;");
    let store = |s: &mut String, from: &str, q0: u32, nq: u32| {
        for i in 0..nq {
            let _ = writeln!(s, "    red[t * {RED_QUADS}u + {i}u] = {from}[{}u];", q0 + i);
        }
    };
    let _ = writeln!(
        s,
        "    var sum: vec4<f32>;
    var k: u32;
    var j: u32;"
    );
    let sum = format!(
        "        sum = vec4<f32>(0.0);
        for (var l = 0u; l < {LANES}u; l++) {{
            sum += red[l * {RED_QUADS}u + t];
        }}"
    );
    for round in 0..nacc.div_ceil(RED_QUADS) {
        let q0 = round * RED_QUADS;
        let nq = RED_QUADS.min(nacc - q0);
        store(&mut s, "acc", q0, nq);
        let _ = writeln!(
            s,
            "    workgroupBarrier();
    if (t < {nq}u) {{
{sum}
        // Quad t of the round is accumulator {q0} + t: input k, outputs j..j + 4.
        k = ({q0}u + t) / {JQ}u;
        j = (({q0}u + t) % {JQ}u) * 4u;
        for (var e = 0u; e < 4u; e++) {{
            if (k < p.k_len && j + e < p.j_len) {{
                partials[dst + p.w_dst + k * p.w_row + j + e] = sum[e];
            }}
        }}
    }}
    workgroupBarrier();"
        );
    }
    let _ = writeln!(s, "    // Every task reduces its bias sums (keeping barriers in uniform control flow); those\n    // with a bias write them.");
    store(&mut s, "bacc", 0, JQ);
    let _ = writeln!(
        s,
        "    workgroupBarrier();
    if (p.has_b && t < {JQ}u) {{
{sum}
        for (var e = 0u; e < 4u; e++) {{
            if (4u * t + e < p.j_len) {{
                partials[dst + p.b_dst + 4u * t + e] = sum[e];
            }}
        }}
    }}
}}"
    );
    super::reduce_entry(&mut s, io, np, SLICE_ROWS, cap, write);
    crate::shaders::compose("generated lanes MLP weight gradients", &s)
}
